"""Leaders' scheduling game of SGCP (paper Sec. V-B, Alg. 2 PDPG, Alg. 3 PPS): pure functions.

Same representation as :mod:`sgcp_des.protocol.coalition`: a local cell universe of
``n_cells`` cells, ``rho[n, n_cells]`` raw densities (points/m^2), boolean ``sens`` / ``req``
masks, vehicles as local indices. A leader's strategy a_h is a :class:`Schedule`: which
members upload which cells, each member on a block of contiguous subchannels (one, as paper
eq. ``one_subchannel_per_link``, unless budget B_h is left over; see :func:`pps`).

Equations (labels of the paper's LaTeX source):

* ``eq:rho_hat``  rho_hat_h,g = rho_h,g + sum_{m scheduled} x_m,g rho_m,g for a leader h,
  rho_hat_i,g = rho_i,g for a non-leader;
* ``eq:U_total_all``  U_h(a) = sum_{g in G_Sh^req} max_k f(rho_hat_k,g);
* Phi(a) = sum_{g in G} max_k f(rho_hat_k,g) (exact potential);
* ``eq:delay``  max_m T^tr_m + T^cp_h <= T_c with T^cp = sum s n_bit / f_h. The paper's
  T^tr = s / r with a Shannon rate r is replaced by the data plane
  (:mod:`~sgcp_des.protocol.dataplane`): every member transmits within the upload window
  and carries at most what its grant carries (TBS at the link-adapted MCS, HARQ reserve,
  headers of the messages sent), the bytes the MAC then fills.

**Exact potential.** For a unilateral change a_h -> a_h' only row h of rho_hat changes, and
only on cells some member of S_h uploads. PPS (and every strategy of a_h, whose variables
x_{m,h,g} range over g in G_Sh^req by definition) uploads only cells of G_Sh^req; moreover a
member m has rho_m,g = 0 outside G_m^sens, and G_m^sens is inside G_m^req, a subset of
G_Sh^req, whenever R_sens <= R_req (both discs centred on m). So the per-cell terms of Phi
outside G_Sh^req are unchanged and U_h(a') - U_h(a) = Phi(a') - Phi(a) exactly
(tested in ``tests/protocol/test_scheduling.py``).

**PPS as a best response (documented choices).**

* The candidate cells are G_cand = {g in G_Sh^req : max(rho_h,g, max_{k != h} rho_hat_k,g)
  < rho_th}: the leader's *own* term is its raw density rho_h, not the fused rho_hat_h of its
  previous strategy. a_h is the variable of the best response; counting its previous uploads
  would make the answer depend on itself (a cell saturated by last round's uploads would be
  dropped, then re-added the round after: an oscillation even without other leaders).
* S_m = sum_{g in G_m} [f(rho_m,g + rho_h,g) - f(rho_h,g)], G_m = G_m^sens cap G_cand, with
  the leader's raw density as rho_hat_h (the strategy is rebuilt from scratch); only members
  with S_m > 0 are scheduled (the paper: PPS "selects only actions with positive marginal
  utility"). Ties in S_m go to the lower ``priority`` value (vehicle id) of the member.
* A member's cells are trimmed, lowest per-cell gain first, to what its grant carries (the
  last cell may be sent in part) and until T^cp fits for the whole schedule so far (T^cp
  couples the members); a member left with no cell is skipped and uses no subchannel.
* Inertia (optional, :func:`best_response`): keep the current cells unless PPS's answer
  raises U_h by more than ``min_gain`` or reaches at least the same U_h with fewer uploaded
  points. PPS is an approximate best response, so without this rule an update can lower
  Phi; with it every update is a better response and :func:`pdpg_sequential` never lowers
  Phi. With the exact f, uploads to cells already above rho_th still raise f a little (f is
  only (1 - eps)-saturated there), so inertia tends to keep a bulky a^(0); with
  :func:`saturated_utility` as f it keeps PPS's lean answers.
* Subchannels (not part of U_h: the paper's utility ignores interference, the medium decides
  what collides): a leader prefers subchannels not claimed in the previous round by a
  conflicting leader of higher priority (lower id), then its own previous ones, then the
  lowest index (:func:`subchannel_preference`). Claims of lower-priority leaders are
  ignored, which makes the choice a greedy colouring in priority order: it settles within
  as many rounds as the longest chain of conflicting leaders once the member sets settle.

**Which PDPG the protocol uses.** Alg. 2 updates all leaders in parallel (Jacobi); in a
potential game simultaneous best responses can oscillate (two leaders covering the same
unsaturated cell both upload it, then both drop it) and Phi need not rise each round.
:func:`pdpg` (``mode="parallel"``, no inertia: PPS's answer each round) is Alg. 2 as
written and is what the message-based protocol runs, one DensityClaim exchange per round,
bounded by ``max_rounds``. :func:`pdpg_sequential` (round-robin in priority order,
Gauss-Seidel, with inertia) is the monotone reference used to check the potential argument.
Measured on 60 random 8-vehicle instances (``tests/protocol`` generator, B_h = 2, K = 10,
4 rounds): parallel PPS converged in 100 % (2.8 rounds on average) at light load and 95 % at
3x density; its mean Phi matched sequential play with :func:`saturated_utility` within
0.01, while sequential play with the exact f kept 1.6x more uploaded points (at 3x density)
for +2.6 % Phi.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .arrays import same_array, sorted_unique
from .coalition_kernels import pairwise_sum
from .dataplane import LinkBudget, _fit

Utility = Callable[[np.ndarray], np.ndarray]

MODES = ("parallel", "sequential")


# --------------------------------------------------------------------------- strategies


@dataclass(frozen=True, slots=True, eq=False)
class Schedule:
    """Strategy a_h of leader ``leader``: ``member_cells[m]`` is the boolean mask (n_cells,)
    of cells member m uploads (x_{m,h,g} = 1), ``member_subch[m]`` the first of its
    ``member_width[m]`` contiguous subchannels (1 when absent).

    ``member_cells`` and ``member_subch`` have the same keys; every mask has at least one
    cell. Equality compares the leader, the cell masks and the subchannel blocks."""

    leader: int
    member_cells: dict[int, np.ndarray] = field(default_factory=dict)
    member_subch: dict[int, int] = field(default_factory=dict)
    member_width: dict[int, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if set(self.member_cells) != set(self.member_subch):
            raise ValueError("Schedule: member_cells and member_subch keys differ")
        if not set(self.member_width) <= set(self.member_subch):
            raise ValueError("Schedule: member_width has members without a subchannel")

    def width(self, m: int) -> int:
        """Subchannels of member ``m``'s grant."""
        return int(self.member_width.get(int(m), 1))

    def block(self, m: int) -> tuple[int, int]:
        """(first subchannel, count) of member ``m``."""
        return int(self.member_subch[int(m)]), self.width(m)

    @classmethod
    def empty(cls, leader: int) -> Schedule:
        """The strategy that schedules nobody."""
        return cls(int(leader), {}, {})

    @property
    def members(self) -> np.ndarray:
        """Scheduled members, sorted (int64)."""
        return np.array(sorted(self.member_cells), dtype=np.int64)

    @property
    def subchannels(self) -> np.ndarray:
        """Claimed subchannels (every member's block), sorted unique (int64)."""
        out: set[int] = set()
        for m in self.member_subch:
            first, count = self.block(m)
            out.update(range(first, first + count))
        return np.array(sorted(out), dtype=np.int64)

    def upload_mask(self, n_cells: int) -> np.ndarray:
        """Union of the scheduled cells (n_cells,) bool."""
        out = np.zeros(n_cells, dtype=bool)
        for mask in self.member_cells.values():
            out |= mask
        return out

    def same_cells(self, other: Schedule) -> bool:
        """Same members uploading the same cells (subchannels ignored)."""
        return (self.leader == other.leader and set(self.member_cells) == set(other.member_cells)
                and all(same_array(self.member_cells[m], other.member_cells[m])
                        for m in self.member_cells))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Schedule):
            return NotImplemented
        return (self.same_cells(other) and self.member_subch == other.member_subch
                and {m: self.width(m) for m in self.member_subch}
                == {m: other.width(m) for m in other.member_subch})

    __hash__ = None  # type: ignore[assignment]  # mutable-array content: not hashable


