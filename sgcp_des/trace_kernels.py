"""Compiled passes of the trace tables (numba, ``cache=True``): a
:class:`~sgcp_des.trace.Repeated` column expanded row by row in one pass straight into its
output array, instead of ``np.repeat`` (which copies one element per ``memcpy`` call: about
7 ns a row against about 0.5 ns here, measured on a messages chunk of 65 k rows in groups of
~130; six such columns are expanded for every spilled messages row)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def repeat_into(values, counts, out):  # pragma: no cover - compiled
    """``out[:] = np.repeat(values, counts)`` (``values[g]`` on the next ``counts[g]``
    rows, group after group); returns the rows written, or -1 having written nothing when
    a count is negative or the counts do not sum to ``out.size`` (numba does no bounds
    check)."""
    total = 0
    for g in range(counts.size):
        c = counts[g]
        if c < 0:
            return -1
        total += c
    if total != out.size or counts.size != values.size:
        return -1
    k = 0
    for g in range(values.size):
        v = values[g]
        for _ in range(counts[g]):
            out[k] = v
            k += 1
    return k


def warm_up() -> None:
    """Load (or compile) :func:`repeat_into` for the messages table's repeated columns: int64
    values into int64 rows, the counts read-only (shared by a message batch's columns)."""
    counts = np.ones(1, dtype=np.int64)
    counts.flags.writeable = False
    repeat_into(np.zeros(1, dtype=np.int64), counts, np.empty(1, dtype=np.int64))
