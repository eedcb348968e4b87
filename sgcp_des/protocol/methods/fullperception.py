"""FullPerception (Liang et al. 2025), RSU-assisted, as the SGCP paper runs it (+ late fusion).

An RSU radio stands at the main intersection (the area-of-interest centre; antenna
``channel.rsu_antenna_height_m``, 5 m). Every cycle:

1. ``[0, t_beacon)``: each CAV sends a :class:`~sgcp_des.protocol.messages.BlindSpotRequest`
   to the RSU over PC5 (unicast): position, velocity, the quantised densities of its sensing
   cells and its *blind spots* (cells of its requirement region where its own density is
   below rho_th). These messages go over the air and are counted.
2. ``t_beacon``: the RSU computes link weights from what it *received* (provider i for
   requester j: sum over j's blind cells of f(rho_j + rho_i) - f(rho_j)), detects conflicts
   (slot-level half-duplex, SINR on the same subchannel and phase from the positions and
   the path-loss model, no shadowing knowledge) and assigns (phase, subchannel) resources
   greedily by marginal weight (:mod:`.linksched`); the MCS is link adaptation on that
   planned SINR with the MAC's margin. It sends an
   :class:`~sgcp_des.protocol.messages.UploadAssignment` (resource, window, MCS, cells) to
   each chosen provider (unicast, by ``t_grant``).
3. ``[t_grant, t_upload)``: on-demand uploads of the assigned blind-spot cells to the
   requesters in the assigned phase of the window, on the assigned subchannel, through the
   same data plane as SGCP (:mod:`~sgcp_des.protocol.dataplane`).
4. ``t_upload``: requesters fuse what arrived; every CAV broadcasts its detections (late
   fusion, the paper's "for fair comparison, we augment it with late fusion").

Where the FullPerception paper is silent (request format, message sizes, the RSU's channel
knowledge), the choices above are ours and stated in the README.
"""

from __future__ import annotations

import numpy as np

from ...radio.types import Packet
from ...units import ms_to_us
from ..arrays import sorted_unique
from ..dataplane import GrantSpec
from ..messages import BlindSpotRequest, DensityQuantizer, UploadAssignment
from .common import RSU_ID, CooperativeMethod, CycleCtx