def fused_density(leader: int, schedule: Schedule, rho: np.ndarray) -> np.ndarray:
    """rho_hat_h (n_cells,) of leader h (paper eq. ``rho_hat``): its own rho_h plus every
    scheduled member's rho_m on the cells it uploads, points/m^2."""
    out = np.array(rho[leader], dtype=float)
    for m, mask in schedule.member_cells.items():
        out += np.where(mask, rho[m], 0.0)
    return out


def rho_hat_matrix(rho: np.ndarray, schedules: Mapping[int, Schedule]) -> np.ndarray:
    """rho_hat[n, n_cells] of every vehicle (paper eq. ``rho_hat``): leaders (the keys of
    ``schedules``) fuse their scheduled uploads, non-leaders keep their own rho."""
    out = np.array(rho, dtype=float)
    for h, s in schedules.items():
        out[h] = fused_density(h, s, rho)
    return out


def max_others(rho_hat: np.ndarray) -> np.ndarray:
    """For every vehicle k, max_{j != k} rho_hat_j,g: shape (n, n_cells) (top-2 per cell)."""
    n = rho_hat.shape[0]
    if n == 1:
        return np.zeros_like(rho_hat)
    arg = np.argmax(rho_hat, axis=0)
    top = rho_hat[arg, np.arange(rho_hat.shape[1])]
    second = np.partition(rho_hat, n - 2, axis=0)[n - 2]
    out = np.broadcast_to(top, rho_hat.shape).copy()
    rows = np.arange(n)[:, None] == arg[None, :]
    out[rows] = np.broadcast_to(second, rho_hat.shape)[rows]
    return out


def potential_phi(rho_hat: np.ndarray, f: Utility, cell_mask: np.ndarray | None = None) -> float:
    """Phi(a) = sum_g max_k f(rho_hat_k,g) (utility units), optionally over ``cell_mask``."""
    best = f(np.asarray(rho_hat, dtype=float)).max(axis=0)
    return float(best.sum() if cell_mask is None else best[np.asarray(cell_mask, bool)].sum())


def leader_utility(req_cluster: np.ndarray, rho_hat: np.ndarray, f: Utility) -> float:
    """U_h(a) = sum_{g in G_Sh^req} max_k f(rho_hat_k,g) (paper eq. ``U_total_all``);
    ``req_cluster`` is the mask of G_Sh^req."""
    return potential_phi(rho_hat, f, req_cluster)


def cluster_requirement(members, req: np.ndarray) -> np.ndarray:
    """G_S^req mask: union of the members' requirement masks."""
    out: np.ndarray = np.asarray(np.asarray(req)[np.asarray(members, dtype=np.int64)].any(axis=0))
    return out


# --------------------------------------------------------------------------- delay model


def compute_delay_s(total_bytes, n_bit: float, f_flops: float) -> float:
    """T^cp = (8 total_bytes) n_bit / f_i in s (paper): bits x FLOP/bit / (FLOP/s)."""
    return float(np.asarray(total_bytes, dtype=float).sum()) * 8.0 * float(n_bit) / float(f_flops)


