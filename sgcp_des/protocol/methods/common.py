"""Machinery shared by the cooperative-perception methods (SGCP and the baselines).

Per cycle a :class:`CycleCtx` holds what each CAV has: its LiDAR
frame captured at the cycle start, the densities per cell, its own detections, the point
clouds it received for early fusion, and the detection lists it received for late fusion.
Contexts are per cycle, so a message of cycle n that arrives while cycle n+1 runs is matched
to its own cycle (and counted late if it missed its window). At the deadline
``t0 + protocol.t_deadline_ms`` every CAV's held detections are recorded for the mAP
evaluation; anything arriving later is counted late and not used.

Point clouds travel as :class:`~sgcp_des.protocol.messages.PointCloudSegment` messages whose
size is the real encoded size (16 B per point + headers); the simulator carries the points
themselves beside the message (``Packet.payload = (message, cloud)``) so that the receiver
fuses exactly what was delivered.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ...perception import lidar, payload, warm
from ...perception.detector import (
    DET_COLUMNS,
    Detections,
    detect_cloud,
    frame_of,
    held_columns,
)
from ...perception.evaluation import evaluate_held
from ...perception.fusion import late_fusion, late_fusion_many
from ...perception.grid import Boxes, Grid
from ...perception.lidar import LidarFrame, PointCloud
from ...perception.utility import Utility
from ...radio.channel import noise_dbm
from ...radio.types import BROADCAST, Packet
from ...units import ms_to_us
from .. import dataplane
from .. import warm as protocol_warm
from ..arrays import values_at
from ..messages import Detections as DetectionsMsg
from ..messages import Encoding, PointCloudSegment, seal
from ..ratios import deadline_ratios
from ..scheduling import compute_delay_s
from . import Method, linksched

if TYPE_CHECKING:
    from ...mobility import Snapshot

#: node id of the road-side unit (FullPerception); vehicle ids are small non-negative ints
RSU_ID = 1_000_000_000


@dataclass
class CavFrame:
    """One CAV in one cycle: what it sensed and what it has received so far."""

    vid: int
    cloud: LidarFrame
    xy: np.ndarray  # (2,) m
    v: np.ndarray  # (2,) m/s
    cells: np.ndarray  # cells holding points (sorted)
    rho: np.ndarray  # points/m^2 of ``cells``
    sens_cells: np.ndarray  # sensing region G_i^sens
    own: Detections | None = None
    result: Detections | None = None  # own or early-fused detections (what it broadcasts)
    result_source: str = "own"
    #: the upload parts received, in order (:func:`payload.decode_received` decodes them)
    uploads: list[PointCloud | payload.EncodedCloud] = field(default_factory=list)
    upload_cells: list[np.ndarray] = field(default_factory=list)
    received: list[Detections] = field(default_factory=list)

    def rho_of(self, cells: np.ndarray) -> np.ndarray:
        """Own density rho_i,g of ``cells`` (0 where no point), points/m^2."""
        return values_at(self.cells, self.rho, cells)


@dataclass
class CycleCtx:
    """Everything of one cycle."""

    cycle: int
    t0: int
    boxes: Boxes
    frames: dict[int, CavFrame]
    measuring: bool
    closed: bool = False
    #: CAVs whose result of this cycle is final (fused): later uploads to them are late
    fused: set[int] = field(default_factory=set)


class CooperativeMethod(Method):
    """Base of NC, RS, MUG, FullPerception and SGCP: perception per cycle, uploads, fusion,
    detection broadcast, the deadline and the mAP evaluation."""

    name = "cooperative"
    uses_radio = True
    late_fusion = True

    def __init__(self, sim) -> None:
        super().__init__(sim)
        self.pcfg = self.sc.perception
        self.prot = self.sc.protocol
        self.grid = Grid(self.pcfg.grid_m)
        self.utility = Utility.from_config(self.pcfg)
        self.enc = Encoding.from_config(self.prot)
        self.ufmt = dataplane.UploadFormat.from_config(self.prot)
        self.geometry = lidar.LidarGeometry.from_config(self.pcfg)
        warm.warm_up(self.pcfg)
        protocol_warm.warm_up()
        self._building_edges: lidar.BuildingEdges | None = None  # known once SUMO started
        #: the frames' buffers, reused once a cycle's frames are all dropped
        self._scan_buffers = lidar.ScanBuffers()
        self.cycle_us = sim.cycle_us
        self.deadline_off_us = ms_to_us(self.prot.t_deadline_ms)
        self.cavs: dict[int, Any] = {}  # vid -> agent state (subclass-defined) or None
        self.ctxs: dict[int, CycleCtx] = {}
        self.stats: dict[str, float] = {
            "uploads_sent": 0, "uploads_received": 0, "uploads_late": 0,
            "upload_points_received": 0, "detections_received": 0, "detections_late": 0,
            "fusions": 0, "detector_passes": 0, "fusion_deadline_misses": 0,
            "control_late": 0,
            "dropped_injected": 0, "upload_links": 0, "upload_links_empty": 0,
            "upload_points_sent": 0, "upload_bytes_planned": 0, "upload_bytes_sent": 0,
        }
        #: loss injection for tests: ``drop_filter(vid, packet, t_us) -> True`` discards a
        #: completely received packet before the protocol sees it
        self.drop_filter: Any = None
        self._regions: dict[tuple[float, float, float], np.ndarray] = {}
        # per-cycle column arrays, made tables once at the end (a table per CAV per cycle
        # cost ~1 ms)
        self._det_parts: list[dict[str, np.ndarray]] = []
        self._gt_parts: list[dict[str, np.ndarray]] = []
        self._fusion_ms: list[float] = []
        #: link adaptation tables per grant width (:meth:`_la_tables`)
        self._la_cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        #: per receiver: the key of its last planning_links query and the budget answered
        self._links_memo: dict[int, tuple[tuple[int, bytes, bytes], dataplane.LinkBudget]] = {}

    # ------------------------------------------------------------------ vehicles

    def vehicles_entered(self, ids: np.ndarray, snap: Snapshot) -> None:
        for vid in map(int, ids):
            i = snap.index_of(vid)
            if not bool(snap.is_cav[i]):
                continue
            if self.uses_radio:
                self.sidelink.add_node(vid, (float(snap.x[i]), float(snap.y[i])))
                self.sidelink.set_receiver(vid, self._receiver(vid))
            self.cavs[vid] = self.make_agent(vid)

    def _receiver(self, vid: int):
        # a partial, not a closure: one Python frame less on every delivery
        return functools.partial(self.on_packet, vid)

    def vehicles_left(self, ids: np.ndarray) -> None:
        for vid in map(int, ids):
            if vid in self.cavs:
                self.cav_left(vid)
                del self.cavs[vid]
                if self.uses_radio:
                    self.sidelink.remove_node(vid)

    def positions_updated(self, snap: Snapshot) -> None:
        if not self.uses_radio or not self.cavs:
            return
        ids = np.fromiter(self.cavs.keys(), dtype=np.int64, count=len(self.cavs))
        rows = snapshot_rows(snap, ids)
        self.sidelink.update_positions(ids, np.column_stack([snap.x[rows], snap.y[rows]]))

    def make_agent(self, vid: int) -> Any:
        """Per-CAV protocol state (subclasses)."""
        return None

    def cav_left(self, vid: int) -> None:
        """A CAV leaves the simulation (subclasses clean up their state)."""

    # ------------------------------------------------------------------ cycle

    def region(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        """Cells whose centre is within ``radius_m`` of ``xy`` (memoised within a cycle: the
        protocol asks for the same vehicles' sensing and requirement regions many times)."""
        key = _region_key(xy, radius_m)
        out = self._regions.get(key)
        if out is None:
            out = self.grid.cells_within(np.asarray(xy, dtype=float), radius_m)
            self._regions[key] = out
        return out

    def region_radii(self) -> tuple[float, ...]:
        """Radii (m) of the regions asked around every CAV's position in a cycle (computed
        for all CAVs at once at the cycle start): the sensing and the requirement region."""
        return (float(self.pcfg.r_sens_m), float(self.pcfg.r_req_m))

    def _prime_regions(self, xy: np.ndarray) -> None:
        """:meth:`region` of every position ``xy`` (n, 2) m for each of :meth:`region_radii`,
        in one :meth:`Grid.cells_within_many` call per radius (the same cells, sorted, as one
        call per position)."""
        if len(xy) == 0:
            return
        for radius in self.region_radii():
            owner, cells = self.grid.cells_within_many(xy, radius)
            bounds = np.searchsorted(owner, np.arange(len(xy) + 1)).tolist()
            for k, q in enumerate(xy):
                self._regions.setdefault(_region_key(q, radius), cells[bounds[k]:bounds[k + 1]])

    def cycle_started(self, cycle: int, snap: Snapshot) -> None:
        self._regions.clear()
        ctx = self.build_ctx(cycle, snap)
        self.ctxs[cycle] = ctx
        for old in [c for c in self.ctxs if c < cycle - 2]:
            del self.ctxs[old]
        self.env.process(self._deadline(ctx))
        proc = self.run_cycle(ctx)
        if proc is not None:
            self.env.process(proc)

    def build_ctx(self, cycle: int, snap: Snapshot) -> CycleCtx:
        """LiDAR frames of every CAV at the cycle start, ground truth rows."""
        boxes = Boxes.from_arrays(snap.ids, snap.x, snap.y, snap.heading, snap.length,
                                  snap.width, snap.height, snap.is_cav)
        t0 = int(self.env.now)
        measuring = self.sim.measuring(t0)
        vids = np.fromiter(self.cavs.keys(), dtype=np.int64, count=len(self.cavs))
        rows = snapshot_rows(snap, vids)
        rng = self.sim.rng.get("lidar")
        if self._building_edges is None:
            self._building_edges = lidar.building_edges(self.sim.mobility.buildings)
        frames: dict[int, CavFrame] = {}
        vel = snap.velocity_xy()
        xys = np.column_stack([snap.x[rows], snap.y[rows]]).astype(float)
        self._prime_regions(xys)
        clouds = lidar.scan_many(rows, boxes, self._building_edges, self.pcfg, rng,
                                 self.geometry, self._scan_buffers)
        for vid, r, xy, cloud in zip(vids.tolist(), rows.tolist(), xys, clouds, strict=True):
            cells, rho = cloud.density()
            frames[vid] = CavFrame(vid, cloud, xy.copy(), vel[r].copy(), cells, rho,
                                   self.region(xy, self.pcfg.r_sens_m))
        if measuring:
            n = len(snap.ids)
            gt = {"cycle": np.full(n, cycle, dtype=np.int64),
                  "vehicle": snap.ids.astype(np.int64), "x": snap.x, "y": snap.y,
                  "yaw": snap.heading, "length": snap.length, "width": snap.width,
                  "is_cav": snap.is_cav.astype(bool)}
            self.sim.sinks["ground_truth"].extend(**gt)
            gt["visible"] = np.isin(snap.ids, lidar.visible_ids(f.cloud for f in frames.values()))
            self._gt_parts.append(gt)
        return CycleCtx(cycle, t0, boxes, frames, measuring)

    def run_cycle(self, ctx: CycleCtx):
        """The method's SimPy process for one cycle (a generator), or None."""
        return None

    def own_detections(self, ctx: CycleCtx, vid: int) -> Detections:
        """The CAV's detections from its own frame (computed once per cycle)."""
        fr = ctx.frames[vid]
        if fr.own is None:
            rng = self.sim.rng.get(f"detector/{vid}")
            fr.own = detect_cloud(fr.cloud, ctx.boxes, rng, self.pcfg, "own")
        return fr.own

    def detector_delay_us(self, n_points: int) -> int:
        """Compute delay of a detection pass over ``n_points`` points, us (paper eq.
        T_cp = bits x n_bit / f_i, plus the fixed detector time)."""
        bits_bytes = n_points * self.prot.bytes_per_point
        t_s = compute_delay_s(bits_bytes, self.prot.n_bit_flop, self.prot.f_flops)
        return ms_to_us(self.prot.detector_base_ms) + int(round(t_s * 1e6))

    def fuse(self, ctx: CycleCtx, vid: int) -> tuple[Detections, int]:
        """Early fusion at ``vid``: own points + received uploads -> detector. Returns the
        detections and the compute delay T_cp (us)."""
        fr = ctx.frames[vid]
        if not fr.uploads:
            dets = self.own_detections(ctx, vid)
            return dets, self.detector_delay_us(len(fr.cloud))
        cloud = PointCloud.concat([fr.cloud, *payload.decode_received(fr.uploads)],
                                  self.pcfg.grid_m)
        rng = self.sim.rng.get(f"detector/{vid}")
        dets = detect_cloud(cloud, ctx.boxes, rng, self.pcfg, "early")
        self.stats["fusions"] += 1
        delay = self.detector_delay_us(len(cloud))
        self._fusion_ms.append(delay / 1000.0)
        return dets, delay

    def misses_deadline(self, ready_us: int, deadline_us: int) -> bool:
        """Count one detector pass whose result is ready at ``ready_us``; True (and a miss
        counted) when that is after ``deadline_us``. The pass and its miss are counted
        together, so ``detector_miss_ratio`` has one population."""
        missed = ready_us > deadline_us
        self.count_detector_pass(missed)
        return missed

    def count_detector_pass(self, missed: bool) -> None:
        """One detector pass and, if ``missed``, its deadline miss: counted together so that
        ``detector_miss_ratio`` has one population."""
        self.stats["detector_passes"] += 1
        if missed:
            self.stats["fusion_deadline_misses"] += 1

    def central_schedule(self, x: np.ndarray, rho: np.ndarray, need: np.ndarray,
                         cells: np.ndarray, gain_db: np.ndarray, greedy: bool,
                         rng: np.random.Generator | None = None) -> list:
        """The centralized baselines' link schedule (:func:`linksched.schedule_links`) with
        this run's radio: transmit power, noise of one subchannel, ``protocol.
        baseline_phases`` phases, and the admission SINR of link adaptation: the threshold
        of the lowest MCS whose one-subchannel TB carries one point
        (:func:`dataplane.min_useful_mcs`) plus the BLER-target margin. Returns ``(tx, rx, phase,
        subchannel, mcs, cells)`` per link, the MCS chosen by link adaptation on the planned
        SINR (the scheduler's mean gains) with the same margin the MAC uses. With
        ``channel.inband_emission`` the planned SINR counts the in-band emission of the
        phase's other links as the PHY applies it (:meth:`emission_profile`)."""
        phy, ch = self.sidelink.phy, self.sc.channel
        margin = phy.la_margin_db(1, ch.fast_fading)
        top = int(self.sc.phy.unicast_mcs_max)

        # the planners ask for the same (subchannel, MCS) profile once per candidate resource,
        # mostly at the same planned SINR (-inf: the lowest MCS)
        profiles: dict[tuple[int, int], np.ndarray] = {}
        by_sinr: dict[tuple[int, float], np.ndarray] = {}

        def emission(k: int, sinr_db: float) -> np.ndarray:
            out = by_sinr.get((int(k), float(sinr_db)))
            if out is None:
                key = (int(k), phy.la_mcs(sinr_db, margin, top, 1))
                if key not in profiles:
                    profiles[key] = self.emission_profile(key[0], 1, key[1])
                out = by_sinr[(int(k), float(sinr_db))] = profiles[key]
            return out

        plan = linksched.schedule_links(
            x, rho, need, cells, self.utility.f, comm_range_m=self.prot.comm_range_m,
            gain_db=gain_db, tx_power_dbm=ch.tx_power_dbm,
            noise_dbm=float(noise_dbm(phy.subch_bw_hz, ch.noise_figure_db,
                                      ch.noise_psd_dbm_hz)),
            n_subch=self.sc.phy.subchannels,
            sinr_min_db=float(phy.threshold_db(
                min(dataplane.min_useful_mcs(phy, 1, self.ufmt), phy.max_mcs), 1)) + margin,
            greedy=greedy, n_phases=int(self.prot.baseline_phases), rng=rng,
            emission=emission if ch.inband_emission else None)
        return [(tx, rx, ph, k, phy.la_mcs(sinr, margin, top, 1), c)
                for tx, rx, ph, k, sinr, c in plan]

    def emission_profile(self, first: int, count: int, mcs: int) -> np.ndarray:
        """(K,) received-power profile of a TB on subchannels ``first .. first + count - 1``
        at ``mcs``, relative to its in-band power per subchannel: the PHY's own emission mask
        (:meth:`~sgcp_des.radio.phy.Phy.tb_profile`; 1 on its subchannels, the TS 38.101-1
        in-band emission elsewhere when ``channel.inband_emission``), at the TB's power."""
        sl = self.sidelink
        power = sl.tb_power_dbm(int(count))
        qm = int(sl.phy.qm_table[int(mcs)])
        return sl.phy.tb_profile(int(first), int(count), qm, power,
                                 bool(self.sc.channel.inband_emission))[1]

    def concurrent_mcs(self, rx: int, uploads: list[tuple[int, int, int, int]]) -> list[int]:
        """MCS of each of several uploads ``(tx, first subchannel, width, planned MCS)`` to
        ``rx`` that share their slots, with the in-band emission of the others counted.

        The planned MCS comes from the link's SINR estimate ``S / (I + N)`` (the MAC's
        link adaptation); here the other uploads add ``sum_j S_j E_j[k]`` on each subchannel
        ``k`` of the link (``S_j`` their received power per subchannel, ``E_j`` their
        :meth:`emission_profile`); the effective SINR is the mean over the link's
        subchannels, and link adaptation on it (same margin and cap as the MAC) can only
        lower the MCS. A lower MCS means a lower modulation and more leakage, so the MCSs
        are recomputed until they no longer change (they only fall). Links never measured
        keep their MCS."""
        planned = [int(u[3]) for u in uploads]
        if not self.sc.channel.inband_emission or len(uploads) < 2:
            return planned
        sl = self.sidelink
        sig, inn = [], []
        for tx, _, w, _ in uploads:
            sinr = sl.link_sinr_db(int(tx), int(rx), int(w))
            i_n = sl.link_interference_mw(int(tx), int(rx))
            ok = np.isfinite(sinr) and np.isfinite(i_n)
            inn.append(float(i_n) if ok else np.nan)
            sig.append(float(10.0 ** (sinr / 10.0) * i_n) if ok else np.nan)
        mcs = list(planned)
        for _ in range(linksched.MAX_PROFILE_ROUNDS):
            new = self._leaky_mcs(uploads, planned, mcs, sig, inn)
            if new == mcs:
                break
            mcs = new
        return mcs

    def _leaky_mcs(self, uploads: list[tuple[int, int, int, int]], planned: list[int],
                   mcs: list[int], sig: list[float], inn: list[float]) -> list[int]:
        """One round of :meth:`concurrent_mcs`: each link's MCS under the others' leakage at
        their current MCS ``mcs``."""
        phy, ray = self.sidelink.phy, bool(self.sc.channel.fast_fading)
        top = int(self.sc.phy.unicast_mcs_max)
        leak = [np.zeros(phy.n_subch) if not np.isfinite(s) else
                s * self.emission_profile(k, w, m)
                for (_, k, w, _), m, s in zip(uploads, mcs, sig, strict=True)]
        out = []
        for i, (_, k, w, _) in enumerate(uploads):
            if not np.isfinite(sig[i]):
                out.append(planned[i])
                continue
            extra = sum((leak[j] for j in range(len(uploads)) if j != i),
                        np.zeros(phy.n_subch))
            eff = float(np.mean(sig[i] / (inn[i] + extra[k:k + w])))
            la = phy.la_mcs(10.0 * np.log10(eff), phy.la_margin_db(w, ray), top, w)
            out.append(min(planned[i], int(la)))
        return out

    def phase_grant(self, ctx: CycleCtx, phase: int, subch: int, mcs: int
                    ) -> dataplane.GrantSpec:
        """The one-subchannel grant of a baseline link in ``phase`` of the upload window
        (``protocol.baseline_phases`` equal runs of consecutive slots)."""
        s0, n = self.upload_window(ctx)
        per = n // max(1, int(self.prot.baseline_phases))
        return dataplane.GrantSpec(s0 + int(phase) * per, per, int(subch), 1, int(mcs))

    # ------------------------------------------------------------------ messages

    def upload_window(self, ctx: CycleCtx) -> tuple[int, int]:
        """(first slot, number of slots) of the cycle's upload window
        ``[t0 + t_grant, t0 + t_upload)``."""
        slot_us = self.sidelink.slot_us
        s0 = (ctx.t0 + ms_to_us(self.prot.t_grant_ms)) // slot_us
        s1 = (ctx.t0 + ms_to_us(self.prot.t_upload_ms)) // slot_us
        return int(s0), int(s1 - s0)

    def harq_reserve(self, n_slots: int) -> int:
        """Slots of an ``n_slots`` grant kept for HARQ (:func:`dataplane.harq_reserve_slots`
        at the link-adaptation BLER target; none without HARQ)."""
        if self.sc.mac.harq_max_retx <= 0:
            return 0
        return dataplane.harq_reserve_slots(n_slots, self.sc.phy.la_bler_target,
                                            self.prot.harq_reserve_quantile)

    def grant_plan(self, grant: dataplane.GrantSpec) -> dataplane.GrantPlan:
        """What ``grant`` carries (the same function the planners use)."""
        return dataplane.grant_plan(self.sidelink.phy, grant.mcs, grant.subch_count,
                                    grant.n_slots, self.harq_reserve(grant.n_slots))

    def planning_links(self, rx: int, ids: np.ndarray, max_width: int) -> dataplane.LinkBudget:
        """The grant capacity of each uplink ``ids[k] -> rx`` for widths 1..``max_width``
        (:class:`dataplane.LinkBudget`), at the MCS the MAC's link adaptation picks now for
        that link and width (SINR estimate minus the BLER-target margin,
        :meth:`Sidelink.link_mcs`); a link never measured (or ``ids[k] == rx``) has no
        capacity, so PPS does not schedule it."""
        sl, phy = self.sidelink, self.sidelink.phy
        W = max(1, min(int(max_width), phy.n_subch))
        mcs = np.full((len(ids), W + 1), int(self.sc.phy.la_default_mcs), dtype=np.int64)
        tb = np.zeros((len(ids), W + 1), dtype=np.int64)
        if not sl.has_node(rx):
            return self.link_budget(mcs, tb)
        # Sidelink.link_mcs at a fixed width: link adaptation on this same SINR estimate,
        # every link and width in one query (the same floats as Sidelink.link_sinr_db each)
        # and one compiled pass (the same MCS and bytes as Phy.la_mcs / tb_bytes each)
        srcs = np.asarray(ids, dtype=np.int64)
        sinrs = sl.link_sinr_db_many(srcs.tolist(), rx, W)  # NaN: node not on the sidelink
        # the rest is a pure function of (W, srcs, sinrs) and the run's PHY tables: a leader
        # asks again in every PDPG round, mostly with the same estimates (which can change
        # between rounds: a decoded TB of a member updates its EWMA), so the last answer is
        # kept per receiver, keyed on those bytes (a byte-equal key: the same kernel inputs)
        key = (W, srcs.tobytes(), sinrs.tobytes())
        hit = self._links_memo.get(int(rx))
        if hit is not None and hit[0] == key:
            return hit[1]
        thr, tb_table, margins = self._la_tables(W)
        top = min(int(self.sc.phy.unicast_mcs_max), int(phy.max_mcs))
        mcs, tb = dataplane.planned_links(sinrs, margins, srcs == rx, thr, tb_table, top,
                                          int(self.sc.phy.la_default_mcs))
        # the budget is shared by the callers of equal queries: nobody may write it
        mcs.flags.writeable = False
        tb.flags.writeable = False
        out = self.link_budget(mcs, tb)
        self._links_memo[int(rx)] = (key, out)
        return out

    def _la_tables(self, max_width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The link-adaptation tables of this run's PHY (:func:`dataplane.
        link_adaptation_table`) and the margins (dB) of widths 0..``max_width`` (0 unused),
        made once per run and width."""
        hit = self._la_cache.get(max_width)
        if hit is None:
            phy, ray = self.sidelink.phy, bool(self.sc.channel.fast_fading)
            thr, tb = dataplane.link_adaptation_table(phy)
            margins = np.array([0.0] + [phy.la_margin_db(w, ray)
                                        for w in range(1, max_width + 1)])
            hit = self._la_cache[max_width] = (thr, tb, margins)
        return hit

    def link_budget(self, mcs: np.ndarray, tb_bytes: np.ndarray) -> dataplane.LinkBudget:
        """A :class:`dataplane.LinkBudget` over this run's upload window and HARQ reserve."""
        n_slots = (ms_to_us(self.prot.t_upload_ms) - ms_to_us(self.prot.t_grant_ms)) // (
            self.sidelink.slot_us)
        return dataplane.LinkBudget(tb_bytes, mcs, int(n_slots) - self.harq_reserve(n_slots),
                                    self.ufmt)

    def upload_cells(self, ctx: CycleCtx, src: int, dst: int, cells: np.ndarray,
                     grant: dataplane.GrantSpec, deadline_us: int, cluster: int = -1) -> int:
        """Send ``src``'s points of ``cells`` (in priority order) to ``dst`` on ``grant``.

        The points (cells in the given order) are packed into PointCloudSegment messages
        that each fill one TB of the grant (:func:`dataplane.pack_points`; headers only for
        the messages sent), at most as many messages as the grant has new TBs
        (:meth:`grant_plan`); the lowest-priority points that do not fit are not sent. Each
        message carries its points encoded with ``perception.payload_encoding`` and is sized
        by the encoded bytes. Returns the number of points sent."""
        cloud = payload.upload_cloud(ctx.frames[src].cloud, self.pcfg)
        cells = np.asarray(cells, dtype=np.int64)
        self.stats["upload_links"] += 1
        plan = self.grant_plan(grant)
        self.stats["upload_bytes_planned"] += plan.bytes
        if len(cells) == 0 or len(cloud) == 0:
            self.stats["upload_links_empty"] += 1
            return 0
        # each cell's points in index order (what a stable sort by cell groups together)
        counts, offsets, index = dataplane.points_by_cell(
            np.ascontiguousarray(cloud.cell, dtype=np.int64), cells)
        msg_of, pos, start, k = dataplane.pack_pieces(counts, plan.tb_bytes, plan.n_tbs,
                                                      self.ufmt)
        if len(k) == 0:
            self.stats["upload_links_empty"] += 1
            return 0
        n_msgs = int(msg_of[-1]) + 1
        # the points of every piece in message order, then cut at the message boundaries
        ends = np.cumsum(k)
        piece_bounds = msg_of.searchsorted(np.arange(n_msgs + 1))
        point_bounds = np.concatenate([[0], ends])[piece_bounds]
        segments = payload.encode_segments(
            cloud.take(dataplane.gather_pieces(index, offsets, pos, start, k)), point_bounds,
            self.pcfg)
        now = int(self.env.now)
        packets: list[Packet] = []
        # the messages share read-only slices of two int64 arrays (no copy per message)
        piece_cells = seal(cells[pos])
        piece_points = seal(k.astype(np.int64))
        bounds = piece_bounds.tolist()
        make = PointCloudSegment.of_sealed
        cycle = ctx.cycle
        sent_bytes = 0
        # each segment's packet as :meth:`packet` makes it (the same id order, size, creation
        # time and fields), its size from the segment's own fields without the message
        header = int(self.enc.header_bytes)
        seg_payload = PointCloudSegment.payload_bytes_of
        kind = PointCloudSegment.MSG_TYPE
        new_id = self.sidelink.new_msg_id
        append = packets.append
        for seg, sub in enumerate(segments):
            p0, p1 = bounds[seg], bounds[seg + 1]
            point_bytes = sub.size_bytes
            msg = make(src, dst, cycle, now, cluster, piece_cells[p0:p1],
                       piece_points[p0:p1], seg, n_msgs, point_bytes)
            size = header + seg_payload(p1 - p0, point_bytes)
            append(Packet(new_id(), kind, src, dst, size, now, deadline_us, (msg, sub), cycle))
            sent_bytes += size
        self.stats["upload_bytes_sent"] += sent_bytes
        sent = int(ends[-1])
        self.sidelink.send_on_grant(packets, grant.resources(), mcs=grant.mcs)
        self.stats["uploads_sent"] += len(packets)
        self.stats["upload_points_sent"] += sent
        return int(sent)

    def packet(self, msg: Any, deadline_us: int, payload: Any = None,
               priority: int = 2) -> Packet:
        """The radio packet of protocol message ``msg``: its encoded size on the air, created
        now (``t_created_us`` of the message is the protocol's own timestamp), ``payload``
        defaulting to the message itself."""
        # positional (msg_id, msg_type, src, dst, size_bytes, t_created_us, deadline_us,
        # payload, cycle, priority): cheaper than by keyword, called for every message
        return Packet(self.sidelink.new_msg_id(), msg.msg_type, msg.src, msg.dst,
                      msg.size_bytes(self.enc), int(self.env.now), deadline_us,
                      msg if payload is None else payload, msg.cycle, priority)

    def send_message(self, msg: Any, deadline_us: int, payload: Any = None,
                     priority: int = 2) -> None:
        """Send a protocol message by dynamic selection (unicast or broadcast by ``dst``)."""
        if self.sidelink.has_node(msg.src) and (msg.dst == BROADCAST
                                                or self.sidelink.has_node(msg.dst)):
            self.sidelink.send(self.packet(msg, deadline_us, payload, priority))

    def broadcast_detections(self, ctx: CycleCtx, vid: int, dets: Detections) -> None:
        """CPM-like broadcast of ``dets`` before the cycle deadline (late fusion)."""
        msg = DetectionsMsg.of_boxes(vid, BROADCAST, ctx.cycle, int(self.env.now), dets.x,
                                     dets.y, dets.yaw, dets.length, dets.width, dets.score)
        # labelled "late" once here, not by each receiver: every receiver holds the same list
        self.send_message(msg, ctx.t0 + self.deadline_off_us,
                          payload=(msg, dets.with_source("late")))

    def on_packet(self, vid: int, packet: Packet, t_us: int) -> None:
        """A packet for ``vid`` was completely received at ``t_us``."""
        if self.drop_filter is not None and self.drop_filter(vid, packet, t_us):
            self.stats["dropped_injected"] += 1
            return
        p_loss = self.prot.loss_injection
        if p_loss > 0.0 and self.sim.rng.get(f"loss/{vid}").random() < p_loss:
            self.stats["dropped_injected"] += 1  # protocol.loss_injection (all types)
            return
        self.on_heard(vid, packet)
        kind = packet.msg_type
        ctx = self.ctxs.get(packet.cycle)
        if kind == "point_cloud":
            msg, cloud = packet.payload
            stats = self.stats
            if (ctx is None or ctx.closed or t_us > packet.deadline_us
                    or (fr := ctx.frames.get(vid)) is None or vid in ctx.fused):
                stats["uploads_late"] += 1
                return
            if isinstance(cloud, payload.EncodedCloud) and cloud.sliced:
                # decoded with the consecutive segments of its upload, at the fusion
                n_points = cloud.n_points
            else:
                cloud = cloud.decode()
                n_points = len(cloud)
            fr.uploads.append(cloud)
            fr.upload_cells.append(msg.cells)
            stats["uploads_received"] += 1
            stats["upload_points_received"] += n_points
        elif kind == "detections":
            _, dets = packet.payload
            if ctx is None or ctx.closed or vid not in ctx.frames:
                self.stats["detections_late"] += 1
                return
            ctx.frames[vid].received.append(dets)  # labelled "late" by the sender
            self.stats["detections_received"] += 1
        else:
            self.on_control(vid, packet, t_us, ctx)

    def on_heard(self, vid: int, packet: Packet) -> None:
        """``vid`` received a packet (any type) from ``packet.src`` (subclasses)."""

    def on_control(self, vid: int, packet: Packet, t_us: int, ctx: CycleCtx | None) -> None:
        """Method-specific control messages (subclasses)."""

    # ------------------------------------------------------------------ deadline

    def held_lists(self, ctx: CycleCtx, fr: CavFrame) -> list[Detections]:
        """The lists the ego holds at the deadline: its own or fused result, then the
        received lists when the method uses late fusion (one list: held as it is, more:
        merged by :func:`late_fusion`, :func:`merge_held`). The one place of that choice
        for :meth:`held_detections` and :meth:`_held_columns`."""
        base = fr.result if fr.result is not None else self.own_detections(ctx, fr.vid)
        if not self.late_fusion or not fr.received:
            return [base]
        return [base, *fr.received]

    def held_detections(self, ctx: CycleCtx, fr: CavFrame) -> Detections:
        """What the ego holds at the deadline: its own or fused result, merged with the
        received lists when the method uses late fusion (:meth:`held_lists`)."""
        return merge_held(self.held_lists(ctx, fr), self.pcfg.late_fusion_iou)

    def _held_columns(self, ctx: CycleCtx) -> dict[str, np.ndarray] | None:
        """:func:`held_columns` of what every CAV holds at the deadline (None when no CAV):
        the lists of :meth:`held_lists` merged for all CAVs at once (:func:`late_fusion_many`:
        each broadcast list packed once, one compiled NMS call), the same rows as one
        :meth:`held_detections` per CAV. That per-CAV path is kept where
        :meth:`held_detections` is not this module's (a subclass, a patched class or an
        instance attribute holds something else); where no CAV holds rows, or one CAV holds
        one list unmerged, the table is that list as it is (its dtypes as built)."""
        egos = [(vid, fr) for vid, fr in ctx.frames.items() if vid in self.cavs]
        if not egos:
            return None
        if type(self).held_detections is not _HELD or "held_detections" in vars(self):
            return held_columns(ctx.cycle, [(vid, self.held_detections(ctx, fr))
                                            for vid, fr in egos])
        iou = self.pcfg.late_fusion_iou
        # own detections in CAV order (their draws: per CAV)
        groups = [self.held_lists(ctx, fr) for _, fr in egos]
        rows, counts = late_fusion_many(groups, iou)
        holding = np.flatnonzero(counts).tolist()
        if len(holding) > 1 or (holding and len(groups[holding[0]]) > 1):
            ego_col = np.repeat(np.array([v for v, _ in egos], dtype=np.int64), counts)
            return rows.columns(ctx.cycle, ego_col)
        # no CAV holds rows, or one holds one list unmerged: the table is that list as it is
        # (its dtypes as built), which the merged rows would not keep
        return held_columns(ctx.cycle, [(egos[g][0], groups[g][0]) for g in holding])

    def _deadline(self, ctx: CycleCtx):
        # +1 us: deliveries at exactly the deadline (a slot ending there) are on time
        yield self.env.timeout(self.deadline_off_us + 1)
        ctx.closed = True
        if not ctx.measuring:
            return
        cols = self._held_columns(ctx)
        if cols is not None:
            self._det_parts.append(cols)
            sink = self.sim.sinks["detections"]
            sink.extend(**{c: cols[c] for c in sink.columns})

    # ------------------------------------------------------------------ results

    def finalize(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self._gt_parts:
            gt = frame_of(self._gt_parts, list(self._gt_parts[0]))
            det = frame_of(self._det_parts, DET_COLUMNS)
            ev = evaluate_held(det, gt, self.pcfg)
            out.update({k: ev[k] for k in ("map_03", "map_05", "map_07")})
            out["evaluation"] = ev["evaluation"]
        s = dict(self.stats)
        out.update(deadline_ratios(s))
        if self._fusion_ms:
            out["fusion_ms"] = {"p50": float(np.percentile(self._fusion_ms, 50)),
                                "p99": float(np.percentile(self._fusion_ms, 99))}
        out["protocol"] = {k: float(v) for k, v in s.items()}
        return out


#: the base class's own ``held_detections``: ``_held_columns`` merges all CAVs at once only
#: when that is what ``self.held_detections`` resolves to (not a subclass's, a patch's or an
#: instance attribute's)
_HELD = CooperativeMethod.held_detections


def merge_held(lists: list[Detections], iou_threshold: float) -> Detections:
    """What an ego holds of its :meth:`~CooperativeMethod.held_lists`: one list as it is,
    more merged by :func:`late_fusion` (``iou_threshold``: BEV IoU, dimensionless)."""
    return late_fusion(lists, iou_threshold) if len(lists) > 1 else lists[0]


def _region_key(xy: np.ndarray, radius_m: float) -> tuple[float, float, float]:
    """Memo key of a region: the position to the millimetre (two vehicles are never that
    close) and the radius."""
    return (round(float(xy[0]), 3), round(float(xy[1]), 3), float(radius_m))


def snapshot_rows(snap: Snapshot, ids: np.ndarray) -> np.ndarray:
    """Row of each vehicle id of ``ids`` in ``snap`` (all must be present)."""
    ids = np.asarray(ids, dtype=np.int64)
    if len(ids) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(snap.ids, kind="stable")
    pos = np.searchsorted(snap.ids[order], ids)
    return order[pos]
