"""Small array helpers of the protocol layer, chosen for the sizes the protocol handles (a
few to a few thousand cell ids): exact replacements of numpy calls whose fixed cost
dominates at those sizes."""

from __future__ import annotations

import numpy as np


def sorted_unique(a: np.ndarray) -> np.ndarray:
    """``np.unique(a)`` (flattened, sorted, distinct) of an integer array by one sort: on
    a few thousand cell ids NumPy's hash-based unique costs several times a sort. The
    sort is the stable one (a merge of runs): the protocol's unions concatenate sorted
    region lists, which it merges in a fraction of a quicksort's time."""
    s = np.asarray(a).flatten()  # a copy, sorted in place: np.sort(axis=None) without
    s.sort(kind="stable")  # its dispatch (the same algorithm on the same array)
    if s.size < 2:
        return s
    keep = np.empty(s.size, dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    out: np.ndarray = s[keep]
    return out


def same_array(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.array_equal(a, b)``; for boolean and integer arrays of the same shape and dtype
    by their bytes (the protocol compares its masks and id lists many times per cycle)."""
    if a.shape == b.shape and a.dtype == b.dtype and a.dtype.kind in "biu":
        return a.tobytes() == b.tobytes()
    return bool(np.array_equal(a, b))
