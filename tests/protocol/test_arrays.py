"""The protocol's fast array paths against the plain NumPy computations they replace
(bit-equal results: the simulation's outputs depend on them)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.perception.grid import window_unique
from sgcp_des.protocol import agent, arrays, coalition, scheduling
from sgcp_des.protocol.arrays import TABLE_MIN_SIZE, positions, same_array, sorted_unique

ints = st.lists(st.integers(-300, 300), max_size=60)


@settings(max_examples=150, deadline=None)
@given(st.lists(ints, max_size=6))
def test_sorted_unique_is_numpy_unique(lists):
    """Of any int64 values, and of concatenated sorted runs (the protocol's case)."""
    flat = np.array([v for lst in lists for v in lst], dtype=np.int64)
    runs = np.concatenate([np.unique(np.array(lst, dtype=np.int64)) for lst in lists]
                          or [np.zeros(0, np.int64)])
    for a in (flat, runs, flat.reshape(-1, 1)):
        got, ref = sorted_unique(a), np.unique(a)
        assert got.dtype == ref.dtype and np.array_equal(got, ref)


@settings(max_examples=100, deadline=None)
@given(ints, ints)
def test_same_array_is_array_equal(a, b):
    for x, y in ((a, b), (a, a), (a, a[:-1])):
        for dt in (np.int64, np.uint8, bool, float):
            u = np.array(x).astype(dt)
            v = np.array(y).astype(dt)
            assert same_array(u, v) == bool(np.array_equal(u, v))
    assert same_array(np.array([0.0]), np.array([-0.0]))  # values, not bytes, for floats


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, 400), max_size=30), st.integers(0, 30), st.integers(0, 9000),
       st.floats(-1.0, 1e5) | st.just(float("inf")))
def test_room_prefix_is_the_cumsum_search(pts, k, sent, room):
    """The T^cp cut of PPS: the prefix of cells whose capped cumulative bytes fit."""
    p = np.array(pts, dtype=np.int64)
    k = min(k, len(p))
    cum = np.minimum(np.cumsum(p[:k]) * 16, sent * 16)
    n_ref = int(np.searchsorted(cum, room, side="right"))
    n, pay = scheduling._room_prefix(p, k, sent, 16, float(room))
    assert n == n_ref and (pay == (cum[n - 1] if n else 0))


def _assign_blocks_reference(ms, widths, pref, previous):
    """assign_blocks as specified, with nothing special-cased."""
    pref = [int(k) for k in pref]
    rank = {k: r for r, k in enumerate(pref)}
    best = set(pref[:sum(max(1, widths.get(m, 1)) for m in ms)])
    taken: set[int] = set()
    first: dict[int, int] = {}
    width: dict[int, int] = {}
    prev = previous or {}

    def starts(w, allowed):
        return [k for k in pref if all(k + j in allowed and k + j not in taken
                                       for j in range(w))]

    for m in ms:
        w, p = max(1, widths.get(m, 1)), prev.get(m)
        if p is not None and p in starts(w, best):
            first[m], width[m] = p, w
            taken.update(range(p, p + w))
    for m in ms:
        if m in first:
            continue
        w = max(1, widths.get(m, 1))
        while w >= 1 and not (starts(w, best) or starts(w, set(pref))):
            w -= 1
        if w < 1:
            raise ValueError("no free subchannel")
        s = starts(w, best) or starts(w, set(pref))
        p = prev.get(m)
        k0 = p if p in s else min(s, key=lambda k: (sorted(rank[k + j] for j in range(w)), k))
        first[m], width[m] = k0, w
        taken.update(range(k0, k0 + w))
    return first, width


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 10).flatmap(lambda K: st.tuples(
    st.permutations(list(range(K))).flatmap(lambda p: st.integers(1, K).map(
        lambda n: p[:n])),
    st.lists(st.integers(0, 20), unique=True, max_size=5),
    st.dictionaries(st.integers(0, 20), st.integers(1, 3)),
    st.none() | st.dictionaries(st.integers(0, 20), st.integers(0, K - 1)))))
def test_assign_blocks_matches_its_reference(case):
    pref, ms, widths, previous = case
    try:
        ref = _assign_blocks_reference(ms, widths, pref, previous)
    except ValueError:
        ref = None
    try:
        got = scheduling.assign_blocks(ms, widths, np.array(pref), previous)
    except ValueError:
        got = None
    assert got == ref


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(st.integers(0, 60), unique=True, max_size=15), max_size=6),
       st.lists(st.integers(0, 60), unique=True, max_size=40))
def test_cells_placed_on_a_universe_as_row_by_row(lists, universe):
    """_placed: one pass over all rows = row by row with searchsorted."""
    uni = np.array(sorted(universe), dtype=np.int64)
    rows = [np.array(sorted(c), dtype=np.int64) for c in lists]
    vals = [np.arange(len(c), dtype=float) + 0.5 for c in rows]
    ref = np.zeros((len(rows), len(uni)))
    for k, (c, v) in enumerate(zip(rows, vals, strict=True)):
        for cell, x in zip(c.tolist(), v.tolist(), strict=True):
            if cell in uni:
                ref[k, int(np.searchsorted(uni, cell))] = x
    r, pos, val = agent._placed(uni, rows, vals)
    got = np.zeros_like(ref)
    got[r, pos] = val
    assert np.array_equal(got, ref)


