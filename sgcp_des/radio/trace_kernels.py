"""Compiled writers of the medium's trace rows (numba, ``cache=True``; what the rows mean is
in :meth:`~sgcp_des.radio.medium.Medium._trace`): the transmissions and receptions rows of a
resolved block written straight into a :class:`~sgcp_des.trace.ColumnBuffer`'s columns in
one pass each, instead of a dozen numpy gathers and a table call per block."""

from __future__ import annotations

import numpy as np
from numba import njit

from .types import read_only


@njit(cache=True)
def tx_rows(slots, si, f, node_of, codes, slot_us, warm_us, every, t_us, slot, tx, msg_id,
            msg_type, first, count, tb_bytes, mcs, retx, pos):
    """One transmissions row per TB ``i`` of the block whose slot ``slots[si[i]]`` ends at or
    after ``warm_us`` (every TB when ``every``), in TB order, from row ``pos`` on; returns
    how many. ``f``: the block's per-TB fields (rows: transmitter radio, first subchannel,
    count, MCS, destination, msg_id, bytes, retx); ``codes[i]`` the TB's msg_type code;
    ``t_us`` = slot start (us)."""
    k = pos
    for i in range(si.size):
        s = slots[si[i]]
        if not every and (s + 1) * slot_us < warm_us:
            continue
        t_us[k] = s * slot_us
        slot[k] = s
        tx[k] = node_of[f[0, i]]
        msg_id[k] = f[5, i]
        msg_type[k] = codes[i]
        first[k] = f[1, i]
        count[k] = f[2, i]
        tb_bytes[k] = f[6, i]
        mcs[k] = f[3, i]
        retx[k] = f[7, i]
        k += 1
    return k - pos


@njit(cache=True)
def rx_rows(pi, si, slots, f, node_of, codes, cause_lut, prx, pdist, psinr, pok, pcause,
            slot_us, warm_us, range_m, every, t_us, slot, tx, rx, msg_id, msg_type, dist,
            sinr, delivered, cause, pos):
    """One receptions row per evaluated pair ``j`` (TB ``pi[j]``, receiver radio
    ``prx[j]``) within ``range_m`` of its transmitter (``pdist[j] <= range_m``) whose slot
    ends at or after ``warm_us`` (every pair when ``every``), in pair order, from row
    ``pos`` on; returns how many. ``t_us`` = slot end (us); ``cause_lut`` the cause codes
    by CAUSES index; ``f`` and ``codes`` as in :func:`tx_rows`."""
    k = pos
    for j in range(pi.size):
        i = pi[j]
        s = slots[si[i]]
        if not every and (not pdist[j] <= range_m or (s + 1) * slot_us < warm_us):
            continue
        t_us[k] = (s + 1) * slot_us
        slot[k] = s
        tx[k] = node_of[f[0, i]]
        rx[k] = node_of[prx[j]]
        msg_id[k] = f[5, i]
        msg_type[k] = codes[i]
        dist[k] = pdist[j]
        sinr[k] = psinr[j]
        delivered[k] = pok[j]
        cause[k] = cause_lut[pcause[j]]
        k += 1
    return k - pos


def warm_up() -> None:
    """Load (or compile) the kernels for the medium's argument types (its pair arrays are
    read-only)."""
    i64, i32, i16 = (np.zeros(1, dtype=d) for d in (np.int64, np.int32, np.int16))
    f32 = np.zeros(1, dtype=np.float32)
    f = np.zeros((8, 1), dtype=np.int64)
    for codes in (i16, f[0]):  # codes looked up by the medium's gather (int64) or made here
        tx_rows(i64, i64, f, i64, codes, 1, 0, True, i64, i32, i32, i64, i16, i16, i16, i64,
                i16, i16, 0)
    rx_rows(read_only(np.zeros(1, dtype=np.int64)), i64, i64, f, i64, i16, i16,
            read_only(np.zeros(1, dtype=np.int64)), read_only(np.zeros(1)), read_only(np.zeros(1)),
            read_only(np.ones(1, dtype=np.bool_)), read_only(np.zeros(1, dtype=np.int8)), 1, 0,
            1.0, True, i64, i32, i32, i32, i64, i16, f32, f32, np.zeros(1, dtype=np.bool_),
            i16, 0)
