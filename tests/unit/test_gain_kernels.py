"""The row ranges of the threaded mean-gain refresh against a brute-force count."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.radio.gain_kernels import _row_ranges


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
