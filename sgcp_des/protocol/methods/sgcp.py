"""SGCP (the paper's decentralized framework): glue between the simulator and the CAV agents.

The protocol itself is :class:`~sgcp_des.protocol.agent.CavAgent`, one per CAV, each driven by
its own SimPy process. This module only

* creates an agent when a CAV enters and stops it when the CAV leaves,
* hands each agent its own sensor frame at the cycle start,
* delivers what the agent's radio received (after any loss) to that agent only,
* implements the agent's :class:`~sgcp_des.protocol.agent.AgentIO` on the shared sidelink,
  detector and per-cycle storage (:class:`HostIO`),
* and records metrics (:class:`SgcpRecorder`: clusters.parquet rows, formation episodes,
  PDPG rounds, cluster sizes and lifetimes, protocol counters).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...radio.types import Packet
from ..agent import CavAgent
from ..agent_state import AgentParams, ClusterView
from ..dataplane import GrantSpec, LinkBudget
from ..messages import Message, StatusBeacon
from ..strategies import Strategies
from .common import CooperativeMethod, CycleCtx


class HostIO:
    """:class:`~sgcp_des.protocol.agent.AgentIO` of vehicle ``vid`` on the simulator."""

    def __init__(self, method: SgcpMethod, vid: int, flow: Any) -> None:
        self.m = method
        self.vid = int(vid)
        self.flow = flow

    def send(self, msg: Message, deadline_us: int, priority: int) -> None:
        self.m.send_message(msg, deadline_us, priority=priority)

    def send_beacon(self, msg: StatusBeacon, deadline_us: int) -> None:
        self.flow.submit(self.m.packet(msg, deadline_us))

    def planning_links(self, ids: np.ndarray, max_width: int) -> LinkBudget:
        return self.m.planning_links(self.vid, ids, max_width)

    def concurrent_mcs(self, uploads: list[tuple[int, int, int, int]]) -> list[int]:
        return self.m.concurrent_mcs(self.vid, uploads)

    def upload_cells(self, cycle: int, dst: int, cells: np.ndarray, grant: GrantSpec,
                     deadline_us: int, cluster: int) -> int:
        ctx = self.m.ctxs.get(cycle)
        if ctx is None or self.vid not in ctx.frames:
            return 0
        return self.m.upload_cells(ctx, self.vid, int(dst), cells, grant, deadline_us,
                                   cluster=cluster)

    def perceive(self, cycle: int, fuse: bool) -> tuple[Any, int]:
        m, ctx = self.m, self.m.ctxs[cycle]
        fr = ctx.frames[self.vid]
        if fuse:
            ctx.fused.add(self.vid)  # later uploads are late (common receive path)
            dets, t_cp = m.fuse(ctx, self.vid)
            fr.result_source = "early" if fr.uploads else "own"
            return dets, t_cp
        dets = m.own_detections(ctx, self.vid)
        # the detector ran on the own frame while the uploads went on
        t_cp = max(0, m.detector_delay_us(len(fr.cloud)) - m.params.t_upload_us)
        return dets, t_cp

    def publish(self, cycle: int, detections: Any, broadcast: bool) -> None:
        ctx = self.m.ctxs.get(cycle)
        if ctx is None or self.vid not in ctx.frames:
            return
        ctx.frames[self.vid].result = detections
        if broadcast and self.vid in self.m.cavs:
            self.m.broadcast_detections(ctx, self.vid, detections)

    def region(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        return self.m.region(xy, radius_m)


class SgcpRecorder:
    """Metrics of the SGCP agents (:class:`~sgcp_des.protocol.agent.AgentRecorder`)."""

    def __init__(self, method: SgcpMethod) -> None:
        self.m = method
        self.counters = {"triggers": 0, "join_requests": 0, "join_accepts": 0,
                         "join_rejects": 0, "leaves": 0, "cluster_updates": 0,
                         "reconfigurations": 0, "claims": 0, "grants_sent": 0,
                         "grants_received": 0, "grants_late": 0}
        self.requests: dict[int, int] = {}  # cycle -> JoinRequests sent
        self.pdpg_rounds: list[int] = []  # per leader and cycle
        self.pdpg_cycle_max: dict[int, int] = {}  # cycle -> max over its leaders
        self.cluster_sizes: list[int] = []
        self.lifetimes: list[int] = []
        self.runs: dict[int, tuple[int, int]] = {}  # vid -> (cluster label, first cycle)

    def count(self, key: str, n: int = 1) -> None:
        if key == "control_late":
            self.m.stats["control_late"] += n
        else:
            self.counters[key] += n

    def join_request(self, cycle: int) -> None:
        self.requests[cycle] = self.requests.get(cycle, 0) + 1

    def pdpg(self, cycle: int, t0: int, rounds: int) -> None:
        if self.m.sim.measuring(t0):
            self.pdpg_rounds.append(rounds)
            self.pdpg_cycle_max[cycle] = max(rounds, self.pdpg_cycle_max.get(cycle, 0))

    def detector_pass(self, missed: bool) -> None:
        self.m.count_detector_pass(missed)

    def view(self, cycle: int, t0: int, view: ClusterView) -> None:
        """clusters.parquet rows and the membership runs behind the cluster lifetime."""
        if not self.m.sim.measuring(t0):
            return
        vid, role, leader = view.vid, view.role, view.leader
        self.m.sim.sinks["clusters"].add_values(cycle, vid, leader, leader, role)
        if role == "leader":
            self.cluster_sizes.append(1 + len(view.members))
        run = self.runs.get(vid)
        label = leader if role != "single" else -1
        if run is not None and run[0] != label:
            self.counters["reconfigurations"] += 1  # this CAV changed cluster
        if run is None or run[0] != label:
            if run is not None and run[0] != -1:
                self.lifetimes.append(cycle - run[1])
            self.runs[vid] = (label, cycle)

    def episodes(self, last_cycle: int) -> list[int]:
        """Lengths of the runs of consecutive cycles in which some CAV sent a JoinRequest."""
        out, run = [], 0
        for c in range(0, last_cycle + 1):
            if self.requests.get(c, 0):
                run += 1
            elif run:
                out.append(run)
                run = 0
        if run:
            out.append(run)
        return out


class SgcpMethod(CooperativeMethod):
    """SGCP with its ablations (``sim.ablation`` -> :class:`Strategies`)."""

    name = "sgcp"

    def __init__(self, sim) -> None:
        super().__init__(sim)
        self.strategies = Strategies.for_ablation(self.sc.sim.ablation)
        self.late_fusion = self.strategies.fusion.late
        self.params = AgentParams.from_scenario(self.sc, self.sidelink.slot_us,
                                                self.grid.cell_area_m2)
        self.recorder = SgcpRecorder(self)
        self.flows: dict[int, Any] = {}

    @property
    def cstats(self) -> dict[str, int]:
        """The protocol counters (JoinRequests, claims, grants...)."""
        return self.recorder.counters

    # ------------------------------------------------------------------ agents

    def make_agent(self, vid: int) -> CavAgent:
        flow = self.sidelink.open_sps(vid, 300, self.sc.traffic.beacon_period_ms)
        self.flows[vid] = flow
        return CavAgent(vid, self.env, self.params, self.strategies, HostIO(self, vid, flow),
                        self.recorder, self.utility.f, self.sim.rng.get(f"sgcp/{vid}"))

    def cav_left(self, vid: int) -> None:
        agent = self.cavs.get(vid)
        if agent is not None:
            agent.stop()
        self.flows.pop(vid, None)

    def run_cycle(self, ctx: CycleCtx):
        for vid, fr in ctx.frames.items():
            agent = self.cavs.get(vid)
            if agent is not None:
                agent.sense(ctx.cycle, ctx.t0, fr)
        return None

    def on_heard(self, vid: int, packet: Packet) -> None:
        agent = self.cavs.get(vid)
        if agent is not None:
            agent.hear(packet.src, packet.cycle)

    def on_control(self, vid: int, packet: Packet, t_us: int, ctx: CycleCtx | None) -> None:
        agent = self.cavs.get(vid)
        if agent is not None:
            agent.receive(packet.payload, t_us, packet.deadline_us)

    # ------------------------------------------------------------------ results

    def finalize(self) -> dict[str, Any]:
        out = super().finalize()
        rec = self.recorder
        dur = max(1e-9, (self.sim.end_us - self.sim.warmup_us) / 1e6)
        episodes = rec.episodes(self.sim.cycle)
        ep = np.array(episodes or [0])
        out["formation_iterations"] = {"mean": float(ep.mean()), "max": int(ep.max()),
                                       "episodes": len(episodes)}
        pr = np.array(rec.pdpg_rounds or [0])
        # per leader: rounds until its own best response stopped changing; per cycle: the
        # same for the slowest leader (the rounds until no leader changed)
        cm = np.array(list(rec.pdpg_cycle_max.values()) or [0])
        out["pdpg_iterations"] = {"mean": float(pr.mean()), "max": int(pr.max()),
                                  "cycle_max_mean": float(cm.mean())}
        # runs still open at the end are counted up to the end (right-censored)
        last = self.sim.cycle
        life = np.array(rec.lifetimes + [last + 1 - c for lab, c in rec.runs.values()
                                         if lab != -1]) * self.sim.cycle_us / 1e6
        out["cluster"] = {
            "size_mean": float(np.mean(rec.cluster_sizes)) if rec.cluster_sizes else 0.0,
            "lifetime_s_mean": float(life.mean()) if len(life) else float("nan"),
            "reconfigurations_per_s": rec.counters["reconfigurations"] / dur,
        }
        out["sgcp"] = dict(rec.counters)
        return out
