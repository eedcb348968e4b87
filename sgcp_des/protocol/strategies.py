"""SGCP's mechanisms as interchangeable strategy objects (the ablations of ``sim.ablation``).

An agent (:mod:`sgcp_des.protocol.agent`) holds one :class:`Strategies` bundle:

* ``formation``: how a triggered CAV picks the cluster it asks to join.
  :class:`CoalitionFormation` is Alg. 1 (Delta V_i = beta_i V_i^early with the
  potential-safe acceptance rule of :mod:`~sgcp_des.protocol.coalition`);
  ``CoalitionFormation(stability=False)`` sets beta_i = 1 (ablation ``no_stability``);
  :class:`ProximityFormation` joins the nearest cluster with room (ablation ``proximity``).
* ``scheduling``: a leader's PDPG best response. :class:`PpsScheduling` is PPS (Alg. 3);
  :class:`UploadEverything` lets every member upload all its sensed cells, one subchannel
  each (ablation ``no_pps``).
* ``fusion``: :class:`FusionPolicy` says whether leaders collect uploads and fuse them
  (early fusion; ablation ``no_early_fusion`` keeps clusters and PDPG but grants nothing) and
  whether CAVs broadcast and merge detection lists (late fusion; ablation
  ``no_late_fusion``).

Each strategy is a pure function of the inputs it is given (no simulator, no SimPy).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from . import coalition, scheduling
from .coalition import CellsWithin, Utility
from .dataplane import LinkBudget


@dataclass(frozen=True)
class LocalGame:
    """The coalition game as one CAV sees it (index 0 = the CAV itself): vehicle ids,
    positions (m) and velocities (m/s), the cell universe, densities rho (points/m^2),
    sensing and requirement masks, cluster labels (= leader ids) and the cluster sizes the
    leaders announced. The agent fills the densities and masks of the vehicles of its own
    coalition and of the neighbouring ones (what Alg. 1's move reads); the other rows are
    empty (the cell universe is all heard vehicles' cells and requirement regions)."""

    ids: np.ndarray
    xy: np.ndarray
    vel: np.ndarray
    cells: np.ndarray
    rho: np.ndarray
    sens: np.ndarray
    req: np.ndarray
    labels: np.ndarray
    sizes: dict[int, int]


@dataclass(frozen=True)
class FormationRule:
    """The constants of a formation decision: N_max, T_stab (s), R_sens (m), the
    neighbouring-cluster distance (m), the minimum potential gain, the utility f and the
    grid's region query."""

    n_max: int
    t_stab_s: float
    r_sens_m: float
    neighbour_dist_m: float
    min_gain: float
    f: Utility
    cells_within: CellsWithin


class FormationStrategy(Protocol):
    def propose(self, game: LocalGame, role: str,
                rule: FormationRule) -> tuple[int, float, float] | None:
        """``(leader id to ask, Delta V, dPhi)`` or None to stay."""


@dataclass(frozen=True)
class CoalitionFormation:
    """Alg. 1 move of the CAV (``stability=False``: beta_i = 1)."""

    stability: bool = True

    def propose(self, game: LocalGame, role: str,
                rule: FormationRule) -> tuple[int, float, float] | None:
        move = coalition.best_move(
            0, game.labels, game.xy, game.vel, game.rho, game.sens, game.req, rule.f,
            n_max=rule.n_max, t_stab_s=rule.t_stab_s, r_sens=rule.r_sens_m,
            cells_within=rule.cells_within if self.stability else None, cells=game.cells,
            neighbour_dist=rule.neighbour_dist_m, sizes=game.sizes, min_gain=rule.min_gain)
        if move is None:
            return None
        target, dv, dphi = move
        return int(target), float(dv), float(dphi)


@dataclass(frozen=True)
class ProximityFormation:
    """A single CAV joins the nearest leader or singleton with room within the
    neighbouring-cluster distance (no perception value is used)."""

    def propose(self, game: LocalGame, role: str,
                rule: FormationRule) -> tuple[int, float, float] | None:
        if role != "single":
            return None
        d = np.linalg.norm(game.xy - game.xy[0], axis=1)
        best, best_d = None, np.inf
        for k in range(1, len(game.ids)):
            lab = int(game.labels[k])
            if lab != int(game.ids[k]):
                continue  # only leaders / singletons can be joined
            if game.sizes.get(lab, 1) + 1 > rule.n_max:
                continue
            if d[k] < rule.neighbour_dist_m and d[k] < best_d:
                best, best_d = lab, d[k]
        return None if best is None else (best, 0.0, 0.0)


@dataclass(frozen=True)
class ClusterGame:
    """A leader's PDPG inputs in one round (index 0 = the leader): member local indices,
    raw densities rho and sensing masks (n x cells), the others' observed max rho_hat, the
    subchannels claimed by conflicting leaders of higher priority, its current schedule (or
    None), the grant capacity of each member's uplink per grant width
    (:class:`~sgcp_des.protocol.dataplane.LinkBudget`, None: unlimited), the vehicle ids
    (tie-break priority) and, optionally, the per-cell upload gains of the cycle."""

    members: np.ndarray
    rho: np.ndarray
    sens: np.ndarray
    others: np.ndarray
    claimed: set[int]
    current: scheduling.Schedule | None
    links: LinkBudget | None
    ids: np.ndarray
    #: :func:`~sgcp_des.protocol.scheduling.upload_gains` of ``rho`` (None: computed by PPS)
    gains: np.ndarray | None = None


@dataclass(frozen=True)
class SchedulingRule:
    """The constants of a best response: the utility f, rho_th (points/m^2), the budget B_h
    and the number of subchannels K, and the delay model."""

    f: Utility
    rho_th: float
    budget: int
    n_subchannels: int
    delay: scheduling.DelayModel


class SchedulingStrategy(Protocol):
    def plan(self, game: ClusterGame, rule: SchedulingRule) -> scheduling.Schedule:
        """The leader's schedule over local indices (leader = 0)."""


@dataclass(frozen=True)
class PpsScheduling:
    """PDPG best response by PPS (Alg. 2 line 7, Alg. 3), parallel updates as written."""

    def plan(self, game: ClusterGame, rule: SchedulingRule) -> scheduling.Schedule:
        req_cluster = np.ones(game.rho.shape[1], dtype=bool)
        return scheduling.best_response(
            0, game.members, game.rho, game.others, req_cluster, game.sens, rule.f,
            rho_th=rule.rho_th, budget=rule.budget, n_subchannels=rule.n_subchannels,
            claimed_higher=game.claimed, current=game.current, links=game.links,
            delay=rule.delay, priority=game.ids, inertia=False, gains_all=game.gains)


@dataclass(frozen=True)
class UploadEverything:
    """Every member (up to K) uploads all its sensed cells holding points, one subchannel
    each in the leader's subchannel preference order."""

    def plan(self, game: ClusterGame, rule: SchedulingRule) -> scheduling.Schedule:
        cells: dict[int, np.ndarray] = {}
        subch: dict[int, int] = {}
        pref = scheduling.subchannel_preference(rule.n_subchannels, game.claimed)
        for j, m in enumerate(game.members[:min(len(game.members), rule.n_subchannels)]):
            mask = game.sens[m] & (game.rho[m] > 0)
            if mask.any():
                cells[int(m)] = mask
                subch[int(m)] = int(pref[j % len(pref)])
        return scheduling.Schedule(0, cells, subch)


@dataclass(frozen=True)
class FusionPolicy:
    """``early``: leaders grant uploads and fuse the points; ``late``: every CAV broadcasts
    its detections and merges the lists it receives."""

    early: bool = True
    late: bool = True


@dataclass(frozen=True)
class Strategies:
    """One agent's mechanisms."""

    formation: FormationStrategy
    scheduling: SchedulingStrategy
    fusion: FusionPolicy

    @classmethod
    def for_ablation(cls, ablation: str) -> Strategies:
        """The bundle of ``sim.ablation`` (``none`` = SGCP as in the paper)."""
        table = {
            "none": cls(CoalitionFormation(), PpsScheduling(), FusionPolicy()),
            "no_stability": cls(CoalitionFormation(stability=False), PpsScheduling(),
                                FusionPolicy()),
            "no_pps": cls(CoalitionFormation(), UploadEverything(), FusionPolicy()),
            "proximity": cls(ProximityFormation(), PpsScheduling(), FusionPolicy()),
            "no_early_fusion": cls(CoalitionFormation(), PpsScheduling(),
                                   FusionPolicy(early=False)),
            "no_late_fusion": cls(CoalitionFormation(), PpsScheduling(),
                                  FusionPolicy(late=False)),
        }
        if ablation not in table:
            raise ValueError(f"sim.ablation: unknown ablation {ablation!r}")
        return table[ablation]