@dataclass(frozen=True, slots=True)
class DelayModel:
    """Parameters of the delay constraint (paper eq. ``delay``, with the transmission time
    of the data plane instead of a Shannon rate).

    ``cell_area_m2`` (grid cell area), ``bytes_per_point`` (16: x, y, z, intensity as
    float32), ``n_bit`` (FLOP per input bit) and ``f_flops`` (leader compute, FLOP/s) from
    ProtocolConfig; ``base_s`` a fixed detector time added to T^cp
    (ProtocolConfig.detector_base_ms); ``t_budget_s`` the time available for transmission
    + fusion; ``window_s`` the upload window: every scheduled member transmits inside it
    (what it carries is the grant's capacity, :mod:`~sgcp_des.protocol.dataplane`), so
    max_m T^tr_m = ``window_s`` and the constraint left for PPS is ``window_s + T^cp <=
    t_budget_s``."""

    cell_area_m2: float
    t_budget_s: float
    bytes_per_point: int = 16
    n_bit: float = 2000.0
    f_flops: float = 1.0e12
    base_s: float = 0.0
    window_s: float = 0.0

    @classmethod
    def from_config(cls, protocol, cell_area_m2: float, t_budget_s: float,
                    window_s: float = 0.0) -> DelayModel:
        """From a :class:`~sgcp_des.config.ProtocolConfig`."""
        return cls(cell_area_m2=float(cell_area_m2), t_budget_s=float(t_budget_s),
                   bytes_per_point=protocol.bytes_per_point, n_bit=protocol.n_bit_flop,
                   f_flops=protocol.f_flops, base_s=protocol.detector_base_ms / 1000.0,
                   window_s=float(window_s))

    def compute_s(self, payload_bytes: float) -> float:
        """T^cp of ``payload_bytes`` uploaded bytes plus the fixed detector time, s."""
        return compute_delay_s(payload_bytes, self.n_bit, self.f_flops) + self.base_s

    def payload_room_bytes(self) -> float:
        """Largest uploaded payload whose T^cp keeps ``window_s + T^cp <= t_budget_s``."""
        t = self.t_budget_s - self.window_s - self.base_s
        if t < 0.0:
            return -1.0
        if self.n_bit <= 0.0:
            return float("inf")
        return t * self.f_flops / (8.0 * self.n_bit)

    def cell_points(self, rho_cells) -> np.ndarray:
        """Estimated points of cells of density ``rho_cells`` (round(rho A), int64)."""
        return np.rint(np.asarray(rho_cells, dtype=float) * self.cell_area_m2).astype(np.int64)


def schedule_payload_bytes(schedule: Schedule, rho: np.ndarray, model: DelayModel) -> float:
    """Point bytes a schedule uploads (estimated from the densities)."""
    return float(sum(model.cell_points(rho[m, mask]).sum() for m, mask in
                     schedule.member_cells.items())) * model.bytes_per_point


def schedule_feasible(schedule: Schedule, rho: np.ndarray, links: LinkBudget | None,
                      model: DelayModel | None) -> bool:
    """The constraints of a whole schedule: every member has a known link at its width
    and ``window + T^cp <= budget`` (True without a delay model)."""
    if model is None or not schedule.member_cells:
        return True
    if links is not None:
        for m in schedule.member_cells:
            w = schedule.width(m)
            if w > links.max_width or links.tb_bytes[m, w] <= 0:
                return False
    return schedule_payload_bytes(schedule, rho, model) <= model.payload_room_bytes()


def _best_first(mask: np.ndarray, gains_m: np.ndarray) -> np.ndarray:
    """Indices of ``mask``'s cells, highest gain first (ties by cell index)."""
    idx = np.flatnonzero(mask)
    # a stable sort of the ascending indices by -gain: ties keep the index order
    return idx[np.argsort(-gains_m[idx], kind="stable")]


def cell_priority(leader: int, m: int, mask: np.ndarray, rho: np.ndarray, f: Utility,
                  gains_all: np.ndarray | None = None) -> np.ndarray:
    """Member m's cells of ``mask`` in PPS's priority order: highest gain f(rho_m,g +
    rho_h,g) - f(rho_h,g) first (ties by cell index), the order the grant lists them and the
    member cuts them in (``gains_all``: :func:`upload_gains` of ``rho``, when kept)."""
    if gains_all is None:
        base = np.asarray(rho[leader], dtype=float)
        gains = np.where(mask, f(rho[m] + base) - f(base), 0.0)
    else:
        gains = np.where(mask, gains_all[m], 0.0)
    return _best_first(np.asarray(mask, bool), gains)


def _ranked(m: int, mask: np.ndarray, gains_m: np.ndarray, rho: np.ndarray,
            delay: DelayModel) -> tuple[np.ndarray, np.ndarray]:
    """Member m's cells of ``mask`` best gain first and their estimated points (what
    :func:`_fit_member` cuts; the same for every width it is asked about)."""
    return _rank_cells(np.asarray(mask, bool), np.ascontiguousarray(gains_m, dtype=float),
                       np.ascontiguousarray(rho[m], dtype=float), float(delay.cell_area_m2))


@njit(cache=True)
def _rank_cells(mask, gains_m, rho_m, area):
    """:func:`_ranked` compiled: the cells of ``mask`` by a stable sort on -gain (as
    :func:`_best_first`) and their points round(rho A) (as :meth:`DelayModel.cell_points`)."""
    idx = np.flatnonzero(mask)
    idx = idx[np.argsort(-gains_m[idx], kind="mergesort")]
    pts = np.empty(idx.size, dtype=np.int64)
    for q in range(idx.size):
        pts[q] = np.int64(np.rint(rho_m[idx[q]] * area))
    return idx, pts


def _fit_member(m: int, mask: np.ndarray, ranked: tuple[np.ndarray, np.ndarray], width: int,
                links: LinkBudget | None, delay: DelayModel, room_bytes: float
                ) -> tuple[np.ndarray | None, float]:
    """Member m's cells (``ranked``: :func:`_ranked` of ``mask``) cut to what a grant of
    ``width`` subchannels carries (:meth:`LinkBudget.fit`: the last cell may be sent
    in part) and to the payload room left by T^cp; returns (mask or None, payload bytes
    planned)."""
    k, payload = _fit_size(m, ranked, width, links, delay, room_bytes)
    if k == 0:
        return None, 0.0
    return _prefix_mask(mask, ranked, k), payload


