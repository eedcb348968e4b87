"""Radio-only method: every radio-equipped vehicle broadcasts a periodic status message with
SB-SPS (the usual Mode 2 PRR study: ``traffic.beacon_bytes`` every ``beacon_period_ms``)."""

from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np
import simpy

from ...radio.types import BROADCAST, Packet
from ...radio.wakeup import Rearmed
from ...units import ms_to_us
from . import Method
from .common import snapshot_rows

if TYPE_CHECKING:
    from ...mobility import Snapshot


class BeaconsMethod(Method):
    """Periodic SB-SPS broadcasts, one flow per radio."""

    name = "beacons"

    def __init__(self, sim) -> None:
        super().__init__(sim)
        self.period_us = ms_to_us(self.sc.traffic.beacon_period_ms)
        self.procs: dict[int, Any] = {}
        self.generated = 0
        self._bytes = self.sc.traffic.beacon_bytes
        self._cycle_us = self.sim.cycle_us
        self._new_id = self.sidelink.new_msg_id

    def _has_radio(self, snap: Snapshot, i: int) -> bool:
        return self.sc.traffic.beacon_senders == "all" or bool(snap.is_cav[i])

    def vehicles_entered(self, ids: np.ndarray, snap: Snapshot) -> None:
        entering: list[tuple[int, int]] = []  # (vehicle id, snapshot index) with a radio
        for vid in map(int, ids):
            i = snap.index_of(vid)
            if self._has_radio(snap, i):
                entering.append((vid, i))
        self.sidelink.reserve_nodes(len(entering))  # one growth of the sensing database
        for vid, i in entering:
            self.sidelink.add_node(vid, (snap.x[i], snap.y[i]))
            self.procs[vid] = self.env.process(self._beacon(vid))

    def vehicles_left(self, ids: np.ndarray) -> None:
        for vid in map(int, ids):
            proc = self.procs.pop(vid, None)
            if proc is not None:
                if proc.is_alive:
                    proc.interrupt("left")
                self.sidelink.remove_node(vid)

    def positions_updated(self, snap: Snapshot) -> None:
        ids = np.fromiter(self.procs.keys(), dtype=np.int64, count=len(self.procs))
        if len(ids):
            rows = snapshot_rows(snap, ids)
            self.sidelink.update_positions(ids, np.column_stack([snap.x[rows], snap.y[rows]]))

    def _beacon(self, vid: int):
        """Start of a vehicle's beacons: the jitter, the SB-SPS flow, the first beacon; the
        later ones follow from :meth:`_tick`, called back by one event per vehicle that is
        scheduled again every period (no process wake-up, no new event per beacon: the
        schedule is the same, in the same order, as with one timeout per beacon)."""
        tr = self.sc.traffic
        rng = self.sim.rng.get(f"traffic/{vid}")
        try:
            if tr.beacon_jitter:
                yield self.env.timeout(int(rng.integers(0, self.period_us)))
            flow = self.sidelink.open_sps(vid, tr.beacon_bytes, tr.beacon_period_ms)
        except simpy.Interrupt:
            return
        timer = Rearmed(self.env, partial(self._tick, vid, flow))
        self._tick(vid, flow, timer)

    def _tick(self, vid: int, flow: Any, timer: Rearmed) -> None:
        """Beacon of ``vid`` now on ``flow``; the next one a period later (``timer``, the
        event calling back). A vehicle that left has its flow closed
        (``Sidelink.remove_node``): its pending tick does nothing."""
        if flow.closed:
            return
        now = int(self.env.now)
        period = self.period_us
        flow.submit(Packet(self._new_id(), "beacon", vid, BROADCAST, self._bytes, now,
                           now + period, None, now // self._cycle_us))
        self.generated += 1
        timer.arm(period)

    def finalize(self) -> dict[str, Any]:
        return {"beacons_generated": self.generated}
