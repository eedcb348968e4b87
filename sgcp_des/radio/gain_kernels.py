"""Compiled mean-gain kernels of :class:`~sgcp_des.radio.channel.GainModel` (numba,
``cache=True``; plain Python with ``NUMBA_DISABLE_JIT=1``): the correlated shadowing update
and the one-pass refresh of every pair with a moved endpoint."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def evolve_shadowing(alive, move, shadow, normals, sigma, decorr_m):
    """Gudmundson update ``S <- a S + sqrt(1 - a^2) sigma z``, ``a = exp(-d / d_corr)``, of
    every pair ``i < j`` of ``alive`` (radio indices, ascending) whose endpoints moved
    ``d = move[i] + move[j] > 0`` m in total, in row-major pair order, ``z`` the next of
    ``normals`` (one draw per such pair); ``shadow`` (dB) stays symmetric."""
    none = np.zeros((0, 0))  # no refresh: the geometry and gain arrays are not read
    _moved_pairs(alive, move, shadow, normals, sigma, decorr_m, True, False, none,
                 np.zeros(0), 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, none, none, none)


@njit(cache=True, inline="always")
def _horizontal_distance_m(dx, dy, wrap_m):
    """``hypot(|dx|, dy)`` with ``|dx|`` wrapped on a ring of ``wrap_m`` m (0: no ring), in
    the operations of the numpy formulation (``mod``, then ``min(dx, L - dx)``)."""
    dx = abs(dx)
    if wrap_m > 0.0:
        dx = dx % wrap_m  # fmod for dx >= 0, L > 0, as numpy's mod
        dx = min(dx, wrap_m - dx)
    return np.hypot(dx, dy)


@njit(cache=True)
def refresh_moved_pairs(alive, move, pos, h, shadow, normals, sigma, decorr_m, evolve,
                        wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist, gain,
                        gain_lin):
    """One pass over every pair ``i < j`` of ``alive`` (ascending radio indices) with a
    moved endpoint (``move[i] + move[j] > 0`` m): the shadowing update of
    :func:`evolve_shadowing` when ``evolve`` (same order, same draws ``normals``), then the
    distance (m), mean gain (dB) and its linear value of a log-distance path loss
    ``PL = 32.4 + slope log10(max(d_3D, d_min)) + pl_fc_db`` (TR 38.901 UMi LOS: slope 21,
    TR 37.885 highway LOS: 20; ``pl_fc_db = 20 log10(f_c / GHz)``), ``G = -PL - S + G_tx +
    G_rx``, written to both ``[i, j]`` and ``[j, i]``. Pairs of two unmoved radios keep their
    values (recomputing them would give the same bits). Positions ``pos`` (cap, 2) and
    heights ``h`` in m; ``wrap_m`` the ring length (0: none). The operations are those of the
    numpy formulation, in its order, so the results are bit-identical to it."""
    _moved_pairs(alive, move, shadow, normals, sigma, decorr_m, evolve, True, pos, h, wrap_m,
                 pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist, gain, gain_lin)


@njit(cache=True)
def _moved_pairs(alive, move, shadow, normals, sigma, decorr_m, evolve, refresh, pos, h,
                 wrap_m, pl_slope, pl_fc_db, d_min_m, g_tx_db, g_rx_db, dist, gain, gain_lin):
    """The pair loop of :func:`evolve_shadowing` and :func:`refresh_moved_pairs`."""
    na = alive.size
    q = 0
    for i in range(na):
        gi = alive[i]
        for j in range(i + 1, na):
            dm = move[i] + move[j]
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
            if not refresh:
                continue
            d2 = _horizontal_distance_m(pos[gi, 0] - pos[gj, 0], pos[gi, 1] - pos[gj, 1],
                                        wrap_m)
            dh = h[gi] - h[gj]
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


def warm_up() -> None:
    """Load (or compile) the kernels for the gain model's argument types."""
    i1 = np.zeros(1, dtype=np.int64)
    f1 = np.zeros(1)
    z = np.zeros((1, 1))
    evolve_shadowing(i1, f1, z, np.zeros(0), 1.0, 1.0)
    refresh_moved_pairs(i1, f1, np.zeros((1, 2)), f1, z, np.zeros(0), 1.0, 1.0, True, 0.0,
                        20.0, 1.0, 1.0, 0.0, 0.0, z, z.copy(), z.copy())
