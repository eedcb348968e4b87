"""The row ranges of the threaded mean-gain refresh against a brute-force count; the row of an
added radio against the closed forms; the compiled refresh bit for bit against a plain-Python
reference of the model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sgcp_des.config import ChannelConfig
from sgcp_des.radio import fastmath as fm
from sgcp_des.radio.channel import GainModel
from sgcp_des.radio.gain_kernels import _row_ranges
from sgcp_des.rng import RngStreams


@settings(max_examples=60, deadline=None)
@given(na=st.integers(0, 60), parts=st.integers(1, 8), seed=st.integers(0, 10_000),
       still=st.floats(0.0, 1.0))
def test_row_ranges_cover_the_rows_and_count_the_draws_before_each(na, parts, seed,
                                                                    still) -> None:
    """The ranges are contiguous, ascending and cover every row once; each starts at the
    number of moved pairs (``move[i] + move[j] > 0``, ``i < j``) of the rows before it; no
    range holds more than its share of pairs plus one row."""
    rng = np.random.default_rng(seed)
    move = np.where(rng.random(na) < still, 0.0, rng.uniform(0.0, 5.0, na))
    bounds, q0 = _row_ranges(na, move, parts)
    assert bounds[0] == 0 and bounds[-1] == na and np.all(np.diff(bounds) >= 0)
    moved_in_row = [sum(1 for j in range(i + 1, na) if move[i] + move[j] > 0.0)
                    for i in range(na)]
    for p in range(parts):
        assert q0[p] == sum(moved_in_row[:bounds[p]])
    total = na * (na - 1) // 2
    for p in range(parts):
        pairs = sum(na - 1 - i for i in range(bounds[p], bounds[p + 1]))
        assert pairs <= total / parts + max(na - 1, 0)


def _reference_row(idx: int, pos: np.ndarray, h: np.ndarray, shadow: np.ndarray,
                   others: list[int], slope: float, fc_ghz: float, wrap_m: float | None,
                   g_ant_db: float) -> dict[int, tuple[float, float, float]]:
    """``(distance m, mean gain dB, linear gain)`` of radio ``idx`` towards each of
    ``others``, from the closed forms in plain Python: ring distance ``min(|dx| mod L,
    L - |dx| mod L)``, ``d_3D = sqrt(d^2 + dh^2)``, ``PL = 32.4 + slope log10(max(d_3D, 1 m))
    + 20 log10(f_c)``, ``G = -PL - S + G_tx + G_rx``."""
    out = {}
    for j in others:
        dx = abs(float(pos[idx, 0]) - float(pos[j, 0]))
        if wrap_m is not None:
            dx = math.fmod(dx, wrap_m)
            dx = min(dx, wrap_m - dx)
        d = math.sqrt(dx * dx + (float(pos[idx, 1]) - float(pos[j, 1])) ** 2)
        d3 = math.sqrt(d * d + (float(h[idx]) - float(h[j])) ** 2)
        pl = 32.4 + slope * math.log10(max(d3, 1.0)) + 20.0 * math.log10(fc_ghz)
        g = -pl - float(shadow[idx, j]) + g_ant_db
        out[j] = (d, g, 10.0 ** (g / 10.0))
    return out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), model=st.sampled_from(["umi-los", "highway-los"]),
       wrap=st.booleans(), n=st.integers(1, 12))
def test_added_radio_row_matches_the_closed_forms(seed, model, wrap, n) -> None:
    """Right after ``GainModel.add`` (the compiled ``refresh_row``), the new radio's row and
    column hold the path loss, shadowing and antenna gains of the closed forms evaluated in
    plain Python, both ways round (reciprocal), with its own diagonal decoupled; radios
    removed before stay decoupled; the shadowing draws have the configured spread."""
    cfg = ChannelConfig(pathloss=model, antenna_gain_tx_db=2.0, antenna_gain_rx_db=1.0)
    wrap_m = 700.0 if wrap else None
    g = GainModel(cfg, RngStreams(seed), capacity=2, wrap_length_m=wrap_m)
    assert g._compiled_refresh()
    rng = np.random.default_rng(seed)
    slope = {"umi-los": 21.0, "highway-los": 20.0}[model]
    present: list[int] = []
    for i in range(n):
        if i == 2 and present:  # a removed radio stays out of every later row
            g.remove(present.pop(0))
        g.add(i, rng.uniform(0, 1000, 2), float(rng.choice([1.5, 3.0])))
        ref = _reference_row(i, g.positions, g.heights_m, g.shadowing_db, present, slope,
                             cfg.carrier_ghz, wrap_m, 3.0)
        for j, (d, gain_db, lin) in ref.items():
            for a, b in ((i, j), (j, i)):
                assert g.distance_m[a, b] == pytest.approx(d, rel=1e-12, abs=1e-9)
                assert g.mean_gain_db[a, b] == pytest.approx(gain_db, rel=1e-12)
                assert g.mean_gain_lin[a, b] == pytest.approx(lin, rel=1e-11)
            assert g.shadowing_db[i, j] == g.shadowing_db[j, i]
        assert g.distance_m[i, i] == 0.0
        assert g.mean_gain_db[i, i] == -np.inf and g.mean_gain_lin[i, i] == 0.0
        gone = np.flatnonzero(~g.alive[:g.capacity])
        assert np.all(g.mean_gain_lin[i, gone] == 0.0) and np.all(g.mean_gain_lin[gone, i] == 0.0)
        present.append(i)


def test_added_rows_shadowing_spread() -> None:
    """The shadowing an added radio draws towards the present ones is N(0, sigma^2): over
    many pairs its sample spread is sigma (4 dB) within sampling error."""
    cfg = ChannelConfig(pathloss="highway-los", shadowing_std_db=4.0)
    g = GainModel(cfg, RngStreams(3), capacity=8)
    rng = np.random.default_rng(3)
    for i in range(120):
        g.add(i, rng.uniform(0, 1000, 2), 1.5)
    s = g.shadowing_db[:120, :120][np.triu_indices(120, 1)]
    assert abs(float(np.std(s)) - 4.0) < 0.15 and abs(float(np.mean(s))) < 0.15


class _ReferenceGains:
    """The gain model's state evolved pair by pair in plain Python, in the model's own
    order and draws: radios added with ``N(0, sigma^2)`` shadowing towards the present ones,
    moved with the Gudmundson update of every pair ``i < j`` with ``move_i + move_j > 0``
    (one draw each, row-major over the present radios), then every pair from the closed
    forms -- with the named functions the model is defined by: ``fastmath.exp`` for the
    correlation, ``sqrt`` distances, ``fastmath.log10`` in the path loss, ``fastmath.db_to_lin``
    for the linear gain."""

    def __init__(self, cfg: ChannelConfig, seed: int, wrap_m: float | None) -> None:
        self.cfg, self.wrap = cfg, wrap_m
        self.rng = RngStreams(seed).get("shadowing")
        self.pos: dict[int, tuple[float, float]] = {}
        self.h: dict[int, float] = {}
        self.s: dict[tuple[int, int], float] = {}

    def add(self, i: int, xy: np.ndarray, h: float) -> None:
        others = sorted(self.pos)
        draws = self.rng.normal(0.0, self.cfg.shadowing_std_db, size=len(others))
        for j, v in zip(others, draws.tolist(), strict=True):
            self.s[(min(i, j), max(i, j))] = v
        self.pos[i] = (float(xy[0]), float(xy[1]))
        self.h[i] = float(h)

    def remove(self, i: int) -> None:
        del self.pos[i], self.h[i]
        self.s = {k: v for k, v in self.s.items() if i not in k}

    def update(self, idx: np.ndarray, xy: np.ndarray) -> None:
        move = dict.fromkeys(self.pos, 0.0)
        for i, (x, y) in zip(idx.tolist(), xy.tolist(), strict=True):
            step = np.array(self.pos[i]) - np.array([x, y])
            if self.wrap is not None:
                step[0] = np.mod(step[0] + self.wrap / 2.0, self.wrap) - self.wrap / 2.0
            move[i] = float(np.hypot(step[0], step[1]))
            self.pos[i] = (x, y)
        alive = sorted(self.pos)
        sigma, dc = self.cfg.shadowing_std_db, float(self.cfg.shadowing_decorr_m)
        pairs = [(i, j) for a, i in enumerate(alive) for j in alive[a + 1:]
                 if move[i] + move[j] > 0.0]
        if sigma > 0.0 and pairs:
            z = self.rng.standard_normal(len(pairs)).tolist()
            for (i, j), zq in zip(pairs, z, strict=True):
                a = fm.exp(-(move[i] + move[j]) / dc)
                self.s[(i, j)] = a * self.s[(i, j)] + math.sqrt(1.0 - a * a) * sigma * zq

    def pair(self, i: int, j: int) -> tuple[float, float, float]:
        """``(distance m, mean gain dB, linear gain)`` of the pair."""
        c = self.cfg
        dx = abs(self.pos[i][0] - self.pos[j][0])
        if self.wrap is not None:
            dx = math.fmod(dx, self.wrap)
            dx = min(dx, self.wrap - dx)
        dy = self.pos[i][1] - self.pos[j][1]
        d = math.sqrt(dx * dx + dy * dy)
        dh = self.h[i] - self.h[j]
        d3 = math.sqrt(d * d + dh * dh)
        slope = {"umi-los": 21.0, "highway-los": 20.0}[c.pathloss]
        pl = 32.4 + slope * fm.log10(max(d3, 1.0)) + float(20.0 * np.log10(c.carrier_ghz))
        g = -pl - self.s[(min(i, j), max(i, j))] + c.antenna_gain_tx_db + c.antenna_gain_rx_db
        return d, g, fm.db_to_lin(g)


def _assert_matches_the_reference(g: GainModel, ref: _ReferenceGains) -> None:
    """Every entry of the four arrays between present radios has the reference's bits; the
    diagonal and the removed radios stay decoupled."""
    alive = np.flatnonzero(g.alive).tolist()
    assert alive == sorted(ref.pos)
    for i in alive:
        for j in alive:
            if i == j:
                assert g.distance_m[i, i] == 0.0 and g.mean_gain_lin[i, i] == 0.0
                continue
            d, gain_db, lin = ref.pair(i, j)
            got = (g.distance_m[i, j], g.mean_gain_db[i, j], g.mean_gain_lin[i, j],
                   g.shadowing_db[i, j])
            want = (d, gain_db, lin, ref.s[(min(i, j), max(i, j))])
            assert [float(v).hex() for v in got] == [float(v).hex() for v in want], (i, j)
    gone = np.flatnonzero(~g.alive[:g.capacity])
    assert np.all(g.mean_gain_lin[gone, :] == 0.0) and np.all(g.mean_gain_lin[:, gone] == 0.0)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 1000), model=st.sampled_from(["umi-los", "highway-los"]),
       wrap=st.booleans(), n=st.integers(2, 30), wide=st.booleans(), threads=st.integers(1, 3))
@example(seed=0, model="highway-los", wrap=True, n=30, wide=True, threads=1)  # mod path
def test_compiled_refresh_equals_the_plain_python_reference_bit_for_bit(
        seed, model, wrap, n, wide, threads) -> None:
    """After radios enter (``refresh_row``), leave and move (``refresh_moved_pairs``: all,
    some or none of them standing still; heights differing; ``wide``: positions over three
    ring lengths, so that ``|dx|`` is often reduced by ``mod``, else within the ring, the
    vectorised path without it), every entry of the four arrays has the bits of
    :class:`_ReferenceGains`, on one thread or spread over ``threads``; removed radios and
    the diagonal stay decoupled. Checked right after the entries (every pair written by
    ``refresh_row``), after a radio re-enters at a lower index than most and nobody moves
    (its pairs recomputed by the moved-pairs kernel from the added row's inputs: the same
    bits either way), and at the end."""
    import sgcp_des.radio.channel as channel

    cfg = ChannelConfig(pathloss=model, antenna_gain_tx_db=2.0, antenna_gain_rx_db=0.5)
    wrap_m = 500.0 if wrap else None
    g = GainModel(cfg, RngStreams(seed), capacity=4, wrap_length_m=wrap_m)
    g._threads = threads
    ref = _ReferenceGains(cfg, seed, wrap_m)
    rng = np.random.default_rng(seed)

    def enter(i: int) -> None:
        xy, h = rng.uniform(0, 1500 if wide else 500, 2), float(rng.choice([1.5, 1.5, 3.0]))
        g.add(i, xy, h)
        ref.add(i, xy, h)

    for i in range(n):
        enter(i)
    g.remove(n // 2)
    ref.remove(n // 2)
    _assert_matches_the_reference(g, ref)
    old = channel.PARALLEL_MIN_PAIRS
    channel.PARALLEL_MIN_PAIRS = 0  # threads > 1: every refresh through the threaded kernel
    try:
        for step in range(4):
            alive = np.flatnonzero(g.alive)
            xy = g.positions[alive] + rng.normal(0, 20, (alive.size, 2))
            if not wide and wrap:
                xy[:, 0] = np.mod(xy[:, 0], 500.0)  # on the ring: no mod in the kernel
            if step == 1:  # some radios stand still
                still = rng.random(alive.size) < 0.5
                xy[still] = g.positions[alive][still]
            if step == 2:  # a radio re-enters, then none moves
                enter(n // 2)
                alive = np.flatnonzero(g.alive)
                xy = g.positions[alive].copy()
            g.update(alive, xy)
            ref.update(alive, xy)
            if step == 2:
                _assert_matches_the_reference(g, ref)
    finally:
        channel.PARALLEL_MIN_PAIRS = old
    _assert_matches_the_reference(g, ref)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 1000), n=st.integers(2, 20))
def test_numpy_path_shadowing_equals_the_reference_bit_for_bit(seed, n) -> None:
    """A path loss refreshed in numpy (WINNER+ B1) evolves the shadowing by
    ``evolve_shadowing``: every pair has the bits of :class:`_ReferenceGains` (its draws,
    ``fastmath.exp``), all radios moving or some standing still, and stays symmetric."""
    cfg = ChannelConfig(pathloss="winner-b1")
    g = GainModel(cfg, RngStreams(seed), capacity=4)
    assert not g._compiled_refresh()
    ref = _ReferenceGains(cfg, seed, None)
    rng = np.random.default_rng(seed)
    for i in range(n):
        xy = rng.uniform(0, 500, 2)
        g.add(i, xy, 1.5)
        ref.add(i, xy, 1.5)
    alive = np.flatnonzero(g.alive)
    for share_still in (0.0, 0.5, 0.0):
        pos = g.positions[alive]
        xy = np.where(rng.random((alive.size, 1)) < share_still, pos,
                      pos + rng.normal(0, 20, (alive.size, 2)))
        g.update(alive, xy)
        ref.update(alive, xy)
    for (i, j), s in ref.s.items():
        assert float(g.shadowing_db[i, j]).hex() == s.hex() == float(g.shadowing_db[j, i]).hex()
