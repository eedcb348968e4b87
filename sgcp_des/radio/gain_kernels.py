"""Compiled mean-gain kernels of :class:`~sgcp_des.radio.channel.GainModel` (numba,
``cache=True``; plain Python with ``NUMBA_DISABLE_JIT=1``): the correlated shadowing update
and the one-pass refresh of every pair with a moved endpoint, on one thread or spread by rows
over numba's threads with the same results."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import fastmath as fm

#: pairs from which :meth:`~sgcp_des.radio.channel.GainModel.update` spreads the refresh over
#: numba's threads: from 65 radios (2048 pairs, the slot kernel's threshold; 65 536 until round
#: 14). Measured alone on the idle 2-core machine (all pairs moved, median of 15): two threads
#: take 0.62 x one thread's time at 100 radios (158 -> 98 us), 0.56 x at 200 and 0.54 x at
#: 1000; they break even near 30 radios (435 pairs) and lose below, where their start costs
#: more than they save. A run on one thread (``NUMBA_NUM_THREADS=1``, a sweep's runs) is
#: unaffected; the results do not depend on it
PARALLEL_MIN_PAIRS = 2048


@njit(cache=True)
def evolve_shadowing(alive, move, shadow, normals, sigma, decorr_m):
    """Gudmundson update ``S <- a S + sqrt(1 - a^2) sigma z``, ``a = exp(-d / d_corr)``
    (:func:`~sgcp_des.radio.fastmath.exp`), of every pair ``i < j`` of ``alive`` (radio
    indices, ascending) whose endpoints moved ``d = move[i] + move[j] > 0`` m in total, in
    row-major pair order, ``z`` the next of ``normals`` (one draw per such pair); ``shadow``
    (dB) stays symmetric."""
    # no refresh: the gain arrays are not read; positions and heights only by the gather of
    # the row inputs (zeros of the capacity's size)
    none = np.zeros((0, 0))
    _moved_rows(0, alive.size, 0, alive, move, shadow, normals, sigma, decorr_m, True, False,
                True, np.zeros((shadow.shape[0], 2)), np.zeros(shadow.shape[0]), 0.0, 0.0, 0.0, 1.0,
                0.0, 0.0, none, none, none)


@njit(cache=True, inline="always")
def _horizontal_distance_m(dx, dy, wrap_m):
    """``sqrt(dx^2 + dy^2)`` with ``|dx|`` wrapped on a ring of ``wrap_m`` m (0: no ring):
    ``mod``, then ``min(dx, L - dx)``. The ``mod`` only where ``|dx| >= L``: below it
    ``fmod`` returns its argument exactly, and the call costs several ns per pair."""
    dx = abs(dx)
    if wrap_m > 0.0:
        if dx >= wrap_m:
            dx = dx % wrap_m  # fmod for dx >= 0, L > 0, as numpy's mod
        dx = min(dx, wrap_m - dx)
    return np.sqrt(dx * dx + dy * dy)


@njit(cache=True, inline="always")
def _gain_db(d2, dh, s, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db):
    """Mean gain (dB) ``-PL - S + G_tx + G_rx`` of a pair at horizontal distance ``d2`` and
    height difference ``dh`` (m) with shadowing ``s`` (dB), ``PL = 32.4 + slope
    log10(max(d_3D, d_min)) + pl_fc_db`` (:func:`~sgcp_des.radio.fastmath.log10`)."""
    d3 = np.sqrt(d2 * d2 + dh * dh)
    pl = 32.4 + pl_slope * fm.log10(max(d3, d_min_m)) + pl_fc_db
    return -pl - s + g_tx_db + g_rx_db


@njit(cache=True, inline="always")
def _evolved(s, dm, z, sigma, decorr_m):
    """Shadowing ``s`` (dB) after the endpoints moved ``dm`` m, with the draw ``z``."""
    a = fm.exp(-dm / decorr_m)
    return a * s + np.sqrt(1.0 - a * a) * sigma * z


@njit(cache=True)
def refresh_moved_pairs(alive, move, pos, h, shadow, normals, sigma, decorr_m, evolve,
                        wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist, gain,
                        gain_lin, threads=1):
    """One pass over every pair ``i < j`` of ``alive`` (ascending radio indices) with a
    moved endpoint (``move[i] + move[j] > 0`` m): the shadowing update of
    :func:`evolve_shadowing` when ``evolve`` (same order, same draws ``normals``; stored on
    ``shadow[i, j]`` only, ``i < j`` by radio index: the lower triangle goes stale, see
    :attr:`~sgcp_des.radio.channel.GainModel.shadowing_db`), then the distance (m), mean
    gain (dB) and its linear value of a log-distance path loss
    ``PL = 32.4 + slope log10(max(d_3D, d_min)) + pl_fc_db`` (TR 38.901 UMi LOS: slope 21,
    TR 37.885 highway LOS: 20; ``pl_fc_db = 20 log10(f_c / GHz)``), ``G = -PL - S + G_tx +
    G_rx``, written to both ``[i, j]`` and ``[j, i]``. Pairs of two unmoved radios keep their
    values (they are recomputed from the same inputs: the same bits). Positions ``pos`` (cap,
    2) and heights ``h`` in m; ``wrap_m`` the ring length (0: none). ``exp``, ``log10`` and
    ``10 ** (g / 10)`` are :mod:`~sgcp_des.radio.fastmath`'s (< 1 ulp, inlined: the row loops
    vectorise), the distances ``sqrt(dx^2 + dy^2)``; :func:`refresh_row` computes a pair
    with the same operations, so an entry has the same bits whichever kernel wrote it.

    ``threads > 1``: the rows go in ``threads`` contiguous ranges of about equal pair counts
    over numba's threads, each range taking its draws from where the moved pairs of the rows
    before it end; every element is computed by one thread from its own inputs, so the
    results do not depend on the thread count."""
    if threads > 1:
        bounds, q0 = _row_ranges(alive.size, move, threads)
        _moved_rows_parallel(bounds, q0, alive, move, shadow, normals, sigma, decorr_m,
                             evolve, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db,
                             g_rx_db, dist, gain, gain_lin)
    else:
        _moved_rows(0, alive.size, 0, alive, move, shadow, normals, sigma, decorr_m, evolve,
                    True, False, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db,
                    dist, gain, gain_lin)


@njit(cache=True)
def _row_ranges(na, move, parts):
    """``(bounds, q0)``: ``parts`` contiguous row ranges ``[bounds[p], bounds[p + 1])`` of
    about equal pair counts (row ``i`` has ``na - 1 - i``), and the draws before each range
    (the pairs ``i < j`` with ``move[i] + move[j] > 0`` of the rows before it)."""
    bounds = np.full(parts + 1, na, dtype=np.int64)
    bounds[0] = 0
    total = na * (na - 1) // 2
    done = 0
    p = 1
    for i in range(na):
        done += na - 1 - i
        while p < parts and done * parts >= p * total:
            bounds[p] = i + 1
            p += 1
    q0 = np.zeros(parts, dtype=np.int64)
    q = 0
    p = 1
    for i in range(na):
        while p < parts and bounds[p] == i:
            q0[p] = q
            p += 1
        mi = move[i]
        for j in range(i + 1, na):
            if mi + move[j] > 0.0:
                q += 1
    while p < parts:
        q0[p] = q
        p += 1
    return bounds, q0


@njit(cache=True, parallel=True)
def _moved_rows_parallel(bounds, q0, alive, move, shadow, normals, sigma, decorr_m, evolve,
                         pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist,
                         gain, gain_lin):
    """:func:`_moved_rows` of each range of :func:`_row_ranges` on a thread of its own."""
    for p in prange(q0.size):
        _moved_rows(bounds[p], bounds[p + 1], q0[p], alive, move, shadow, normals, sigma,
                    decorr_m, evolve, True, False, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m,
                    g_tx_db, g_rx_db, dist, gain, gain_lin)


@njit(cache=True, inline="always")
def _evolve_row(s_row, mi, mv, zs, q, moved, lo, sigma, decorr_m):
    """:func:`_evolved` over the pairs ``(i, lo + k)`` of a row, ``s_row[k]`` their
    shadowing (dB), ``mi`` radio ``i``'s move and ``mv[k]`` radio ``lo + k``'s (m), the first
    moved pair taking draw ``zs[q]``, ``moved[j]`` the moved radios of rank below ``j``;
    returns the next draw's index."""
    m = s_row.size
    if mi > 0.0:  # every pair of the row moved: draws q, q + 1, ...
        z_row = zs[q:q + m]
        for k in range(m):
            s_row[k] = _evolved(s_row[k], mi + mv[k], z_row[k], sigma, decorr_m)
        return q + m
    # radio i stood still: only the pairs with a moved radio j, each its draw; the others
    # keep their value (selected: the index is clamped, the draw unused)
    before = moved[lo:lo + m]
    z0 = q - moved[lo]
    z_last = zs.size - 1
    for k in range(m):
        dm = mi + mv[k]
        e = _evolved(s_row[k], dm, zs[min(z0 + before[k], z_last)], sigma, decorr_m)
        s_row[k] = e if dm > 0.0 else s_row[k]
    return q + moved[lo + m] - moved[lo]


