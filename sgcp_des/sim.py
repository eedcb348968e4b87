"""Simulation: builds the world from a Scenario, runs it on SimPy, returns Results.

Time is integer microseconds. Cycle n starts at n * T_c (aligned to GNSS time: every vehicle
derives the cycle grid from its own GNSS clock) with a mobility snapshot; the method (SGCP, a
baseline, or plain beacons) runs its per-cycle processes on top of the shared
:class:`~sgcp_des.radio.mac.Sidelink`. Statistics are kept from ``sim.warmup_s`` on; the run
lasts ``warmup_s + duration_s`` simulated seconds. Every vehicle a snapshot reports is
remembered (:meth:`Simulation.vehicles_frame`, ``vehicles.parquet``).
"""

from __future__ import annotations

import contextlib
import gc
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import simpy

from ._jitcache import compile_lock
from .config import Scenario
from .mobility import Snapshot, diff_ids, make_mobility
from .radio.mac import Sidelink
from .rng import RngStreams
from .trace import TraceSinks
from .units import ms_to_us, s_to_us

#: generation-0 threshold of Python's cyclic garbage collector during a run (CPython's
#: default is 700 allocations)
RUN_GC_GEN0 = 50_000


@contextlib.contextmanager
def collector_for_run() -> Iterator[None]:
    """Python's cyclic garbage collector tuned for the event loop, restored afterwards.

    A run allocates millions of short-lived objects (events, packets, TBs) that reference
    counting frees; at CPython's default the collector still walks the young generation every
    700 allocations and every live object (the world built at setup, compiled kernels' caches)
    at each full collection, 3-6 % of an SGCP run. Inside the block the objects alive at its
    start are frozen out of collection (``gc.freeze``) and the young generation is collected
    every :data:`RUN_GC_GEN0` allocations. Garbage cycles are still collected, later; nothing
    the run computes depends on when. A caller that froze objects itself keeps its freeze
    (then nothing is frozen or unfrozen here)."""
    old = gc.get_threshold()
    own_freeze = gc.get_freeze_count() == 0
    if own_freeze:
        gc.freeze()
    gc.set_threshold(RUN_GC_GEN0, old[1], old[2])
    try:
        yield
    finally:
        gc.set_threshold(*old)
        if own_freeze:
            gc.unfreeze()


@dataclass
class Results:
    """What a run returns: metrics (JSON-able) and the simulated time in seconds."""

    metrics: dict[str, Any]
    sim_s: float
    extra: dict[str, Any] = field(default_factory=dict)