class FullPerceptionMethod(CooperativeMethod):
    """RSU-centralized on-demand uploads plus late fusion."""

    name = "fullperception"
    late_fusion = True

    def __init__(self, sim) -> None:
        super().__init__(sim)
        self.off = {k: ms_to_us(getattr(self.prot, k)) for k in
                    ("t_beacon_ms", "t_grant_ms", "t_upload_ms")}
        self.rsu_xy: np.ndarray | None = None
        self.requests: dict[int, dict[int, BlindSpotRequest]] = {}
        self.assignments: dict[int, dict[int, UploadAssignment]] = {}
        self.links_per_cycle: list[int] = []
        self.quant = DensityQuantizer.from_config(self.prot)

    def _ensure_rsu(self, ctx: CycleCtx) -> None:
        if self.rsu_xy is not None:
            return
        aoi = getattr(self.sim.mobility, "aoi_xy", None)
        if aoi is not None:
            self.rsu_xy = np.asarray(aoi, dtype=float)
        else:
            pts = np.array([fr.xy for fr in ctx.frames.values()]) if ctx.frames else \
                np.zeros((1, 2))
            self.rsu_xy = pts.mean(axis=0)
        self.sidelink.add_node(RSU_ID, tuple(self.rsu_xy),
                               height_m=self.sc.channel.rsu_antenna_height_m)
        self.sidelink.set_receiver(RSU_ID, self._receiver(RSU_ID))

    def run_cycle(self, ctx: CycleCtx):
        self._ensure_rsu(ctx)
        self.requests[ctx.cycle] = {}
        for vid in list(ctx.frames):
            self._send_request(ctx, vid)
        yield self.env.timeout(self.off["t_beacon_ms"])
        self._plan(ctx)
        yield self.env.timeout(ctx.t0 + self.off["t_grant_ms"] - int(self.env.now))
        for vid, a in self.assignments.pop(ctx.cycle, {}).items():
            if vid not in self.cavs or vid not in ctx.frames:
                continue
            spec = GrantSpec(int(a.slot_start), int(a.n_slots), int(a.subchannel), 1,
                             int(a.mcs))
            self.upload_cells(ctx, vid, int(a.receiver), a.cells, spec,
                              ctx.t0 + self.off["t_upload_ms"])
        yield self.env.timeout(ctx.t0 + self.off["t_upload_ms"] - int(self.env.now))
        for vid in list(ctx.frames):
            if vid in self.cavs:
                self.env.process(self._detect_and_broadcast(ctx, vid))
        self.requests.pop(ctx.cycle - 1, None)

    def _send_request(self, ctx: CycleCtx, vid: int) -> None:
        fr = ctx.frames[vid]
        rho = fr.rho_of(fr.sens_cells)
        keep = rho > 0
        req_cells = self.region(fr.xy, self.pcfg.r_req_m)
        blind = req_cells[fr.rho_of(req_cells) < self.pcfg.rho_th]
        msg = BlindSpotRequest(src=vid, dst=RSU_ID, cycle=ctx.cycle, t_created_us=ctx.t0,
                               x_m=float(fr.xy[0]), y_m=float(fr.xy[1]),
                               vx_mps=float(fr.v[0]), vy_mps=float(fr.v[1]),
                               cells=fr.sens_cells[keep],
                               density_code=self.quant.encode(rho[keep]), blind_cells=blind)
        self.send_message(msg, ctx.t0 + self.off["t_beacon_ms"], priority=1)

    def on_control(self, vid: int, packet: Packet, t_us: int, ctx: CycleCtx | None) -> None:
        msg = packet.payload
        if ctx is None or t_us > packet.deadline_us:
            self.stats["control_late"] += 1
            return
        if packet.msg_type == "blind_spot_request" and vid == RSU_ID:
            self.requests.setdefault(msg.cycle, {})[msg.src] = msg
        elif packet.msg_type == "upload_assignment":
            self.assignments.setdefault(msg.cycle, {})[vid] = msg

    def _plan(self, ctx: CycleCtx) -> None:
        reqs = self.requests.get(ctx.cycle, {})
        vids = sorted(reqs)
        if len(vids) < 2:
            return
        x = np.array([[reqs[v].x_m, reqs[v].y_m] for v in vids])
        cells = sorted_unique(np.concatenate([reqs[v].cells for v in vids]
                                             + [reqs[v].blind_cells for v in vids]))
        n = len(vids)
        rho = np.zeros((n, len(cells)))
        need = np.zeros((n, len(cells)), dtype=bool)
        for k, v in enumerate(vids):
            r = reqs[v]
            rho[k, np.searchsorted(cells, r.cells)] = self.quant.decode(r.density_code)
            need[k, np.searchsorted(cells, r.blind_cells)] = True
        # the RSU's planning channel: path loss from the reported positions (no shadowing)
        ch = self.sc.channel
        h = ch.antenna_height_m
        d = np.maximum(np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1), 1.0)
        gain = (-self.sidelink.gains.pathloss_db(d, np.full_like(d, h), np.full_like(d, h))
                + ch.antenna_gain_tx_db + ch.antenna_gain_rx_db)
        plan = self.central_schedule(x, rho, need, cells, gain, greedy=True)
        chosen = 0
        for tx, rx, ph, k, mcs, c in plan:
            g = self.phase_grant(ctx, ph, k, mcs)
            msg = UploadAssignment(src=RSU_ID, dst=vids[tx], cycle=ctx.cycle,
                                   t_created_us=int(self.env.now), receiver=vids[rx],
                                   subchannel=int(k), slot_start=g.slot_start,
                                   n_slots=g.n_slots, cells=c, mcs=int(mcs))
            self.send_message(msg, ctx.t0 + self.off["t_grant_ms"], priority=1)
            chosen += 1
        if ctx.measuring:
            self.links_per_cycle.append(chosen)

    def _detect_and_broadcast(self, ctx: CycleCtx, vid: int):
        fr = ctx.frames[vid]
        if fr.uploads:
            ctx.fused.add(vid)
            dets, t_cp = self.fuse(ctx, vid)
        else:
            dets = self.own_detections(ctx, vid)
            t_cp = max(0, self.detector_delay_us(len(fr.cloud)) - self.off["t_upload_ms"])
        if self.misses_deadline(int(self.env.now) + t_cp, ctx.t0 + self.deadline_off_us):
            return
        if t_cp:
            yield self.env.timeout(t_cp)
        fr.result = dets
        if vid in self.cavs:
            self.broadcast_detections(ctx, vid, dets)

    def finalize(self):
        out = super().finalize()
        out["scheduler"] = {"links_per_cycle": float(np.mean(self.links_per_cycle))
                            if self.links_per_cycle else 0.0, "rsu_xy": (
                                self.rsu_xy.tolist() if self.rsu_xy is not None else None)}
        return out