@njit(cache=True, inline="always")
def _row_values(xi, yi, hi, xr, yr, hr, s_row, wrap_m, inside, pl_slope, pl_fc_db, d_min_m,
                g_tx_db, g_rx_db, d_row, g_row, l_row):
    """Distance (m), mean gain (dB) and linear gain of the pairs of radio ``(xi, yi, hi)``
    with the radios ``(xr[k], yr[k], hr[k])`` (m), shadowing ``s_row[k]`` (dB), into
    ``d_row``, ``g_row``, ``l_row``; ``inside``: every ``x`` within ``[0, wrap_m)``, so that
    ``|dx| < wrap_m`` and the ring needs no ``mod`` (a call: that loop stays scalar)."""
    m = s_row.size
    if wrap_m > 0.0 and inside:
        for k in range(m):
            dx = abs(xi - xr[k])
            dx = min(dx, wrap_m - dx)
            dy = yi - yr[k]
            d_row[k] = np.sqrt(dx * dx + dy * dy)
    elif wrap_m > 0.0:  # a position off the ring's [0, L): the reduction by mod where needed
        for k in range(m):
            d_row[k] = _horizontal_distance_m(xi - xr[k], yi - yr[k], wrap_m)
    else:
        for k in range(m):
            dx = xi - xr[k]
            dy = yi - yr[k]
            d_row[k] = np.sqrt(dx * dx + dy * dy)
    for k in range(m):
        g = _gain_db(d_row[k], hi - hr[k], s_row[k], pl_slope, pl_fc_db, d_min_m, g_tx_db,
                     g_rx_db)
        g_row[k] = g
        l_row[k] = fm.db_to_lin(g)


