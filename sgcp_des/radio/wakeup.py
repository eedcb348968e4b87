"""A SimPy event re-armed in place: a callback at chosen later times without a new event
object (or a process and its generator) per wake-up."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import simpy
from simpy.core import EventPriority
from simpy.events import NORMAL


class Rearmed(simpy.Event):
    """An event that calls ``fn(event)`` and is scheduled again by :meth:`arm` once
    processed (SimPy's :meth:`~simpy.core.Environment.schedule`, one event id per arming as
    a new timeout or a process's initialisation takes, so ties at one instant keep the order
    of those): a periodic or stepwise callback without a new event object per wake-up."""

    def __init__(self, env: simpy.Environment, fn: Callable[[Any], None]) -> None:
        super().__init__(env)
        self._ok = True  # triggered, as a timeout is
        self._value = None
        self.fn = fn

    def arm(self, delay: int, priority: EventPriority = NORMAL) -> None:
        """Call ``fn`` ``delay`` us (>= 0, else SimPy's Timeout ValueError) from now (the
        event must be new or processed), at SimPy ``priority`` (NORMAL as a timeout, URGENT
        as a process's start)."""
        if delay < 0:  # as simpy's Timeout: an event in the past would move env.now back
            raise ValueError(f"Negative delay {delay}")
        self.callbacks = [self.fn]
        self.env.schedule(self, priority, delay)


class Call(simpy.Event):
    """A one-off callback: ``fn(event)`` ``delay`` us from now, scheduled at construction as
    ``env.timeout(delay)`` with ``fn`` appended to its callbacks would be (same priority,
    same event id order, the same ValueError for a negative delay), in one object set-up.
    Unlike a Timeout it has no ``_delay`` and its value is None."""

    def __init__(self, env: simpy.Environment, delay: int, fn: Callable[[Any], None]) -> None:
        if delay < 0:
            raise ValueError(f"Negative delay {delay}")
        # Event.__init__ inlined, as simpy's Timeout does
        self.env = env
        self.callbacks = [fn]
        self._value = None
        self._ok = True
        env.schedule(self, NORMAL, delay)


def fail_as_process(env: simpy.Environment, exc: Exception) -> None:
    """Let ``exc``, raised by a callback standing in for a process, surface as the failed
    process's would: a fresh event failed with it (scheduled NORMAL at now, so the events
    already queued for this instant run first), whose processing makes ``env.step`` raise
    SimPy's copy of ``exc`` with ``exc`` as ``__cause__``."""
    simpy.Event(env).fail(exc)
