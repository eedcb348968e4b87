"""Coalition game of SGCP cluster formation (paper Sec. V-A, Alg. 1): pure functions.

Everything here works over a *local cell universe*: ``cells`` (int64 global cell ids, any
order, ``n_cells`` of them) and dense per-vehicle arrays over it:

* ``rho[n, n_cells]``: raw point density rho_i,g in points/m^2 (0 outside G_i^sens),
* ``sens[n, n_cells]``, ``req[n, n_cells]``: boolean masks of G_i^sens and G_i^req,
* ``x[n, 2]`` positions in m, ``v[n, 2]`` velocities in m/s.

Vehicles are local indices ``0..n-1``; callers that hold vehicle ids pass them as ``ids`` so
that ties are broken by the lowest id (otherwise by the lowest index). ``f`` is the
perception utility, a vectorised callable ``f(rho) -> utility`` with f(0) = 0 and f' > 0
(paper eq. f; the perception module supplies f_max (1 - exp(-rho / rho0))).

A partition is ``cluster_of[n]`` (int labels; one label per coalition).

Equations implemented (labels of the paper's LaTeX source):

* ``eq:V_overlap``  V(S) = sum_g [ f(sum_{i in S} rho_i,g) - max_{i in S} f(rho_i,g) ]
* V_i^early(S) = sum_{g in G_i^sens cap G_S^req} [ f(rho_hat_S,g + rho_i,g) - f(rho_hat_S,g) ]
  with rho_hat_S,g = sum_{j in S} rho_j,g (full upload, as in the valuation of V(S))
* ``eq:x_pred_vec``  p_i = x_i + (v_i - v_bar_S) T_stab, and
  beta_i = |G_i^pred cap G_S^req| / |G_i^pred|, G_i^pred = cells within R_sens of p_i
* ``eq:deltaV_i``  Delta V_i(S) = beta_i V_i^early(S)
* leader election h* = argmin_{i in S} alpha |x_i - x_bar_S| + (1 - alpha) |v_i - v_bar_S|
* Phi(C) = sum_{S in C} V(S)

**Deviation from Alg. 1 (documented, deliberate).** Alg. 1 lets v_i move to the neighbouring
coalition with the largest Delta V_i(S) > 0 and never evaluates its own coalition. Because
Delta V_i(S) is the gain of *joining* S and is net neither of what i's departure costs its old
coalition nor of the late-fusion baseline, that rule does not make Phi non-decreasing, and it
need not terminate: with f strictly increasing, V_i^early(S) > 0 for every S whose
requirement region meets i's non-empty sensing region, so a vehicle keeps hopping between two
coalitions (see ``tests/protocol/test_coalition.py::test_paper_rule_can_cycle``). The default
acceptance rule here (``acceptance="potential"``) keeps the paper's preference (rank the
candidate coalitions by Delta V_i) but accepts a move S_i -> S only if

1. Delta V_i(S) > Delta V_i(S_i minus i)  (i's stability-weighted contribution where it is
   now, which is 0 for a singleton, i.e. the paper's initial Delta V_i^max = 0), and
2. dPhi = [V(S + i) - V(S)] - [V(S_i) - V(S_i minus i)] > ``min_gain``  (the exact change of
   the potential Phi(C) caused by the move).

Condition 2 makes every accepted move raise Phi by more than ``min_gain`` > 0; Phi is bounded
(by |G| f_max per coalition) and the partitions are finite, so the procedure terminates in a
partition where no vehicle has a move satisfying 1 and 2: Nash-stable under this rule
(:func:`is_nash_stable`). ``acceptance="paper"`` runs Alg. 1 literally (bounded by
``max_iter``; ``converged`` tells whether it stopped by itself).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..perception.utility import Utility as ExpUtility
from . import coalition_kernels
from .arrays import sorted_unique

#: the perception utility f(rho) (vectorised): points/m^2 -> utility
Utility = Callable[[np.ndarray], np.ndarray]
#: the grid's region query: cells_within(xy (2,), radius_m) -> int64 global cell ids
CellsWithin = Callable[[np.ndarray, float], np.ndarray]

ACCEPTANCE_RULES = ("potential", "paper")


def _as_members(members) -> np.ndarray:
    return sorted_unique(np.asarray(members, dtype=np.int64))


def _without(members, i: int) -> np.ndarray:
    m = _as_members(members)
    return m[m != i]


# --------------------------------------------------------------------------- values


def coalition_value(members, rho: np.ndarray, f: Utility) -> float:
    """V(S) of coalition ``members`` (paper eq. ``V_overlap``): the early-fusion gain over
    late fusion, sum_g [f(sum_{i in S} rho_i,g) - max_{i in S} f(rho_i,g)] (utility units).

    V(S) >= 0 because f is increasing and sum_i rho_i,g >= max_i rho_i,g; V({i}) = 0 and
    V(empty set) = 0."""
    m = _as_members(members)
    if m.size == 0:
        return 0.0
    r = rho[m]
    return float(np.sum(f(r.sum(axis=0)) - f(r).max(axis=0)))


def potential(cluster_of: np.ndarray, rho: np.ndarray, f: Utility) -> float:
    """Phi(C) = sum_{S in C} V(S), the potential of coalition formation (paper Sec. V-A)."""
    labels = np.asarray(cluster_of)
    return float(sum(coalition_value(np.flatnonzero(labels == c), rho, f)
                     for c in sorted_unique(labels)))


def v_early(i: int, members, rho: np.ndarray, req: np.ndarray, f: Utility,
            sens: np.ndarray | None = None) -> float:
    """V_i^early(S): the immediate utility gain of v_i joining S (paper Sec. V-A-2),

    sum over g in G_i^sens cap G_S^req of f(rho_hat_S,g + rho_i,g) - f(rho_hat_S,g),

    with rho_hat_S,g = sum_{j in S} rho_j,g (full upload, as the valuation V(S) assumes) and
    G_S^req the union of the members' requirement masks ``req``. ``members`` is S; i is removed
    from it if present, so the call on i's own coalition gives V_i^early(S_i minus i).
    ``sens`` (G_i^sens mask) defaults to rho_i,g > 0, which gives the same sum because the
    term vanishes where rho_i,g = 0. Empty S gives 0."""
    return _v_early(i, _without(members, i), rho, req, f, sens)


def _v_early(i: int, s: np.ndarray, rho: np.ndarray, req: np.ndarray, f: Utility,
             sens: np.ndarray | None) -> float:
    """:func:`v_early` over ``s`` (sorted unique local indices, i not among them)."""
    if s.size == 0:
        return 0.0
    mask = req[s].any(axis=0)
    mask &= sens[i] if sens is not None else rho[i] > 0
    if not mask.any():
        return 0.0
    base = rho[s][:, mask].sum(axis=0)
    return float(np.sum(f(base + rho[i, mask]) - f(base)))


def predicted_position(i: int, members, x: np.ndarray, v: np.ndarray,
                       t_stab_s: float) -> np.ndarray:
    """p_i^pred = x_i + (v_i - v_bar_S) T_stab in m (paper eq. ``x_pred_vec``).

    v_bar_S is the mean velocity of the coalition S that i evaluates, *without* i: the paper
    defines the deviation relative to "the average ... of its [S's] members", and i is not yet
    a member (for i's own coalition, S_i minus i). With S empty, p_i = x_i."""
    return _predicted(i, _without(members, i), x, v, t_stab_s)


def _predicted(i: int, s: np.ndarray, x: np.ndarray, v: np.ndarray,
               t_stab_s: float) -> np.ndarray:
    """:func:`predicted_position` over ``s`` (sorted unique, without i)."""
    if s.size == 0:
        return np.asarray(x[i], dtype=float).copy()
    # the mean over s as np.mean computes it (add.reduce over the rows, then / count), without
    # its argument handling
    vbar = np.add.reduce(np.asarray(v[s], dtype=float), axis=0) / s.size
    return np.asarray(x[i], dtype=float) + (v[i] - vbar) * float(t_stab_s)


def beta(i: int, members, x: np.ndarray, v: np.ndarray, t_stab_s: float, r_sens: float,
         cells_within: CellsWithin, cells: np.ndarray, req: np.ndarray) -> float:
    """Stability coefficient beta_i = |G_i^pred cap G_S^req| / |G_i^pred| in [0, 1].

    G_i^pred = cells within ``r_sens`` m of the predicted position
    (:func:`predicted_position`); ``cells_within`` returns global ids, so |G_i^pred| also
    counts predicted cells outside the local universe ``cells`` (they are never in G_S^req,
    which is built from ``req`` over ``cells``). Empty S or empty G_i^pred give 0."""
    return _beta(i, _without(members, i), x, v, t_stab_s, r_sens, cells_within, cells, req)


def _beta(i: int, s: np.ndarray, x: np.ndarray, v: np.ndarray, t_stab_s: float,
          r_sens: float, cells_within: CellsWithin, cells: np.ndarray,
          req: np.ndarray, cells_increasing: bool | None = None) -> float:
    """:func:`beta` over ``s`` (sorted unique, without i); ``cells_increasing``: whether
    ``cells`` is strictly increasing, when the caller knows."""
    if s.size == 0:
        return 0.0
    found = np.asarray(cells_within(_predicted(i, s, x, v, t_stab_s), float(r_sens)),
                       dtype=np.int64)
    if cells_increasing:  # both counts in one compiled pass (the same integers)
        n_pred, n_in = coalition_kernels.beta_counts(found.reshape(-1), cells, req, s)
        return 0.0 if n_pred == 0 else float(n_in / n_pred)
    pred = sorted_unique(found)
    if pred.size == 0:
        return 0.0
    req_cells = np.asarray(cells, dtype=np.int64)[req[s].any(axis=0)]
    return float(_count_in(pred, req_cells, cells_increasing) / pred.size)


def _count_in(values: np.ndarray, pool: np.ndarray, increasing: bool | None = None) -> int:
    """How many of ``values`` are in ``pool`` (``np.isin(values, pool).sum()``; by binary
    search when ``pool`` is strictly increasing, as a sorted cell universe is;
    ``increasing``: whether it is, when the caller knows)."""
    if pool.size == 0 or values.size == 0:
        return 0
    if increasing is None:
        increasing = pool.size < 2 or bool(np.all(pool[1:] > pool[:-1]))
    if not increasing:
        return int(np.isin(values, pool).sum())
    pos = np.minimum(np.searchsorted(pool, values), pool.size - 1)
    return int(np.count_nonzero(pool[pos] == values))


def delta_v(i: int, members, rho: np.ndarray, req: np.ndarray, f: Utility, x: np.ndarray,
            v: np.ndarray, t_stab_s: float, r_sens: float, cells_within: CellsWithin | None,
            cells: np.ndarray, sens: np.ndarray | None = None) -> float:
    """Delta V_i(S) = beta_i V_i^early(S) (paper eq. ``deltaV_i``).

    ``cells_within=None`` sets beta_i = 1 (the ``no_stability`` ablation)."""
    ve = v_early(i, members, rho, req, f, sens)
    if ve == 0.0 or cells_within is None:
        return ve
    return beta(i, members, x, v, t_stab_s, r_sens, cells_within, cells, req) * ve


# --------------------------------------------------------------------------- leaders


def elect_leader(members, x: np.ndarray, v: np.ndarray, alpha: float,
                 ids: np.ndarray | None = None, rel_tol: float = 1e-9) -> int:
    """h* = argmin_{i in S} alpha |x_i - x_bar_S| + (1 - alpha) |v_i - v_bar_S| (paper,
    leader election; m and m/s mixed as the paper does, alpha = 0.7 by default).

    Ties (costs within ``rel_tol`` relative of the minimum, so that symmetric layouts do not
    depend on the last bit of a float) go to the lowest ``ids`` value (the lowest index when
    ``ids`` is None). Returns the local index of the leader."""
    m = _as_members(members)
    if m.size == 0:
        raise ValueError("elect_leader: empty coalition")
    dx = np.linalg.norm(x[m] - x[m].mean(axis=0), axis=1)
    dv = np.linalg.norm(v[m] - v[m].mean(axis=0), axis=1)
    cost = alpha * dx + (1.0 - alpha) * dv
    best = cost.min()
    tied = m[cost <= best + rel_tol * (1.0 + abs(best))]
    if ids is None:
        return int(tied.min())
    return int(tied[np.argmin(np.asarray(ids)[tied])])


def elect_all(cluster_of: np.ndarray, x: np.ndarray, v: np.ndarray, alpha: float,
              ids: np.ndarray | None = None) -> dict[int, int]:
    """Leader of every coalition: {label: leader index}."""
    labels = np.asarray(cluster_of)
    return {int(c): elect_leader(np.flatnonzero(labels == c), x, v, alpha, ids)
            for c in sorted_unique(labels)}


def neighbouring_clusters(i: int, cluster_of: np.ndarray, x: np.ndarray,
                          dist: float) -> np.ndarray:
    """Labels (sorted) of the coalitions other than i's own with at least one member closer
    than ``dist`` m to v_i (Alg. 1 line 6: "distance < 2 R_sens")."""
    labels = np.asarray(cluster_of)
    d = np.linalg.norm(np.asarray(x, dtype=float) - x[i], axis=1)
    near = (d < dist) & (labels != labels[i])
    return sorted_unique(labels[near])


# --------------------------------------------------------------------------- Alg. 1


@dataclass(frozen=True, slots=True)
class Move:
    """One accepted migration of Alg. 1: vehicle ``vehicle`` from coalition ``src`` to
    ``dst`` (working labels: the labels of the initial partition), its Delta V_i(dst) and
    the exact change of the potential it caused."""

    vehicle: int
    src: int
    dst: int
    delta_v: float
    delta_phi: float


@dataclass(frozen=True, slots=True, eq=False)
class FormationResult:
    """Outcome of a cluster formation.

    ``cluster_of[n]``: canonical labels 0..C-1 (coalitions ordered by their lowest member
    index); ``leaders[C]``: local index of each coalition's leader; ``iterations``: passes
    over all vehicles (Alg. 1 repeat-loop iterations, the final pass without moves
    included); ``moves``: accepted migrations in order; ``potential_trace``: Phi(C) initially
    and after every move; ``converged``: the last pass made no move."""

    cluster_of: np.ndarray
    leaders: np.ndarray
    iterations: int
    moves: tuple[Move, ...]
    potential_trace: np.ndarray
    converged: bool

    @property
    def n_clusters(self) -> int:
        """Number of coalitions C."""
        return int(self.leaders.size)

    def members(self, c: int) -> np.ndarray:
        """Sorted local indices of coalition ``c``."""
        return np.flatnonzero(self.cluster_of == c)

    @property
    def leader_of_vehicle(self) -> np.ndarray:
        """Local index of each vehicle's leader, shape (n,)."""
        return self.leaders[self.cluster_of]

    @property
    def is_leader(self) -> np.ndarray:
        """Boolean mask (n,) of the elected leaders."""
        out = np.zeros(self.cluster_of.size, dtype=bool)
        out[self.leaders] = True
        return out


def canonical_labels(cluster_of: np.ndarray) -> np.ndarray:
    """Relabel a partition 0..C-1 with coalitions ordered by their lowest member index."""
    labels = np.asarray(cluster_of)
    _, first = np.unique(labels, return_index=True)
    old = labels[np.sort(first)]  # labels in order of their lowest member index
    mapping = {int(o): k for k, o in enumerate(old)}
    return np.array([mapping[int(c)] for c in labels], dtype=np.int64)


def _finish(cluster_of, x, v, alpha, ids, iterations, moves, trace, converged):
    lab = canonical_labels(cluster_of)
    leaders = np.array([elect_leader(np.flatnonzero(lab == c), x, v, alpha, ids)
                        for c in range(int(lab.max()) + 1 if lab.size else 0)], dtype=np.int64)
    return FormationResult(lab, leaders, iterations, tuple(moves),
                           np.asarray(trace, dtype=float), converged)


@dataclass(frozen=True, slots=True)
class _Game:
    """The inputs of Alg. 1 bundled (internal)."""

    x: np.ndarray
    v: np.ndarray
    rho: np.ndarray
    sens: np.ndarray
    req: np.ndarray
    f: Utility
    n_max: int
    t_stab_s: float
    r_sens: float
    cells_within: CellsWithin | None
    cells: np.ndarray
    neighbour_dist: float
    #: f(rho) of every vehicle and cell (f is elementwise: the same values as f of any
    #: rows); None with the compiled terms (which evaluate f where they read it)
    f_rho: np.ndarray | None
    #: (f_max, rho0) when f is the exponential utility (compiled terms), else None
    exp_f: tuple[float, float] | None
    #: whether ``cells`` is strictly increasing (a sorted universe)
    cells_increasing: bool

    @classmethod
    def of(cls, x, v, rho, sens, req, f: Utility, n_max, t_stab_s, r_sens,
           cells_within: CellsWithin | None, cells, neighbour_dist) -> _Game:
        r = np.ascontiguousarray(np.asarray(rho, float))
        c = np.ascontiguousarray(np.asarray(cells, np.int64))
        exp_f = exp_utility(f)
        return cls(np.asarray(x, float), np.asarray(v, float), r,
                   np.ascontiguousarray(np.asarray(sens, bool)),
                   np.ascontiguousarray(np.asarray(req, bool)), f, int(n_max),
                   float(t_stab_s), float(r_sens), cells_within, c, float(neighbour_dist),
                   f(r) if exp_f is None else None, exp_f,
                   c.size < 2 or bool(np.all(c[1:] > c[:-1])))

    def scaled(self, i: int, s: np.ndarray, ve: float) -> float:
        """Delta V_i(S) = beta_i V_i^early(S) of i joining ``s`` (sorted unique, without i)
        from its V_i^early ``ve``."""
        if ve == 0.0 or self.cells_within is None:
            return ve
        return _beta(i, s, self.x, self.v, self.t_stab_s, self.r_sens, self.cells_within,
                     self.cells, self.req, self.cells_increasing) * ve

    def dv(self, i: int, members: np.ndarray) -> float:
        """:func:`delta_v` of i joining ``members`` (sorted unique local indices)."""
        s = members[members != i]
        return self.scaled(i, s, _v_early(i, s, self.rho, self.req, self.f, self.sens))

    def value(self, members: np.ndarray) -> float:
        """:func:`coalition_value` of ``members`` (sorted unique local indices) with
        f(rho_i,g) read from ``f_rho``."""
        m = members
        if m.size == 0:
            return 0.0
        f_rho = self.f_rho[m] if self.f_rho is not None else self.f(self.rho[m])
        return float(np.sum(self.f(self.rho[m].sum(axis=0)) - f_rho.max(axis=0)))

    def join_terms(self, i: int, groups: list[np.ndarray]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(V_i^early(S), V(S), V(S + i))`` of each coalition ``S`` of ``groups`` (sorted
        unique local indices, i not among them), three (len(groups),) arrays: in one
        compiled call for the exponential utility (the same floats,
        :mod:`~sgcp_des.protocol.coalition_kernels`), else by :func:`_v_early` and
        :meth:`value`."""
        if self.exp_f is not None:
            bounds = np.zeros(len(groups) + 1, dtype=np.int64)
            np.cumsum([len(s) for s in groups], out=bounds[1:])
            flat = (np.concatenate(groups).astype(np.int64, copy=False) if groups
                    else np.zeros(0, np.int64))
            ve, v_s, v_si = coalition_kernels.join_terms(
                int(i), flat, bounds, self.rho, self.req, self.sens, self.exp_f[0],
                self.exp_f[1])
            return ve, v_s, v_si
        ve = np.array([_v_early(i, s, self.rho, self.req, self.f, self.sens) for s in groups])
        v_s = np.array([self.value(s) for s in groups])
        v_si = np.array([self.value(_as_members(np.append(s, i))) for s in groups])
        return ve, v_s, v_si


def exp_utility(f: Utility) -> tuple[float, float] | None:
    """``(f_max, rho0)`` when ``f`` is the exponential utility (:class:`~sgcp_des.
    perception.utility.Utility` or its bound ``f``), else None."""
    owner = getattr(f, "__self__", f)
    if not isinstance(owner, ExpUtility) or type(owner).f is not ExpUtility.f:
        return None  # a subclass with its own f is not the exponential utility
    if owner is f and type(owner).__call__ is not ExpUtility.__call__:
        return None
    if owner is not f and getattr(f, "__func__", None) is not ExpUtility.f:
        return None
    return float(owner.f_max), float(owner.rho0)


def _candidates(g: _Game, i: int, labels: np.ndarray, acceptance: str, min_gain: float,
                sizes: dict[int, int] | None = None) -> list[tuple[float, int, float]]:
    """(Delta V_i(S), label, dPhi) of every move v_i would accept under ``acceptance``;
    ``sizes`` {label: |S|} overrides the member count seen in ``labels`` for the room test."""
    own = labels[i]
    s_i = np.flatnonzero(labels == own)
    rest = s_i[s_i != i]
    targets: list[tuple[int, np.ndarray]] = []  # the neighbouring coalitions with room
    for c in neighbouring_clusters(i, labels, g.x, g.neighbour_dist).tolist():
        s = np.flatnonzero(labels == c)
        size = s.size if sizes is None else max(s.size, int(sizes.get(int(c), s.size)))
        if size + 1 <= g.n_max:
            targets.append((int(c), s))
    # row 0: i's own coalition without i (V(S_i minus i + i) = V(S_i))
    ve, v_s, v_si = g.join_terms(i, [rest] + [s for _, s in targets])
    if acceptance == "potential":
        stay = g.scaled(i, rest, float(ve[0])) if rest.size else 0.0
        loss = float(v_si[0]) - float(v_s[0])
    else:
        stay, loss = 0.0, 0.0
    out = []
    for k, (c, s) in enumerate(targets, start=1):
        dv = g.scaled(i, s, float(ve[k]))
        if not dv > stay:
            continue
        dphi = float(v_si[k]) - float(v_s[k]) - loss
        if acceptance == "potential" and not dphi > min_gain:
            continue
        out.append((dv, c, dphi))
    return out


def _pick(cands: list[tuple[float, int, float]]) -> tuple[float, int, float]:
    """Largest Delta V wins; among equal Delta V the lowest label."""
    return max(cands, key=lambda t: (t[0], -t[1]))


def best_move(i: int, cluster_of: np.ndarray, x: np.ndarray, v: np.ndarray, rho: np.ndarray,
              sens: np.ndarray, req: np.ndarray, f: Utility, *, n_max: int, t_stab_s: float,
              r_sens: float, cells_within: CellsWithin | None, cells: np.ndarray,
              neighbour_dist: float, sizes: dict[int, int] | None = None,
              acceptance: str = "potential",
              min_gain: float = 1e-9) -> tuple[int, float, float] | None:
    """The move of vehicle ``i`` in one step of Alg. 1 (the body of its for-loop), for the
    distributed protocol: ``(target label, Delta V_i(target), dPhi)`` or None to stay.

    Same rule as :func:`form_coalitions` over the partition ``cluster_of`` of the vehicles
    ``i`` knows (e.g. from beacons; labels = cluster ids). ``sizes`` {label: |S|} gives the
    true coalition sizes announced by leaders when not every member is in view (the room
    test uses the larger of it and the members seen)."""
    _check(acceptance, n_max)
    g = _Game.of(x, v, rho, sens, req, f, n_max, t_stab_s, r_sens, cells_within, cells,
                 neighbour_dist)
    cands = _candidates(g, int(i), np.asarray(cluster_of, dtype=np.int64), acceptance,
                        min_gain, sizes)
    if not cands:
        return None
    dv, c, dphi = _pick(cands)
    return c, dv, dphi


def _check(acceptance: str, n_max: int) -> None:
    if acceptance not in ACCEPTANCE_RULES:
        raise ValueError(f"acceptance must be one of {ACCEPTANCE_RULES}, got {acceptance!r}")
    if n_max < 1:
        raise ValueError("n_max must be >= 1")


def form_coalitions(x: np.ndarray, v: np.ndarray, rho: np.ndarray, sens: np.ndarray,
                    req: np.ndarray, f: Utility, *, n_max: int, t_stab_s: float,
                    r_sens: float, cells_within: CellsWithin | None, cells: np.ndarray,
                    neighbour_dist: float, alpha: float = 0.7,
                    initial: np.ndarray | None = None, order: np.ndarray | None = None,
                    max_iter: int = 64, acceptance: str = "potential",
                    min_gain: float = 1e-9, ids: np.ndarray | None = None) -> FormationResult:
    """Sequential reference of Alg. 1 (Stability-Constrained Cluster Formation and Leader
    Election).

    Starts from singletons (or the partition ``initial``); in each pass every vehicle, in
    ``order`` (default 0..n-1), evaluates the neighbouring coalitions (a member closer than
    ``neighbour_dist`` m, 2 R_sens in the paper) that have room (|S| + 1 <= ``n_max``) and
    moves to the one with the largest Delta V_i(S) among the moves it accepts (see the module
    docstring for ``acceptance``; ties go to the lowest label). Passes repeat until one makes
    no move or ``max_iter`` passes are done; then every coalition elects its leader
    (:func:`elect_leader`). ``cells_within=None`` sets beta = 1 (ablation ``no_stability``).
    T_stab in s, distances in m.

    Under ``acceptance="potential"`` Phi(C) never decreases along ``potential_trace`` and a
    converged result is Nash-stable (:func:`is_nash_stable`)."""
    _check(acceptance, n_max)
    n = int(np.asarray(x).shape[0])
    labels = (np.arange(n, dtype=np.int64) if initial is None
              else np.asarray(initial, dtype=np.int64).copy())
    seq = np.arange(n) if order is None else np.asarray(order, dtype=np.int64)
    g = _Game.of(x, v, rho, sens, req, f, n_max, t_stab_s, r_sens, cells_within, cells,
                 neighbour_dist)
    phi = potential(labels, g.rho, f)
    trace, moves = [phi], []
    iterations, converged = 0, n == 0
    while iterations < max_iter and not converged:
        iterations += 1
        updated = False
        for i in seq:
            i = int(i)
            cands = _candidates(g, i, labels, acceptance, min_gain)
            if not cands:
                continue
            dv, c, dphi = _pick(cands)
            src = int(labels[i])
            labels[i] = c
            phi = potential(labels, g.rho, f)
            trace.append(phi)
            moves.append(Move(i, src, c, dv, dphi))
            updated = True
        converged = not updated
    return _finish(labels, g.x, g.v, alpha, ids, iterations, moves, trace, converged)


def profitable_moves(cluster_of: np.ndarray, x: np.ndarray, v: np.ndarray, rho: np.ndarray,
                     sens: np.ndarray, req: np.ndarray, f: Utility, *, n_max: int,
                     t_stab_s: float, r_sens: float, cells_within: CellsWithin | None,
                     cells: np.ndarray, neighbour_dist: float, acceptance: str = "potential",
                     min_gain: float = 1e-9) -> list[tuple[int, int, float, float]]:
    """Brute force: every (vehicle, target label, Delta V, dPhi) move that the rule
    ``acceptance`` would accept in partition ``cluster_of`` (empty list = Nash-stable)."""
    _check(acceptance, n_max)
    labels = np.asarray(cluster_of, dtype=np.int64)
    g = _Game.of(x, v, rho, sens, req, f, n_max, t_stab_s, r_sens, cells_within, cells,
                 neighbour_dist)
    return [(i, c, dv, dphi) for i in range(labels.size)
            for dv, c, dphi in _candidates(g, i, labels, acceptance, min_gain)]


def is_nash_stable(cluster_of: np.ndarray, *args, **kwargs) -> bool:
    """True when no vehicle has a move to a neighbouring coalition with room that it would
    accept (same arguments as :func:`profitable_moves`)."""
    return not profitable_moves(cluster_of, *args, **kwargs)


# --------------------------------------------------------------------------- ablation


def form_proximity(x: np.ndarray, v: np.ndarray, *, n_max: int, dist: float,
                   alpha: float = 0.7, ids: np.ndarray | None = None,
                   rho: np.ndarray | None = None, f: Utility | None = None) -> FormationResult:
    """Proximity-only clustering (ablation ``proximity``): complete-linkage agglomeration.

    Vehicle pairs are visited by increasing distance (ties by index); two coalitions merge
    when the merged size is <= ``n_max`` and *every* pair of their members is closer than
    ``dist`` m. Leaders by :func:`elect_leader`. No perception value is used; with ``rho``
    and ``f`` the potential Phi(C) of the result is reported in ``potential_trace``."""
    _check("potential", n_max)
    xx = np.asarray(x, dtype=float)
    n = xx.shape[0]
    labels = np.arange(n, dtype=np.int64)
    d = np.linalg.norm(xx[:, None, :] - xx[None, :, :], axis=-1)
    iu, ju = np.triu_indices(n, k=1)
    keep = d[iu, ju] < dist
    iu, ju = iu[keep], ju[keep]
    order = np.lexsort((ju, iu, d[iu, ju]))
    for k in order:
        a, b = labels[iu[k]], labels[ju[k]]
        if a == b:
            continue
        ma, mb = np.flatnonzero(labels == a), np.flatnonzero(labels == b)
        if ma.size + mb.size > n_max or d[np.ix_(ma, mb)].max() >= dist:
            continue
        labels[mb] = a
    trace = [potential(labels, np.asarray(rho, float), f)] if rho is not None and f else []
    return _finish(labels, xx, np.asarray(v, float), alpha, ids, 1, (), trace, True)


# --------------------------------------------------------------------------- inputs


def densify(cell_lists: list[np.ndarray], value_lists: list[np.ndarray] | None = None,
            universe: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Dense arrays over a local cell universe from per-vehicle sparse lists.

    ``cell_lists[i]``: global cell ids of vehicle i (e.g. its beacon's sensing cells);
    ``value_lists[i]``: values on them (densities), or None for a boolean mask. Returns
    ``(cells, dense)`` with ``cells`` the sorted universe (the union of the lists, or
    ``universe`` if given; ids outside it are dropped) and ``dense[n, n_cells]``."""
    lists = [np.asarray(c, dtype=np.int64).ravel() for c in cell_lists]
    if universe is None:
        cells = np.unique(np.concatenate(lists)) if lists else np.zeros(0, np.int64)
    else:
        cells = np.unique(np.asarray(universe, dtype=np.int64))
    boolean = value_lists is None
    dense = np.zeros((len(lists), cells.size), dtype=bool if boolean else float)
    for i, c in enumerate(lists):
        if c.size == 0 or cells.size == 0:
            continue
        pos = np.clip(np.searchsorted(cells, c), 0, cells.size - 1)
        ok = cells[pos] == c
        if value_lists is None:
            dense[i, pos[ok]] = True
        else:
            dense[i, pos[ok]] = np.asarray(value_lists[i], float).ravel()[ok]
    return cells, dense
