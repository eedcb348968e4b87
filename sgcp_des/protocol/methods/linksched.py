"""Centralized upload-link scheduling of the baselines (RS, MUG, FullPerception): pure maths.

A candidate link i -> j means "CAV i uploads the points of some of its cells to CAV j". The
scheduler places links on (phase, subchannel) resources of the upload window: the window is
split into ``n_phases`` equal runs of consecutive slots, and a placed link transmits on one
subchannel (paper eq. ``one_subchannel_per_link``) in every slot of its phase. A placement is
conflict-free under the paper's constraints:

* **half-duplex** (paper eq. ``half_duplex``: no transmitting and receiving at the same
  time), at slot level: within one phase a vehicle does not both transmit and receive, and
  it transmits at most one link (one PSSCH per slot); in different phases it may do both,
  so a CAV can upload more than once per window and receive in the other phase. A receiver
  decodes several links of one phase on different subchannels;
* **SINR**: every link of a phase keeps a planned SINR (mean gains, no fading) at or above
  ``sinr_min_db`` -- the caller passes the lowest MCS threshold plus the link-adaptation
  margin, so every placed link has a decodable MCS at the BLER target -- and a receiver
  takes at most one link per (phase, subchannel). The interferers of a link are the other
  links of its phase, each weighted by its TB's received-power profile on the link's
  subchannel (``emission``: 1 on its own subchannel, the TS 38.101-1 in-band emission
  leakage on the others, as the PHY applies it); without ``emission`` only the co-channel
  links count.

RS places the candidate links in a random order, each on the first feasible resource (a
random maximal conflict-free set); MUG repeatedly places, among the links that still fit
somewhere, the one with the highest marginal utility (the receiver's fused density updated
after each choice). Each placed link comes with its planned SINR, from which the caller
picks the MCS (link adaptation on the oracle's mean gains).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Utility = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, slots=True)
class Link:
    """A candidate upload ``tx -> rx`` (local indices) and the cells it would carry."""

    tx: int
    rx: int
    cells: np.ndarray  # bool mask over the cell universe


def candidate_links(x: np.ndarray, rho: np.ndarray, need: np.ndarray, f: Utility,
                    comm_range_m: float, max_per_rx: int | None = None
                    ) -> tuple[list[Link], np.ndarray]:
    """Links i -> j within ``comm_range_m`` that carry i's cells where j ``need``s data and i
    has points, with their stand-alone utility w_ij = sum_g [f(rho_j + rho_i) - f(rho_j)]
    over those cells. ``max_per_rx`` keeps the best providers of each receiver. Returns the
    links (positive weight only) and their weights."""
    n = len(x)
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    has = rho > 0
    links, weights = [], []
    for j in range(n):
        cand = []
        masks = need[j][None, :] & has  # masks[i]: the cells link i -> j would carry
        useful = masks.any(axis=1)
        # f is elementwise: the gain of every cell for every provider at once; each link's
        # weight sums its own cells, in cell order, as the per-link sum does
        gain = f(rho[j][None, :] + rho) - f(rho[j])[None, :]
        for i in range(n):
            if i == j or d[i, j] > comm_range_m or not useful[i]:
                continue
            mask = masks[i]
            w = float(np.sum(gain[i, mask]))
            if w > 0:
                cand.append((w, i, mask))
        cand.sort(key=lambda t: (-t[0], t[1]))
        for w, i, mask in cand[:max_per_rx] if max_per_rx else cand:
            links.append(Link(i, j, mask))
            weights.append(w)
    return links, np.asarray(weights, dtype=float)


@dataclass(slots=True)
class Placement:
    """Links already placed: per phase the transmitters and receivers, per (phase,
    subchannel) the link indices."""

    n_phases: int
    n_subch: int
    tx: list[set[int]]
    rx: list[set[int]]
    on: dict[tuple[int, int], list[int]]

    @classmethod
    def empty(cls, n_phases: int, n_subch: int) -> Placement:
        return cls(int(n_phases), int(n_subch), [set() for _ in range(n_phases)],
                   [set() for _ in range(n_phases)], {})


def half_duplex_ok(pl: Placement, phase: int, link: Link) -> bool:
    """Whether ``link`` can go in ``phase`` without a vehicle transmitting and receiving in
    the same slots, or transmitting twice."""
    tx, rx = pl.tx[phase], pl.rx[phase]
    return link.tx not in tx and link.tx not in rx and link.rx not in tx


#: received-power profile (K,) of a one-subchannel TB on subchannel k, relative to its
#: in-band power: ``emission(k, planned_sinr_db)`` (the caller's link adaptation turns the
#: SINR into the TB's MCS, whose modulation sets the leakage; -inf: the lowest MCS)
Emission = Callable[[int, float], np.ndarray]


def _sinr_db(members: list[int], subch: list[int], profiles: list[np.ndarray | None],
             links: list[Link], g: np.ndarray, p_mw: float, n_mw: float) -> np.ndarray:
    """Planned SINR (dB) of each link ``members[i]`` on subchannel ``subch[i]`` with the
    other links of its phase as interferers, link ``c`` weighted by ``profiles[c]`` at the
    victim's subchannel (None: co-channel only, weight 1 on its own subchannel).

    All (interferer, victim) terms at once; each victim's interference is summed over the
    interferers in order (a running sum, as a loop would add them; a term that does not
    count is 0 and leaves the sum unchanged)."""
    m = len(members)
    if m == 0:
        return np.empty(0)
    ids = np.asarray(members, dtype=np.int64)
    tx = np.array([links[c].tx for c in members], dtype=np.int64)
    rx = np.array([links[c].rx for c in members], dtype=np.int64)
    k = np.asarray(subch, dtype=np.int64)
    w = np.empty((m, m))  # w[j, i]: weight of interferer j on victim i's subchannel
    for j, prof in enumerate(profiles):
        w[j] = prof[k] if prof is not None else (k == k[j])
    terms = p_mw * g[tx[:, None], rx[None, :]] * w
    terms = np.where(ids[:, None] != ids[None, :], terms, 0.0)
    interf = np.cumsum(terms, axis=0)[-1]
    ratio = p_mw * g[tx, rx] / (n_mw + interf)
    return np.array([10.0 * np.log10(v) for v in ratio])


def _phase_view(pl: Placement, ph: int) -> tuple[list[int], list[int]]:
    """Links placed in phase ``ph`` and their subchannels, in subchannel then placement
    order."""
    members, subch = [], []
    for k in range(pl.n_subch):
        for b in pl.on.get((ph, k), []):
            members.append(b)
            subch.append(k)
    return members, subch


def try_place(pl: Placement, a: int, links: list[Link], g: np.ndarray, p_mw: float,
              n_mw: float, sinr_min_db: float, commit: bool = True,
              emission: Emission | None = None) -> tuple[int, int] | None:
    """The first (phase, subchannel) where link ``a`` fits (module docstring), placed there
    when ``commit``; None if it fits nowhere. With ``emission`` every link of the phase is
    checked (leakage couples the subchannels), each TB at the lowest MCS's profile."""
    la = links[a]
    for ph in range(pl.n_phases):
        if not half_duplex_ok(pl, ph, la):
            continue
        leaky = None if emission is None else _LeakyPhase(pl, ph, links, g, p_mw, emission)
        for k in range(pl.n_subch):
            group = pl.on.get((ph, k), [])
            if any(links[b].rx == la.rx for b in group):
                continue
            if leaky is not None:
                fits = leaky.fits(la, k, n_mw, sinr_min_db)
            else:
                members = group + [a]
                fits = bool(np.all(_sinr_db(members, [k] * len(members),
                                            [None] * len(members), links, g, p_mw, n_mw)
                                   >= sinr_min_db))
            if fits:
                if commit:
                    pl.on.setdefault((ph, k), []).append(a)
                    pl.tx[ph].add(la.tx)
                    pl.rx[ph].add(la.rx)
                return ph, k
    return None


