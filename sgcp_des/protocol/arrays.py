"""Small array helpers of the protocol layer, chosen for the sizes the protocol handles (a
few to a few thousand cell ids): exact replacements of numpy calls whose fixed cost
dominates at those sizes."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..perception.grid import window_unique

#: below this many values the sort's fixed cost is smaller than the compiled table's
TABLE_MIN_SIZE = 64

#: packed cell ids are ``ix * 2**31 + iy`` (:mod:`sgcp_des.perception.grid`)
_IX_MUL = np.int64(2**31)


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


def positions(universe: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``np.searchsorted(universe, values)`` (side ``left``: how many entries of the sorted
    int64 ``universe`` are smaller than each value) for int64 ``values``. From
    :data:`TABLE_MIN_SIZE` values on, for packed cell ids whose (ix, iy) window is small
    (the protocol's local cell universes), one compiled pass ranks every cell of the window
    and each value is read from that table (:func:`_table_positions`) instead of a binary
    search per value; otherwise, or for other ints, numpy's search. The same integers either
    way."""
    u = np.asarray(universe)
    v = np.asarray(values)
    if (v.size >= TABLE_MIN_SIZE and u.size and u.dtype == np.int64 and v.dtype == np.int64
            and u.ndim == 1 and v.ndim == 1):
        out, ok = _table_positions(np.ascontiguousarray(u), np.ascontiguousarray(v))
        if ok:
            return out
    res: np.ndarray = np.searchsorted(u, v)
    return res


@njit(cache=True)
def _table_positions(u, v):
    """:func:`positions` through a rank table over the (ix, iy) window of the sorted packed
    ids ``u`` (n >= 1): ``rank[q]`` = entries of ``u`` below window cell q (cells in id
    order, so one merge pass), and a value's insertion point read at its own cell, at the
    first cell of its row (``iy`` below the window: no entry of ``u`` lies between) or of
    the next row (``iy`` above it), 0 or n outside the window's ``ix`` range. Returns
    ``(positions, True)``, or ``(undefined, False)`` when the window of ``u`` has more than
    ``4 (n + m) + 1024`` cells (left to the binary search). Any int64 ``x`` is ``ix 2**31 +
    iy`` with ``0 <= iy < 2**31`` (floor division), ordered as ``(ix, iy)``, so the table
    holds for every value, cell id or not."""
    n = u.size
    out = np.empty(v.size, dtype=np.int64)
    ix0 = u[0] // _IX_MUL
    ix1 = u[n - 1] // _IX_MUL   # u ascends, so its ix do too
    iy0 = iy1 = u[0] % _IX_MUL
    for k in range(1, n):
        iy = u[k] % _IX_MUL
        iy0 = min(iy0, iy)
        iy1 = max(iy1, iy)
    nx = ix1 - ix0 + 1
    ny = iy1 - iy0 + 1
    # (ix0 <= ix1 since u ascends; a product that could overflow is far above the limit)
    if nx > 4 * (n + v.size) + 1024 or nx * ny > 4 * (n + v.size) + 1024:
        return out, False
    rank = np.empty(nx * ny, dtype=np.int64)
    j = 0
    for q in range(nx * ny):
        cell = (q // ny + ix0) * _IX_MUL + (q % ny + iy0)
        while j < n and u[j] < cell:
            j += 1
        rank[q] = j
    for k in range(v.size):
        x = v[k]
        ix = x // _IX_MUL
        iy = x % _IX_MUL
        if ix < ix0:
            out[k] = 0
        elif ix > ix1:
            out[k] = n
        elif iy < iy0:
            out[k] = rank[(ix - ix0) * ny]
        elif iy > iy1:
            out[k] = rank[(ix + 1 - ix0) * ny] if ix < ix1 else n
        else:
            out[k] = rank[(ix - ix0) * ny + (iy - iy0)]
    return out, True


def values_at(keys: np.ndarray, vals: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """``vals`` of the sorted distinct int64 ``keys`` at each of ``queries`` (0.0 for a
    query not among the keys): float64, the same as ``pos = np.minimum(np.searchsorted(keys,
    queries), len(keys) - 1)``, ``out[keys[pos] == queries] = vals[pos]`` on zeros, in one
    compiled pass (a CAV looks its own densities up every beacon and game) for int64 keys and
    queries and float64 values; otherwise that numpy code."""
    k, v, q = np.asarray(keys), np.asarray(vals), np.asarray(queries)
    if (k.dtype == np.int64 and q.dtype == np.int64 and v.dtype == np.float64
            and k.ndim == 1 and q.ndim == 1 and v.shape == k.shape):
        res: np.ndarray = _values_at(k, v, q)
        return res
    out = np.zeros(len(q))
    if len(k) == 0:
        return out
    pos = np.minimum(np.searchsorted(k, q), len(k) - 1)
    hit = k[pos] == q
    out[hit] = v[pos[hit]]
    return out


@njit(cache=True, inline="always")
def _lower_bound(keys, x):
    """The first index of the sorted ``keys`` whose key is not below ``x`` (``searchsorted``'s
    side ``left``; ``keys.size`` when every key is below it)."""
    lo, hi = 0, keys.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _values_at(keys, vals, queries):
    """:func:`values_at` by a binary search per query (``searchsorted``'s side ``left``)."""
    n = keys.size
    out = np.zeros(queries.size)
    if n == 0:
        return out
    for i in range(queries.size):
        x = queries[i]
        lo = _lower_bound(keys, x)
        if lo < n and keys[lo] == x:
            out[i] = vals[lo]
    return out


@njit(cache=True)
def place_rows(universe, flat, lens, vals, with_vals):
    """The entries of ``flat`` (row r: the next ``lens[r]`` of them) that are in the sorted
    distinct int64 ``universe``, in ``flat``'s order: their row, their position (a binary
    search, ``searchsorted``'s side ``left``) and, with ``with_vals``, their value in
    ``vals`` (aligned with ``flat``; otherwise an empty array). The agent's ``_placed``."""
    n = universe.size
    m = flat.size
    rows = np.empty(m, dtype=np.int64)
    pos = np.empty(m, dtype=np.int64)
    out = np.empty(m if with_vals else 0)
    k = 0
    i = 0
    for r in range(lens.size):
        for _ in range(lens[r]):
            x = flat[i]
            lo = _lower_bound(universe, x)
            if lo < n and universe[lo] == x:
                rows[k] = r
                pos[k] = lo
                if with_vals:
                    out[k] = vals[i]
                k += 1
            i += 1
    return rows[:k], pos[:k], out[:k]
