"""Alg. 1 (cluster formation) against independent brute-force references."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sgcp_des.protocol import coalition as co

RHO_TH, EPS = 2.0, 0.05
RHO0 = RHO_TH / math.log(1.0 / EPS)
CELL = 10.0
R_SENS, R_REQ = 30.0, 60.0
T_STAB = 0.5
N_MAX = 3


def f(rho):
    """f(rho) = 1 - exp(-rho / rho0), f(rho_th) = 1 - eps."""
    return 1.0 - np.exp(-np.asarray(rho, dtype=float) / RHO0)


def cells_within(xy, r):
    """Brute-force grid query: ids ix * 1000 + iy of 10 m cells with centre within r of xy."""
    xy = np.asarray(xy, dtype=float)
    lo = np.floor((xy - r) / CELL).astype(int) - 1
    hi = np.floor((xy + r) / CELL).astype(int) + 1
    out = []
    for ix in range(lo[0], hi[0] + 1):
        for iy in range(lo[1], hi[1] + 1):
            c = np.array([(ix + 0.5) * CELL, (iy + 0.5) * CELL])
            if np.hypot(*(c - xy)) <= r:
                out.append(ix * 1000 + iy)
    return np.array(sorted(out), dtype=np.int64)


def centre(cell):
    return np.array([(cell // 1000 + 0.5) * CELL, (cell % 1000 + 0.5) * CELL])


def instance(seed: int, n: int, spread: float = 90.0):
    """Random small scene: positions in a square, velocities up to 15 m/s, LiDAR-like
    densities decaying with distance with random occlusion."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(100.0, 100.0 + spread, size=(n, 2))
    v = rng.uniform(-15.0, 15.0, size=(n, 2))
    cells = np.unique(np.concatenate([cells_within(p, R_REQ) for p in x]))
    cxy = np.array([centre(c) for c in cells])
    d = np.linalg.norm(cxy[None, :, :] - x[:, None, :], axis=-1)
    sens = d <= R_SENS
    req = d <= R_REQ
    visible = rng.random(sens.shape) < 0.8
    rho = np.where(sens & visible, 6.0 / (1.0 + d / 6.0) ** 2 * rng.uniform(0.5, 1.5,
                                                                             sens.shape), 0.0)
    return x, v, rho, sens, req, cells


def kwargs(cells, **extra):
    base = dict(n_max=N_MAX, t_stab_s=T_STAB, r_sens=R_SENS, cells_within=cells_within,
                cells=cells, neighbour_dist=2 * R_SENS)
    base.update(extra)
    return base


# ------------------------------------------------------------------ naive references


def naive_v(members, rho):
    if not members:
        return 0.0
    total = 0.0
    for g in range(rho.shape[1]):
        s = sum(rho[i, g] for i in members)
        total += (1 - math.exp(-s / RHO0)) - max(1 - math.exp(-rho[i, g] / RHO0)
                                                 for i in members)
    return total


def naive_delta_v(i, s, x, v, rho, sens, req, cells):
    s = [j for j in s if j != i]
    if not s:
        return 0.0
    req_s = [any(req[j, g] for j in s) for g in range(len(cells))]
    ve = 0.0
    for g in range(len(cells)):
        if sens[i, g] and req_s[g]:
            base = sum(rho[j, g] for j in s)
            ve += math.exp(-base / RHO0) - math.exp(-(base + rho[i, g]) / RHO0)
    vbar = np.mean([v[j] for j in s], axis=0)
    p = x[i] + (v[i] - vbar) * T_STAB
    pred = cells_within(p, R_SENS)
    req_ids = {int(cells[g]) for g in range(len(cells)) if req_s[g]}
    b = sum(int(c) in req_ids for c in pred) / len(pred)
    return b * ve


def naive_profitable(labels, x, v, rho, sens, req, cells, n_max=N_MAX):
    """Every (i, label) move satisfying the documented acceptance rule, by brute force."""
    out = []
    groups = {c: [j for j in range(len(labels)) if labels[j] == c] for c in set(labels)}
    for i in range(len(labels)):
        own = groups[labels[i]]
        rest = [j for j in own if j != i]
        stay = naive_delta_v(i, rest, x, v, rho, sens, req, cells)
        loss = naive_v(own, rho) - naive_v(rest, rho)
        for c, s in groups.items():
            if c == labels[i] or len(s) + 1 > n_max:
                continue
            if min(np.linalg.norm(x[j] - x[i]) for j in s) >= 2 * R_SENS:
                continue
            dv = naive_delta_v(i, s, x, v, rho, sens, req, cells)
            dphi = naive_v(s + [i], rho) - naive_v(s, rho) - loss
            if dv > stay and dphi > 1e-9:
                out.append((i, c))
    return out