class _LeakyPhase:
    """The links placed in one phase, for testing candidates with in-band leakage: every
    link of the phase is a victim of every other (:func:`_sinr_db` on the phase view plus
    the candidate). The interference among the placed links does not depend on the
    candidate, so it is summed once; the candidate's term comes last in each victim's sum,
    as it does in :func:`_sinr_db`'s running sum, so the SINRs are the same bit for bit."""

    def __init__(self, pl: Placement, ph: int, links: list[Link], g: np.ndarray, p_mw: float,
                 emission: Emission) -> None:
        members, subch = _phase_view(pl, ph)
        self.emission, self.g, self.p_mw = emission, g, p_mw
        self.tx = np.array([links[c].tx for c in members], dtype=np.int64)
        self.rx = np.array([links[c].rx for c in members], dtype=np.int64)
        self.k = np.asarray(subch, dtype=np.int64)
        m = len(members)
        self.prof = (np.array([emission(kk, -np.inf) for kk in subch]) if m
                     else np.zeros((0, pl.n_subch)))
        ids = np.asarray(members, dtype=np.int64)
        terms = p_mw * g[self.tx[:, None], self.rx[None, :]] * self.prof[:, self.k]
        terms = np.where(ids[:, None] != ids[None, :], terms, 0.0)
        self.interf = np.cumsum(terms, axis=0)[-1] if m else np.zeros(0)
        self.signal = p_mw * g[self.tx, self.rx]

    def fits(self, la: Link, k: int, n_mw: float, sinr_min_db: float) -> bool:
        """Whether every placed link and ``la`` on subchannel ``k`` keep ``sinr_min_db``."""
        g, p_mw = self.g, self.p_mw
        pa = self.emission(k, -np.inf)
        own = np.cumsum(p_mw * g[self.tx, la.rx] * self.prof[:, k])[-1] if len(self.tx) else 0.0
        if not 10.0 * np.log10(p_mw * g[la.tx, la.rx] / (n_mw + own)) >= sinr_min_db:
            return False
        ratio = self.signal / (n_mw + (self.interf + p_mw * g[la.tx, self.rx] * pa[self.k]))
        return all(10.0 * np.log10(v) >= sinr_min_db for v in ratio)