@njit(cache=True, error_model="numpy")
def _moved_rows(i_lo, i_hi, q, alive, move, shadow, normals, sigma, decorr_m, evolve,
                refresh, mirror, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db,
                dist, gain, gain_lin):
    """The pair loop of :func:`evolve_shadowing` and :func:`refresh_moved_pairs` over the
    rows ``i`` in ``[i_lo, i_hi)``, the first moved pair taking draw ``normals[q]``.

    Each row goes in three loops over ``j > i``: the stored shadowing gathered into a
    contiguous row, the arithmetic over it and the radios' inputs gathered by rank (no
    branch, no call, no draw counter: the loops vectorise; ``error_model="numpy"`` drops
    the zero-divisor test), then the stores to ``[gi, gj]`` and ``[gj, gi]`` (the
    shadowing's to ``[gj, gi]`` only if ``mirror``: only the numpy path's block refresh reads
    the lower triangle, and the store, a cache line per pair, is about 15 % of the pass at
    1000 radios). A row whose
    radio moved has every pair moved, its draws in order; in a row of a radio standing
    still, pair ``j`` takes the draw after the moved radios between, and a pair of two
    unmoved radios keeps its shadowing (selected, not branched) and gets its distance and
    gains recomputed from unchanged inputs: the same bits."""
    na = alive.size
    # inputs by rank in alive, contiguous for the row loops; moved[j]: moved radios before j
    xa = np.empty(na)
    ya = np.empty(na)
    ha = np.empty(na)
    moved = np.zeros(na + 1, dtype=np.int64)
    inside = True  # every x in [0, L): |x_i - x_j| < L, no mod needed
    for j in range(na):
        g = alive[j]
        xa[j] = pos[g, 0]
        ya[j] = pos[g, 1]
        ha[j] = h[g]
        moved[j + 1] = moved[j] + (1 if move[j] > 0.0 else 0)
        if not (xa[j] >= 0.0 and xa[j] < wrap_m):
            inside = False
    zs = normals if normals.size else np.zeros(1)
    s_buf = np.empty(na)
    d_buf = np.empty(na)
    g_buf = np.empty(na)
    l_buf = np.empty(na)
    for i in range(i_lo, i_hi):
        gi = alive[i]
        mi = move[i]
        lo = i + 1
        m = na - lo
        # the row's pairs j = lo + k as unit-stride slices indexed from 0 (with an offset
        # index, or one that may be negative, the loops do not vectorise)
        rank, mv = alive[lo:], move[lo:]
        s_row, d_row, g_row, l_row = s_buf[:m], d_buf[:m], g_buf[:m], l_buf[:m]
        shadow_i = shadow[gi]
        for k in range(m):
            s_row[k] = shadow_i[rank[k]]
        if evolve:
            q = _evolve_row(s_row, mi, mv, zs, q, moved, lo, sigma, decorr_m)
        if refresh:
            _row_values(xa[i], ya[i], ha[i], xa[lo:], ya[lo:], ha[lo:], s_row, wrap_m, inside,
                        pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, d_row, g_row, l_row)
        if evolve:
            for k in range(m):
                gj = rank[k]
                shadow_i[gj] = s_row[k]
            if mirror:
                for k in range(m):
                    shadow[rank[k], gi] = s_row[k]
        if refresh:
            dist_i, gain_i, lin_i = dist[gi], gain[gi], gain_lin[gi]
            for k in range(m):
                gj = rank[k]
                dist_i[gj] = d_row[k]
                dist[gj, gi] = d_row[k]
                gain_i[gj] = g_row[k]
                gain[gj, gi] = g_row[k]
                lin_i[gj] = l_row[k]
                gain_lin[gj, gi] = l_row[k]