def test_coalition_values_from_the_f_table_are_the_plain_ones():
    """_Game.value / dv (f(rho) read from a table, members already sorted) give the same
    floats as coalition_value / delta_v."""
    rng = np.random.default_rng(3)
    n, c = 7, 40
    rho = rng.exponential(1.0, (n, c)) * (rng.random((n, c)) < 0.5)
    sens, req = rho > 0, rng.random((n, c)) < 0.7
    x, v = rng.uniform(0, 100, (n, 2)), rng.normal(0, 3, (n, 2))
    cells = np.arange(c, dtype=np.int64) * 3

    def f(r):
        return 1.0 - np.exp(-np.asarray(r, float) / 0.7)

    def within(xy, radius):
        return np.arange(int(xy[0]) % 7, 60, 2, dtype=np.int64)

    g = coalition._Game.of(x, v, rho, sens, req, f, 4, 2.0, 30.0, within, cells, 60.0)
    for members in ([0], [1, 3], [0, 2, 5, 6], list(range(n))):
        m = np.array(members, dtype=np.int64)
        assert g.value(m) == coalition.coalition_value(m, rho, f)
        for i in range(n):
            assert g.dv(i, m) == coalition.delta_v(i, m, rho, req, f, x, v, 2.0, 30.0,
                                                   within, cells, sens)