def place_random(links: list[Link], rng: np.random.Generator, g: np.ndarray, p_mw: float,
                 n_mw: float, sinr_min_db: float, n_phases: int, n_subch: int,
                 emission: Emission | None = None) -> dict[int, tuple[int, int]]:
    """RS: links in a random order, each on the first resource where it fits."""
    pl = Placement.empty(n_phases, n_subch)
    out: dict[int, tuple[int, int]] = {}
    for a in rng.permutation(len(links)).tolist():
        r = try_place(pl, int(a), links, g, p_mw, n_mw, sinr_min_db, emission=emission)
        if r is not None:
            out[int(a)] = r
    return out


def place_greedy(links: list[Link], rho: np.ndarray, f: Utility, g: np.ndarray, p_mw: float,
                 n_mw: float, sinr_min_db: float, n_phases: int, n_subch: int,
                 emission: Emission | None = None) -> dict[int, tuple[int, int]]:
    """MUG / FullPerception: repeatedly place the link of highest marginal utility (given
    the links already placed) among those that still fit somewhere; stop when no link with
    a positive gain fits."""
    pl = Placement.empty(n_phases, n_subch)
    fused = np.array(rho, dtype=float)
    alive = set(range(len(links)))
    out: dict[int, tuple[int, int]] = {}
    # a link's marginal utility changes only when a link to the same receiver is placed
    # (that updates the receiver's fused row only): the others keep their value
    weight: dict[int, float] = {}
    by_rx: dict[int, list[int]] = {}
    for a, lk in enumerate(links):
        by_rx.setdefault(lk.rx, []).append(a)
    stale = set(by_rx)
    while alive:
        for rx in stale:
            # f is elementwise: every provider's cell gains at this receiver at once; each
            # link sums its own cells in cell order, as the per-link expression does
            base = fused[rx]
            gain = f(base[None, :] + rho) - f(base)[None, :]
            for a in by_rx[rx]:
                if a in alive:
                    weight[a] = float(np.sum(gain[links[a].tx, links[a].cells]))
        stale = set()
        gains = [(-weight[a], a) for a in alive if weight[a] > 0.0]
        if not gains:
            break
        gains.sort()
        placed = None
        for _, a in gains:
            r = try_place(pl, a, links, g, p_mw, n_mw, sinr_min_db, emission=emission)
            if r is not None:
                placed = a
                out[a] = r
                break
            alive.discard(a)  # fits nowhere now, and placements only add constraints
        if placed is None:
            break
        alive.discard(placed)
        lk = links[placed]
        fused[lk.rx, lk.cells] += rho[lk.tx, lk.cells]
        stale = {lk.rx}
    return out


