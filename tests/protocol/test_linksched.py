"""Centralized link scheduling of the baselines (RS, MUG, FullPerception)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.perception.utility import Utility
from sgcp_des.protocol.methods import linksched as ls


def f(rho):
    return 1.0 - np.exp(-np.asarray(rho, dtype=float) / 0.5)


def lin(db):
    return 10.0 ** (np.asarray(db, dtype=float) / 10.0)


def test_half_duplex_is_per_phase_by_hand():
    m = np.ones(3, dtype=bool)
    links = [ls.Link(0, 1, m), ls.Link(2, 1, m), ls.Link(1, 3, m), ls.Link(0, 3, m)]
    g = lin(np.full((4, 4), -60.0))  # strong links, no interference limit at 0 dB
    pl = ls.Placement.empty(2, 4)
    p_mw, n_mw = lin(23.0), lin(-95.0)
    assert ls.try_place(pl, 0, links, g, p_mw, n_mw, -100.0) == (0, 0)
    # two transmitters to one receiver in one phase: another subchannel
    assert ls.try_place(pl, 1, links, g, p_mw, n_mw, -100.0) == (0, 1)
    # 1 receives in phase 0: it transmits in phase 1 (slot-level half-duplex)
    assert ls.try_place(pl, 2, links, g, p_mw, n_mw, -100.0) == (1, 0)
    # 0 transmits in phase 0, 3 receives in phase 1 from 1 and 0 is free there: phase 1
    assert ls.try_place(pl, 3, links, g, p_mw, n_mw, -100.0) == (1, 1)
    # a second upload of 0 fits nowhere now (it transmits in both phases)
    assert ls.try_place(pl, 0, links, g, p_mw, n_mw, -100.0, commit=False) is None


def test_sinr_shared_subchannel_by_hand():
    m = np.ones(1, dtype=bool)
    links = [ls.Link(0, 1, m), ls.Link(2, 3, m)]
    gain = np.full((4, 4), -200.0)
    gain[0, 1] = gain[2, 3] = -80.0
    gain[2, 1] = gain[0, 3] = -85.0  # each interferer 5 dB below the signal
    p_mw, n_mw, g = lin(23.0), lin(-95.0), lin(gain)
    pl = ls.Placement.empty(1, 1)
    assert ls.try_place(pl, 0, links, g, p_mw, n_mw, 10.0) == (0, 0)
    assert ls.try_place(pl, 1, links, g, p_mw, n_mw, 10.0) is None  # 5 dB < 10 dB
    pl = ls.Placement.empty(1, 1)
    ls.try_place(pl, 0, links, g, p_mw, n_mw, 3.0)
    assert ls.try_place(pl, 1, links, g, p_mw, n_mw, 3.0) == (0, 0)  # 5 dB >= 3 dB
    sinr = ls.planned_sinr_db({0: (0, 0), 1: (0, 0)}, links, gain, 23.0, -95.0)
    # signal -57 dBm, interference -62 dBm, noise -95 dBm
    want = -57.0 - 10 * np.log10(lin(-62.0) + lin(-95.0))
    assert abs(sinr[0] - want) < 1e-9 and abs(sinr[1] - want) < 1e-9


def test_greedy_takes_the_marginal_best():
    rho = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    need = np.array([[True, True], [False, False], [False, False], [False, False]])
    x = np.zeros((4, 2))
    links, w = ls.candidate_links(x, rho, need, f, 100.0)
    assert {(lk.tx, lk.rx) for lk in links} == {(1, 0), (2, 0), (3, 0)}
    g = lin(np.full((4, 4), -60.0))
    placed = ls.place_greedy(links, rho, f, g, lin(23.0), lin(-95.0), -100.0, 1, 3)
    chosen = [(links[a].tx, links[a].rx) for a in placed]
    # 1 and 2 carry the same cell: after the first, the second adds f(4) - f(2) > 0,
    # less than 3's f(1) for the other cell
    assert chosen[0] in {(1, 0), (2, 0)} and chosen[1] == (3, 0) and len(chosen) == 3


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 9), st.integers(0, 10_000), st.booleans(), st.integers(1, 3))
def test_placements_are_conflict_free(n, seed, greedy, n_phases):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 150, (n, 2))
    rho = rng.exponential(1.0, (n, 6)) * (rng.random((n, 6)) < 0.5)
    need = rng.random((n, 6)) < 0.6
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    gain = -(32.4 + 21 * np.log10(np.maximum(d, 1.0)) + 20 * np.log10(5.9))
    plan = ls.schedule_links(x, rho, need, np.arange(6), f, comm_range_m=100.0,
                             gain_db=gain, tx_power_dbm=23.0, noise_dbm=-95.0, n_subch=3,
                             sinr_min_db=4.0, greedy=greedy, n_phases=n_phases, rng=rng)
    for ph in range(n_phases):
        sub = [p for p in plan if p[2] == ph]
        txs = [p[0] for p in sub]
        rxs = [p[1] for p in sub]
        assert len(set(txs)) == len(txs)  # one upload per transmitter and phase
        assert not set(txs) & set(rxs)  # half-duplex within the slots of a phase
        assert len({(p[1], p[3]) for p in sub}) == len(sub)  # a receiver once per subch
    for tx, rx, ph, k, sinr, cells in plan:
        assert d[tx, rx] <= 100.0 and 0 <= k < 3 and 0 <= ph < n_phases and len(cells) > 0
        assert sinr >= 4.0 - 1e-9
    # brute-force check of the SINR constraint from scratch
    for tx, rx, ph, k, sinr, _ in plan:
        co = [p for p in plan if p[2] == ph and p[3] == k and p[0] != tx]
        s = lin(23.0 + gain[tx, rx])
        i = sum(lin(23.0 + gain[p[0], rx]) for p in co)
        assert abs(10 * np.log10(s / (i + lin(-95.0))) - sinr) < 1e-9


def _leak_profile(adjacent_db: float, n_subch: int):
    """A one-subchannel TB's profile: 1 on its subchannel, ``adjacent_db`` on the neighbours,
    nothing farther (a stand-in for the PHY's mask with a hand-computable answer)."""
    def emission(k: int, sinr_db: float) -> np.ndarray:
        e = np.zeros(n_subch)
        e[k] = 1.0
        for j in (k - 1, k + 1):
            if 0 <= j < n_subch:
                e[j] = lin(adjacent_db)
        return e
    return emission


def test_inband_leakage_of_a_near_link_by_hand():
    """Two uploads to one receiver on adjacent subchannels: the near one (-60 dB) leaks
    -30 dB onto the far one's (-100 dB) subchannel. Co-channel planning sees only noise;
    with the emission profile the far link's SINR is signal / (noise + leak)."""
    m = np.ones(1, dtype=bool)
    links = [ls.Link(0, 2, m), ls.Link(1, 2, m)]
    gain = np.full((3, 3), -200.0)
    gain[0, 2], gain[1, 2] = -60.0, -100.0
    p_mw, n_mw, g = lin(23.0), lin(-95.0), lin(gain)
    em = _leak_profile(-30.0, 2)
    placed = {0: (0, 0), 1: (0, 1)}
    plain = ls.planned_sinr_db(placed, links, gain, 23.0, -95.0)
    leaky = ls.planned_sinr_db(placed, links, gain, 23.0, -95.0, emission=em)
    assert abs(plain[1] - (23.0 - 100.0 + 95.0)) < 1e-9                       # 18 dB
    want_far = 23.0 - 100.0 - 10 * np.log10(lin(-95.0) + lin(23.0 - 60.0 - 30.0))
    want_near = 23.0 - 60.0 - 10 * np.log10(lin(-95.0) + lin(23.0 - 100.0 - 30.0))
    assert abs(leaky[1] - want_far) < 1e-9 and abs(leaky[0] - want_near) < 1e-9
    assert want_far < 0.0
    # admission: at a 3 dB minimum the far link no longer fits next to the near one
    for emission, fits in ((None, (0, 1)), (em, None)):
        pl = ls.Placement.empty(1, 2)
        assert ls.try_place(pl, 0, links, g, p_mw, n_mw, 3.0, emission=emission) == (0, 0)
        assert ls.try_place(pl, 1, links, g, p_mw, n_mw, 3.0, emission=emission) == fits


def test_profiles_follow_the_planned_mcs_to_a_fixed_point():
    """Leakage that falls as the interferer's SINR rises (a higher MCS, a cleaner
    modulation): the returned SINRs are those of the profiles their own SINRs select."""
    m = np.ones(1, dtype=bool)
    links = [ls.Link(0, 3, m), ls.Link(1, 3, m), ls.Link(2, 3, m)]
    gain = np.full((4, 4), -200.0)
    gain[0, 3], gain[1, 3], gain[2, 3] = -70.0, -90.0, -80.0

    def emission(k: int, sinr_db: float) -> np.ndarray:
        level = -20.0 if sinr_db < 10.0 else -35.0
        return np.where(np.arange(3) == k, 1.0, lin(level))

    placed = {0: (0, 0), 1: (0, 1), 2: (0, 2)}
    sinr = ls.planned_sinr_db(placed, links, gain, 23.0, -95.0, emission=emission)
    p = lin(23.0)
    for b in range(3):
        interf = sum(p * lin(gain[c, 3]) * emission(placed[c][1], sinr[c])[placed[b][1]]
                     for c in range(3) if c != b)
        want = 10 * np.log10(p * lin(gain[b, 3]) / (lin(-95.0) + interf))
        assert abs(sinr[b] - want) < 1e-9


@settings(max_examples=25, deadline=None)
@given(st.integers(3, 9), st.integers(0, 2**31 - 1), st.booleans(), st.integers(1, 2))
def test_leak_free_profiles_plan_as_co_channel_only(n, seed, greedy, n_phases):
    """Profiles with no leakage (1 on the own subchannel, 0 elsewhere) give the same
    placement and SINRs as co-channel-only planning."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 80, (n, 2))
    rho = rng.uniform(0, 2, (n, 6)) * (rng.random((n, 6)) < 0.5)
    need = rng.random((n, 6)) < 0.7
    gain = -60.0 - 30.0 * rng.random((n, n))
    cells = np.arange(6)

    def onehot(k: int, sinr_db: float) -> np.ndarray:
        return (np.arange(3) == k).astype(float)

    runs = [ls.schedule_links(x, rho, need, cells, f, comm_range_m=100.0, gain_db=gain,
                              tx_power_dbm=23.0, noise_dbm=-95.0, n_subch=3,
                              sinr_min_db=5.0, greedy=greedy, n_phases=n_phases,
                              rng=np.random.default_rng(seed), emission=em)
            for em in (None, onehot)]
    assert [r[:5] for r in runs[0]] == [r[:5] for r in runs[1]]


class _FakeSidelink:
    """Link SINR estimates from fixed received powers per subchannel (mW) at node 0."""

    def __init__(self, phy, rx_mw: dict[int, float], inn_mw: float) -> None:
        self.phy, self.rx_mw, self.inn_mw = phy, rx_mw, inn_mw

    def radio_of(self, node_id: int) -> int:
        return int(node_id)

    def link_sinr_db(self, src: int, dst: int, n_subch: int) -> float:
        return float(10.0 * np.log10(self.rx_mw[src] / self.inn_mw))

    def link_interference_mw(self, src: int, dst: int) -> float:
        return self.inn_mw

    def tb_power_dbm(self, n_subch: int) -> float:
        return 23.0


def _method_with(rx_mw: dict[int, float], inband: bool):
    from types import SimpleNamespace

    from sgcp_des.config import ChannelConfig, PhyConfig
    from sgcp_des.protocol.methods.common import CooperativeMethod
    from sgcp_des.radio.phy import Phy

    phy_cfg = PhyConfig()
    m = CooperativeMethod.__new__(CooperativeMethod)
    m.sc = SimpleNamespace(channel=ChannelConfig(inband_emission=inband), phy=phy_cfg)
    m.sidelink = _FakeSidelink(Phy(phy_cfg), rx_mw, inn_mw=lin(-95.0))
    return m


def test_concurrent_mcs_counts_the_near_members_leakage_by_hand():
    """A far member (signal 25 dB over noise) next to a near one (70 dB over noise) on the
    adjacent subchannel: its MCS is the link adaptation of signal / (noise + the near TB's
    leakage from the PHY's mask), the near member keeps its MCS, and without in-band
    emission nothing changes."""
    near, far = lin(-25.0), lin(-70.0)
    m = _method_with({1: near, 2: far}, inband=True)
    phy, ray = m.sidelink.phy, bool(m.sc.channel.fast_fading)
    top = int(m.sc.phy.unicast_mcs_max)
    planned = [phy.la_mcs(70.0, phy.la_margin_db(1, ray), top, 1),
               phy.la_mcs(25.0, phy.la_margin_db(1, ray), top, 1)]
    uploads = [(1, 0, 1, planned[0]), (2, 1, 1, planned[1])]
    got = m.concurrent_mcs(0, uploads)
    # fixed point by hand: the near member keeps its MCS, so its profile is that MCS's
    leak = near * m.emission_profile(0, 1, planned[0])[1]
    sinr_db = 10.0 * np.log10(far / (lin(-95.0) + leak))
    assert got[0] == planned[0]
    assert got[1] == min(planned[1], phy.la_mcs(sinr_db, phy.la_margin_db(1, ray), top, 1))
    assert got[1] < planned[1]
    assert _method_with({1: near, 2: far}, inband=False).concurrent_mcs(0, uploads) == planned


def _reference_sinr_db(members, subch, profiles, links, g, p_mw, n_mw):
    """The planned SINR as the plain double loop (interferers added one by one)."""
    out = []
    for i, b in enumerate(members):
        lb, kb = links[b], subch[i]
        interf = 0.0
        for j, c in enumerate(members):
            if c == b or (profiles[j] is None and subch[j] != kb):
                continue
            w = 1.0 if profiles[j] is None else float(profiles[j][kb])
            interf += p_mw * g[links[c].tx, lb.rx] * w
        out.append(10.0 * np.log10(p_mw * g[lb.tx, lb.rx] / (n_mw + interf)))
    return np.array(out)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 6), st.booleans())
def test_sinr_matrix_form_equals_the_loop_bit_for_bit(seed, n_links, n_subch, leaky):
    rng = np.random.default_rng(seed)
    n = 8
    g = 10.0 ** (rng.uniform(-120.0, -60.0, (n, n)) / 10.0)
    links = [ls.Link(int(a), int(b), np.ones(3, bool))
             for a, b in (rng.choice(n, 2, replace=False) for _ in range(n_links))]
    members = rng.permutation(n_links).tolist()
    subch = rng.integers(0, n_subch, n_links).tolist()
    profiles = ([10.0 ** (rng.uniform(-5.0, 0.0, n_subch)) for _ in members] if leaky
                else [None] * n_links)
    got = ls._sinr_db(members, subch, profiles, links, g, 200.0, 1e-10)
    np.testing.assert_array_equal(got, _reference_sinr_db(members, subch, profiles, links, g,
                                                          200.0, 1e-10))


def _reference_candidates(x, rho, need, f, comm_range_m):
    """The candidate links and weights as the plain per-pair loop."""
    n = len(x)
    out = []
    for j in range(n):
        cand = []
        for i in range(n):
            if i == j or np.linalg.norm(x[i] - x[j]) > comm_range_m:
                continue
            mask = need[j] & (rho[i] > 0)
            if mask.any():
                w = float(np.sum(f(rho[j, mask] + rho[i, mask]) - f(rho[j, mask])))
                if w > 0:
                    cand.append((w, i, mask))
        cand.sort(key=lambda t: (-t[0], t[1]))
        out += [(i, j, w, mask) for w, i, mask in cand]
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 9), st.integers(1, 40))
def test_candidate_links_equal_the_pair_loop_bit_for_bit(seed, n, n_cells):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 150.0, (n, 2))
    rho = np.where(rng.random((n, n_cells)) < 0.5, rng.exponential(1.0, (n, n_cells)), 0.0)
    need = rng.random((n, n_cells)) < 0.6
    fu = Utility().f  # the simulator's utility (expm1)
    links, w = ls.candidate_links(x, rho, need, fu, 100.0)
    ref = _reference_candidates(x, rho, need, fu, 100.0)
    assert [(lk.tx, lk.rx) for lk in links] == [(i, j) for i, j, _, _ in ref]
    assert w.tolist() == [r[2] for r in ref]
    for lk, r in zip(links, ref, strict=True):
        np.testing.assert_array_equal(lk.cells, r[3])


def _random_emission(rng, n_subch, lo_exp):
    """An emission function: per subchannel a fixed random leakage profile (1 in band,
    10^lo_exp .. 0.1 elsewhere), whatever the planned SINR."""
    prof = [10.0 ** rng.uniform(lo_exp, -1.0, n_subch) for _ in range(n_subch)]
    for k in range(n_subch):
        prof[k][k] = 1.0

    def emission(k, sinr_db):
        return prof[k]

    return emission


def _reference_greedy(links, rho, f, g, p_mw, n_mw, sinr_min_db, n_phases, n_subch, emission):
    """MUG as written: every marginal utility recomputed in every round."""
    pl = ls.Placement.empty(n_phases, n_subch)
    fused = np.array(rho, dtype=float)
    alive = set(range(len(links)))
    out = {}
    while alive:
        gains = []
        for a in alive:
            lk = links[a]
            w = float(np.sum(f(fused[lk.rx, lk.cells] + rho[lk.tx, lk.cells])
                             - f(fused[lk.rx, lk.cells])))
            if w > 0.0:
                gains.append((-w, a))
        if not gains:
            break
        gains.sort()
        placed = None
        for _, a in gains:
            r = ls.try_place(pl, a, links, g, p_mw, n_mw, sinr_min_db, emission=emission)
            if r is not None:
                placed = a
                out[a] = r
                break
            alive.discard(a)
        if placed is None:
            break
        alive.discard(placed)
        fused[links[placed].rx, links[placed].cells] += rho[links[placed].tx,
                                                             links[placed].cells]
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 8), st.booleans())
def test_greedy_with_cached_utilities_equals_the_full_recomputation(seed, n, leaky):
    rng = np.random.default_rng(seed)
    n_cells, n_subch = 12, 3
    x = rng.uniform(0.0, 80.0, (n, 2))
    rho = np.where(rng.random((n, n_cells)) < 0.5, rng.exponential(1.0, (n, n_cells)), 0.0)
    need = rng.random((n, n_cells)) < 0.6
    links, _ = ls.candidate_links(x, rho, need, f, 100.0)
    g = lin(rng.uniform(-100.0, -60.0, (n, n)))
    em = _random_emission(rng, n_subch, -4.0) if leaky else None
    args = (links, rho, f, g, lin(23.0), lin(-95.0), 5.0, 2, n_subch, em)
    assert ls.place_greedy(*args) == _reference_greedy(*args)


def _reference_try_place(pl, a, links, g, p_mw, n_mw, sinr_min_db, emission):
    """First fitting (phase, subchannel) with leakage: the whole phase plus the candidate
    through the SINR of every link (no commit)."""
    la = links[a]
    for ph in range(pl.n_phases):
        if not ls.half_duplex_ok(pl, ph, la):
            continue
        for k in range(pl.n_subch):
            if any(links[b].rx == la.rx for b in pl.on.get((ph, k), [])):
                continue
            members, subch = ls._phase_view(pl, ph)
            members, subch = members + [a], subch + [k]
            profiles = [emission(kk, -np.inf) for kk in subch]
            if np.all(ls._sinr_db(members, subch, profiles, links, g, p_mw, n_mw)
                      >= sinr_min_db):
                return ph, k
    return None


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 10), st.floats(-5.0, 25.0))
def test_leaky_placement_equals_the_whole_phase_check(seed, n, sinr_min):
    rng = np.random.default_rng(seed)
    n_subch = 4
    links = [ls.Link(int(t), int(r), np.ones(2, bool))
             for t, r in (rng.choice(n, 2, replace=False) for _ in range(3 * n))]
    g = lin(rng.uniform(-110.0, -55.0, (n, n)))
    emission = _random_emission(rng, n_subch, -5.0)
    pl = ls.Placement.empty(2, n_subch)
    for a in rng.permutation(len(links)).tolist():
        want = _reference_try_place(pl, a, links, g, lin(23.0), lin(-95.0), sinr_min, emission)
        assert ls.try_place(pl, a, links, g, lin(23.0), lin(-95.0), sinr_min, commit=False,
                            emission=emission) == want
        ls.try_place(pl, a, links, g, lin(23.0), lin(-95.0), sinr_min, emission=emission)
