"""Compiled writers of the medium's trace rows (numba, ``cache=True``; what the rows mean is
in :meth:`~sgcp_des.radio.medium.Medium._trace`): the transmissions and receptions rows of a
resolved block written straight into a :class:`~sgcp_des.trace.ColumnBuffer`'s columns in
one pass each, instead of a dozen numpy gathers and a table call per block."""

from __future__ import annotations

import numpy as np
from numba import njit

from .physics import (
    N_ROW,
    ROW_BYTES,
    ROW_COUNT,
    ROW_FIRST,
    ROW_MCS,
    ROW_MSG,
    ROW_RETX,
    ROW_RX_TYPE,
    ROW_TX,
    ROW_TX_TYPE,
)
from .types import read_only


@njit(cache=True)
def tx_rows(slots, si, rows, node_of, codes, slot_us, warm_us, every, t_us, slot, tx, msg_id,
            msg_type, first, count, tb_bytes, mcs, retx, pos):
    """One transmissions row per TB ``i`` of the block whose slot ``slots[si[i]]`` ends at or
    after ``warm_us`` (every TB when ``every``), in TB order, from row ``pos`` on; returns
    how many. ``rows``: the block's per-TB rows (:data:`~sgcp_des.radio.physics.ROW_TX`
    ...); ``codes[i]`` the TB's msg_type code, or, when ``codes`` is empty, the row's
    :data:`~sgcp_des.radio.physics.ROW_TX_TYPE`; ``t_us`` = slot start (us)."""
    k = pos
    own = codes.size == 0
    for i in range(si.size):
        s = slots[si[i]]
        if not every and (s + 1) * slot_us < warm_us:
            continue
        t_us[k] = s * slot_us
        slot[k] = s
        r = rows[i]
        tx[k] = node_of[r[ROW_TX]]
        msg_id[k] = r[ROW_MSG]
        msg_type[k] = r[ROW_TX_TYPE] if own else codes[i]
        first[k] = r[ROW_FIRST]
        count[k] = r[ROW_COUNT]
        tb_bytes[k] = r[ROW_BYTES]
        mcs[k] = r[ROW_MCS]
        retx[k] = r[ROW_RETX]
        k += 1
    return k - pos


@njit(cache=True)
def rx_rows(pi, si, slots, rows, node_of, codes, cause_lut, prx, pdist, psinr, pok, pcause,
            slot_us, warm_us, range_m, every, t_us, slot, tx, rx, msg_id, msg_type, dist,
            sinr, delivered, cause, pos):
    """One receptions row per evaluated pair ``j`` (TB ``pi[j]``, receiver radio
    ``prx[j]``) within ``range_m`` of its transmitter (``pdist[j] <= range_m``) whose slot
    ends at or after ``warm_us`` (every pair when ``every``), in pair order, from row
    ``pos`` on; returns how many. ``t_us`` = slot end (us); ``cause_lut`` the cause codes
    by CAUSES index; ``rows`` as in :func:`tx_rows`, ``codes`` too (an empty one: the rows'
    :data:`~sgcp_des.radio.physics.ROW_RX_TYPE`)."""
    k = pos
    own = codes.size == 0
    for j in range(pi.size):
        i = pi[j]
        s = slots[si[i]]
        if not every and (not pdist[j] <= range_m or (s + 1) * slot_us < warm_us):
            continue
        t_us[k] = (s + 1) * slot_us
        slot[k] = s
        tx[k] = node_of[rows[i, ROW_TX]]
        rx[k] = node_of[prx[j]]
        msg_id[k] = rows[i, ROW_MSG]
        msg_type[k] = rows[i, ROW_RX_TYPE] if own else codes[i]
        dist[k] = pdist[j]
        sinr[k] = psinr[j]
        delivered[k] = pok[j]
        cause[k] = cause_lut[pcause[j]]
        k += 1
    return k - pos


def warm_up() -> None:
    """Load (or compile) the kernels for the medium's argument types (its pair arrays are
    read-only; msg_type codes int16, empty when the rows hold them)."""
    i64, i32, i16 = (np.zeros(1, dtype=d) for d in (np.int64, np.int32, np.int16))
    f32 = np.zeros(1, dtype=np.float32)
    rows = np.zeros((1, N_ROW), dtype=np.int64)
    tx_rows(i64, i64, rows, i64, i16, 1, 0, True, i64, i32, i32, i64, i16, i16, i16, i64, i16,
            i16, 0)
    rx_rows(read_only(np.zeros(1, dtype=np.int64)), i64, i64, rows, i64, i16, i16,
            read_only(np.zeros(1, dtype=np.int64)), read_only(np.zeros(1)), read_only(np.zeros(1)),
            read_only(np.ones(1, dtype=np.bool_)), read_only(np.zeros(1, dtype=np.int8)), 1, 0,
            1.0, True, i64, i32, i32, i32, i64, i16, f32, f32, np.zeros(1, dtype=np.bool_),
            i16, 0)
