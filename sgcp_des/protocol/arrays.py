"""Small array helpers of the protocol layer, chosen for the sizes the protocol handles (a
few to a few thousand cell ids): exact replacements of numpy calls whose fixed cost
dominates at those sizes."""

from __future__ import annotations

import numpy as np
from numba import njit

#: :mod:`~sgcp_des.perception.grid`'s cell packing ``ix * 2**31 + iy`` (offset): the
#: table of :func:`sorted_unique` spans the (ix, iy) window of the values
_IX_MUL = np.int64(2**31)

#: below this many values the sort's fixed cost is smaller than a compiled call's
TABLE_MIN_SIZE = 64


def sorted_unique(a: np.ndarray) -> np.ndarray:
    """``np.unique(a)`` (flattened, sorted, distinct) of an integer array. Of a few
    thousand int64 cell ids (the protocol's unions of regions) one compiled pass marks them
    in a table over their (ix, iy) window and reads it back in id order, where the window
    is at most about four times their number (:func:`_table_unique`); otherwise one sort:
    the stable one (a merge of runs), since the protocol's unions concatenate sorted region
    lists. The distinct sorted values are the same whichever way they are found."""
    s = np.asarray(a).flatten()  # a copy (sorted in place below)
    if s.size >= TABLE_MIN_SIZE and s.dtype == np.int64:
        out, done = _table_unique(s)
        if done:
            return out
    # np.sort(axis=None) without its dispatch (the same algorithm on the same array)
    s.sort(kind="stable")
    if s.size < 2:
        return s
    keep = np.empty(s.size, dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    res: np.ndarray = s[keep]
    return res


@njit(cache=True)
def _table_unique(c):
    """Distinct values of int64 ``c`` (n >= 1) in increasing order through a boolean table
    over the window of ``(c // 2**31, c % 2**31)`` (floor division: ``c = ix 2**31 + iy``,
    ``0 <= iy < 2**31``, so the table's (ix, iy) order is the values' order); ``(values,
    True)``, or ``(c, False)`` untouched when the window exceeds ``4 n + 1024`` entries."""
    n = c.size
    ix0 = ix1 = c[0] // _IX_MUL
    iy0 = iy1 = c[0] % _IX_MUL
    for k in range(1, n):
        ix = c[k] // _IX_MUL
        iy = c[k] % _IX_MUL
        ix0 = min(ix0, ix)
        ix1 = max(ix1, ix)
        iy0 = min(iy0, iy)
        iy1 = max(iy1, iy)
    limit = 4 * n + 1024
    nx = ix1 - ix0 + 1
    ny = iy1 - iy0 + 1
    if nx > limit or ny > limit or nx * ny > limit:  # (each side first: no overflow)
        return c, False
    table = np.zeros(nx * ny, dtype=np.bool_)
    for k in range(n):
        table[(c[k] // _IX_MUL - ix0) * ny + (c[k] % _IX_MUL - iy0)] = True
    m = 0
    for q in range(table.size):
        m += table[q]
    out = np.empty(m, dtype=np.int64)
    j = 0
    for q in range(table.size):
        if table[q]:
            out[j] = (q // ny + ix0) * _IX_MUL + (q % ny + iy0)
            j += 1
    return out, True


def same_array(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.array_equal(a, b)``; for boolean and integer arrays of the same shape and dtype
    by their bytes (the protocol compares its masks and id lists many times per cycle)."""
    if a.shape == b.shape and a.dtype == b.dtype and a.dtype.kind in "biu":
        return a.tobytes() == b.tobytes()
    return bool(np.array_equal(a, b))