#: rounds of the planned-SINR fixed point (each link's leakage follows its MCS)
MAX_PROFILE_ROUNDS = 8


def planned_sinr_db(placed: dict[int, tuple[int, int]], links: list[Link], gain_db: np.ndarray,
                    tx_power_dbm: float, noise_dbm: float, emission: Emission | None = None
                    ) -> dict[int, float]:
    """Planned SINR of every placed link with the other links of its phase (co-channel
    only without ``emission``).

    With ``emission`` each interferer leaks with the profile of the MCS its own planned SINR
    gives: starting from the lowest MCS (largest leakage) the SINRs can only rise, so the
    MCSs and profiles rise monotonically to a fixed point (at most ``MAX_PROFILE_ROUNDS``
    rounds; the last round's SINRs are returned)."""
    p_mw = 10.0 ** (tx_power_dbm / 10.0)
    n_mw = 10.0 ** (noise_dbm / 10.0)
    g = 10.0 ** (np.asarray(gain_db, dtype=float) / 10.0)
    groups: dict[tuple[int, int], list[int]] = {}
    for a, r in placed.items():
        key = r if emission is None else (r[0], 0)  # with leakage: one group per phase
        groups.setdefault(key, []).append(a)
    out: dict[int, float] = {}
    for members in groups.values():
        subch = [placed[a][1] for a in members]
        sinr = np.full(len(members), -np.inf)
        for _ in range(1 if emission is None else MAX_PROFILE_ROUNDS):
            profiles: list[np.ndarray | None] = (
                [None] * len(members) if emission is None else
                [emission(k, float(v)) for k, v in zip(subch, sinr, strict=True)])
            new = _sinr_db(members, subch, profiles, links, g, p_mw, n_mw)
            done = np.array_equal(new, sinr)
            sinr = new
            if done:
                break
        for a, v in zip(members, sinr, strict=True):
            out[a] = float(v)
    return out


def schedule_links(x: np.ndarray, rho: np.ndarray, need: np.ndarray, cells: np.ndarray,
                   f: Utility, *, comm_range_m: float, gain_db: np.ndarray,
                   tx_power_dbm: float, noise_dbm: float, n_subch: int, sinr_min_db: float,
                   greedy: bool, n_phases: int = 1, rng: np.random.Generator | None = None,
                   emission: Emission | None = None
                   ) -> list[tuple[int, int, int, int, float, np.ndarray]]:
    """The whole centralized pipeline: candidate links, RS (random order, ``greedy=False``)
    or MUG (marginal utility) placement on (phase, subchannel) resources under half-duplex
    and SINR (in-band leakage of the phase's other links included with ``emission``).
    Returns ``(tx, rx, phase, subchannel, planned SINR dB, cells)`` per placed link (local
    indices; the cells of ``cells`` to upload, highest gain first), in placement order."""
    links, _ = candidate_links(x, rho, need, f, comm_range_m)
    if not links:
        return []
    p_mw = 10.0 ** (tx_power_dbm / 10.0)
    n_mw = 10.0 ** (noise_dbm / 10.0)
    g = 10.0 ** (np.asarray(gain_db, dtype=float) / 10.0)
    if greedy:
        placed = place_greedy(links, rho, f, g, p_mw, n_mw, sinr_min_db, n_phases, n_subch,
                              emission)
    else:
        if rng is None:
            raise ValueError("schedule_links: the random order needs an rng")
        placed = place_random(links, rng, g, p_mw, n_mw, sinr_min_db, n_phases, n_subch,
                              emission)
    sinr = planned_sinr_db(placed, links, gain_db, tx_power_dbm, noise_dbm, emission)
    out = []
    for a, (ph, k) in placed.items():
        lk = links[a]
        m = lk.cells
        gains = f(rho[lk.rx, m] + rho[lk.tx, m]) - f(rho[lk.rx, m])
        out.append((lk.tx, lk.rx, ph, k, sinr[a],
                    cells[m][np.argsort(-gains, kind="stable")]))
    return out