# ------------------------------------------------------------------ values


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 8))
def test_value_matches_naive_and_nonnegative(seed, n):
    x, v, rho, sens, req, cells = instance(seed, n)
    rng = np.random.default_rng(seed + 1)
    for _ in range(4):
        k = int(rng.integers(1, n + 1))
        s = sorted(rng.choice(n, size=k, replace=False).tolist())
        val = co.coalition_value(s, rho, f)
        assert val >= -1e-12
        assert val == pytest.approx(naive_v(s, rho), abs=1e-9)
    assert co.coalition_value([0], rho, f) == pytest.approx(0.0, abs=1e-12)
    assert co.coalition_value([], rho, f) == 0.0


def test_v_early_and_delta_v_hand_case():
    # two cells; S = {0} with rho 1 and 0.5; i = 1 with rho 2 and 0 (only cell 0 sensed)
    rho = np.array([[1.0, 0.5], [2.0, 0.0]])
    req = np.array([[True, False], [True, True]])  # G_S^req = {cell 0}
    sens = np.array([[True, True], [True, True]])
    expect = (1 - math.exp(-3.0 / RHO0)) - (1 - math.exp(-1.0 / RHO0))
    assert co.v_early(1, [0], rho, req, f, sens) == pytest.approx(expect)
    assert co.v_early(1, [0, 1], rho, req, f, sens) == pytest.approx(expect)  # i dropped
    x = np.zeros((2, 2))
    v = np.zeros((2, 2))
    # beta = 1 switched off -> Delta V = V_early
    assert co.delta_v(1, [0], rho, req, f, x, v, T_STAB, R_SENS, None,
                      np.array([0, 1])) == pytest.approx(expect)
    assert co.v_early(1, [], rho, req, f) == 0.0


def test_beta_hand_cases():
    x = np.array([[105.0, 105.0], [115.0, 105.0]])
    v = np.zeros((2, 2))
    cells = np.unique(np.concatenate([cells_within(p, R_REQ) for p in x]))
    cxy = np.array([centre(c) for c in cells])
    req = np.linalg.norm(cxy[None] - x[:, None], axis=-1) <= R_REQ
    # same velocity: p_pred = x_1, whose sensing disc (30 m) lies in S's 60 m disc:
    # every predicted cell is within 10 + 30 = 40 m of member 0
    assert co.beta(1, [0], x, v, T_STAB, R_SENS, cells_within, cells, req) == 1.0
    # relative velocity 400 m/s for 0.5 s: predicted 200 m away, beyond 60 + 30 m
    v2 = np.array([[0.0, 0.0], [400.0, 0.0]])
    assert co.beta(1, [0], x, v2, T_STAB, R_SENS, cells_within, cells, req) == 0.0
    # partial: exact fraction by brute force over the predicted disc
    v3 = np.array([[0.0, 0.0], [100.0, 0.0]])
    p = x[1] + v3[1] * T_STAB
    pred = cells_within(p, R_SENS)
    frac = np.mean([np.hypot(*(centre(c) - x[0])) <= R_REQ for c in pred])
    assert 0.0 < frac < 1.0
    assert co.beta(1, [0], x, v3, T_STAB, R_SENS, cells_within, cells, req) == pytest.approx(
        frac)
    # mean velocity is over S without i: i's own velocity must not move the reference
    p_pred = co.predicted_position(1, [0, 1], x, v3, T_STAB)
    np.testing.assert_allclose(p_pred, p)


def test_neighbouring_clusters():
    x = np.array([[0.0, 0.0], [50.0, 0.0], [59.0, 0.0], [61.0, 0.0], [200.0, 0.0]])
    labels = np.array([0, 0, 1, 2, 3])
    # vehicle 0: cluster 1 has member 2 at 59 m < 60; cluster 2 at 61 m is not a neighbour
    np.testing.assert_array_equal(co.neighbouring_clusters(0, labels, x, 60.0), [1])
    np.testing.assert_array_equal(co.neighbouring_clusters(3, labels, x, 60.0), [0, 1])


# ------------------------------------------------------------------ leader election


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8),
       alpha=st.floats(0.0, 1.0))
