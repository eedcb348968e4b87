"""Small array helpers of the protocol layer, chosen for the sizes the protocol handles (a
few to a few thousand cell ids): exact replacements of numpy calls whose fixed cost
dominates at those sizes."""

from __future__ import annotations

import numpy as np

from ..perception.grid import window_unique

#: below this many values the sort's fixed cost is smaller than the compiled table's
TABLE_MIN_SIZE = 64


def sorted_unique(a: np.ndarray) -> np.ndarray:
    """``np.unique(a)`` (flattened, sorted, distinct) of an integer array. Of a few
    thousand int64 cell ids (the protocol's unions of regions) compiled passes mark them
    in a table over their (ix, iy) window and read it back in id order, where the window
    is at most about four times their number
    (:func:`~sgcp_des.perception.grid.window_unique`); otherwise one sort: the stable one
    (a merge of runs), since the protocol's unions concatenate sorted region lists. Ints
    spanning 0 (e.g. labels with -1) always sort, after one O(n) compiled pass. The
    distinct sorted values are the same whichever way they are found."""
    s = np.asarray(a).flatten()  # a copy (sorted in place below)
    if s.size >= TABLE_MIN_SIZE and s.dtype == np.int64:
        out = window_unique(s)
        if out is not None:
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


def same_array(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.array_equal(a, b)``; for boolean and integer arrays of the same shape and dtype
    by their bytes (the protocol compares its masks and id lists many times per cycle)."""
    if a.shape == b.shape and a.dtype == b.dtype and a.dtype.kind in "biu":
        return a.tobytes() == b.tobytes()
    return bool(np.array_equal(a, b))