class Simulation:
    """One run. Everything a run needs hangs off this object (no globals)."""

    def __init__(self, scenario: Scenario, progress: bool = False) -> None:
        from .protocol.methods import make_method  # methods import sim types lazily

        self.scenario = scenario
        self.progress = progress
        self.env = simpy.Environment()
        self.rng = RngStreams(scenario.sim.seed)
        self.sinks = TraceSinks(scenario.sim.trace_level)
        self.cycle_us = ms_to_us(scenario.sim.cycle_ms)
        self.warmup_us = s_to_us(scenario.sim.warmup_s)
        self.end_us = self.warmup_us + s_to_us(scenario.sim.duration_s)
        self.mobility = make_mobility(scenario, self.rng)
        self.snapshot: Snapshot | None = None
        self.cycle = -1
        self.counters: dict[str, int] = {"vehicles_entered": 0, "vehicles_left": 0,
                                         "cycles": 0}
        self.cbr_samples: list[float] = []
        # the components load (or compile) their kernels as they are built: one process at a
        # time per kernel cache (numba's cache files are not safe for concurrent compiles);
        # the mobility's start (a SUMO warm-up can take minutes) stays outside the lock
        with compile_lock():
            self.sidelink = Sidelink(self.env, scenario, self.rng, self.sinks,
                                     wrap_length_m=self.mobility.wrap_length_m,
                                     buildings=self.mobility.buildings)
            self.method = make_method(scenario.sim.method, self)
            if self.sinks["messages"].enabled:  # the end-of-run kernels load with the world
                from .metrics import warm_up as warm_metrics

                warm_metrics()
        self._closed = False
        # every vehicle a snapshot reported: id -> [first_us, last_us, vtype, is_cav]; last_us
        # of the vehicles in the current snapshot is set when read (_seen_rows)
        self._seen: dict[int, list] = {}
        self.warnings: list[str] = []

    # ------------------------------------------------------------------ helpers for methods

    def measuring(self, t_us: int | None = None) -> bool:
        """True once the warm-up is over (statistics are collected)."""
        return (self.env.now if t_us is None else t_us) >= self.warmup_us

    def cycle_start_us(self, cycle: int) -> int:
        """Start time of cycle ``cycle``, us."""
        return cycle * self.cycle_us

    # ------------------------------------------------------------------ main loop

    def _record_seen(self, snap: Snapshot, prev: Snapshot | None, entered: np.ndarray,
                     left: np.ndarray) -> None:
        """Update :attr:`_seen` for the vehicles that entered or left (O(changes), not
        O(vehicles) per step): a vehicle's last snapshot is ``prev`` when it left, and the
        current one (:meth:`_seen_rows`) while it is still reported."""
        seen = self._seen
        if prev is not None:
            for vid in left.tolist():
                seen[vid][1] = prev.t_us
        if not len(entered):
            return
        t = snap.t_us
        rows = np.searchsorted(snap.ids, entered)
        for i, vid in zip(rows.tolist(), entered.tolist(), strict=True):
            if vid not in seen:
                seen[vid] = [t, t, str(snap.vtype[i]), bool(snap.is_cav[i])]

    def _seen_rows(self) -> dict[int, list]:
        """Every vehicle a snapshot reported: id -> [first_us, last_us, vtype, is_cav]."""
        snap = self.snapshot
        if snap is not None:
            for vid in snap.ids.tolist():
                self._seen[vid][1] = snap.t_us
        return self._seen

    def _apply_snapshot(self, snap: Snapshot, prev: Snapshot | None) -> None:
        entered, left = diff_ids(prev, snap)
        self._record_seen(snap, prev, entered, left)
        self.counters["vehicles_entered"] += len(entered)
        self.counters["vehicles_left"] += len(left)
        self.snapshot = snap
        if len(left):
            self.method.vehicles_left(left)
        if len(entered):
            self.method.vehicles_entered(entered, snap)
        self.method.positions_updated(snap)

    def _driver(self):
        step_us = self.mobility.step_us
        snap = self.mobility.start()
        # SUMO knows its buildings once started: the radio and the LiDAR need them from t = 0
        self.sidelink.set_buildings(self.mobility.buildings)
        self._check_buildings()
        self._apply_snapshot(snap, None)
        t = 0
        bar = None
        if self.progress:
            from tqdm import tqdm

            # disable=None: no bar when stderr is not a terminal (logs, CI, sweeps)
            bar = tqdm(total=round(self.end_us / 1e6, 1), unit="sim-s", leave=False,
                       disable=None, mininterval=0.5,
                       desc=f"{self.scenario.name}/{self.scenario.sim.method}",
                       bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim-s "
                                  "[{elapsed}<{remaining}]")
        next_cycle = 0
        while t < self.end_us:
            if t >= next_cycle * self.cycle_us:
                self.cycle = next_cycle
                self.counters["cycles"] += 1
                self.method.cycle_started(next_cycle, snap)
                if next_cycle % 10 == 0 and self.measuring(t):
                    self._sample_cbr()
                next_cycle += 1
                if bar is not None:
                    bar.update(round(t / 1e6, 1) - bar.n)
            step = min(step_us, self.cycle_us * next_cycle - t)
            yield self.env.timeout(step)
            t = int(self.env.now)
            if t < self.end_us and t % step_us == 0:
                prev = snap
                snap = self.mobility.advance(t)
                self._apply_snapshot(snap, prev)
        if bar is not None:
            bar.n = bar.total
            bar.close()

    def _check_buildings(self) -> None:
        mob = self.scenario.mobility
        if mob.kind == "sumo" and mob.buildings and not self.mobility.buildings:
            self.warn("mobility.buildings: requested, but the SUMO network has no polygon "
                      "whose type names a building: the LiDAR and the radio see no "
                      "buildings (set mobility.buildings = false to silence this)")

    def warn(self, text: str) -> None:
        """Record a warning of this run (run.json ``warnings``) and issue it."""
        self.warnings.append(text)
        warnings.warn(text, UserWarning, stacklevel=2)

    def _sample_cbr(self) -> None:
        """Record the TS 38.215 CBR of every radio (sampled once per simulated second)."""
        self.cbr_samples.extend(self.sidelink.cbr_many(self.sidelink.node_ids()))

    def run(self) -> Results:
        """Run to the end and compute the metrics."""
        from .metrics import compute_metrics

        self.env.process(self._driver())
        with collector_for_run():
            self.env.run(until=self.end_us)
        self.sidelink.flush_messages()
        metrics = compute_metrics(self)
        metrics.update(self.method.finalize())
        return Results(metrics=metrics, sim_s=self.end_us / 1e6)

    # ------------------------------------------------------------------ what the run saw

    def vehicles_frame(self) -> pd.DataFrame:
        """``vehicles.parquet``: one row per vehicle any snapshot reported, plus the RSU when
        the method placed one. Columns: ``id`` (the int64 id used by every other table),
        ``sumo_id`` (the mobility source's name: SUMO/FCD vehicle id, ``veh<i>``/``v<i>`` for
        scripted layouts, ``rsu`` for the RSU), ``vtype``, ``is_cav``, ``is_rsu``,
        ``first_seen_us`` / ``last_seen_us`` (first and last snapshot, us since t = 0, warm-up
        included, that reported it inside the area; the RSU: 0 and the end of the run)."""
        from .protocol.methods.common import RSU_ID

        names = getattr(self.mobility, "names", {})
        rows = [(vid, str(names.get(vid, vid)), vtype, is_cav, False, first, last)
                for vid, (first, last, vtype, is_cav) in sorted(self._seen_rows().items())]
        if self._has_rsu():
            rows.append((RSU_ID, "rsu", "rsu", False, True, 0, self.end_us))
        cols = ["id", "sumo_id", "vtype", "is_cav", "is_rsu", "first_seen_us", "last_seen_us"]
        df = pd.DataFrame(rows, columns=cols)
        return df.astype({"id": np.int64, "sumo_id": str, "vtype": str, "is_cav": bool,
                          "is_rsu": bool, "first_seen_us": np.int64, "last_seen_us": np.int64})

    def _has_rsu(self) -> bool:
        from .protocol.methods.common import RSU_ID

        return RSU_ID in self.sidelink.node_ids()

    def resolved(self) -> dict[str, Any]:
        """What the run resolved from its inputs (run.json ``resolved``): the area of
        interest centre (m; None for sources without one), its radius, the vehicle and CAV
        counts (distinct vehicles ever reported), whether an RSU took part, the number of
        building footprints, and the SUMO command line (SUMO sources only)."""
        vt = self._seen_rows().values()
        aoi = getattr(self.mobility, "aoi_xy", None)
        out: dict[str, Any] = {
            "aoi_center_m": [float(aoi[0]), float(aoi[1])] if aoi is not None else None,
            "aoi_radius_m": float(self.scenario.mobility.aoi_radius_m) if aoi is not None
            else None,
            "vehicles": len(self._seen),
            "cavs": sum(1 for r in vt if r[3]),
            "rsu": self._has_rsu(),
            "buildings": len(self.mobility.buildings),
        }
        command = getattr(self.mobility, "command", None)
        if command is not None:
            out["sumo_command"] = [str(c) for c in command]
        return out

    def close(self) -> None:
        """Release external resources (SUMO). SUMO's own outputs stay staged until
        :meth:`release_outputs`."""
        if not self._closed:
            self._closed = True
            self.mobility.close()

    def release_outputs(self, dest: Path | None) -> list[str]:
        """Move the mobility source's own outputs (SUMO's tripinfo, log, detector files ...)
        into ``dest`` (None: delete them); the file names moved. Call after :meth:`close`."""
        release = getattr(self.mobility, "release_outputs", None)
        return release(dest) if release is not None else []

