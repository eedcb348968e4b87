"""The radio registry of a run: radio index <-> node id, and when a freed index may be reused.

One :class:`RadioRegistry` is shared by the sidelink MAC and the medium (the medium asks it for
an index in ``add_radio`` and returns it in ``remove_radio``); the capacity-sized arrays of the
medium, the gain model and the MAC are indexed by these radio indices.

Reuse rule. A removed radio's index goes to the end of a free list. ``acquire`` takes the
longest-free index once both hold:

* it has been free for :data:`RADIO_REUSE_HOLD_US` (1 s), so the capacity-sized arrays follow the
  most radios present at once instead of every radio that ever entered, while a vehicle that
  leaves and a new one that enters within a beacon period never share an index;
* no item that may still refer to the index is pending: the owner of the pending items (the
  MAC's messages, whose TBs, destination sets and per-receiver arrays are indexed by radio
  index) registers a :class:`PendingWatch`; an index released when the watch's serial was
  ``s`` is reusable only once every item with a serial up to ``s`` is final. Without a watch
  (a medium on its own) the hold alone applies.
"""

from __future__ import annotations

import collections
from typing import Protocol

import numpy as np

#: How long a removed radio's index stays unused before a new radio may take it, us.
RADIO_REUSE_HOLD_US = 1_000_000


class PendingWatch(Protocol):
    """What the registry asks the owner of pending items before reusing an index."""

    def issued_serial(self) -> int:
        """Serial of the newest item issued so far (0: none)."""
        ...

    def oldest_pending_serial(self) -> int | None:
        """Serial of the oldest item not yet final (None: nothing pending)."""
        ...


class RadioRegistry:
    """Radio indices of the nodes present, node ids of every index, and the free list."""

    def __init__(self, hold_us: int = RADIO_REUSE_HOLD_US) -> None:
        self.hold_us = int(hold_us)
        #: node id per radio index (the last node that held it; -1: never issued); grown by
        #: doubling
        self.node_arr = np.full(64, -1, dtype=np.int64)
        self._issued = 0
        #: radio index of every node present
        self.radio_of_node: dict[int, int] = {}
        self._free: collections.deque[tuple[int, int, int]] = collections.deque()
        self._watch: PendingWatch | None = None

    def set_watch(self, watch: PendingWatch | None) -> None:
        """Let ``watch`` hold freed indices while items issued before their release pend."""
        self._watch = watch

    @property
    def issued(self) -> int:
        """Number of radio indices ever issued (every index is below it)."""
        return self._issued

    def _reusable(self, now_us: int) -> bool:
        if not self._free:
            return False
        freed_us, _, serial = self._free[0]
        if freed_us + self.hold_us > now_us:
            return False
        if self._watch is None:
            return True
        oldest = self._watch.oldest_pending_serial()
        return oldest is None or oldest > serial

    def acquire(self, node_id: int, now_us: int) -> int:
        """A radio index for node ``node_id`` at time ``now_us`` (us): the longest-free one when
        it may be reused (module doc), else a new one."""
        node_id = int(node_id)
        if node_id in self.radio_of_node:
            raise ValueError(f"node {node_id} already has radio {self.radio_of_node[node_id]}")
        if self._reusable(int(now_us)):
            idx = self._free.popleft()[1]
        else:
            idx = self._issued
            self._issued += 1
        if idx >= self.node_arr.size:
            grown = np.full(max(2 * self.node_arr.size, idx + 1), -1, dtype=np.int64)
            grown[: self.node_arr.size] = self.node_arr
            self.node_arr = grown
        self.node_arr[idx] = node_id
        self.radio_of_node[node_id] = idx
        return idx

    def release(self, idx: int, now_us: int) -> None:
        """Radio ``idx`` left at ``now_us`` (us): its index joins the free list."""
        idx = int(idx)
        del self.radio_of_node[self.node_of(idx)]
        serial = self._watch.issued_serial() if self._watch is not None else 0
        self._free.append((int(now_us), idx, serial))

    def node_of(self, idx: int) -> int:
        """Node id of radio ``idx`` (the last node that held it)."""
        idx = int(idx)
        if not 0 <= idx < self._issued:
            raise IndexError(f"radio index {idx} was never issued")
        return int(self.node_arr[idx])

    def radio_of(self, node_id: int) -> int | None:
        """Radio index of node ``node_id`` if present, else None."""
        return self.radio_of_node.get(int(node_id))
