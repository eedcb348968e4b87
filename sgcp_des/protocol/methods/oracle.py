"""Random Schedule (RS) and Maximum Utility Greedy (MUG): the paper's centralized baselines.

An *oracle* scheduler (free, instantaneous knowledge of every CAV's true grid densities,
positions and mean channel gains; it sends no control message, which favours these
baselines and is stated as such) builds the candidate upload links between CAVs within
``protocol.comm_range_m`` and places a conflict-free set under the SINR and slot-level
half-duplex constraints (:mod:`.linksched`): RS in a random order, MUG greedily by marginal
utility. Each placed link uploads on one subchannel in its phase of the same window as
SGCP's members (``[t_grant, t_upload)``), over the simulated medium, through the same data
plane as SGCP (:mod:`~sgcp_des.protocol.dataplane`: TBs at the grant's MCS, HARQ reserve,
messages that fill TBs). The MCS is link adaptation on the scheduler's planned SINR (mean
gains, co-channel links of the phase) with the margin the MAC uses; RS/MUG send no
beacons, so the MAC has no estimate of its own and the grant carries the oracle's MCS.
Each receiver fuses what arrived (early fusion). There is no late fusion: a CAV holds its
own (or fused) detections only.
"""

from __future__ import annotations

import numpy as np

from ...units import ms_to_us
from ..arrays import sorted_unique
from .common import CooperativeMethod, CycleCtx


class OracleMethod(CooperativeMethod):
    """RS (``greedy=False``) or MUG (``greedy=True``)."""

    late_fusion = False

    def __init__(self, sim, greedy: bool) -> None:
        super().__init__(sim)
        self.greedy = greedy
        self.name = "mug" if greedy else "rs"
        self.rng = sim.rng.get(f"scheduler/{self.name}")
        self.off = {k: ms_to_us(getattr(self.prot, k)) for k in
                    ("t_claims_ms", "t_grant_ms", "t_upload_ms")}
        self.links_per_cycle: list[int] = []

    def run_cycle(self, ctx: CycleCtx):
        yield self.env.timeout(self.off["t_grant_ms"])
        plan = self.plan(ctx)
        for tx, rx, ph, k, mcs, cells in plan:
            self.upload_cells(ctx, tx, rx, cells, self.phase_grant(ctx, ph, k, mcs),
                              ctx.t0 + self.off["t_upload_ms"])
        yield self.env.timeout(ctx.t0 + self.off["t_upload_ms"] - int(self.env.now))
        receivers = {p[1] for p in plan}
        for vid in list(ctx.frames):
            if vid in receivers and vid in self.cavs:
                self.env.process(self._fuse(ctx, vid))

    def _fuse(self, ctx: CycleCtx, vid: int):
        ctx.fused.add(vid)
        dets, t_cp = self.fuse(ctx, vid)
        if self.misses_deadline(int(self.env.now) + t_cp, ctx.t0 + self.deadline_off_us):
            return
        yield self.env.timeout(t_cp)
        ctx.frames[vid].result = dets

    def plan(self, ctx: CycleCtx) -> list[tuple[int, int, int, int, int, np.ndarray]]:
        """(tx, rx, phase, subchannel, MCS, cells in priority order) of the chosen links."""
        vids = [v for v in ctx.frames if v in self.cavs]
        if len(vids) < 2:
            return []
        frames = [ctx.frames[v] for v in vids]
        x = np.array([fr.xy for fr in frames])
        req = [self.region(p, self.pcfg.r_req_m) for p in x]
        cells = sorted_unique(np.concatenate(req + [fr.cells for fr in frames]))
        rho = np.array([fr.rho_of(cells) for fr in frames])
        need = np.zeros_like(rho, dtype=bool)
        for j, r in enumerate(req):
            need[j, np.searchsorted(cells, r)] = True
        radios = [self.sidelink.radio_of(v) for v in vids]
        gain = self.sidelink.gains.mean_gain_db[np.ix_(radios, radios)]
        plan = self.central_schedule(x, rho, need, cells, gain, self.greedy, self.rng)
        out = [(vids[tx], vids[rx], ph, k, mcs, c) for tx, rx, ph, k, mcs, c in plan]
        if ctx.measuring:
            self.links_per_cycle.append(len(out))
        return out

    def finalize(self):
        out = super().finalize()
        out["scheduler"] = {"links_per_cycle": float(np.mean(self.links_per_cycle))
                            if self.links_per_cycle else 0.0,
                            "oracle": True}
        return out
