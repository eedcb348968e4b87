"""The random choice among candidates (TS 38.321 5.22.1.2) against its plain numpy
formulation: the same picks from the same draws, and the generator left in the same state."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.radio.selection import choose
from sgcp_des.radio.sensing_kernels import nth_candidate, row_counts


def numpy_choose(mask: np.ndarray, rng: np.random.Generator,
                 n: int) -> tuple[list[int], list[int]]:
    """Distinct-slot choice written out: a row with probability (its count / total) from
    one uniform draw, then a uniform candidate of the row from one integer draw."""
    weights = mask.sum(axis=1).astype(np.float64)
    picks = []
    for _ in range(n):
        if not weights.any():
            break
        x = rng.random() * weights.sum()
        r = int(np.searchsorted(np.cumsum(weights), x, side="right"))
        r = min(r, weights.size - 1)
        while weights[r] == 0:
            r -= 1
        cols = np.flatnonzero(mask[r])
        picks.append((r, int(cols[rng.integers(cols.size)])))
        weights[r] = 0.0
    picks.sort()
    return [r for r, _ in picks], [s for _, s in picks]


@settings(max_examples=200, deadline=None)
@given(rows=st.integers(1, 30), cols=st.integers(1, 12), density=st.floats(0.0, 1.0),
       n=st.integers(1, 6), seed=st.integers(0, 2**32 - 1))
def test_choose_draws_as_the_numpy_formulation(rows, cols, density, n, seed) -> None:
    mask = np.random.default_rng(seed ^ 0x5EED).random((rows, cols)) < density
    a, b = np.random.default_rng(seed), np.random.default_rng(seed)
    got_r, got_s = choose(mask, a, n)
    want_r, want_s = numpy_choose(mask, b, n)
    assert got_r.tolist() == want_r and got_s.tolist() == want_s
    assert a.bit_generator.state == b.bit_generator.state
    assert all(mask[r, s] for r, s in zip(got_r, got_s, strict=True))


def test_choose_of_a_strided_mask_equals_its_copy() -> None:
    mask = np.random.default_rng(3).random((20, 16)) < 0.4
    view = mask[:, ::2]
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    for x, y in zip(choose(view, a, 3), choose(view.copy(), b, 3), strict=True):
        np.testing.assert_array_equal(x, y)


def test_row_counts_and_nth_candidate_by_hand() -> None:
    mask = np.array([[0, 1, 1, 0], [0, 0, 0, 0], [1, 0, 0, 1]], dtype=bool)
    per_row, left = row_counts(mask)
    assert per_row.tolist() == [2.0, 0.0, 2.0] and left == 2
    assert [nth_candidate(mask, 0, k) for k in range(3)] == [1, 2, -1]
    assert [nth_candidate(mask, 2, k) for k in range(2)] == [0, 3]
    assert nth_candidate(mask, 1, 0) == -1


@settings(max_examples=60, deadline=None)
@given(busy=st.lists(st.integers(-50, 150), max_size=12), slot0=st.integers(-20, 60),
       rows=st.integers(0, 40))
def test_busy_rows_marks_the_busy_slots_of_the_window(busy, slot0, rows) -> None:
    """Row y is busy exactly when slot ``slot0 + y`` is one of ``busy`` (brute force)."""
    from sgcp_des.radio.sensing_kernels import busy_rows

    got = busy_rows(np.asarray(busy, dtype=np.int64), slot0, rows)
    assert got.tolist() == [slot0 + y in set(busy) for y in range(rows)]
