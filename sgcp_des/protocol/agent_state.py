"""Typed state of one SGCP CAV agent (:mod:`sgcp_des.protocol.agent`).

Two kinds of state, both owned by exactly one agent and changed only by its own decisions
and the messages it received:

* :class:`CavState` lives as long as the CAV: its neighbour table (from beacons), its cluster
  view (leader, members, epoch), formation bookkeeping, and the fused densities of its last
  cycle as a leader (announced in the next beacon).
* :class:`CycleState` lives one collaboration cycle: the sensor frame of that cycle, the
  cluster view frozen at the beacon reconciliation (the data plane of the cycle uses it), the
  JoinRequests and DensityClaims received for the cycle, the PDPG schedule, the grant.

:class:`AgentParams` gathers the configuration an agent needs (times in integer us from the
cycle start, distances in m), so that an agent can be built without a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..units import ms_to_us
from .messages import DensityClaim, DensityQuantizer, Grant, JoinRequest
from .scheduling import DelayModel

if TYPE_CHECKING:
    from ..config import Scenario
    from .methods.common import CavFrame


@dataclass(frozen=True)
class AgentParams:
    """What an SGCP agent knows of the configuration (all agents share the values; none is a
    piece of another vehicle's state). Times: us after the cycle start; distances: m."""

    cycle_us: int
    t_beacon_us: int
    t_join_us: int
    t_formation_us: int
    t_claims_us: int
    t_grant_us: int
    t_upload_us: int
    t_deadline_us: int
    pdpg_rounds: int
    round_us: int
    n_max: int
    alpha: float
    t_stab_us: int
    neighbour_dist_m: float  # neighbouring clusters: within neighbour_factor x R_sens
    neighbour_timeout_cycles: int
    comm_range_m: float
    motion_deviation_m: float
    r_sens_m: float
    r_req_m: float
    rho_th: float
    budget_subchannels: int
    n_subchannels: int
    slot_us: int
    formation_min_gain: float
    quant: DensityQuantizer
    delay: DelayModel

    @classmethod
    def from_scenario(cls, sc: Scenario, slot_us: int, cell_area_m2: float) -> AgentParams:
        p, pc = sc.protocol, sc.perception
        off = {k: ms_to_us(getattr(p, k)) for k in
               ("t_beacon_ms", "t_join_ms", "t_formation_ms", "t_claims_ms", "t_grant_ms",
                "t_upload_ms", "t_deadline_ms")}
        rounds = max(1, p.pdpg_max_rounds)
        # the delay constraint of eq. (delay) covers grant -> deadline minus a 5 ms guard for
        # the detection broadcast
        delay = DelayModel.from_config(
            p, cell_area_m2, (off["t_deadline_ms"] - off["t_grant_ms"]) / 1e6 - 0.005,
            window_s=(off["t_upload_ms"] - off["t_grant_ms"]) / 1e6)
        return cls(
            cycle_us=ms_to_us(sc.sim.cycle_ms), t_beacon_us=off["t_beacon_ms"],
            t_join_us=off["t_join_ms"], t_formation_us=off["t_formation_ms"],
            t_claims_us=off["t_claims_ms"], t_grant_us=off["t_grant_ms"],
            t_upload_us=off["t_upload_ms"], t_deadline_us=off["t_deadline_ms"],
            pdpg_rounds=rounds,
            round_us=(off["t_claims_ms"] - off["t_beacon_ms"]) // rounds,
            n_max=p.n_max, alpha=p.alpha, t_stab_us=ms_to_us(p.t_stab_ms),
            neighbour_dist_m=p.neighbour_factor * pc.r_sens_m,
            neighbour_timeout_cycles=p.neighbour_timeout_cycles, comm_range_m=p.comm_range_m,
            motion_deviation_m=p.motion_deviation_m, r_sens_m=pc.r_sens_m, r_req_m=pc.r_req_m,
            rho_th=pc.rho_th, budget_subchannels=p.budget_subchannels,
            n_subchannels=sc.phy.subchannels, slot_us=int(slot_us),
            formation_min_gain=p.formation_min_gain,
            quant=DensityQuantizer.from_config(p), delay=delay)


@dataclass(frozen=True, slots=True, eq=False)
class Neighbour:
    """What a CAV knows of another CAV from its last status beacon (``cycle``: the cycle of
    that beacon). Immutable: every receiver of the beacon holds the same record."""

    vid: int
    cycle: int
    xy: np.ndarray
    v: np.ndarray
    role: str
    cluster: int
    cells: np.ndarray
    rho: np.ndarray
    cluster_size: int = 1
    members: frozenset[int] = frozenset()


def role_of(vid: int, leader: int, has_members: bool) -> str:
    """The role of CAV ``vid`` led by ``leader`` (its own id when single or leader):
    ``"member"``, ``"leader"`` (own cluster with other members) or ``"single"``."""
    if leader != vid:
        return "member"
    return "leader" if has_members else "single"


@dataclass(frozen=True)
class ClusterView:
    """A CAV's view of its cluster: its leader (its own id when single or leader) and, for a
    leader, the other members."""

    vid: int
    leader: int
    members: frozenset[int] = frozenset()

    @property
    def role(self) -> str:
        return role_of(self.vid, self.leader, bool(self.members))


@dataclass
class CavState:
    """Protocol state of one CAV that outlives a cycle."""

    vid: int
    leader: int  # own id when single or leader
    members: set[int] = field(default_factory=set)  # leaders: the others in the cluster
    epoch: int = 0
    neighbours: dict[int, Neighbour] = field(default_factory=dict)
    heard: dict[int, int] = field(default_factory=dict)  # vid -> last cycle any message came
    triggered: bool = True
    last_neighbours: frozenset[tuple[int, int]] = frozenset()
    pending_join: int = -1  # leader asked, waiting for the answer
    pending_cycle: int = -1
    backoff: bool = False  # last attempt collided with a concurrent one: retry at random
    join_pred: np.ndarray | None = None  # predicted position at join + T_stab, m
    join_t_us: int = 0
    announce: bool = False  # a ClusterUpdate is due
    #: last cycle's fused rho_hat as a leader: (cycle, cells, rho), announced in the beacon
    fused_map: tuple[int, np.ndarray, np.ndarray] | None = None

    @property
    def role(self) -> str:
        """:attr:`ClusterView.role` of :meth:`view` (without building the view)."""
        return role_of(self.vid, self.leader, bool(self.members))

    @property
    def cluster(self) -> int:
        """Cluster id = the leader's vehicle id."""
        return self.leader

    def view(self) -> ClusterView:
        return ClusterView(self.vid, self.leader, frozenset(self.members))


@dataclass
class ClusterInputs:
    """A leader's game inputs over its cluster region in one cycle (PDPG / PPS): local ids
    (index 0 = the leader), positions (m), the cell universe, raw densities rho (points/m^2)
    and sensing masks per member, and the max density of the non-members heard this cycle."""

    ids: np.ndarray
    xy: np.ndarray
    cells: np.ndarray
    rho: np.ndarray
    sens: np.ndarray
    others: np.ndarray
    #: :func:`~sgcp_des.protocol.scheduling.upload_gains` of ``rho`` (every round's PPS)
    gains: np.ndarray | None = None


@dataclass
class CycleState:
    """What one agent holds for one collaboration cycle."""

    cycle: int
    t0: int  # cycle start, us
    frame: CavFrame
    view: ClusterView | None = None  # frozen at t_beacon: the data plane of this cycle
    requests: list[JoinRequest] = field(default_factory=list)
    claims: dict[int, DensityClaim] = field(default_factory=dict)  # leader -> latest claim
    new_claim: bool = False  # a claim with new content arrived since the last best response
    inputs: ClusterInputs | None = None
    schedule: Any = None  # the leader's _LocalSchedule
    pdpg_rounds: int = 0  # rounds until this leader's best response stopped changing
    #: the leader's last best response of this cycle and its round-varying inputs
    #: (``agent._PlanMemo``): a round whose inputs are all the same reuses it
    last_plan: Any = None
    grant: Grant | None = None