def test_leader_election_by_formula(seed, n, alpha):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-50, 50, size=(n, 2))
    v = rng.uniform(-10, 10, size=(n, 2))
    ids = rng.permutation(1000)[:n]
    h = co.elect_leader(range(n), x, v, alpha, ids)
    xb, vb = x.mean(axis=0), v.mean(axis=0)
    cost = [alpha * np.hypot(*(x[i] - xb)) + (1 - alpha) * np.hypot(*(v[i] - vb))
            for i in range(n)]
    best = min(cost)
    assert cost[h] <= best + 1e-9 * (1 + best)
    tied = [i for i in range(n) if cost[i] <= best + 1e-9 * (1 + best)]
    assert ids[h] == min(ids[i] for i in tied)


def test_leader_tie_lowest_id():
    # two members symmetric about the centroid: exact tie, lowest id wins
    x = np.array([[0.0, 0.0], [10.0, 0.0]])
    v = np.array([[1.0, 0.0], [-1.0, 0.0]])
    assert co.elect_leader([0, 1], x, v, 0.7) == 0
    assert co.elect_leader([0, 1], x, v, 0.7, ids=np.array([9, 3])) == 1


# ------------------------------------------------------------------ Alg. 1


def check_result(res, n):
    sizes = np.bincount(res.cluster_of)
    assert sizes.max() <= N_MAX
    assert sizes.sum() == n
    for c in range(res.n_clusters):
        assert res.cluster_of[res.leaders[c]] == c  # each leader in its own coalition
    tr = res.potential_trace
    assert np.all(np.diff(tr) > 0.0)  # every accepted move strictly raises Phi
    for mv in res.moves:
        assert mv.delta_phi > 0.0


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 8))
def test_formation_nash_stable_and_monotone(seed, n):
    x, v, rho, sens, req, cells = instance(seed, n)
    res = co.form_coalitions(x, v, rho, sens, req, f, **kwargs(cells), max_iter=100)
    assert res.converged
    check_result(res, n)
    assert res.potential_trace[-1] == pytest.approx(co.potential(res.cluster_of, rho, f))
    # Nash stability checked by an independent brute force and by the module's own check
    assert naive_profitable(list(res.cluster_of), x, v, rho, sens, req, cells) == []
    assert co.is_nash_stable(res.cluster_of, x, v, rho, sens, req, f, **kwargs(cells))
    # leaders by the formula
    for c in range(res.n_clusters):
        m = res.members(c)
        assert res.leaders[c] == co.elect_leader(m, x, v, 0.7)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 8))
def test_formation_from_initial_partition_and_order(seed, n):
    x, v, rho, sens, req, cells = instance(seed, n)
    rng = np.random.default_rng(seed)
    initial = np.arange(n) // N_MAX  # groups of N_MAX in index order
    order = rng.permutation(n)
    res = co.form_coalitions(x, v, rho, sens, req, f, **kwargs(cells), initial=initial,
                             order=order, max_iter=100)
    assert res.converged
    check_result(res, n)
    assert res.potential_trace[0] == pytest.approx(co.potential(initial, rho, f))
    assert co.is_nash_stable(res.cluster_of, x, v, rho, sens, req, f, **kwargs(cells))


def test_brute_force_detects_instability():
    # two vehicles seeing the same cells, apart: joining is profitable
    x, v, rho, sens, req, cells = instance(7, 2, spread=5.0)
    singles = np.array([0, 1])
    assert naive_profitable(list(singles), x, v, rho, sens, req, cells) != []
    assert not co.is_nash_stable(singles, x, v, rho, sens, req, f, **kwargs(cells))


def test_paper_rule_can_cycle():
    """Alg. 1 as written (move whenever Delta V > 0, own coalition not evaluated): three
    vehicles that all see the same cells with N_max = 2 hop forever; the potential rule
    stops after one move."""
    x = np.array([[100.0, 100.0], [101.0, 100.0], [100.0, 101.0]])
    v = np.zeros((3, 2))
    cells = np.unique(np.concatenate([cells_within(p, R_REQ) for p in x]))
    cxy = np.array([centre(c) for c in cells])
    d = np.linalg.norm(cxy[None] - x[:, None], axis=-1)
    sens, req = d <= R_SENS, d <= R_REQ
    rho = np.where(sens, 0.5, 0.0)
    kw = kwargs(cells, n_max=2)
    lit = co.form_coalitions(x, v, rho, sens, req, f, **kw, acceptance="paper", max_iter=20)
    assert not lit.converged and len(lit.moves) >= 20  # a move in every pass, forever
    pot = co.form_coalitions(x, v, rho, sens, req, f, **kw, max_iter=20)
    assert pot.converged and len(pot.moves) == 1
    assert sorted(np.bincount(pot.cluster_of)) == [1, 2]