def _packed(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
    """Cell ids as :mod:`~sgcp_des.perception.grid` packs them (ix 2**31 + iy + 2**30)."""
    return ix.astype(np.int64) * np.int64(2**31) + (iy.astype(np.int64) + np.int64(2**30))


def _regions(rng: np.random.Generator, most: int, spread: int, far: int, r_max: int
             ) -> list[np.ndarray]:
    """1 .. ``most`` - 1 discs of packed cells (radius 0 .. ``r_max`` - 1 cells, centres
    within ``spread`` cells of the origin or of ``(-far, -far)``), each sorted and unique:
    region lists as a local game unites them. The draws in the order the tests made them."""
    parts = []
    for _ in range(rng.integers(1, most)):
        cx, cy = rng.integers(-spread, spread, 2) + rng.integers(-1, 1) * far
        r = int(rng.integers(0, r_max))
        gx, gy = np.meshgrid(np.arange(cx - r, cx + r + 1), np.arange(cy - r, cy + r + 1),
                             indexing="ij")
        keep = (gx - cx) ** 2 + (gy - cy) ** 2 <= r * r
        parts.append(np.unique(_packed(gx[keep], gy[keep])))
    return parts


@pytest.mark.parametrize("seed", range(6))
def test_sorted_unique_table_path_is_numpy_unique(seed):
    """The table path (int64, >= TABLE_MIN_SIZE values, a small (ix, iy) window) and its
    fall-back to the sort (a window too wide, huge spreads that would overflow the table's
    size) give np.unique's array: overlapping region lists of packed cells around negative
    and positive coordinates, plain small ints, negative values, int64 extremes, windows
    of exactly the size limit and one more, along iy and along ix; each case on the path
    it is meant to take."""
    rng = np.random.default_rng(seed)
    regions = np.concatenate(_regions(rng, 30, 20, 50_000, 8))
    near = _packed(rng.integers(-5, 5, 300), rng.integers(-6, 6, 300))
    i64 = np.iinfo(np.int64)
    n = 100
    limit = 4 * n + 1024  # the largest window of n values the table takes
    # (case, whether the table takes it; None: either, by the seed)
    cases = [(regions, None), (near, True), (rng.integers(0, 3, 64), True),
             (rng.integers(-50, 50, 500), False),      # spans 0: iy wraps to near 2**31
             (rng.integers(-2**40, 2**40, 200), False),  # window far too wide
             (np.array([i64.min, i64.max, 0] * 30), False),
             (np.repeat([-3, 4, -9, 0, 8], 20), False), (np.full(64, 7), True),
             (i64.min + rng.integers(0, 100, 200), True),   # the int64 ends, table
             (i64.max - rng.integers(0, 100, 200), True),
             (rng.integers(-200, 0, 300), True),            # negatives only
             # windows of exactly the limit (in, ends included) and one more (out)
             (np.r_[0, limit - 1, rng.integers(0, limit, n - 2)], True),
             (np.r_[0, limit, rng.integers(0, limit, n - 2)], False),
             (-(2**31) * np.r_[0, limit - 1, rng.integers(0, limit, n - 2)], True),
             (-(2**31) * np.r_[0, limit, rng.integers(0, limit, n - 2)], False)]
    for a, table in cases:
        a = np.asarray(a, dtype=np.int64)
        assert a.size >= TABLE_MIN_SIZE
        got, ref = sorted_unique(a), np.unique(a)
        assert got.dtype == ref.dtype and got.tobytes() == ref.tobytes()
        if table is not None:
            assert (window_unique(a.copy()) is not None) == table
    # the input is never modified
    a = near.copy()
    sorted_unique(a)
    assert a.tobytes() == near.tobytes()


@pytest.mark.parametrize("seed", range(8))
def test_positions_is_searchsorted(seed):
    """positions = np.searchsorted (side left) for sorted universes of packed cells (a local
    game's union of regions) and for plain, negative and extreme int64 universes, queried
    with their own values, values of the window that are not in them, values left and
    right of the window along ix and along iy, duplicates and arbitrary int64; the table
    path is taken where the window is small and the binary search where it is too wide."""
    rng = np.random.default_rng(seed)
    region = np.unique(np.concatenate(_regions(rng, 25, 15, 40_000, 7)))
    region = region[:: int(rng.integers(1, 3))]
    local = np.unique(_packed(rng.integers(-6, 6, 80), rng.integers(-8, 8, 80)))
    i64 = np.iinfo(np.int64)
    universes = [(region, None), (local, True),
                 (np.unique(rng.integers(-50, 50, 70)), None),
                 (np.unique(rng.integers(-2**40, 2**40, 90)), False),
                 (np.array([i64.min, -1, 0, 1, i64.max], dtype=np.int64), False),
                 (np.unique(i64.min + rng.integers(0, 100, 80)), True),
                 (np.unique(i64.max - rng.integers(0, 100, 80)), True),
                 (np.repeat(local[:: 3], 2), True),   # sorted with repeats: left side
                 (local[:1], True)]
    for u, table in universes:
        u = np.asarray(u, dtype=np.int64)
        ix, iy = u // 2**31, u % 2**31
        with np.errstate(over="ignore"):  # (near the int64 ends the neighbours wrap)
            around = np.concatenate([u, u + 1, u - 1, u + 2**31, u - 2**31, u + 5 * 2**31,
                                     (ix.min() - 1) * 2**31 + iy, (ix.max() + 1) * 2**31 + iy,
                                     ix * 2**31 + iy.min() - 1 + 0 * iy,
                                     ix * 2**31 + iy.max() + 1 + 0 * iy,
                                     ix * 2**31 + 0 * iy, ix * 2**31 + (2**31 - 1) + 0 * iy])
        queries = [rng.permutation(around), np.repeat(u[: 3], 30),
                   rng.integers(i64.min, i64.max, 200, dtype=np.int64),
                   np.array([i64.min, i64.max] * 40, dtype=np.int64), u[: 5]]
        for v in queries:
            v = np.asarray(v, dtype=np.int64)
            got, ref = positions(u, v), np.searchsorted(u, v)
            assert got.dtype == ref.dtype and np.array_equal(got, ref)
        if table is not None:
            assert arrays._table_positions(u, around)[1] == table
    assert np.array_equal(positions(np.zeros(0, np.int64), local), np.zeros(local.size))
    assert positions(local, np.zeros(0, np.int64)).size == 0


def test_placed_kernel_equals_the_numpy_version():
    """_placed's compiled pass (int64 lists) = _placed_numpy: the same rows, positions and
    values, dtypes included; packed cell ids, universes above the table size, read-only
    inputs, no values; other dtypes take the numpy code."""
    rng = np.random.default_rng(11)
    for trial in range(60):
        n_u = int(rng.integers(1, 200))
        ix = rng.integers(-5, 5, 3 * n_u)
        iy = rng.integers(0, 40, 3 * n_u)
        pool = np.unique(ix * 2**31 + iy).astype(np.int64)
        uni = np.sort(rng.choice(pool, size=min(n_u, pool.size), replace=False))
        lists = [rng.choice(pool, size=min(int(rng.integers(0, 50)), pool.size), replace=False)
                 for _ in range(int(rng.integers(1, 8)))]
        if trial % 3 == 0:
            lists = [np.sort(c) for c in lists]
        vals = [rng.exponential(1.0, len(c)) for c in lists]
        if trial % 4 == 1:
            uni.flags.writeable = False
            for c in lists:
                c.flags.writeable = False
        for v in (vals, None):
            got = agent._placed(uni, lists, v)
            ref = agent._placed_numpy(uni, lists, v)
            for g, r in zip(got, ref, strict=True):
                assert g.dtype == r.dtype and g.tobytes() == r.tobytes()
    # int32 lists and float32 values: the numpy code, as before
    uni = np.array([2, 5, 9], dtype=np.int64)
    got = agent._placed(uni, [np.array([9, 2, 3], dtype=np.int32)],
                        [np.array([1.5, 2.5, 3.5], dtype=np.float32)])
    assert got[0].tolist() == [0, 0] and got[1].tolist() == [2, 0]
    assert got[2].dtype == np.float64 and got[2].tolist() == [1.5, 2.5]
    with pytest.raises(IndexError):  # values that do not match the cells, as before
        agent._placed(uni, [np.array([9, 2], dtype=np.int64)], [np.array([1.0])])