def _fit_size(m: int, ranked: tuple[np.ndarray, np.ndarray], width: int,
              links: LinkBudget | None, delay: DelayModel, room_bytes: float
              ) -> tuple[int, float]:
    """:func:`_fit_member` without its mask: (cells k of ``ranked`` it keeps, payload
    bytes planned); k = 0 where it returns None (the mask, :func:`_prefix_mask`, is made
    only for the answers the caller keeps)."""
    idx, pts = ranked
    if links is not None:
        if width > links.max_width or links.tb_bytes[m, width] <= 0:
            return 0, 0.0
        # LinkBudget.fit and the T^cp prefix in one compiled call
        fmt = links.fmt
        k, payload = _fit_room(pts, int(links.tb_bytes[m, width]) - fmt.header_bytes
                               - fmt.fixed_bytes, int(fmt.per_cell_bytes),
                               int(fmt.bytes_per_point), max(0, int(links.n_tbs)),
                               delay.bytes_per_point, float(room_bytes))
    else:
        k, payload = _room_prefix(pts, len(idx), int(pts.sum()), delay.bytes_per_point,
                                  float(room_bytes))
    if k == 0:
        return 0, 0.0
    return int(k), float(payload)


def _prefix_mask(mask: np.ndarray, ranked: tuple[np.ndarray, np.ndarray], k: int
                 ) -> np.ndarray:
    """The mask (shaped and typed as ``mask``) of the first ``k`` cells of ``ranked``."""
    out = np.zeros_like(mask)
    out[ranked[0][:k]] = True
    return out


@njit(cache=True)
def _fit_room(pts, room0, per_cell, bpp, n_tbs, bytes_per_point, room_bytes):
    """:func:`~sgcp_des.protocol.dataplane.fit_counts` of ``pts`` (the arguments of its
    kernel) followed by :func:`_room_prefix`."""
    k, sent = _fit(pts, room0, per_cell, bpp, n_tbs)
    return _room_prefix(pts, k, sent, bytes_per_point, room_bytes)


@njit(cache=True)
def _room_prefix(pts, k, sent, bytes_per_point, room_bytes):
    """T^cp: the longest prefix of the first ``k`` cells (``pts`` points each, of which
    ``sent`` in all are carried) whose point bytes fit ``room_bytes``, and those bytes."""
    n = 0
    payload = 0
    cum = 0
    for j in range(k):
        cum += pts[j] * bytes_per_point
        c = min(cum, sent * bytes_per_point)
        if not c <= room_bytes:
            break
        n = j + 1
        payload = c
    return n, payload


# --------------------------------------------------------------------------- subchannels


def subchannel_preference(n_subchannels: int, claimed_higher: Iterable[int] = (),
                          own_previous: Iterable[int] = (),
                          unavailable: Iterable[int] = ()) -> np.ndarray:
    """Subchannel indices in the order a leader takes them: first those not claimed in the
    previous round by a conflicting leader of higher priority (``claimed_higher``), among
    them its own previous claims first, then by lowest index; subchannels in
    ``unavailable`` (e.g. reserved by others' SB-SPS) are left out."""
    hi = set(map(int, claimed_higher))
    own = set(map(int, own_previous))
    bad = set(map(int, unavailable))
    ks = [k for k in range(int(n_subchannels)) if k not in bad]
    if not hi and not own:
        return np.array(ks, dtype=np.int64)
    # the sort by (k in hi, k not in own, k) as four ascending runs (ks ascends)
    free = [k for k in ks if k not in hi]
    taken = [k for k in ks if k in hi]
    return np.array([k for k in free if k in own] + [k for k in free if k not in own]
                    + [k for k in taken if k in own] + [k for k in taken if k not in own],
                    dtype=np.int64)


def assign_subchannels(members_in_order: Iterable[int], preference: np.ndarray,
                       previous: Mapping[int, int] | None = None) -> dict[int, int]:
    """One subchannel per member: the first len(members) entries of ``preference`` are
    used; a member keeps its ``previous`` subchannel if it is among them, the others take the
    remaining ones in preference order (members in the given order)."""
    ms = [int(m) for m in members_in_order]
    chosen = [int(k) for k in preference[:len(ms)]]
    if len(chosen) < len(ms):
        raise ValueError("assign_subchannels: fewer subchannels than members")
    prev = previous or {}
    out: dict[int, int] = {}
    for m in ms:
        k = prev.get(m)
        if k is not None and k in chosen and k not in out.values():
            out[m] = k
    free = [k for k in chosen if k not in out.values()]
    for m in ms:
        if m not in out:
            out[m] = free.pop(0)
    return out


def assign_blocks(members_in_order: Iterable[int], widths: Mapping[int, int],
                  preference: np.ndarray, previous: Mapping[int, int] | None = None
                  ) -> tuple[dict[int, int], dict[int, int]]:
    """Contiguous subchannel blocks: member m (in the given order) gets ``widths[m]``
    adjacent free subchannels of ``preference`` (the allowed subchannels, best first).
    Blocks inside the best ``sum(widths)`` subchannels of ``preference`` are preferred (so a
    one-subchannel schedule uses the same subchannels as :func:`assign_subchannels`); among
    those members keep the block starting at ``previous[m]`` (all of them before the
    others choose), the others take, in order, the one whose
    subchannels rank best (lexicographically on the sorted ranks). A member whose width has
    no free block gets the widest free one (at least 1). Returns ({m: first}, {m: width})."""
    ms = [int(v) for v in members_in_order]
    pref = [int(k) for k in np.asarray(preference, dtype=np.int64).tolist()]
    rank = {k: r for r, k in enumerate(pref)}
    total = sum(max(1, int(widths.get(m, 1))) for m in ms)
    best = set(pref[:total])
    taken: set[int] = set()
    first: dict[int, int] = {}
    width: dict[int, int] = {}
    prev = previous or {}

    every = set(pref)

    def free(k: int, w: int, allowed: set[int]) -> bool:
        return all((k + j) in allowed and (k + j) not in taken for j in range(w))

    def free_starts(w: int, allowed: set[int]) -> list[int]:
        if w == 1:
            return [k for k in pref if k in allowed and k not in taken]
        return [k for k in pref if free(k, w, allowed)]

    for m in ms:  # members whose previous block is free among the best keep it first
        w, p = max(1, int(widths.get(m, 1))), prev.get(m)
        if p is not None and free(p, w, best):  # (best is a subset of pref)
            first[m], width[m] = int(p), w
            taken.update(range(int(p), int(p) + w))
    for m in ms:
        if m in first:
            continue
        w = max(1, int(widths.get(m, 1)))
        starts: list[int] = []
        while w >= 1:
            starts = free_starts(w, best) or free_starts(w, every)
            if starts:
                break
            w -= 1
        if w < 1:
            raise ValueError("assign_blocks: no free subchannel left")
        p = prev.get(m)
        if p in starts:
            k0 = int(p)
        elif w == 1:  # the sorted-ranks key of a one-subchannel block is its rank
            k0 = min(starts, key=lambda k: (rank[k], k))
        else:
            k0 = min(starts, key=lambda k: (sorted(rank[k + j] for j in range(w)), k))
        first[m], width[m] = k0, w
        taken.update(range(k0, k0 + w))
    return first, width


