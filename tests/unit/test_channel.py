"""Channel formulas at hand-computed points, noise power, shadowing statistics, distances."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sgcp_des.config import ChannelConfig
from sgcp_des.radio.channel import (
    GainModel,
    noise_dbm,
    pathloss_highway_los,
    pathloss_umi_los,
    pathloss_winner_b1,
    winner_b1_breakpoint_m,
)
from sgcp_des.rng import RngStreams

LOG_59 = 20 * math.log10(5.9)  # 15.4170 dB


# ------------------------------------------------------------------ path loss
def test_umi_los_hand_points():
    # 32.4 + 21 log10(d) + 20 log10(5.9): d = 10 -> 32.4 + 21 + 15.417 = 68.817
    assert pathloss_umi_los(10.0, 5.9) == pytest.approx(68.8170, abs=1e-3)
    # d = 100 -> 32.4 + 42 + 15.417 = 89.817
    assert pathloss_umi_los(100.0, 5.9) == pytest.approx(89.8170, abs=1e-3)
    # d = 1000, f_c = 2 GHz -> 32.4 + 63 + 6.0206 = 101.4206
    assert pathloss_umi_los(1000.0, 2.0) == pytest.approx(101.4206, abs=1e-3)
    # vectorized, clamped below 1 m
    out = pathloss_umi_los(np.array([0.0, 0.5, 1.0]), 5.9)
    assert np.allclose(out, 32.4 + LOG_59)


def test_highway_los_hand_points():
    # 32.4 + 20 log10(d) + 20 log10(f_c): d = 10 -> 67.817, d = 1000 -> 107.817
    assert pathloss_highway_los(10.0, 5.9) == pytest.approx(67.8170, abs=1e-3)
    assert pathloss_highway_los(1000.0, 5.9) == pytest.approx(107.8170, abs=1e-3)
    # d = 250 m, 6 GHz: 32.4 + 47.9588 + 15.5630 = 95.9218
    assert pathloss_highway_los(250.0, 6.0) == pytest.approx(95.9218, abs=1e-3)


def test_winner_b1_breakpoint_and_branches():
    # effective heights h' = 0.5 m: d_BP = 4 * 0.25 * 5.9e9 / c = 19.680 m
    assert winner_b1_breakpoint_m(5.9, 1.5, 1.5, True) == pytest.approx(19.6803, abs=1e-3)
    # actual heights 1.5 m: d_BP = 4 * 2.25 * 5.9e9 / c = 177.12 m
    assert winner_b1_breakpoint_m(5.9, 1.5, 1.5, False) == pytest.approx(177.123, abs=1e-2)
    # d = 10 < d_BP: 22.7 + 27 + 15.417 = 65.117
    assert pathloss_winner_b1(10.0, 5.9, 1.5, 1.5, True) == pytest.approx(65.1170, abs=1e-3)
    # d = 100 > d_BP (h' = 0.5): 80 + 7.56 + 2 * 17.3 * 0.30103 + 2.7 * 0.77085 = 100.0566
    assert pathloss_winner_b1(100.0, 5.9, 1.5, 1.5, True) == pytest.approx(100.0566, abs=1e-3)
    # without the correction d = 100 < 177 m: 45.4 + 27 + 15.417 = 87.817
    assert pathloss_winner_b1(100.0, 5.9, 1.5, 1.5, False) == pytest.approx(87.8170, abs=1e-3)
    # d = 300 > 177 m, h = 1.5: 99.0849 + 7.56 - 2 * 17.3 * 0.17609 + 2.0813 = 102.6335
    assert pathloss_winner_b1(300.0, 5.9, 1.5, 1.5, False) == pytest.approx(102.6335, abs=1e-3)
    # clamp at 3 m
    assert pathloss_winner_b1(1.0, 5.9, 1.5, 1.5) == pathloss_winner_b1(3.0, 5.9, 1.5, 1.5)


@pytest.mark.parametrize("eff", [True, False])
def test_winner_b1_continuous_at_breakpoint(eff):
    d_bp = float(winner_b1_breakpoint_m(5.9, 1.5, 1.5, eff))
    lo = pathloss_winner_b1(d_bp * (1 - 1e-9), 5.9, 1.5, 1.5, eff)
    hi = pathloss_winner_b1(d_bp * (1 + 1e-9), 5.9, 1.5, 1.5, eff)
    assert abs(hi - lo) < 0.05


def test_noise_10_prbs_30khz():
    # 10 PRBs x 12 x 30 kHz = 3.6 MHz: -174 + 10 log10(3.6e6) + 9 = -174 + 65.563 + 9
    assert noise_dbm(3.6e6, 9.0) == pytest.approx(-99.4370, abs=1e-3)
    assert noise_dbm(1e6, 0.0, psd=-170.0) == pytest.approx(-110.0)


# ------------------------------------------------------------------ gain model
def _model(n: int, sigma: float = 4.0, decorr: float = 10.0, seed: int = 3, **kw) -> GainModel:
    cfg = replace(ChannelConfig(), shadowing_std_db=sigma, shadowing_decorr_m=decorr, **kw)
    g = GainModel(cfg, RngStreams(seed), capacity=4)
    rng = np.random.default_rng(seed)
    for i in range(n):
        g.add(i, rng.uniform(0, 500, 2), 1.5)
    return g


def test_mean_gain_is_minus_pl_minus_shadowing_plus_antennas():
    g = _model(6, antenna_gain_tx_db=2.0, antenna_gain_rx_db=1.0)
    pos = g.positions[:6]
    for i in range(6):
        for j in range(6):
            if i == j:
                assert g.mean_gain_db[i, j] == -np.inf
                continue
            d = float(np.hypot(*(pos[i] - pos[j])))
            want = -pathloss_umi_los(d, 5.9) - g.shadowing_db[i, j] + 3.0
            assert g.mean_gain_db[i, j] == pytest.approx(want, abs=1e-9)
            assert g.distance_m[i, j] == pytest.approx(d)
            assert g.mean_gain_lin[i, j] == pytest.approx(10 ** (want / 10), rel=1e-9)


def test_capacity_grows_and_keeps_data():
    g = _model(3)
    before = g.mean_gain_db[:3, :3].copy()
    g.add(100, (10.0, 10.0), 1.5)
    assert g.capacity >= 101
    assert np.array_equal(g.mean_gain_db[:3, :3], before)
    assert np.isfinite(g.mean_gain_db[100, 0])


def _z(p: float) -> float:
    from scipy.stats import norm
    return float(norm.ppf(1 - p / 2))


def test_shadowing_symmetric_with_correct_std():
    n = 80
    g = _model(n, sigma=4.0)
    S = g.shadowing_db[:n, :n]
    assert np.array_equal(S, S.T)
    vals = S[np.triu_indices(n, 1)]
    # chi-square 99.9 % interval of the sample variance of N iid normals
    from scipy.stats import chi2
    N = vals.size
    var = float(np.mean(vals ** 2))  # mean is known to be 0
    lo, hi = chi2.ppf(0.0005, N) / N, chi2.ppf(0.9995, N) / N
    assert lo * 16.0 <= var <= hi * 16.0
    # reciprocity of the mean gain
    G = g.mean_gain_db[:n, :n]
    assert np.array_equal(G, G.T)


@pytest.mark.parametrize("step_m", [2.0, 5.0, 12.0])
def test_shadowing_correlation_exp_distance(step_m):
    n = 70
    dcorr = 10.0
    g = _model(n, sigma=4.0, decorr=dcorr, seed=11)
    iu = np.triu_indices(n, 1)
    s0 = g.shadowing_db[:n, :n][iu].copy()
    # every radio moves by step_m: each pair's endpoints moved 2 * step_m in total
    g.update(np.arange(n), g.positions[:n] + np.array([step_m, 0.0]))
    s1 = g.shadowing_db[:n, :n][iu]
    S1 = g.shadowing_db[:n, :n]
    assert np.array_equal(S1, S1.T)
    rho_true = math.exp(-2 * step_m / dcorr)
    r = float(np.corrcoef(s0, s1)[0, 1])
    # Fisher z 99.9 % interval
    half = _z(0.001) / math.sqrt(s0.size - 3)
    assert math.tanh(math.atanh(rho_true) - half) <= r <= math.tanh(math.atanh(rho_true) + half)
    # the marginal stays N(0, sigma^2)
    assert np.std(s1) == pytest.approx(4.0, rel=0.1)


def test_no_movement_keeps_shadowing_and_refreshes_pathloss():
    g = _model(5)
    S = g.shadowing_db[:5, :5].copy()
    g.update(np.arange(5), g.positions[:5].copy())
    assert np.array_equal(S, g.shadowing_db[:5, :5])
    # move only radio 0: pairs not involving 0 keep their shadowing
    g.update(np.array([0]), np.array([[1000.0, 0.0]]))
    S2 = g.shadowing_db[:5, :5]
    assert np.array_equal(S[1:, 1:], S2[1:, 1:])
    assert not np.array_equal(S[0, 1:], S2[0, 1:])
    d = float(np.hypot(*(g.positions[0] - g.positions[1])))
    assert g.mean_gain_db[0, 1] == pytest.approx(-pathloss_umi_los(d, 5.9) - S2[0, 1])


def test_remove_decouples():
    g = _model(4)
    g.remove(2)
    assert np.all(g.mean_gain_db[2] == -np.inf) and np.all(g.mean_gain_lin[:, 2] == 0.0)
    with pytest.raises(ValueError):
        g.remove(2)
    with pytest.raises(ValueError):
        g.update(np.array([2]), np.array([[0.0, 0.0]]))


def test_wraparound_distance():
    cfg = ChannelConfig()
    g = GainModel(cfg, RngStreams(1), capacity=4, wrap_length_m=1000.0)
    g.add(0, (10.0, 0.0), 1.5)
    g.add(1, (990.0, 0.0), 1.5)
    g.add(2, (500.0, 3.0), 1.5)
    assert g.distance_m[0, 1] == pytest.approx(20.0)
    assert g.distance_m[0, 2] == pytest.approx(math.hypot(490.0, 3.0))
    assert g.distance_m[1, 2] == pytest.approx(math.hypot(490.0, 3.0))
    g2 = GainModel(cfg, RngStreams(1), capacity=4)
    g2.add(0, (10.0, 0.0), 1.5)
    g2.add(1, (990.0, 0.0), 1.5)
    assert g2.distance_m[0, 1] == pytest.approx(980.0)


@settings(max_examples=40, deadline=None)
@given(x1=st.floats(0, 999.9), x2=st.floats(0, 999.9), y=st.floats(-20, 20))
def test_wraparound_distance_property(x1, x2, y):
    g = GainModel(ChannelConfig(), RngStreams(1), capacity=2, wrap_length_m=1000.0)
    g.add(0, (x1, 0.0), 1.5)
    g.add(1, (x2, y), 1.5)
    dx = abs(x1 - x2)
    assert g.distance_m[0, 1] == pytest.approx(math.hypot(min(dx, 1000.0 - dx), y), abs=1e-9)
    assert g.distance_m[0, 1] <= math.hypot(500.0, y) + 1e-9


def test_winner_model_uses_heights():
    cfg = replace(ChannelConfig(), pathloss="winner-b1", shadowing_std_db=0.0)
    g = GainModel(cfg, RngStreams(1))
    g.add(0, (0.0, 0.0), 1.5)
    g.add(1, (100.0, 0.0), 5.0)
    d3 = math.hypot(100.0, 3.5)
    assert g.mean_gain_db[0, 1] == pytest.approx(-pathloss_winner_b1(d3, 5.9, 1.5, 5.0, True))


def test_umi_nlos_at_a_hand_point():
    from sgcp_des.radio.channel import pathloss_umi_nlos

    # 35.3 * 2 + 22.4 + 21.3 * log10(5.9) = 109.42 dB > LOS 32.4 + 42 + 15.42 = 89.82 dB
    assert float(pathloss_umi_nlos(100.0, 5.9, 1.5)) == pytest.approx(109.419, abs=1e-3)
    # very close, the LOS formula is the larger one and wins (max)
    assert float(pathloss_umi_nlos(1.0, 5.9, 1.5)) == pytest.approx(
        float(pathloss_umi_los(1.0, 5.9)))


def test_segments_cross_by_hand():
    from sgcp_des.radio.channel import segments_cross

    a = np.array([[5.0, -1.0], [20.0, 5.0]])
    b = np.array([[5.0, 1.0], [30.0, 5.0]])
    p = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 5.0]])
    q = np.array([[10.0, 0.0], [4.0, 0.0], [40.0, 5.0]])
    # crosses the wall x=5; stops short of it; runs along (parallel to) the second wall
    assert list(segments_cross(p, q, a, b)) == [True, False, False]


def test_building_blockage_switch():
    import dataclasses

    from sgcp_des.config import ChannelConfig

    square = np.array([[40.0, -10.0], [60.0, -10.0], [60.0, 10.0], [40.0, 10.0]])
    gains = {}
    for on in (False, True):
        cfg = dataclasses.replace(ChannelConfig(), building_blockage=on, shadowing_std_db=0.0)
        g = GainModel(cfg, RngStreams(1), capacity=4, buildings=[square])
        g.add(0, np.array([0.0, 0.0]), 1.5)
        g.add(1, np.array([100.0, 0.0]), 1.5)  # behind the building
        g.add(2, np.array([0.0, 50.0]), 1.5)  # clear line of sight
        gains[on] = g.mean_gain_db.copy()
    from sgcp_des.radio.channel import pathloss_umi_nlos

    d = 100.0
    assert gains[True][0, 1] == pytest.approx(-float(pathloss_umi_nlos(d, 5.9, 1.5)))
    assert gains[False][0, 1] == pytest.approx(-float(pathloss_umi_los(d, 5.9)))
    assert gains[True][1, 0] == gains[True][0, 1]  # reciprocal
    assert gains[True][0, 2] == gains[False][0, 2]  # line of sight: unchanged


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 1000), model=st.sampled_from(["umi-los", "highway-los"]),
       wrap=st.booleans(), n=st.integers(2, 30), wide=st.booleans())
@example(seed=0, model="highway-los", wrap=True, n=30, wide=True)  # the ring's mod path, always
def test_symmetric_refresh_equals_the_full_block_bit_for_bit(seed, model, wrap, n,
                                                             wide) -> None:
    """The numpy upper-triangle refresh gives every entry the full block computation gives
    (same draws, radios entering, leaving, moving -- all or some, or none of them --, heights
    differing; ``wide``: spread over three ring lengths, so that ``|dx|`` is often beyond one
    and is reduced by ``mod``). (The compiled refresh, whose operations differ in the last
    bits -- ``sqrt`` for ``hypot``, fastmath's ``log10`` and ``10 **`` --, is checked bit for
    bit against a plain-Python reference in ``test_gain_kernels.py``.)"""
    models = []
    for variant in ("symmetric", "full"):
        g = GainModel(ChannelConfig(pathloss=model), RngStreams(seed), capacity=4,
                      wrap_length_m=500.0 if wrap else None)
        g._compiled_refresh = lambda: False
        if variant == "full":
            g._refresh_symmetric = lambda idx, g=g: g._refresh_block(idx, idx)
        rng = np.random.default_rng(seed)
        for i in range(n):
            g.add(i, rng.uniform(0, 1500 if wide else 500, 2),
                  float(rng.choice([1.5, 1.5, 3.0])))
        g.remove(n // 2)
        alive = np.flatnonzero(g.alive)
        for step in range(4):
            xy = g.positions[alive] + rng.normal(0, 20, (alive.size, 2))
            if step == 2:  # some radios stand still (their pairs keep their values)
                still = rng.random(alive.size) < 0.5
                xy[still] = g.positions[alive][still]
            g.update(alive, xy)
        models.append(g)
    for other in models[1:]:
        for arr in ("mean_gain_db", "mean_gain_lin", "distance_m", "shadowing_db"):
            np.testing.assert_array_equal(getattr(models[0], arr), getattr(other, arr))


def test_horizontal_distance_at_the_ring_edges_is_the_numpy_formulation() -> None:
    """The compiled kernels' wrapped distance has the bits of the numpy formulation
    (``np.mod``, ``np.minimum(dx, L - dx)``, ``np.sqrt(dx^2 + dy^2)``) where its shortcut (no
    ``mod`` below ``|dx| < L``) could part from it: ``dx`` at, just below and just above
    ``L``, signed zeros, multiples of ``L``, NaN and infinities; and without a ring (``L``
    0)."""
    from sgcp_des.radio.gain_kernels import _horizontal_distance_m

    for L in (500.0, 3.0, 0.1):
        below, above = np.nextafter(L, 0.0), np.nextafter(L, np.inf)
        edges = [0.0, -0.0, below, L, above, 2 * L, np.nextafter(2 * L, np.inf), 3 * L + 1e-9,
                 7.3 * L, -below, -L, -above, -2 * L, 1e-300, 5e-324, 1e308, np.nan, -np.nan,
                 np.inf, -np.inf]
        for dx in edges:
            for dy in (0.0, -0.0, 3.5, -1e-3):
                with np.errstate(invalid="ignore", over="ignore"):
                    adx = np.abs(np.float64(dx))
                    w = np.minimum(np.mod(adx, L), L - np.mod(adx, L))
                    want = np.sqrt(w * w + np.float64(dy) * dy)
                    free = np.sqrt(adx * adx + np.float64(dy) * dy)
                got = np.float64(_horizontal_distance_m(dx, dy, L))
                assert got.tobytes() == want.tobytes(), (L, dx, dy, got, want)
                no_ring = np.float64(_horizontal_distance_m(dx, dy, 0.0))
                assert no_ring.tobytes() == free.tobytes()


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 1000), wrap=st.booleans(), n=st.integers(2, 40),
       threads=st.integers(2, 5))
def test_threaded_refresh_equals_one_thread_bit_for_bit(seed, wrap, n, threads) -> None:
    """The refresh spread over threads by rows (each range from its own draw) gives every
    entry one thread gives, whatever the thread count (radios entering, leaving, some
    standing still); with numba's threads the ranges really run in parallel."""
    import sgcp_des.radio.channel as channel

    models = []
    for k in (1, threads):
        g = GainModel(ChannelConfig(pathloss="highway-los"), RngStreams(seed), capacity=4,
                      wrap_length_m=500.0 if wrap else None)
        g._threads = k
        rng = np.random.default_rng(seed)
        for i in range(n):
            g.add(i, rng.uniform(0, 500, 2), 1.5)
        g.remove(n // 3)
        alive = np.flatnonzero(g.alive)
        old = channel.PARALLEL_MIN_PAIRS
        channel.PARALLEL_MIN_PAIRS = 0  # every refresh through the threaded kernel
        try:
            for step in range(3):
                xy = g.positions[alive] + rng.normal(0, 20, (alive.size, 2))
                if step == 1:
                    still = rng.random(alive.size) < 0.6
                    xy[still] = g.positions[alive][still]
                g.update(alive, xy)
        finally:
            channel.PARALLEL_MIN_PAIRS = old
        models.append(g)
    for arr in ("mean_gain_db", "mean_gain_lin", "distance_m", "shadowing_db"):
        np.testing.assert_array_equal(getattr(models[0], arr), getattr(models[1], arr))
