"""Compiled inner loop of the reception side (numba, ``cache=True``; the model is in
:mod:`~sgcp_des.radio.reassembly`): one broadcast TB's (TB, receiver) pairs applied to its
message's per-radio arrays in a single pass instead of a chain of small numpy calls."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def broadcast_tb(t_del, got, seg, fail, track_fail, rx, ok, cause, t_end, new_out):
    """Apply the pairs ``(rx[j], ok[j], cause[j])`` of one broadcast TB (segment ``seg``)
    ended at ``t_end`` (us) to its message, and return ``k``: ``new_out[:k]`` are the radios
    that completed the packet with this TB, in pair order.

    A pair received marks the segment at the radio (``got[seg, r]``, when ``got`` has rows:
    a multi-segment packet) and, when the radio has no delivery time yet (``t_del[r]`` NaN)
    and now holds every segment, sets ``t_del[r] = t_end``. A pair lost records its cause in
    ``fail[r]`` (the last failure of a radio wins) when ``track_fail``."""
    multi = got.shape[0] > 0
    k = 0
    for j in range(rx.size):
        r = rx[j]
        if ok[j]:
            if multi:
                got[seg, r] = True
            if np.isnan(t_del[r]):
                complete = True
                if multi:
                    for s in range(got.shape[0]):
                        if not got[s, r]:
                            complete = False
                            break
                if complete:
                    t_del[r] = t_end
                    new_out[k] = r
                    k += 1
        elif track_fail:
            fail[r] = cause[j]
    return k


@njit(cache=True)
def traced_dests(dist_row, report_range_m, listening, src):
    """Radio indices (ascending) of the listening radios within ``report_range_m`` (m) of the
    source (``dist_row``: its distances, NaN where no radio), the source excluded."""
    out = np.empty(dist_row.size, dtype=np.int64)
    k = 0
    for r in range(dist_row.size):
        if dist_row[r] <= report_range_m and listening[r] and r != src:
            out[k] = r
            k += 1
    return out[:k].copy()


def warm_up() -> None:
    """Load (or compile) the kernels for the MAC's argument types."""
    traced_dests(np.zeros(2), 1.0, np.ones(2, dtype=bool), 0)
    got = np.zeros((2, 1), dtype=bool)
    for g in (got, np.zeros((0, 0), dtype=bool)):
        broadcast_tb(np.full(1, np.nan), g, 0, np.full(1, -1, dtype=np.int16), True,
                     np.zeros(1, dtype=np.int64), np.ones(1, dtype=bool),
                     np.zeros(1, dtype=np.int8), 1.0, np.zeros(1, dtype=np.int64))