def test_no_stability_ablation_and_singletons():
    x, v, rho, sens, req, cells = instance(3, 5)
    res = co.form_coalitions(x, v, rho, sens, req, f, **kwargs(cells, cells_within=None))
    check_result(res, 5)
    one = co.form_coalitions(x[:1], v[:1], rho[:1], sens[:1], req[:1], f, **kwargs(cells))
    assert one.converged and one.n_clusters == 1 and one.leaders[0] == 0


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 10), n_max=st.integers(1, 4))
def test_form_proximity(seed, n, n_max):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 200, size=(n, 2))
    v = rng.uniform(-5, 5, size=(n, 2))
    res = co.form_proximity(x, v, n_max=n_max, dist=60.0)
    assert np.bincount(res.cluster_of).max() <= n_max
    for c in range(res.n_clusters):
        m = res.members(c)
        for a, b in itertools.combinations(m, 2):
            assert np.hypot(*(x[a] - x[b])) < 60.0
        assert res.leaders[c] == co.elect_leader(m, x, v, 0.7)
    # maximality: no two singletons closer than dist could have merged (n_max >= 2)
    if n_max >= 2:
        singles = [res.members(c)[0] for c in range(res.n_clusters) if res.members(c).size == 1]
        for a, b in itertools.combinations(singles, 2):
            assert np.hypot(*(x[a] - x[b])) >= 60.0


def test_canonical_labels():
    np.testing.assert_array_equal(co.canonical_labels(np.array([7, 3, 7, 5])), [0, 1, 0, 2])


def test_densify():
    cells, dense = co.densify([np.array([5, 1]), np.array([3, 5])],
                              [np.array([0.5, 1.0]), np.array([2.0, 3.0])])
    np.testing.assert_array_equal(cells, [1, 3, 5])
    np.testing.assert_allclose(dense, [[1.0, 0.0, 0.5], [0.0, 2.0, 3.0]])
    cells, mask = co.densify([np.array([9, 1])], universe=np.array([1, 3]))
    np.testing.assert_array_equal(cells, [1, 3])
    assert mask.tolist() == [[True, False]]  # id 9 outside the universe is dropped


def test_beta_with_the_perception_grid():
    grid_mod = pytest.importorskip("sgcp_des.perception.grid")
    grid = grid_mod.Grid(CELL)
    x = np.array([[105.0, 103.0], [131.0, 96.0], [90.0, 140.0]])
    v = np.array([[10.0, 0.0], [-30.0, 20.0], [0.0, -5.0]])
    cells, req = co.densify([grid.cells_within(p, R_REQ) for p in x])
    mine, req_b = co.densify([cells_within(p, R_REQ) for p in x])
    for i in range(3):
        s = [j for j in range(3) if j != i]
        b_grid = co.beta(i, s, x, v, T_STAB, R_SENS, grid.cells_within, cells, req)
        b_ref = co.beta(i, s, x, v, T_STAB, R_SENS, cells_within, mine, req_b)
        assert b_grid == pytest.approx(b_ref)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 8))
def test_best_move_replays_formation(seed, n):
    """Replaying Alg. 1 one vehicle at a time with best_move gives form_coalitions' moves."""
    x, v, rho, sens, req, cells = instance(seed, n)
    res = co.form_coalitions(x, v, rho, sens, req, f, **kwargs(cells), max_iter=100)
    labels = np.arange(n)
    moves = []
    for _ in range(res.iterations):
        for i in range(n):
            mv = co.best_move(i, labels, x, v, rho, sens, req, f, **kwargs(cells))
            if mv is not None:
                moves.append((i, int(labels[i]), mv[0]))
                labels[i] = mv[0]
    assert moves == [(m.vehicle, m.src, m.dst) for m in res.moves]
    # a full coalition (announced size) is not a target
    for i in range(n):
        full = {int(c): N_MAX for c in np.unique(labels)}
        assert co.best_move(i, labels, x, v, rho, sens, req, f, **kwargs(cells),
                            sizes=full) is None


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-20, 20), max_size=15, unique=True),
       st.lists(st.integers(-20, 20), max_size=15), st.booleans())
def test_count_in_equals_isin(values, pool, sort_pool):
    v = np.array(values, dtype=np.int64)
    p = np.array(sorted(set(pool)) if sort_pool else pool, dtype=np.int64)
    assert co._count_in(v, p) == int(np.isin(v, p).sum())


