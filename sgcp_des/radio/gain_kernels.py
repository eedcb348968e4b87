"""Compiled mean-gain kernels of :class:`~sgcp_des.radio.channel.GainModel` (numba,
``cache=True``; plain Python with ``NUMBA_DISABLE_JIT=1``): the correlated shadowing update
and the one-pass refresh of every pair with a moved endpoint, on one thread or spread by rows
over numba's threads with the same results."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: pairs from which :meth:`~sgcp_des.radio.channel.GainModel.update` spreads the refresh over
#: numba's threads: the medium's threshold (``medium.PARALLEL_MIN_PAIRS``), i.e. from 363
#: radios (65 536 pairs, about 6.5 ms on one thread). Below it the threads' start and their
#: wait for each other cost more than they save, even more when the other core is busy
#: (OpenMP threads spin while they wait)
PARALLEL_MIN_PAIRS = 65536


@njit(cache=True)
def evolve_shadowing(alive, move, shadow, normals, sigma, decorr_m):
    """Gudmundson update ``S <- a S + sqrt(1 - a^2) sigma z``, ``a = exp(-d / d_corr)``, of
    every pair ``i < j`` of ``alive`` (radio indices, ascending) whose endpoints moved
    ``d = move[i] + move[j] > 0`` m in total, in row-major pair order, ``z`` the next of
    ``normals`` (one draw per such pair); ``shadow`` (dB) stays symmetric."""
    none = np.zeros((0, 0))  # no refresh: the geometry and gain arrays are not read
    _moved_rows(0, alive.size, 0, alive, move, shadow, normals, sigma, decorr_m, True, False,
                none, np.zeros(0), 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, none, none, none)


@njit(cache=True, inline="always")
def _horizontal_distance_m(dx, dy, wrap_m):
    """``hypot(|dx|, dy)`` with ``|dx|`` wrapped on a ring of ``wrap_m`` m (0: no ring), in
    the operations of the numpy formulation (``mod``, then ``min(dx, L - dx)``). The ``mod``
    only where ``|dx| >= L``: below it ``fmod`` returns its argument exactly, and the call
    costs several ns per pair."""
    dx = abs(dx)
    if wrap_m > 0.0:
        if dx >= wrap_m:
            dx = dx % wrap_m  # fmod for dx >= 0, L > 0, as numpy's mod
        dx = min(dx, wrap_m - dx)
    return np.hypot(dx, dy)


@njit(cache=True)
def refresh_moved_pairs(alive, move, pos, h, shadow, normals, sigma, decorr_m, evolve,
                        wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist, gain,
                        gain_lin, threads=1):
    """One pass over every pair ``i < j`` of ``alive`` (ascending radio indices) with a
    moved endpoint (``move[i] + move[j] > 0`` m): the shadowing update of
    :func:`evolve_shadowing` when ``evolve`` (same order, same draws ``normals``), then the
    distance (m), mean gain (dB) and its linear value of a log-distance path loss
    ``PL = 32.4 + slope log10(max(d_3D, d_min)) + pl_fc_db`` (TR 38.901 UMi LOS: slope 21,
    TR 37.885 highway LOS: 20; ``pl_fc_db = 20 log10(f_c / GHz)``), ``G = -PL - S + G_tx +
    G_rx``, written to both ``[i, j]`` and ``[j, i]``. Pairs of two unmoved radios keep their
    values (recomputing them would give the same bits). Positions ``pos`` (cap, 2) and
    heights ``h`` in m; ``wrap_m`` the ring length (0: none). The operations are those of the
    numpy formulation, in its order, so the results are bit-identical to it.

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
                    True, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist,
                    gain, gain_lin)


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
                    decorr_m, evolve, True, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m,
                    g_tx_db, g_rx_db, dist, gain, gain_lin)


@njit(cache=True)
def _moved_rows(i_lo, i_hi, q, alive, move, shadow, normals, sigma, decorr_m, evolve,
                refresh, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist,
                gain, gain_lin):
    """The pair loop of :func:`evolve_shadowing` and :func:`refresh_moved_pairs` over the
    rows ``i`` in ``[i_lo, i_hi)``, the first moved pair taking draw ``normals[q]``."""
    na = alive.size
    for i in range(i_lo, i_hi):
        gi = alive[i]
        # row i's own terms read once: the compiler cannot hoist them itself past the
        # stores into the (possibly aliasing, as far as it knows) output arrays
        mi = move[i]
        xi = pos[gi, 0] if refresh else 0.0
        yi = pos[gi, 1] if refresh else 0.0
        hi = h[gi] if refresh else 0.0
        for j in range(i + 1, na):
            dm = mi + move[j]
            if not dm > 0.0:
                continue
            gj = alive[j]
            s = shadow[gi, gj]
            if evolve:
                a = np.exp(-dm / decorr_m)
                s = a * s + np.sqrt(1.0 - a * a) * sigma * normals[q]
                shadow[gi, gj] = s
                shadow[gj, gi] = s
                q += 1
            if refresh:
                _refresh_pair(gi, gj, xi, yi, hi, s, pos, h, wrap_m, pl_slope, pl_fc_db,
                              d_min_m, g_tx_db, g_rx_db, dist, gain, gain_lin)


@njit(cache=True, inline="always")
def _refresh_pair(gi, gj, xi, yi, hi, s, pos, h, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db,
                  g_rx_db, dist, gain, gain_lin):
    """Distance, mean gain and its linear value of the pair ``(gi, gj)`` with shadowing
    ``s`` (dB), written to ``[gi, gj]`` and ``[gj, gi]`` (see :func:`refresh_moved_pairs`;
    the same bits either way round: ``|dx|``, ``dh^2`` and ``hypot`` are symmetric);
    ``(xi, yi)`` and ``hi`` are ``pos[gi]`` and ``h[gi]`` (m)."""
    d2 = _horizontal_distance_m(xi - pos[gj, 0], yi - pos[gj, 1], wrap_m)
    dh = hi - h[gj]
    d3 = np.sqrt(d2 * d2 + dh * dh)
    pl = 32.4 + pl_slope * np.log10(max(d3, d_min_m)) + pl_fc_db
    g = -pl - s + g_tx_db + g_rx_db
    lin = 10.0 ** (g / 10.0)
    dist[gi, gj] = d2
    dist[gj, gi] = d2
    gain[gi, gj] = g
    gain[gj, gi] = g
    gain_lin[gi, gj] = lin
    gain_lin[gj, gi] = lin


@njit(cache=True)
def refresh_row(idx, others, pos, h, shadow, wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db,
                g_rx_db, dist, gain, gain_lin):
    """The pairs of radio ``idx`` with every radio of ``others`` (:func:`refresh_moved_pairs`
    without a shadowing update: a radio just added, its shadowing already drawn), and its
    own diagonal entries (distance 0, gain ``-inf``, linear 0)."""
    xi, yi, hi = pos[idx, 0], pos[idx, 1], h[idx]
    for j in range(others.size):
        gj = others[j]
        _refresh_pair(idx, gj, xi, yi, hi, shadow[idx, gj], pos, h, wrap_m, pl_slope,
                      pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist, gain, gain_lin)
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
