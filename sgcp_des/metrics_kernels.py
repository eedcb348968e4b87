"""Compiled passes of the message tally (numba, ``cache=True``; what they count is in
:meth:`~sgcp_des.metrics.MessageTally.add`): a chunk of the messages table counted per message
type in one pass, its whole-number latencies binned in a second, instead of a dozen numpy
passes and temporaries per chunk. The inputs are checked by the caller (codes in
``0 .. k-1``, equal lengths): numba does no bounds check."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def tally_pass(codes, t_del, late, t_cre, k, with_latency):  # pragma: no cover - compiled
    """One pass over a chunk of the messages table: per type code (0 .. k-1) its rows, lost
    rows (NaN delivery time), late delivered rows and, when ``with_latency``, the least and
    greatest latency ``t_del - t_cre`` (us) of its delivered rows and whether they are all
    finite whole numbers (``lo`` +inf, ``hi`` -inf for a type without any)."""
    rows = np.zeros(k, dtype=np.int64)
    lost = np.zeros(k, dtype=np.int64)
    late_n = np.zeros(k, dtype=np.int64)
    lo = np.full(k, np.inf)
    hi = np.full(k, -np.inf)
    whole = np.ones(k, dtype=np.bool_)
    for i in range(codes.size):
        c = codes[i]
        rows[c] += 1
        d = t_del[i]
        if np.isnan(d):
            lost[c] += 1
            continue
        if late[i]:
            late_n[c] += 1
        if with_latency:
            x = d - t_cre[i]
            if not (np.isfinite(x) and x == np.floor(x)):
                whole[c] = False
            elif whole[c]:
                if x < lo[c]:
                    lo[c] = x
                if x > hi[c]:
                    hi[c] = x
    return rows, lost, late_n, lo, hi, whole


@njit(cache=True)
def latency_bins(codes, t_del, t_cre, lo, offset, width):  # pragma: no cover - compiled
    """Counts of the whole-number latencies ``t_del - t_cre`` (us) of the delivered rows of
    every type with ``offset[c] >= 0``: latency ``x`` of type ``c`` counts at
    ``offset[c] + (x - lo[c])`` of the ``width`` counts returned."""
    cnt = np.zeros(width, dtype=np.int64)
    for i in range(codes.size):
        off = offset[codes[i]]
        if off < 0:
            continue
        d = t_del[i]
        if np.isnan(d):
            continue
        cnt[off + np.int64(d - t_cre[i] - lo[codes[i]])] += 1
    return cnt