def test_pairwise_sum_is_numpys_sum():
    """The compiled sum of the coalition terms is numpy's pairwise summation, to the bit."""
    from sgcp_des.protocol.coalition_kernels import pairwise_sum
    rng = np.random.default_rng(11)
    for n in [*range(0, 140), 255, 256, 257, 1000, 4099]:
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-4, 4, n)
        assert pairwise_sum(a, 0, n) == np.sum(a)


def _numpy_expm1_is_svml() -> bool:
    """numpy's float64 ``expm1`` is Intel SVML's on AVX512-SKX CPUs (the kernels call the C
    library's, so the last bits may differ there)."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:  # pragma: no cover - numpy < 2
        return False
    return bool(__cpu_features__.get("AVX512_SKX"))


@pytest.mark.skipif(_numpy_expm1_is_svml(), reason="numpy's expm1 is SVML's on this CPU")
def test_compiled_join_terms_equal_numpy_terms():
    """V_i^early, V(S), V(S + i) of the compiled path (exponential utility) = the numpy
    functions (the same utility behind a plain callable), to the bit, and so do the moves.
    Coalitions of up to 24 vehicles (numpy sums a masked column of 8 or more pairwise, not
    row by row) and up to 300 cells (pairwise blocks of 128 and halves above)."""
    from sgcp_des.perception.utility import Utility
    u = Utility.from_threshold(1.0, 2.0, 0.05)
    rng = np.random.default_rng(5)
    for _ in range(60):
        n, nc = int(rng.integers(2, 25)), int(rng.integers(1, 300))
        rho = rng.uniform(0, 3, (n, nc)) * (rng.random((n, nc)) < 0.5)
        req = rng.random((n, nc)) < 0.6
        x, v = rng.uniform(0, 100, (n, 2)), rng.uniform(-10, 10, (n, 2))
        labels = rng.integers(0, int(rng.integers(1, n + 1)), n)  # few labels: big groups
        cells = np.sort(rng.choice(10000, nc, replace=False))

        def cw(xy, r, cells=cells):
            return cells[: max(1, len(cells) // 2)]

        args = (x, v, rho, rho > 0, req)
        fast = co._Game.of(*args, u.f, 4, 2.0, 50.0, cw, cells, 80.0)
        ref = co._Game.of(*args, lambda r: u.f(r), 4, 2.0, 50.0, cw, cells, 80.0)
        assert fast.exp_f is not None and ref.exp_f is None
        for i in range(n):
            groups = [np.flatnonzero((labels == c) & (np.arange(n) != i)) for c in range(n)]
            for a, b in zip(fast.join_terms(i, groups), ref.join_terms(i, groups), strict=True):
                assert np.array_equal(a, b)
            for acc in ("potential", "paper"):
                assert (co._candidates(fast, i, labels, acc, 1e-9)
                        == co._candidates(ref, i, labels, acc, 1e-9))


def test_compiled_beta_counts_equal_numpy_counts():
    """beta_i from the compiled counts (sorted universe) = the numpy path, also for
    predicted cells that repeat or fall outside the universe."""
    rng = np.random.default_rng(9)
    for _ in range(200):
        n, nc = int(rng.integers(2, 8)), int(rng.integers(1, 300))
        cells = np.sort(rng.choice(5000, nc, replace=False))
        req = rng.random((n, nc)) < 0.5
        x, v = rng.uniform(0, 100, (n, 2)), rng.uniform(-10, 10, (n, 2))
        pick = rng.choice(np.concatenate([cells, rng.integers(0, 5000, 50)]),
                          int(rng.integers(0, 80)))
        s = np.flatnonzero(rng.random(n) < 0.6)
        s = s[s != 0]

        def cw(xy, r, pick=pick):
            return pick

        assert (co._beta(0, s, x, v, 2.0, 50.0, cw, cells, req, True)
                == co._beta(0, s, x, v, 2.0, 50.0, cw, cells, req, None))


def test_predicted_position_mean_is_numpy_mean_to_the_bit():
    """_predicted's mean velocity over S equals np.mean(axis=0) bit for bit."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        n = int(rng.integers(2, 40))
        x, v = rng.normal(0, 300, (n, 2)), rng.normal(0, 20, (n, 2))
        s = np.sort(rng.choice(np.arange(1, n), size=int(rng.integers(1, n)), replace=False))
        ref = np.asarray(x[0], dtype=float) + (v[0] - v[s].mean(axis=0)) * 2.5
        assert co._predicted(0, s, x, v, 2.5).tobytes() == ref.tobytes()
