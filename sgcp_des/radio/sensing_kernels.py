"""Compiled kernels of Mode 2 sensing and selection (numba, ``cache=True``; pure functions
on the arrays of :class:`~sgcp_des.radio.sensing_database.SensingDatabase`; they run as
plain Python under ``NUMBA_DISABLE_JIT=1``).

The database is a per-TB *reservation log*: one entry per sensed TB (slot, subchannels,
announced period, priority, the SCI-announced further resources) with the PSSCH-RSRP every
radio decoded it with (``float32`` dBm, ``-inf`` = not decoded), radio-major so that one
radio's history is one contiguous row. Selection reads that row once:

* :func:`resolve_cells` rebuilds the per-(slot, subchannel) cells a scatter-max ring would
  hold (per cell the strongest decoded SCI of a recording call, on an exact tie the longest
  announced reservation; a later call replaces it only when strictly stronger);
* :func:`reservation_block` projects the reservations of those cells and of the announced
  resources into the selection window (TS 38.214 8.1.4 step 6) and takes the strongest over
  every candidate single-slot resource;
* :func:`candidate_mask` adds steps 5, 5a and the step 7 threshold loop.

A reselection is one compiled call (one pass over the radio's row, about 30 ns per TB in the
window, then the projection) instead of a chain of numpy calls.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: slot value of a pruned announced resource (never >= a selection slot)
DEAD = -(2**62)
#: length of the per-prio_RX threshold vector (index 1..8, entry 0 unused)
N_TH = 9
#: radio rows listed per own-ring row (:func:`record_rings`; with the count 64 bytes a
#: row): a slot is marked by its transmitters, on average 0.8 on the highway with 100
#: vehicles, 2.1 with 400 and 5.0 with 1000 (there ~5 % of the slots have more than 7 and
#: are cleared over the whole column)
OWN_LISTED = 7


#: the TB attributes of one row of ``fields`` (:func:`log_tbs`, :func:`record_rings`)
TB_FIELDS = ("tx", "subch_first", "subch_count", "packet.priority", "slot", "rri_slots",
             "reserved_next")
_TX, _FIRST, _COUNT, _PRIO, _SLOT, _RRI, _RESERVED = range(len(TB_FIELDS))


@njit(cache=True)
def log_tbs(e0, slots, tb_slot, fields, batch, rtx_slot, rtx_first, rsrp_dbm, sci_ok, cv,
            rows, e_int, e_rtx, e_rsrp):
    """Append the TBs ``i`` (``fields[i]``, see :data:`TB_FIELDS`, sent in
    ``slots[tb_slot[i]]``) at log entries ``e0 + i``.

    ``e_int[e] = (slot sensed, first subchannel, subchannels, P_rsvp_RX slots (0: no further
    reservation, i.e. ``reserved_next`` False or aperiodic), prio_RX clamped to 1..8, TB
    slot, recording call)``; ``e_rtx[e] = (slot 1, first 1, slot 2, first 2)`` of the further
    resources the SCI announces (``DEAD`` where none); ``e_rsrp[rows[c], e]`` the PSSCH-RSRP
    (dBm, float32) at database row ``rows[c]`` when ``sci_ok[i, cv[c]]`` and
    ``rsrp_dbm[i, cv[c]]`` is finite; every other row keeps the ``-inf`` the entries beyond
    the ones in use hold (the database keeps them so: allocated, compacted and cleared
    rows), so only the rows of radios that decoded a TB of the call are touched. The log
    is radio-major (a selection reads one contiguous row); the TBs of one call are
    consecutive entries, so their writes go row by row, one short contiguous run per
    radio. Returns the largest ``P_rsvp_RX`` logged (0: none)."""
    n = tb_slot.size
    rri_max = 0
    for i in range(n):
        e = e0 + i
        f = fields[i]
        rri = f[_RRI]
        e_int[e, 0] = slots[tb_slot[i]]
        e_int[e, 1] = f[_FIRST]
        e_int[e, 2] = f[_COUNT]
        e_int[e, 3] = rri if (f[_RESERVED] != 0 and rri > 0) else 0
        rri_max = max(rri_max, e_int[e, 3])
        e_int[e, 4] = min(max(f[_PRIO], 1), 8)
        e_int[e, 5] = f[_SLOT]
        e_int[e, 6] = batch
        for j in range(4):
            e_rtx[e, j] = rtx_slot[i, j // 2] if j % 2 == 0 else rtx_first[i, j // 2]
    for c in range(cv.size):
        out = e_rsrp[rows[c]]
        col = cv[c]
        for i in range(n):
            v = rsrp_dbm[i, col]
            if sci_ok[i, col] and np.isfinite(v):
                out[e0 + i] = np.float32(v)
    return rri_max


@njit(cache=True)
def _claim(tags, s):
    """Ring row of slot ``s`` and whether it held another slot (to be cleared first); the
    row takes the tag ``s``."""
    w = s % tags.size
    stale = tags[w] != s
    tags[w] = s
    return w, stale


@njit(cache=True, inline="always")
def _clear_own(own_subch, own_any, own_tx, v):
    """Clear own-ring row ``v`` (``own_subch[v]`` to 0, ``own_any[:, v]`` False): only the
    radio rows ``own_tx[v]`` lists, all of them once more rows marked it than the list
    holds (``own_any[:, v]`` is a column: one cache line per radio row)."""
    c = own_tx[v, 0]
    if c >= own_tx.shape[1]:
        own_subch[v] = 0
        own_any[:, v] = False
    else:
        for j in range(1, c + 1):
            r = own_tx[v, j]
            own_subch[v, r] = 0
            own_any[r, v] = False
    own_tx[v, 0] = 0


@njit(cache=True)
def record_rings(slots, tags, own_tags, own_subch, own_any, own_tx, rssi_tags, rssi_mw, cv,
                 rows, rssi_src, tb_slot, fields, row_of_radio):
    """The ring part of one recording call (distinct ``slots`` spanning less than each
    ring): every ring row of a slot that held an older slot is cleared (``own_subch`` to 0,
    ``own_any`` False for every radio, ``rssi_mw`` to 0) and tagged with the slot; the
    S-RSSI ``rssi_src[b, cv[c], :]`` (float32 mW) of slot ``b`` goes to radio row
    ``rows[c]``; each TB ``i`` (``fields[i]``, see :data:`TB_FIELDS`) whose transmitter has
    a row (``row_of_radio``) and whose slot is the slot it was sent in adds its subchannels
    to its transmitter's own-ring row of its priority (clamped to 1..8) and marks the slot
    as transmitted (half-duplex: not monitored).

    ``own_tx`` (own ring length, ``1 + OWN_LISTED``) int64 lists per own-ring row the radio
    rows that marked it since it was last cleared (column 0: how many; beyond
    ``OWN_LISTED`` only counted), so that a clear writes those rows only: every row with a
    non-zero ``own_subch[v, r]`` or ``own_any[r, v]`` is listed (or the count exceeds the
    list) -- rows cleared otherwise (a reused radio row) may stay listed, or be listed
    twice once marked again: clearing a listed row is always what the whole-column clear
    does to it."""
    B = slots.size
    v_of = np.empty(B, dtype=np.int64)
    for b in range(B):
        s = slots[b]
        _claim(tags, s)
        v, stale = _claim(own_tags, s)
        if stale:
            _clear_own(own_subch, own_any, own_tx, v)
        v_of[b] = v
        u, stale = _claim(rssi_tags, s)
        if stale:
            rssi_mw[u] = 0.0
        dst = rssi_mw[u]
        src = rssi_src[b]
        for c in range(rows.size):
            d = dst[rows[c]]
            x = src[cv[c]]
            for k in range(d.size):
                d[k] = x[k]
    n_p = own_subch.shape[2]
    for i in range(tb_slot.size):
        f = fields[i]
        t = f[_TX]
        if t < 0 or t >= row_of_radio.size:
            continue
        r = row_of_radio[t]
        if r < 0 or f[_SLOT] != slots[tb_slot[i]]:
            continue
        p = min(max(f[_PRIO], 1), n_p) - 1
        v = v_of[tb_slot[i]]
        if not own_any[r, v]:  # a row marking v for the first time: listed
            own_any[r, v] = True
            c = own_tx[v, 0] + 1
            own_tx[v, 0] = c
            if c < own_tx.shape[1]:
                own_tx[v, c] = r
        own_subch[v, r, p] += np.uint8(f[_COUNT])


@njit(cache=True)
def prune_announced(e_rtx, ann, first_slot):
    """Announced resources reserved before ``first_slot`` are gone (set to ``DEAD``);
    returns the entries of ``ann`` with a resource left, in their order."""
    keep = np.empty(ann.size, dtype=np.int64)
    q = 0
    for e in ann:
        alive = False
        for j in range(0, e_rtx.shape[1], 2):
            if e_rtx[e, j] < first_slot:
                e_rtx[e, j] = DEAD
            else:
                alive = True
        if alive:
            keep[q] = e
            q += 1
    return keep[:q].copy()


@njit(cache=True)
def gather_columns(src, keep, dst):
    """``dst[r, i] = src[r, keep[i]]`` for every row ``r`` and ``i < keep.size`` (the log's
    compaction, one row after the other). No bounds checks: ``dst.shape[0] >=
    src.shape[0]``, ``dst.shape[1] >= keep.size`` and ``0 <= keep[i] < src.shape[1]``.
    ``dst`` may be ``src`` when ``keep`` is strictly ascending: then ``keep[i] >= i``, and
    entry ``i`` is read before any write reaches it."""
    k = keep.size
    for r in range(src.shape[0]):
        a = src[r]
        b = dst[r]
        for i in range(k):
            b[i] = a[keep[i]]


@njit(cache=True)
def record_block(slots, tags, own_tags, own_subch, own_any, own_tx, rssi_tags, rssi_mw, cv,
                 rows, rssi_src, tb_slot, fields, row_of_radio, ann, e0, batch, rtx_slot,
                 rtx_first, rsrp_dbm, sci_ok, e_int, e_rtx, e_rsrp):
    """One recording call whose TBs fit in the log (``e0 + len(tb_slot)`` entries): the
    rings (:func:`record_rings`), the announced resources reserved before ``slots[0]``
    pruned (:func:`prune_announced`) and the TBs appended (:func:`log_tbs`), in the order
    of those three calls, in one call. Returns ``(largest P_rsvp_RX logged, entries of
    ann with a resource left)``."""
    record_rings(slots, tags, own_tags, own_subch, own_any, own_tx, rssi_tags, rssi_mw, cv,
                 rows, rssi_src, tb_slot, fields, row_of_radio)
    if ann.size:
        ann = prune_announced(e_rtx, ann, slots[0])
    rri = log_tbs(e0, slots, tb_slot, fields, batch, rtx_slot, rtx_first, rsrp_dbm, sci_ok,
                  cv, rows, e_int, e_rtx, e_rsrp)
    return rri, ann


@njit(cache=True, inline="always")
def _n_busy(x, busy_mw):
    """How many subchannels of one slot's S-RSSI row ``x`` (mW, float32) are at least
    ``busy_mw``: the count both CBR kernels make."""
    c = 0
    for k in range(x.size):
        if x[k] >= busy_mw:
            c += 1
    return c


@njit(cache=True)
def busy_cells(rssi_mw, rssi_tags, row, lo, hi, busy_mw):
    """The (slot, subchannel) cells of radio row ``row`` in the slots ``[lo, hi)`` still
    held by the S-RSSI ring whose S-RSSI (mW, float32) is at least ``busy_mw``."""
    U = rssi_tags.size
    c = 0
    for m in range(lo, hi):
        u = m % U
        if rssi_tags[u] != m:
            continue
        c += _n_busy(rssi_mw[u, row], busy_mw)
    return c


@njit(cache=True)
def busy_cells_many(rssi_mw, rssi_tags, rows, lo, hi, busy_mw):
    """:func:`busy_cells` of every radio row of ``rows`` (int64 counts, in their order): the
    slots outer and the radios inner, so that each slot's ring row (every radio's S-RSSI
    of that slot, contiguous) is read once and in order instead of one cold cache line per
    (radio, slot)."""
    U = rssi_tags.size
    out = np.zeros(rows.size, dtype=np.int64)
    for m in range(lo, hi):
        u = m % U
        if rssi_tags[u] != m:
            continue
        ring = rssi_mw[u]
        for i in range(rows.size):
            out[i] += _n_busy(ring[rows[i]], busy_mw)
    return out


@njit(cache=True)
def _lower_bound(e_int, n_e, s):
    """First log entry (sorted by slot) whose slot is ``>= s``."""
    lo, hi = 0, n_e
    while lo < hi:
        mid = (lo + hi) // 2
        if e_int[mid, 0] < s:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def resolve_cells(e_int, e_rsrp_row, n_e, tags, lo, hi, K, only_reserving):
    """Cells ``(slot m, subchannel, RSRP dBm float32, P_rsvp_RX, prio_RX)`` of one radio's
    log row sensed in slots ``[lo, hi)`` whose ring row is still tagged with their slot, in
    slot order: per cell the strongest decoded SCI of each recording call (an exact tie: the
    longest reservation) replaces the cell's value only when strictly stronger.
    ``only_reserving``: keep the cells whose SCI announced a reservation."""
    m_o, k_o, v_o, p_o, pr_o, q = _cells(e_int, e_rsrp_row, n_e, tags, lo, hi, K,
                                         only_reserving)
    return m_o[:q], k_o[:q], v_o[:q], p_o[:q], pr_o[:q]


@njit(cache=True)
def _cells(e_int, e_rsrp_row, n_e, tags, lo, hi, K, only_reserving):
    """:func:`resolve_cells` as buffers and their filled length (no slicing: called from
    the other kernels, nothing is boxed)."""
    a, z, ub = _window_entries(e_int, e_rsrp_row, n_e, lo, hi, K)
    m_o = np.empty(ub, dtype=np.int64)
    k_o = np.empty(ub, dtype=np.int64)
    v_o = np.empty(ub, dtype=np.float32)
    p_o = np.empty(ub, dtype=np.int64)
    pr_o = np.empty(ub, dtype=np.int64)
    q = _resolve_into(e_int, e_rsrp_row, a, z, tags, lo, K, only_reserving, m_o, k_o, v_o,
                      p_o, pr_o)
    return m_o, k_o, v_o, p_o, pr_o, q


@njit(cache=True)
def _window_entries(e_int, e_rsrp_row, n_e, lo, hi, K):
    """``(a, z, ub)``: the log entries ``[a, z)`` sensed in ``[lo, hi)`` and an upper bound
    of the cells they give to the radio."""
    a = _lower_bound(e_int, n_e, lo)
    z = _lower_bound(e_int, n_e, hi)
    ub = 0
    for e in range(a, z):
        if e_rsrp_row[e] > -np.inf:
            ub += min(e_int[e, 2], K)
    return a, z, ub


@njit(cache=True)
def _resolve_into(e_int, e_rsrp_row, a, z, tags, lo, K, only_reserving, m_o, k_o, v_o, p_o,
                  pr_o):
    """:func:`resolve_cells` of the entries ``[a, z)`` into the buffers; returns the count."""
    W = tags.size
    scratch_v = np.empty((2, K), dtype=np.float32)
    scratch_i = np.empty((4, K), dtype=np.int64)
    q = 0
    g = a
    s_prev = lo
    w = lo % W
    while g < z:
        s = e_int[g, 0]
        h = g
        while h < z and e_int[h, 0] == s:
            h += 1
        w += s - s_prev  # ring row s mod W, stepped without a division
        while w >= W:
            w -= W
        s_prev = s
        if tags[w] == s:
            if h == g + 1 or _disjoint(e_int, e_rsrp_row, g, h):
                # every decoded TB of the slot on subchannels of its own: cells as they are
                for i in range(g, h):
                    v = e_rsrp_row[i]
                    rri = e_int[i, 3]
                    if v > -np.inf and (rri > 0 or not only_reserving):
                        f = e_int[i, 1]
                        for k in range(max(f, 0), min(f + e_int[i, 2], K)):
                            m_o[q], k_o[q], v_o[q], p_o[q], pr_o[q] = s, k, v, rri, e_int[i, 4]
                            q += 1
            else:
                q = _resolve_slot(e_int, e_rsrp_row, g, h, K, only_reserving, s, m_o, k_o,
                                  v_o, p_o, pr_o, q, scratch_v, scratch_i)
        g = h
    return q


@njit(cache=True)
def _disjoint(e_int, e_rsrp_row, g, h):
    """Whether the decoded entries ``[g, h)`` of one slot cover disjoint subchannels."""
    for i in range(g, h):
        if e_rsrp_row[i] == -np.inf:
            continue
        for j in range(i + 1, h):
            if e_rsrp_row[j] == -np.inf:
                continue
            if (e_int[i, 1] < e_int[j, 1] + e_int[j, 2]
                    and e_int[j, 1] < e_int[i, 1] + e_int[i, 2]):
                return False
    return True


@njit(cache=True)
def _resolve_slot(e_int, e_rsrp_row, g, h, K, only_reserving, s, m_o, k_o, v_o, p_o, pr_o,
                  q, scratch_v, scratch_i):
    """:func:`resolve_cells` for the entries ``[g, h)`` (two or more) of one slot ``s``;
    returns the new output count. ``scratch_v`` (2, K) float32 and ``scratch_i`` (4, K) int64
    are work space: per subchannel the cell so far and the best of the current call."""
    cell, best = scratch_v[0], scratch_v[1]
    cell_rri, cell_prio, best_rri, best_prio = (scratch_i[0], scratch_i[1], scratch_i[2],
                                                scratch_i[3])
    k_lo, k_hi = K, 0  # the subchannels the decoded entries cover
    for i in range(g, h):
        if e_rsrp_row[i] > -np.inf:
            k_lo = min(k_lo, max(e_int[i, 1], 0))
            k_hi = max(k_hi, min(e_int[i, 1] + e_int[i, 2], K))
    for k in range(k_lo, k_hi):
        cell[k] = -np.inf
        cell_rri[k] = 0
        cell_prio[k] = 0
    i = g
    while i < h:  # recording calls in order
        b = e_int[i, 6]
        for k in range(k_lo, k_hi):
            best[k] = -np.inf
            best_rri[k] = -1
            best_prio[k] = 0
        while i < h and e_int[i, 6] == b:
            v = e_rsrp_row[i]
            if v > -np.inf:
                rri, pr = e_int[i, 3], e_int[i, 4]
                for k in range(max(e_int[i, 1], 0), min(e_int[i, 1] + e_int[i, 2], K)):
                    if v > best[k]:
                        best[k], best_rri[k], best_prio[k] = v, rri, pr
                    elif v == best[k] and rri > best_rri[k]:
                        best_rri[k], best_prio[k] = rri, pr
            i += 1
        for k in range(k_lo, k_hi):
            if best[k] > cell[k]:
                cell[k], cell_rri[k], cell_prio[k] = best[k], best_rri[k], best_prio[k]
    for k in range(k_lo, k_hi):
        if cell[k] > -np.inf and (cell_rri[k] > 0 or not only_reserving):
            m_o[q], k_o[q], v_o[q], p_o[q], pr_o[q] = s, k, cell[k], cell_rri[k], cell_prio[k]
            q += 1
    return q


@njit(cache=True, inline="always")
def _q_count(p_rx, m, n, t_scal):
    """Q of TS 38.214 8.1.4 step 6 for one sensed slot ``m`` and period ``p_rx`` (slots)."""
    p = max(p_rx, 1)
    if p < t_scal and (n - m) <= p:
        return -(-t_scal // p)
    return 1


@njit(cache=True)
def project_unmonitored(um, periods, n, t_scal, horizon):
    """Step 5 of TS 38.214 8.1.4: future offsets ``m + q P - n`` in ``[0, horizon)`` of every
    unmonitored slot ``m`` of ``um`` and period ``P`` of ``periods``, ``q = 1 .. Q``."""
    proj = np.zeros(horizon, dtype=np.bool_)
    for p in periods:
        for m in um:
            for q in range(1, _q_count(p, m, n, t_scal) + 1):
                f = m + q * p - n
                if 0 <= f < horizon:
                    proj[f] = True
    return proj


@njit(cache=True, inline="always")
def _value(v, prio, th_rx, use_margin):
    """What step 6 compares with the threshold: the RSRP (dBm), or with per-pair thresholds
    the margin ``RSRP - Th(prio_RX, prio_TX)`` (float32)."""
    if use_margin:
        return np.float32(v - th_rx[prio])
    return np.float32(v)


@njit(cache=True)
def reservation_block(e_int, e_rtx, e_rsrp_row, n_e, ann, tags, n, lo, hi, K, t1, t2,
                      t_scal, p_tx, n_j, L, th_rx, use_margin, prio_below, rri_max):
    """``block[y, s]`` (float32): the strongest projected reservation (RSRP or per-pair
    margin, see :func:`_value`) over the ``L`` subchannels from ``s`` of the offsets
    ``t1 + y + j P_rsvp_TX`` (``j < n_j``) from the selection slot ``n``, of the SCIs one
    radio decoded in ``[lo, hi)`` with ``prio_RX < prio_below``: their periodic reservations
    (step 6: each to ``m + q P_rsvp_RX - n``, ``q = 1 .. Q``) and the further resources they
    announced (entries ``ann`` of the log, reserved at or after ``n``). Each projected
    reservation goes straight into the candidate rows it hits (``acc[y, subchannel]``, the
    strongest over the rows' ``n_j`` offsets), not into an array over the whole horizon.
    ``rri_max``: no logged SCI announced a longer period (slots; see :func:`_add_periodic`)."""
    rows = t2 - t1 + 1
    acc = np.full((rows, K), -np.inf, dtype=np.float32)
    hit = np.zeros(rows, dtype=np.bool_)  # rows with any reservation
    _add_periodic(e_int, e_rsrp_row, n_e, tags, lo, hi, K, n, t_scal, th_rx, use_margin,
                  prio_below, acc, hit, t1, p_tx, n_j, rri_max)
    _add_announced(e_int, e_rtx, e_rsrp_row, ann, n, lo, hi, K, th_rx, use_margin,
                   prio_below, acc, hit, t1, p_tx, n_j)
    return _strongest_over_resource(acc, hit, L)


@njit(cache=True, inline="always")
def _reaches_rows(m, rri, n, t_scal, t1, d_max):
    """Whether a reservation of period ``rri`` (> 0) sensed in slot ``m`` projects (``m + q
    rri``, ``q = 1 .. Q``) to an offset ``t1 + d`` from ``n`` with ``0 <= d <= d_max``,
    i.e. can hit a candidate row (:func:`_raise`)."""
    base = m - n - t1  # d of q = 0
    q0 = 1
    if base + rri < 0:
        q0 = (rri - 1 - base) // rri  # ceil(-base / rri): the first q with d >= 0
    return q0 <= _q_count(rri, m, n, t_scal) and base + q0 * rri <= d_max


@njit(cache=True)
def _add_periodic(e_int, e_rsrp_row, n_e, tags, lo, hi, K, n, t_scal, th_rx, use_margin,
                  prio_below, acc, hit, t1, p_tx, n_j, rri_max):
    """Raise the candidate rows (:func:`_raise`) by the periodic reservations of the cells
    :func:`resolve_cells` gives for ``[lo, hi)`` (``only_reserving``) with ``prio_RX <
    prio_below``, each to ``m + q P_rsvp_RX - n``, ``q = 1 .. Q``. A slot none of whose
    decoded reserving SCIs can reach a candidate row (:func:`_reaches_rows`) is skipped
    before its cells are resolved: each cell's period and priority are those of one of its
    SCIs, so it would raise nothing (the maximum does not depend on the order either). No
    slot before ``n - rri_max`` (``+ t1`` when ``t1 < 0``) can reach one (there ``n - m >
    P_rsvp_RX``, so ``Q = 1`` and ``m + P_rsvp_RX - n < min(t1, 0)``), so the scan starts at
    the first entry sensed from then on: with 100 ms reservations the last 100 ms of the
    window, not the whole 1100 ms."""
    d_max = acc.shape[0] - 1 + (n_j - 1) * p_tx
    W = tags.size
    a = _lower_bound(e_int, n_e, max(lo, n - rri_max + min(t1, 0)))
    z = _lower_bound(e_int, n_e, hi)
    scratch_v = np.empty((2, K), dtype=np.float32)
    scratch_i = np.empty((4, K), dtype=np.int64)
    m_o = np.empty(K, dtype=np.int64)
    k_o = np.empty(K, dtype=np.int64)
    v_o = np.empty(K, dtype=np.float32)
    p_o = np.empty(K, dtype=np.int64)
    pr_o = np.empty(K, dtype=np.int64)
    g = a
    while g < z:
        s = e_int[g, 0]
        h = g
        reach = False
        while h < z and e_int[h, 0] == s:
            if (not reach and e_rsrp_row[h] > -np.inf and e_int[h, 3] > 0
                    and e_int[h, 4] < prio_below):
                reach = _reaches_rows(s, e_int[h, 3], n, t_scal, t1, d_max)
            h += 1
        if reach and tags[s % W] == s:
            if h == g + 1 or _disjoint(e_int, e_rsrp_row, g, h):
                for i in range(g, h):  # every SCI's cells as they are
                    v = e_rsrp_row[i]
                    rri, pr = e_int[i, 3], e_int[i, 4]
                    if v > -np.inf and rri > 0 and pr < prio_below:
                        f = e_int[i, 1]
                        _project(acc, hit, s, rri, n, t_scal, max(f, 0),
                                 min(f + e_int[i, 2], K), _value(v, pr, th_rx, use_margin),
                                 t1, p_tx, n_j)
            else:
                q = _resolve_slot(e_int, e_rsrp_row, g, h, K, True, s, m_o, k_o, v_o, p_o,
                                  pr_o, 0, scratch_v, scratch_i)
                for c in range(q):
                    if pr_o[c] < prio_below:
                        _project(acc, hit, s, p_o[c], n, t_scal, k_o[c], k_o[c] + 1,
                                 _value(v_o[c], pr_o[c], th_rx, use_margin), t1, p_tx, n_j)
        g = h


@njit(cache=True, inline="always")
def _project(acc, hit, m, rri, n, t_scal, x_lo, x_hi, val, t1, p_tx, n_j):
    """:func:`_raise` of subchannels ``[x_lo, x_hi)`` by ``val`` at every projection ``m + q
    rri - n`` (``q = 1 .. Q``) of a reservation sensed in slot ``m``."""
    for q in range(1, _q_count(rri, m, n, t_scal) + 1):
        _raise(acc, hit, m + q * rri - n, x_lo, x_hi, val, t1, p_tx, n_j)


@njit(cache=True, inline="always")
def _raise(acc, hit, f, x_lo, x_hi, val, t1, p_tx, n_j):
    """Raise ``acc[y, x]`` to ``val`` for the subchannels ``[x_lo, x_hi)`` of every candidate
    row ``y`` one of whose offsets ``t1 + y + j P_rsvp_TX`` (``j < n_j``) is ``f``, marking
    the row in ``hit``."""
    rows = acc.shape[0]
    d = f - t1
    if d < 0:
        return
    if d < p_tx or p_tx <= 0 or n_j == 1:  # only j = 0 (no division: the common case)
        if d < rows:
            for x in range(x_lo, x_hi):
                if val > acc[d, x]:
                    acc[d, x] = val
                    hit[d] = True
        return
    j_hi = min(d // p_tx, n_j - 1)  # p_tx > 0 here
    j_lo = max(-((rows - 1 - d) // p_tx), 0)  # ceil((d - rows + 1) / p_tx)
    for j in range(j_lo, j_hi + 1):
        y = d - j * p_tx
        if y < 0 or y >= rows:
            continue
        for x in range(x_lo, x_hi):
            if val > acc[y, x]:
                acc[y, x] = val
                hit[y] = True


@njit(cache=True)
def _strongest_over_resource(acc, hit, L):
    """``block[y, s]``: the strongest ``acc[y, subchannel]`` over the ``L`` subchannels from
    ``s`` of the rows with a reservation (``hit``); ``-inf`` elsewhere."""
    rows, K = acc.shape
    n_starts = K - L + 1
    block = np.full((rows, n_starts), -np.inf, dtype=np.float32)
    for y in range(rows):
        if hit[y]:
            per_subch = acc[y]
            for s in range(n_starts):
                b = per_subch[s]
                for x in range(s + 1, s + L):
                    if per_subch[x] > b:
                        b = per_subch[x]
                block[y, s] = b
    return block


@njit(cache=True)
def _add_announced(e_int, e_rtx, e_rsrp_row, ann, n, lo, hi, K, th_rx, use_margin,
                   prio_below, acc, hit, t1, p_tx, n_j):
    """Raise the candidate rows (:func:`_raise`) by the further resources of a TB (SCI 1-A)
    that the log entries ``ann`` announce: sensed (TB slot) in ``[lo, hi)``, decoded by the
    radio, reserved at or after ``n`` and within the horizon of the candidate rows."""
    horizon = t1 + acc.shape[0] + (n_j - 1) * p_tx
    for e in ann:
        v = e_rsrp_row[e]
        m = e_int[e, 5]
        if v == -np.inf or m < lo or m >= hi or e_int[e, 4] >= prio_below:
            continue
        val = _value(v, e_int[e, 4], th_rx, use_margin)
        for j in range(2):
            slot_r = e_rtx[e, 2 * j]
            off = slot_r - n
            if slot_r < n or off >= horizon:
                continue
            f = e_rtx[e, 2 * j + 1]
            _raise(acc, hit, off, max(f, 0), min(f + e_int[e, 2], K), val, t1, p_tx, n_j)


@njit(cache=True)
def candidate_mask(block, allowed, th0, step_db, x_needed):
    """Step 7 of TS 38.214 8.1.4: ``Th = th0 + steps x step_db`` (compared in float32) is
    raised until the candidates of ``allowed`` rows with ``block <= Th`` number at least
    ``x_needed`` or every allowed candidate is back. Returns ``(mask, Th, steps)``."""
    rows, n_starts = block.shape
    n_allowed = 0
    for y in range(rows):
        if allowed[y]:
            n_allowed += n_starts
    mask = np.zeros((rows, n_starts), dtype=np.bool_)
    steps = 0
    while True:
        th = th0 + steps * step_db
        th32 = np.float32(th)
        cnt = 0
        for y in range(rows):
            if allowed[y]:
                for s in range(n_starts):
                    ok = block[y, s] <= th32
                    mask[y, s] = ok
                    cnt += ok
        if cnt >= x_needed or cnt >= n_allowed:
            return mask, th, steps
        steps += 1


@njit(cache=True)
def select_mask(own_any_row, own_tags, periods, e_int, e_rtx, e_rsrp_row, n_e, ann, tags, n,
                lo, hi, K, t1, t2, p_tx, n_j, L, th_rx, use_margin, th0, step_db, x_needed,
                in_pool, busy, rri_max):
    """Steps 5-7 of TS 38.214 8.1.4 for one radio in one pass: the rows of the selection
    window ``[n + t1, n + t2]`` hit by projected unmonitored slots (the own transmissions of
    ``[lo, hi)``, ``own_any_row``/``own_tags``, with every period of ``periods``) are
    excluded unless fewer than ``x_needed`` candidates of pool rows would remain (step 5a);
    pool rows (``in_pool``) that are neither excluded nor in ``busy`` (absolute slots) are
    allowed; then
    :func:`reservation_block` and :func:`candidate_mask`. Returns ``(mask, Th, steps,
    reset)``."""
    rows, n_starts = t2 - t1 + 1, K - L + 1
    excl = unmonitored_rows(_own_slots(own_any_row, own_tags, lo, hi), periods, n, t2, t1,
                            rows, p_tx, n_j)
    kept = 0
    for y in range(rows):
        if in_pool[y] and not excl[y]:
            kept += n_starts
    reset = kept < x_needed
    busy_row = busy_rows(busy, n + t1, rows)
    allowed = np.empty(rows, dtype=np.bool_)
    for y in range(rows):
        allowed[y] = in_pool[y] and not busy_row[y] and (reset or not excl[y])
    block = reservation_block(e_int, e_rtx, e_rsrp_row, n_e, ann, tags, n, lo, hi, K, t1, t2,
                              t2, p_tx, n_j, L, th_rx, use_margin, N_TH, rri_max)
    mask, th, steps = candidate_mask(block, allowed, th0, step_db, x_needed)
    return mask, th, steps, reset


@njit(cache=True)
def _own_slots(own_any_row, own_tags, lo, hi):
    """The slots in ``[lo, hi)`` of the own-ring rows ``v`` with ``own_any_row[v]``, in ring
    order: a branch-free count of the marked rows first (a few in a ring of thousands),
    then one pass reading the tags of those only."""
    cnt = 0
    for v in range(own_any_row.size):
        cnt += own_any_row[v]
    um = np.empty(cnt, dtype=np.int64)
    q = 0
    if cnt:
        for v in range(own_any_row.size):
            if own_any_row[v]:
                m = own_tags[v]
                if lo <= m < hi:
                    um[q] = m
                    q += 1
    return um[:q]


@njit(cache=True)
def busy_rows(busy, slot0, rows):
    """Which of the ``rows`` slots from ``slot0`` are in ``busy`` (absolute slots): bool
    (rows,)."""
    out = np.zeros(rows, dtype=np.bool_)
    for b in busy:
        if 0 <= b - slot0 < rows:
            out[b - slot0] = True
    return out


@njit(cache=True)
def unmonitored_rows(um, periods, n, t_scal, t1, rows, p_tx, n_j):
    """Step 5 (a): rows ``y`` of the selection window whose slot ``n + t1 + y`` (or
    ``+ j P_rsvp_TX``, ``j < n_j``) coincides with a projected unmonitored slot."""
    horizon = t1 + rows - 1 + (n_j - 1) * p_tx + 1
    proj = project_unmonitored(um, periods, n, t_scal, horizon)
    excl = np.zeros(rows, dtype=np.bool_)
    for y in range(rows):
        for j in range(n_j):
            if proj[t1 + y + j * p_tx]:
                excl[y] = True
                break
    return excl


@njit(cache=True)
def pick_row(per_row, u):
    """Row of a uniform pick among candidates counted ``per_row`` (integer-valued float64
    weights; ``u`` uniform in [0, 1)): the first row whose cumulative count exceeds
    ``u x total`` (the float edge at the top falls back to the last non-empty row)."""
    tot = 0.0
    for r in range(per_row.size):
        tot += per_row[r]
    x = u * tot
    acc = 0.0
    r = per_row.size
    for i in range(per_row.size):
        acc += per_row[i]
        if acc > x:
            r = i
            break
    r = min(r, per_row.size - 1)
    while per_row[r] == 0:
        r -= 1
    return r


@njit(cache=True)
def row_counts(mask):
    """``(per_row, rows)``: the candidates of each row of ``mask`` (float64, the weights of
    :func:`pick_row`) and the number of rows with any."""
    rows, n_starts = mask.shape
    per_row = np.zeros(rows)
    left = 0
    for y in range(rows):
        c = 0
        for x in range(n_starts):
            c += mask[y, x]
        per_row[y] = c
        left += c > 0
    return per_row, left


@njit(cache=True)
def nth_candidate(mask, r, k):
    """Column of the ``k``-th (0-based) True of row ``r`` of ``mask`` (-1: fewer)."""
    for x in range(mask.shape[1]):
        if mask[r, x]:
            if k == 0:
                return x
            k -= 1
    return -1


def warm_up(n_subch: int) -> None:
    """Load (or compile) the kernels for the database's argument types."""
    i1 = np.zeros(1, dtype=np.int64)
    e_int = np.zeros((1, 7), dtype=np.int64)
    e_rtx = np.full((1, 4), DEAD, dtype=np.int64)
    e_rsrp = np.full((1, 1), -np.inf, dtype=np.float32)
    col = e_rsrp[0]
    fields = np.ones((1, len(TB_FIELDS)), dtype=np.int64)
    log_tbs(0, i1, i1, fields, 0, np.full((1, 2), DEAD, dtype=np.int64),
            np.zeros((1, 2), dtype=np.int64), np.zeros((1, 1)), np.ones((1, 1), dtype=np.bool_),
            i1, i1, e_int, e_rtx, e_rsrp)
    own = np.zeros((1, 1, 8), dtype=np.uint8)
    rssi = np.zeros((1, 1, n_subch), dtype=np.float32)
    own_tx = np.zeros((1, 1 + OWN_LISTED), dtype=np.int64)
    record_rings(i1, i1.copy(), i1.copy(), own, np.zeros((1, 1), dtype=np.bool_), own_tx,
                 i1.copy(), rssi, i1, i1, rssi.copy(), i1, fields, i1)
    prune_announced(e_rtx, i1, 0)
    gather_columns(e_rsrp, i1, e_rsrp)  # (keeps entry 0: the body runs)
    rtx = np.full((1, 2), DEAD, dtype=np.int64)
    record_block(i1, i1.copy(), i1.copy(), own, np.zeros((1, 1), dtype=np.bool_), own_tx,
                 i1.copy(), rssi, i1, i1, rssi.copy(), i1, fields, i1, i1[:0], 0, 0, rtx,
                 np.zeros((1, 2), dtype=np.int64), np.zeros((1, 1)),
                 np.ones((1, 1), dtype=np.bool_), e_int, e_rtx, e_rsrp)
    busy_cells(rssi, i1, 0, 0, 1, np.float32(1.0))
    busy_cells_many(rssi, i1, i1, 0, 1, np.float32(1.0))
    # the selection passes read-only thresholds and pool rows (SensingDatabase.all_rows,
    # threshold_vectors): load those specialisations
    th = np.zeros(N_TH, dtype=np.float32)
    th.flags.writeable = False
    tags = np.full(1, -1, dtype=np.int64)
    resolve_cells(e_int, col, 1, tags, 0, 1, n_subch, False)
    block = reservation_block(e_int, e_rtx, col, 1, i1, tags, 1, 0, 1, n_subch, 0, 0,
                              0, 0, 1, 1, th, True, 9, 1)
    candidate_mask(block, np.ones(1, dtype=np.bool_), 0.0, 3.0, 0.0)
    b1 = np.ones(1, dtype=np.bool_)
    pool = np.ones(1, dtype=np.bool_)
    pool.flags.writeable = False
    busy_rows(i1, 0, 1)
    select_mask(b1, i1, i1, e_int, e_rtx, col, 1, i1, tags, 1, 0, 1, n_subch, 0, 0, 0,
                1, 1, th, True, 0.0, 3.0, 0.0, pool, i1, 1)
    unmonitored_rows(i1, i1, 0, 1, 0, 1, 0, 1)
    project_unmonitored(i1, i1, 0, 1, 1)
    pick_row(np.ones(1), 0.5)
    row_counts(np.ones((1, 1), dtype=np.bool_))
    nth_candidate(np.ones((1, 1), dtype=np.bool_), 0, 0)