@njit(cache=True)
def refresh_row(idx, others, pos, h, shadow, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db,
                g_rx_db, dist, gain, gain_lin):
    """The pairs of radio ``idx`` with every radio of ``others`` (:func:`refresh_moved_pairs`
    without a shadowing update, the same operations: a radio just added, its shadowing
    already drawn), and its own diagonal entries (distance 0, gain ``-inf``, linear 0)."""
    xi, yi, hi = pos[idx, 0], pos[idx, 1], h[idx]
    for j in range(others.size):
        gj = others[j]
        d2 = _horizontal_distance_m(xi - pos[gj, 0], yi - pos[gj, 1], wrap_m)
        g = _gain_db(d2, hi - h[gj], shadow[idx, gj], pl_slope, pl_fc_db, d_min_m, g_tx_db,
                     g_rx_db)
        lin = fm.db_to_lin(g)
        dist[idx, gj] = d2
        dist[gj, idx] = d2
        gain[idx, gj] = g
        gain[gj, idx] = g
        gain_lin[idx, gj] = lin
        gain_lin[gj, idx] = lin
    dist[idx, idx] = 0.0
    gain[idx, idx] = -np.inf
    gain_lin[idx, idx] = 0.0


def warm_up() -> None:
    """Load (or compile) the kernels for the gain model's argument types."""
    i1 = np.zeros(1, dtype=np.int64)
    f1 = np.zeros(1)
    z = np.zeros((1, 1))
    evolve_shadowing(i1, f1, z, np.zeros(0), 1.0, 1.0)
    refresh_row(0, i1[:0], np.zeros((1, 2)), f1, z, 0.0, 20.0, 1.0, 1.0, 0.0, 0.0, z.copy(),
                z.copy(), z.copy())
    for threads in (1, 2):
        refresh_moved_pairs(i1, f1, np.zeros((1, 2)), f1, z, np.zeros(0), 1.0, 1.0, True, 0.0,
                            20.0, 1.0, 1.0, 0.0, 0.0, z, z.copy(), z.copy(), threads)