# --------------------------------------------------------------------------- PPS (Alg. 3)


def candidate_cells(leader: int, rho: np.ndarray, rho_hat_others: np.ndarray,
                    req_cluster: np.ndarray, rho_th: float) -> np.ndarray:
    """G_cand mask: cells of G_Sh^req where max(rho_h,g, max_{k != h} rho_hat_k,g) < rho_th
    (Alg. 3 line 2; the leader's own term is its raw density, see module docstring)."""
    level = np.maximum(rho[leader], rho_hat_others)
    return np.asarray(req_cluster, bool) & (level < rho_th)


def upload_gains(leader: int, rho: np.ndarray, f: Utility) -> np.ndarray:
    """gain_k,g = f(rho_k,g + rho_h,g) - f(rho_h,g) of every vehicle k (n, n_cells): what
    uploading cell g of k adds to leader h on its own (fixed within a cycle: PDPG rounds
    change only which cells are candidates)."""
    base = np.asarray(rho[leader], dtype=float)
    out: np.ndarray = f(np.asarray(rho, dtype=float) + base[None, :]) - f(base)[None, :]
    return out


def perception_scores(leader: int, members: np.ndarray, rho: np.ndarray, sens: np.ndarray,
                      cand: np.ndarray, f: Utility, gains_all: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """S_m (n_members,) and the per-cell gains (n_members, n_cells) of Alg. 3:
    gain_m,g = f(rho_m,g + rho_h,g) - f(rho_h,g) on G_m = G_m^sens cap G_cand, 0 elsewhere
    (``gains_all``: :func:`upload_gains` of ``rho``, when already computed)."""
    arr = np.asarray(members, dtype=np.int64)
    ml = arr.tolist()
    m: np.ndarray | slice = arr
    if (arr.ndim == 1 and ml and 0 <= ml[0] and ml[-1] < rho.shape[0]
            and ml == list(range(ml[0], ml[0] + len(ml)))):
        m = slice(ml[0], ml[0] + len(ml))  # consecutive rows (PPS's members): views
    g_m = np.asarray(sens, bool)[m] & cand[None, :] & (rho[m] > 0)
    if gains_all is None:
        base = np.asarray(rho[leader], dtype=float)
        gains = np.where(g_m, f(rho[m] + base[None, :]) - f(base)[None, :], 0.0)
    else:
        gains = np.where(g_m, gains_all[m], 0.0)
    return gains.sum(axis=1), gains


def pps(leader: int, members, rho: np.ndarray, rho_hat_others: np.ndarray,
        req_cluster: np.ndarray, sens: np.ndarray, f: Utility, *, rho_th: float, budget: int,
        subchannels: np.ndarray, links: LinkBudget | None = None,
        delay: DelayModel | None = None, previous: Mapping[int, int] | None = None,
        priority: np.ndarray | None = None, gains_all: np.ndarray | None = None) -> Schedule:
    """Perception-Priority Scheduling, Alg. 3: the approximate best response of leader h.

    ``members``: S_h (the leader is ignored if listed); ``rho_hat_others`` (n_cells,): max
    over the other vehicles of rho_hat_k,g as observed; ``req_cluster``: G_Sh^req mask;
    ``rho_th`` in points/m^2; ``budget``: B_h subchannels; ``subchannels``: idle
    subchannels in preference order (:func:`subchannel_preference`); ``links`` (the grant
    capacity of each member's uplink per width, :class:`~sgcp_des.protocol.dataplane.
    LinkBudget`) and ``delay``: the constraints (skipped when ``delay`` is None; with
    ``delay`` but no ``links`` only T^cp counts); ``previous``: last first subchannel per
    member (kept when possible); ``priority[n]``: tie-break key (vehicle ids, default
    index); ``gains_all``: :func:`upload_gains` of ``rho`` when the caller keeps it.

    Alg. 3: members are taken by descending S_m while S_m > 0, one subchannel each, until
    min(B_h, len(subchannels)) are used; each uploads G_m (cells with rho_m,g > 0) best
    gain first, cut to what its grant carries (the data plane's bytes for that link and
    width) and to the T^cp room left by the members before it; a member with an unknown
    link (no capacity) or no cell left is skipped. Budget left after that pass (fewer
    scheduled members than B_h) widens grants: one subchannel at a time to the first member,
    in score order, whose cells were cut by its grant, while that adds points. Blocks are
    contiguous (:func:`assign_blocks`)."""
    ms = sorted_unique(np.asarray(members, np.int64))
    ms = ms[ms != leader]
    cand = candidate_cells(leader, rho, rho_hat_others, req_cluster, rho_th)
    if ms.size == 0 or not cand.any():
        return Schedule.empty(leader)
    key = ms if priority is None else np.asarray(priority)[ms]
    if gains_all is not None:
        wanted = _pps_wanted(ms, key, rho, sens, cand, gains_all)
        if wanted is not None:
            return _schedule_members(leader, wanted, rho, budget, subchannels, links, delay,
                                     previous)
    scores, gains = perception_scores(leader, ms, rho, sens, cand, f, gains_all)
    order = np.lexsort((key, -scores))
    return _schedule_members(leader, [(int(ms[j]), gains[j] > 0.0, gains[j]) for j in order
                                      if scores[j] > 0.0],
                             rho, budget, subchannels, links, delay, previous)


def _pps_wanted(ms: np.ndarray, key: np.ndarray, rho: np.ndarray, sens: np.ndarray,
                cand: np.ndarray, gains_all: np.ndarray
                ) -> list[tuple[int, np.ndarray, np.ndarray]] | None:
    """:func:`pps`'s members ``ms`` in its order with their cell masks and gains (what
    :func:`perception_scores` and the lexsort give), by one compiled pass
    (:func:`_pps_front`) instead of a dozen numpy calls on small arrays. None (the numpy
    path then runs) for inputs the kernel is not typed for or whose scores hold a NaN
    (whose order only the lexsort defines)."""
    if not (rho.ndim == 2 and rho.dtype == np.float64 and sens.shape == rho.shape
            and sens.dtype == np.bool_ and gains_all.shape == rho.shape
            and gains_all.dtype == np.float64 and key.dtype == np.int64
            and ms.dtype == np.int64 and cand.shape == rho.shape[1:]
            and cand.dtype == np.bool_ and ms.ndim == 1 and key.shape == ms.shape
            and 0 <= int(ms[0]) and int(ms[-1]) < rho.shape[0]):  # (ms: sorted, not empty)
        return None
    ok, order, rows, masks = _pps_front(
        np.ascontiguousarray(ms), np.ascontiguousarray(key), np.ascontiguousarray(rho),
        np.ascontiguousarray(sens), np.ascontiguousarray(cand),
        np.ascontiguousarray(gains_all))
    if not ok:
        return None
    return list(zip(order.tolist(), masks, rows, strict=True))


@njit(cache=True)
def _pps_front(ms, key, rho, sens, cand, gains_all):
    """PPS up to its member order, compiled: G_m = sens_m & G_cand & (rho_m > 0), the
    gains ``gains_all[m]`` on G_m (0 elsewhere), S_m their sum (numpy's pairwise row sum,
    :func:`~sgcp_des.protocol.coalition_kernels.pairwise_sum`) and the members with
    S_m > 0 by descending S_m, ties by ``key`` then by position (``np.lexsort((key, -S))``
    is stable). Returns ``(ok, members, their gain rows, their masks gain > 0)``; ``ok``
    False when a score is NaN."""
    nm = ms.size
    c = rho.shape[1]
    gains = np.zeros((nm, c))  # the members' gain rows
    scores = np.empty(nm)
    for j in range(nm):
        m = ms[j]
        for g in range(c):
            if sens[m, g] & cand[g] & (rho[m, g] > 0):
                gains[j, g] = gains_all[m, g]
        scores[j] = pairwise_sum(gains[j], 0, c)
        if np.isnan(scores[j]):
            return (False, np.zeros(0, dtype=np.int64), np.zeros((0, c)),
                    np.zeros((0, c), dtype=np.bool_))
    # the positive scores' rows by (-S, key, position): insertion sort (a few members)
    sel = np.empty(nm, dtype=np.int64)
    k = 0
    for j in range(nm):
        if not scores[j] > 0.0:
            continue
        q = k
        while q > 0 and (scores[sel[q - 1]] < scores[j]
                         or (scores[sel[q - 1]] == scores[j] and key[sel[q - 1]] > key[j])):
            sel[q] = sel[q - 1]
            q -= 1
        sel[q] = j
        k += 1
    order = np.empty(k, dtype=np.int64)
    rows = np.empty((k, c))
    masks = np.empty((k, c), dtype=np.bool_)
    for q in range(k):
        order[q] = ms[sel[q]]
        for g in range(c):
            v = gains[sel[q], g]
            rows[q, g] = v
            masks[q, g] = v > 0.0
    return True, order, rows, masks


def _schedule_members(leader: int, wanted: list[tuple[int, np.ndarray, np.ndarray]],
                      rho: np.ndarray, budget: int, subchannels: np.ndarray,
                      links: LinkBudget | None, delay: DelayModel | None,
                      previous: Mapping[int, int] | None = None) -> Schedule:
    """Shared tail of PPS and a^(0): members ``wanted`` [(m, cell mask, per-cell gains)] in
    order (distinct members: the callers' sorted unique ones; a repeated one would mix two
    rankings in its mask), one subchannel each within the budget, cells cut to the grant
    and to T^cp, then the left budget widens cut grants (see :func:`pps`)."""
    cap = min(int(budget), len(subchannels))
    room = delay.payload_room_bytes() if delay is not None else float("inf")
    chosen: list[int] = []
    cells: dict[int, np.ndarray] = {}
    payload: dict[int, float] = {}
    want: dict[int, np.ndarray] = {}
    ranks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    kept: dict[int, int] = {}  # with a delay model: the cells of ranks[m] member m keeps
    widths: dict[int, int] = {}
    for m, mask, g in wanted:
        if len(chosen) >= cap:
            break
        if delay is not None:
            ranks[m] = _ranked(m, mask, g, rho, delay)
            k, pay = _fit_size(m, ranks[m], 1, links, delay, room)
            if k == 0:
                continue
            kept[m] = k
            room -= pay
            payload[m] = pay
        chosen.append(m)
        widths[m] = 1
        want[m] = mask
    left = cap - len(chosen)
    if delay is not None and links is not None:
        for m in list(chosen):
            while left > 0 and widths[m] < links.max_width:
                k, pay = _fit_size(m, ranks[m], widths[m] + 1, links, delay,
                                   room + payload[m])
                if k == 0 or pay <= payload[m]:
                    break
                room += payload[m] - pay
                payload[m] = pay
                kept[m] = k
                widths[m] += 1
                left -= 1
    # the masks (in the members' order) of the widths kept only: the cut of every width
    # tried is a count, the mask is made once
    for m in chosen:
        cells[m] = want[m] if delay is None else _prefix_mask(want[m], ranks[m], kept[m])
    first, width = assign_blocks(chosen, widths, np.asarray(subchannels, np.int64), previous)
    for m in chosen:
        if width[m] < widths[m] and delay is not None:  # no contiguous room: narrower grant
            out, _ = _fit_member(m, want[m], ranks[m], width[m], links, delay,
                                 float("inf"))
            if out is not None:
                cells[m] = out & cells[m]  # _fit_member never returns an empty mask
    return Schedule(int(leader), cells, first, {m: w for m, w in width.items() if w != 1})


def initial_schedule(leader: int, members, x: np.ndarray, rho: np.ndarray, sens: np.ndarray,
                     req_cluster: np.ndarray, f: Utility, *, budget: int,
                     subchannels: np.ndarray, links: LinkBudget | None = None,
                     delay: DelayModel | None = None) -> Schedule:
    """a_h^(0) of Alg. 2 (distance-based heuristic): the B_h members nearest to the leader
    (ties by index) upload all their sensing cells inside G_Sh^req, cut like PPS (best gain
    first) to their grants and to T^cp."""
    ms = sorted_unique(np.asarray(members, np.int64))
    ms = ms[ms != leader]
    if ms.size == 0:
        return Schedule.empty(leader)
    d = np.linalg.norm(x[ms] - x[leader], axis=1)
    ms = ms[np.lexsort((ms, d))]
    everything = np.asarray(req_cluster, bool)  # no saturation test: heuristic start
    _, gains = perception_scores(leader, ms, rho, sens, everything, f)
    wanted = []
    for j, m in enumerate(ms):
        mask = np.asarray(sens, bool)[m] & everything & (rho[m] > 0)
        if mask.any():
            wanted.append((int(m), mask, gains[j]))
    return _schedule_members(leader, wanted, rho, budget, subchannels, links, delay)


def _utility_with(leader: int, schedule: Schedule, rho: np.ndarray, rho_hat_others: np.ndarray,
                  req_cluster: np.ndarray, f: Utility) -> float:
    """U_h when h plays ``schedule`` against others whose max density is rho_hat_others
    (max_k f(rho_hat_k) = f(max_k rho_hat_k) since f is increasing)."""
    own = fused_density(leader, schedule, rho)
    best = np.maximum(f(own), f(np.asarray(rho_hat_others, dtype=float)))
    return float(best[np.asarray(req_cluster, bool)].sum())


def uploaded_mass(schedule: Schedule, rho: np.ndarray) -> float:
    """sum_m sum_{g uploaded} rho_m,g (points/m^2 summed over cells): proportional to the
    points, hence the bytes, a schedule uploads."""
    return float(sum(rho[m, mask].sum() for m, mask in schedule.member_cells.items()))


def best_response(leader: int, members, rho: np.ndarray, rho_hat_others: np.ndarray,
                  req_cluster: np.ndarray, sens: np.ndarray, f: Utility, *, rho_th: float,
                  budget: int, n_subchannels: int, claimed_higher: Iterable[int] = (),
                  unavailable: Iterable[int] = (), current: Schedule | None = None,
                  links: LinkBudget | None = None, delay: DelayModel | None = None,
                  priority: np.ndarray | None = None, inertia: bool = True,
                  min_gain: float = 1e-9, gains_all: np.ndarray | None = None) -> Schedule:
    """One PDPG update of leader h (Alg. 2 line 7 with PPS as the best-response solver).

    PPS against the observed max density of the others (``rho_hat_others``), with the
    subchannel rule of the module docstring. With ``inertia`` (a better-response rule),
    ``current``'s cells are kept unless PPS's answer raises U_h by more than ``min_gain``, or
    gives at least the same U_h with fewer uploaded points (:func:`uploaded_mass`); so U_h,
    hence Phi, never decreases. Without ``inertia`` PPS's answer is taken as is (Alg. 2/3 as
    written). The result's subchannels are what h announces in its next DensityClaim.
    ``gains_all``: :func:`upload_gains` of ``rho`` (for PPS) when the caller keeps it."""
    own_prev = current.subchannels if current is not None else ()
    pref = subchannel_preference(n_subchannels, claimed_higher, own_prev, unavailable)
    previous = current.member_subch if current is not None else None
    new = pps(leader, members, rho, rho_hat_others, req_cluster, sens, f, rho_th=rho_th,
              budget=budget, subchannels=pref, links=links, delay=delay,
              previous=previous, priority=priority, gains_all=gains_all)
    if not inertia or current is None or not current.member_cells or new.same_cells(current):
        return new
    keep_ok = (sum(current.width(m) for m in current.member_cells) <= min(int(budget),
                                                                           len(pref))
               and schedule_feasible(current, rho, links, delay))
    if keep_ok:
        u_new = _utility_with(leader, new, rho, rho_hat_others, req_cluster, f)
        u_cur = _utility_with(leader, current, rho, rho_hat_others, req_cluster, f)
        better = u_new > u_cur + min_gain
        leaner = u_new >= u_cur and uploaded_mass(new, rho) < uploaded_mass(current, rho)
        if not (better or leaner):
            order = sorted(current.member_subch, key=lambda m: (current.member_subch[m], m))
            first, width = assign_blocks(order, {m: current.width(m) for m in order}, pref,
                                         current.member_subch)
            return Schedule(int(leader), dict(current.member_cells), first,
                            {m: w for m, w in width.items() if w != 1})
    return new


def saturated_utility(f: Utility, rho_th: float) -> Utility:
    """f_sat(rho) = f(min(rho, rho_th)): the utility PPS's saturation test implicitly
    optimises (no gain above rho_th). Using it as the game's f keeps Phi an exact
    potential (it is still non-decreasing) and lets the inertia rule of
    :func:`best_response` prefer PPS's lean answers to schedules that only add points to
    saturated cells."""
    th = float(rho_th)

    def f_sat(rho: np.ndarray) -> np.ndarray:
        return f(np.minimum(np.asarray(rho, dtype=float), th))

    return f_sat


# --------------------------------------------------------------------------- PDPG (Alg. 2)


def conflict_graph(leaders: np.ndarray, clusters: Mapping[int, np.ndarray], x: np.ndarray,
                   comm_range_m: float) -> np.ndarray:
    """Leaders that must not share a subchannel in the same upload window, (H, H) bool:
    h, h' conflict when |x_h - x_h'| <= 2 R_comm (their members' uplinks can reach each
    other's leader), or when a member of one cluster is within R_comm of the other leader."""
    hs = np.asarray(leaders, dtype=np.int64)
    xx = np.asarray(x, dtype=float)
    H = hs.size
    out = np.zeros((H, H), dtype=bool)
    for a in range(H):
        for b in range(a + 1, H):
            close = np.linalg.norm(xx[hs[a]] - xx[hs[b]]) <= 2.0 * comm_range_m
            ma = np.asarray(clusters[int(hs[a])], dtype=np.int64)
            mb = np.asarray(clusters[int(hs[b])], dtype=np.int64)
            reach = (np.linalg.norm(xx[ma] - xx[hs[b]], axis=1).min(initial=np.inf)
                     <= comm_range_m
                     or np.linalg.norm(xx[mb] - xx[hs[a]], axis=1).min(initial=np.inf)
                     <= comm_range_m)
            out[a, b] = out[b, a] = bool(close or reach)
    return out


@dataclass(frozen=True, slots=True, eq=False)
class PdpgResult:
    """Outcome of PDPG: ``schedules`` {leader: Schedule}; ``rounds`` executed (update rounds
    after a^(0)); ``phi_trace``: Phi(a^(0)) then Phi after every round (parallel) or after
    every single leader update (sequential); ``converged``: a full round changed nothing."""

    schedules: dict[int, Schedule]
    rounds: int
    phi_trace: np.ndarray
    converged: bool


def _claimed_higher(h_idx: int, hs: np.ndarray, conflicts: np.ndarray, prio: np.ndarray,
                    schedules: Mapping[int, Schedule]) -> set[int]:
    out: set[int] = set()
    for b in np.flatnonzero(conflicts[h_idx]):
        if (prio[b], hs[b]) < (prio[h_idx], hs[h_idx]):
            out.update(int(k) for k in schedules[int(hs[b])].subchannels)
    return out


def pdpg(clusters: Mapping[int, np.ndarray], rho: np.ndarray, sens: np.ndarray,
         req: np.ndarray, f: Utility, x: np.ndarray, *, rho_th: float, budget: int,
         n_subchannels: int, max_rounds: int, conflicts: np.ndarray | None = None,
         comm_range_m: float = 100.0, links: LinkBudget | None = None,
         delay: DelayModel | None = None, priority: np.ndarray | None = None,
         mode: str = "parallel", inertia: bool | None = None, min_gain: float = 1e-9,
         initial: Mapping[int, Schedule] | None = None) -> PdpgResult:
    """Perception-Driven Potential Game, Alg. 2.

    ``clusters`` {leader: members of S_h (leader included or not)}; every leader starts from
    ``initial`` or the distance heuristic a_h^(0) (:func:`initial_schedule`), then each round
    every leader plays :func:`best_response` against the others' strategies of the previous
    round (``mode="parallel"``, Alg. 2 as written) or leaders update one at a time in
    priority order against the latest strategies (``mode="sequential"``), until a round
    changes nothing or ``max_rounds`` rounds are done. ``conflicts`` (H, H) over the leaders
    sorted ascending defaults to :func:`conflict_graph`; ``priority[n]`` (vehicle ids;
    default index) orders leaders for subchannels (lower = higher priority). ``inertia``
    (see :func:`best_response`) defaults to False for ``parallel`` (PPS's answer is taken,
    as in the paper) and True for ``sequential`` (monotone Phi)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    use_inertia = (mode == "sequential") if inertia is None else bool(inertia)
    hs = np.array(sorted(int(h) for h in clusters), dtype=np.int64)
    prio_all = np.arange(rho.shape[0]) if priority is None else np.asarray(priority)
    prio = prio_all[hs]
    if conflicts is None:
        conflicts = conflict_graph(hs, clusters, x, comm_range_m)
    req_c = {int(h): cluster_requirement(np.append(clusters[int(h)], h), req) for h in hs}
    if initial is not None:
        cur = {int(h): initial.get(int(h), Schedule.empty(int(h))) for h in hs}
    else:
        cur = {int(h): initial_schedule(int(h), clusters[int(h)], x, rho, sens, req_c[int(h)],
                                        f, budget=budget,
                                        subchannels=subchannel_preference(n_subchannels),
                                        links=links, delay=delay) for h in hs}
    rho_hat = rho_hat_matrix(rho, cur)
    trace = [potential_phi(rho_hat, f)]
    seq = [hs[k] for k in np.lexsort((hs, prio))]
    rounds, converged = 0, False

    def update(h: int, state: Mapping[int, Schedule], others_max: np.ndarray) -> Schedule:
        a = int(np.flatnonzero(hs == h)[0])
        return best_response(h, clusters[h], rho, others_max, req_c[h], sens, f,
                             rho_th=rho_th, budget=budget, n_subchannels=n_subchannels,
                             claimed_higher=_claimed_higher(a, hs, conflicts, prio, state),
                             current=state[h], links=links, delay=delay,
                             priority=prio_all, inertia=use_inertia, min_gain=min_gain)

    while rounds < max_rounds:
        rounds += 1
        changed = False
        if mode == "parallel":
            others = max_others(rho_hat)
            new = {int(h): update(int(h), cur, others[h]) for h in hs}
            changed = any(new[h] != cur[h] for h in new)
            cur = new
            rho_hat = rho_hat_matrix(rho, cur)
            trace.append(potential_phi(rho_hat, f))
        else:
            for h in seq:
                h = int(h)
                others = max_others(rho_hat)[h]
                s = update(h, cur, others)
                if s != cur[h]:
                    changed = True
                    cur[h] = s
                    rho_hat[h] = fused_density(h, s, rho)
                trace.append(potential_phi(rho_hat, f))
        if not changed:
            converged = True
            break
    return PdpgResult(cur, rounds, np.asarray(trace, dtype=float), converged)


def pdpg_sequential(clusters: Mapping[int, np.ndarray], rho: np.ndarray, sens: np.ndarray,
                    req: np.ndarray, f: Utility, x: np.ndarray, **kwargs) -> PdpgResult:
    """Round-robin PDPG (one leader per step, priority order): every step is a better
    response (inertia rule), so Phi never decreases along ``phi_trace``. Same arguments as
    :func:`pdpg`."""
    return pdpg(clusters, rho, sens, req, f, x, mode="sequential", **kwargs)
