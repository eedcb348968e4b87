"""Propagation: path loss, log-normal shadowing, noise, and the per-pair mean-gain cache.

Path-loss models (all LOS, dB, vectorized over distance arrays):

* :func:`pathloss_umi_los` -- the SGCP paper's Table I formula, the TR 38.901 UMi street-canyon
  LOS form below the breakpoint: ``PL = 32.4 + 21 log10(d_3D) + 20 log10(f_c/GHz)``.
* :func:`pathloss_highway_los` -- TR 37.885 (clause 6.2.1) highway LOS:
  ``PL = 32.4 + 20 log10(d_3D) + 20 log10(f_c/GHz)``.
* :func:`pathloss_winner_b1` -- WINNER+ B1 (urban micro) LOS as used for V2V by TR 36.885
  (Annex A) and the LTE/NR-V2X literature, with the breakpoint
  ``d'_BP = 4 h'_1 h'_2 f_c / c`` and, optionally, the effective antenna heights
  ``h' = h - 1 m``.

Shadowing ``S_ij`` (dB) is log-normal with standard deviation sigma, reciprocal
(``S_ij = S_ji``) and correlated with the distance the two endpoints moved (Gudmundson's
exponential model, as in the TR 36.885 Annex A V2V model):
``S <- a S + sqrt(1 - a^2) sigma N(0, 1)`` with ``a = exp(-d_move / d_corr)``.

Fast fading (Rayleigh, ``|h|^2 ~ Exp(1)`` per link, subchannel and slot) is computed inside the
slot kernel from the link's coordinates and the run's ``"fading"`` key
(:mod:`~sgcp_des.radio.fading`); this module only holds the slowly varying part
``mean gain = -PL - S + G_tx + G_rx`` per radio pair.
"""

from __future__ import annotations

import numpy as np

from ..config import ChannelConfig
from ..rng import RngStreams
from . import gain_kernels, normal_draws
from .gain_kernels import PARALLEL_MIN_PAIRS, evolve_shadowing, refresh_moved_pairs, refresh_row
from .physics import thread_count

#: speed of light, m/s
C_LIGHT_M_S = 299_792_458.0

#: Distance clamp of the free-space-like LOS formulas (UMi LOS, highway LOS), m. Below 1 m the
#: log-distance formulas leave their domain; at 1 m both give about the free-space loss
#: (47.8 dB at 5.9 GHz for UMi vs 47.9 dB Friis), so clamping there keeps them physical.
MIN_DISTANCE_M = 1.0

#: Distance clamp of WINNER+ B1, m: the TR 36.885 (Annex A) V2V model uses the path loss at
#: 3 m below 3 m.
WINNER_MIN_DISTANCE_M = 3.0

#: distance slope (dB per decade) of the log-distance LOS models the compiled refresh covers
#: (:func:`pathloss_umi_los`, :func:`pathloss_highway_los`)
_PL_SLOPE = {"umi-los": 21.0, "highway-los": 20.0}


def _clamped(d_m: np.ndarray | float, d_min: float) -> np.ndarray:
    return np.maximum(np.asarray(d_m, dtype=float), d_min)


def pathloss_umi_los(d3d_m: np.ndarray | float, fc_ghz: float,
                     min_distance_m: float = MIN_DISTANCE_M) -> np.ndarray:
    """Path loss of the SGCP paper (Table I; TR 38.901 UMi LOS form), dB.

    ``PL = 32.4 + 21 log10(d_3D / m) + 20 log10(f_c / GHz)``, with ``d_3D`` clamped below at
    ``min_distance_m``.
    """
    d = _clamped(d3d_m, min_distance_m)
    return 32.4 + 21.0 * np.log10(d) + 20.0 * np.log10(fc_ghz)


def pathloss_highway_los(d3d_m: np.ndarray | float, fc_ghz: float,
                         min_distance_m: float = MIN_DISTANCE_M) -> np.ndarray:
    """TR 37.885 (clause 6.2.1, V2V highway LOS) path loss, dB.

    ``PL = 32.4 + 20 log10(d_3D / m) + 20 log10(f_c / GHz)``, ``d_3D`` clamped at
    ``min_distance_m``.
    """
    d = _clamped(d3d_m, min_distance_m)
    return 32.4 + 20.0 * np.log10(d) + 20.0 * np.log10(fc_ghz)


def winner_b1_breakpoint_m(fc_ghz: float, h_tx_m: np.ndarray | float, h_rx_m: np.ndarray | float,
                           effective_height: bool = True) -> np.ndarray:
    """WINNER+ B1 breakpoint distance ``d'_BP = 4 h'_1 h'_2 f_c / c``, m.

    With ``effective_height`` the heights are ``h' = h - 1 m`` (WINNER+ D5.3 / TR 36.885: the
    environment height of 1 m is removed), otherwise the actual heights are used.
    """
    h1 = np.asarray(h_tx_m, dtype=float)
    h2 = np.asarray(h_rx_m, dtype=float)
    if effective_height:
        h1 = h1 - 1.0
        h2 = h2 - 1.0
    if np.any(h1 <= 0.0) or np.any(h2 <= 0.0):
        raise ValueError("WINNER+ B1: (effective) antenna heights must be above 0 m")
    return 4.0 * h1 * h2 * fc_ghz * 1e9 / C_LIGHT_M_S


def pathloss_winner_b1(d_m: np.ndarray | float, fc_ghz: float, h_tx: np.ndarray | float,
                       h_rx: np.ndarray | float, effective_height: bool = True,
                       min_distance_m: float = WINNER_MIN_DISTANCE_M) -> np.ndarray:
    """WINNER+ B1 LOS path loss, dB (``d`` in m, ``f_c`` in GHz, heights in m).

    * ``d < d'_BP``: ``PL = 22.7 log10(d) + 27.0 + 20 log10(f_c)``
    * ``d >= d'_BP``: ``PL = 40 log10(d) + 7.56 - 17.3 log10(h'_1) - 17.3 log10(h'_2)
      + 2.7 log10(f_c)``

    ``h'`` are the effective heights ``h - 1 m`` when ``effective_height`` (as in TR 36.885 and
    the LTE-V2X literature), else the actual heights; the breakpoint uses the same heights
    (:func:`winner_b1_breakpoint_m`). ``d`` is clamped below at ``min_distance_m`` (3 m,
    TR 36.885). The two branches meet at ``d'_BP`` to within 0.05 dB.
    """
    d = _clamped(d_m, min_distance_m)
    h1 = np.asarray(h_tx, dtype=float) - (1.0 if effective_height else 0.0)
    h2 = np.asarray(h_rx, dtype=float) - (1.0 if effective_height else 0.0)
    d_bp = winner_b1_breakpoint_m(fc_ghz, h_tx, h_rx, effective_height)
    near = 22.7 * np.log10(d) + 27.0 + 20.0 * np.log10(fc_ghz)
    far = (40.0 * np.log10(d) + 7.56 - 17.3 * np.log10(h1) - 17.3 * np.log10(h2)
           + 2.7 * np.log10(fc_ghz))
    return np.where(d < d_bp, near, far)


def pathloss_umi_nlos(d3d_m: np.ndarray | float, fc_ghz: float, h_ut_m: np.ndarray | float,
                      min_distance_m: float = 1.0) -> np.ndarray:
    """TR 38.901 Table 7.4.1-1 UMi street canyon NLOS, dB:
    ``PL'_NLOS = 35.3 log10(d_3D) + 22.4 + 21.3 log10(f_c) - 0.3 (h_UT - 1.5)``, taken as
    ``max(PL_LOS, PL'_NLOS)`` with the UMi LOS formula of :func:`pathloss_umi_los`."""
    d = _clamped(d3d_m, min_distance_m)
    nlos = (35.3 * np.log10(d) + 22.4 + 21.3 * np.log10(fc_ghz)
            - 0.3 * (np.asarray(h_ut_m, dtype=float) - 1.5))
    return np.maximum(pathloss_umi_los(d3d_m, fc_ghz, min_distance_m), nlos)


def segments_cross(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether segment p->q crosses any of the segments a->b; ``p``, ``q`` (..., 2),
    ``a``, ``b`` (m, 2) in m. Returns a bool array of shape ``p.shape[:-1]`` (proper
    crossings and touching both count)."""
    if len(a) == 0:
        return np.zeros(p.shape[:-1], dtype=bool)
    r = (q - p)[..., None, :]
    sv = (b - a)[None, :, :] if p.ndim == 2 else (b - a)
    w = a - p[..., None, :]
    den = r[..., 0] * sv[..., 1] - r[..., 1] * sv[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * sv[..., 1] - w[..., 1] * sv[..., 0]) / den
        u = (w[..., 0] * r[..., 1] - w[..., 1] * r[..., 0]) / den
    hit = (den != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return hit.any(axis=-1)


def noise_dbm(bandwidth_hz: np.ndarray | float, nf_db: float, psd: float = -174.0) -> np.ndarray:
    """Thermal noise power over ``bandwidth_hz``, dBm: ``psd + 10 log10(B/Hz) + NF``.

    ``psd`` is the noise spectral density in dBm/Hz (-174 dBm/Hz at 290 K).
    """
    return psd + 10.0 * np.log10(np.asarray(bandwidth_hz, dtype=float)) + nf_db


def _block_index(rows: np.ndarray, cols: np.ndarray) -> tuple:
    """Index of the block rows x cols of a square array: slices when both are contiguous
    ascending ranges (the usual case: every radio moved, none left), else ``np.ix_``."""
    def rng(a: np.ndarray):
        if a.size and int(a[-1]) - int(a[0]) + 1 == a.size and (a.size < 2 or bool(
                np.all(np.diff(a) == 1))):
            return slice(int(a[0]), int(a[-1]) + 1)
        return None

    r, c = rng(rows), rng(cols)
    if r is not None and c is not None:
        return r, c
    return np.ix_(rows, cols)


class GainModel:
    """Per-pair cache of the mean (slow) channel gain between radios, dB.

    ``mean_gain_db[i, j] = -PL(d_ij) - S_ij + G_tx + G_rx`` over radio indices ``i, j``;
    removed or never-added radios and the diagonal hold ``-inf`` (no coupling). Distances are
    3-D (antenna heights included) for the path loss and 2-D in :attr:`distance_m`, with
    wrap-around in x (``min(|dx|, L - |dx|)``) when ``wrap_length_m`` is set (a ring road).

    Shadowing is drawn from ``rng.get("shadowing")``. The arrays grow by doubling when an index
    beyond the capacity is added. An update refreshes O(n_alive^2) pairs: with a path loss of
    the distance alone (highway / UMi LOS, no blockage) in one compiled pass, spread over
    numba's threads from :data:`~sgcp_des.radio.gain_kernels.PARALLEL_MIN_PAIRS` pairs (the
    same bits for any thread count), otherwise with numpy; a radio added costs one row.
    """

    _pos: np.ndarray
    _height: np.ndarray
    _alive: np.ndarray
    _shadow: np.ndarray
    _gain: np.ndarray
    _gain_lin: np.ndarray
    _dist: np.ndarray

    def __init__(self, cfg: ChannelConfig, rng: RngStreams, capacity: int = 64,
                 wrap_length_m: float | None = None,
                 buildings: list[np.ndarray] | None = None) -> None:
        self.cfg = cfg
        self._rng = rng.get("shadowing")
        gain_kernels.warm_up()
        normal_draws.warm_up()
        #: the update's normal draws, reused (grown by doubling)
        self._z_buf = np.zeros(0)
        #: numba's threads (NUMBA_NUM_THREADS): the refresh of many pairs spreads over them
        self._threads = thread_count()
        self.wrap_length_m = wrap_length_m
        self._wall_a = np.zeros((0, 2))
        self._wall_b = np.zeros((0, 2))
        self._cap = 0
        self._pair_key = b""
        self._pair_cache = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        self._alloc(max(1, int(capacity)))
        self.set_buildings(buildings)

    def set_buildings(self, buildings: list[np.ndarray] | None) -> None:
        """Building footprints (closed polygons (k, 2), m) whose walls block links when
        ``cfg.building_blockage`` is on; the gains of present radios are recomputed."""
        a, b = [], []
        for poly in buildings or []:
            pts = np.asarray(poly, dtype=float).reshape(-1, 2)
            if len(pts) >= 2:
                a.append(pts)
                b.append(np.roll(pts, -1, axis=0))
        self._wall_a = np.concatenate(a) if a else np.zeros((0, 2))
        self._wall_b = np.concatenate(b) if b else np.zeros((0, 2))
        alive = np.flatnonzero(self._alive)
        if self.cfg.building_blockage and alive.size:
            self._refresh(alive, alive)

    # ------------------------------------------------------------------ storage
    def _alloc(self, cap: int) -> None:
        old = self._cap
        pos = np.full((cap, 2), np.nan)
        height = np.full(cap, np.nan)
        alive = np.zeros(cap, dtype=bool)
        shadow = np.zeros((cap, cap))
        gain = np.full((cap, cap), -np.inf)
        gain_lin = np.zeros((cap, cap))
        dist = np.full((cap, cap), np.nan)
        if old:
            pos[:old] = self._pos
            height[:old] = self._height
            alive[:old] = self._alive
            shadow[:old, :old] = self._shadow
            gain[:old, :old] = self._gain
            gain_lin[:old, :old] = self._gain_lin
            dist[:old, :old] = self._dist
        self._pos, self._height, self._alive = pos, height, alive
        self._shadow, self._gain, self._gain_lin, self._dist = shadow, gain, gain_lin, dist
        self._cap = cap

    def _ensure(self, idx: int) -> None:
        cap = self._cap
        while idx >= cap:
            cap *= 2
        if cap != self._cap:
            self._alloc(cap)

    # ------------------------------------------------------------------ views
    @property
    def capacity(self) -> int:
        """Current size of the square arrays (>= every radio index added)."""
        return self._cap

    @property
    def mean_gain_db(self) -> np.ndarray:
        """(cap, cap) mean gain ``-PL - S + G_tx + G_rx``, dB (``-inf``: no coupling)."""
        return self._gain

    @property
    def mean_gain_lin(self) -> np.ndarray:
        """(cap, cap) mean gain as a linear power ratio (0: no coupling)."""
        return self._gain_lin

    @property
    def shadowing_db(self) -> np.ndarray:
        """(cap, cap) symmetric shadowing ``S_ij``, dB (0 where undefined).

        The compiled refresh keeps ``S`` current on the upper triangle only (``[i, j]``,
        ``i < j``: the one it reads); the lower one is mirrored from it here, when read."""
        if self._compiled_refresh():
            low = np.tril_indices(self._cap, -1)
            self._shadow[low] = self._shadow.T[low]
        return self._shadow

    @property
    def distance_m(self) -> np.ndarray:
        """(cap, cap) horizontal distance, m (wrap-around in x if configured; NaN if unknown)."""
        return self._dist

    @property
    def positions(self) -> np.ndarray:
        """(cap, 2) x, y of every radio, m (NaN for unused indices)."""
        return self._pos

    @property
    def heights_m(self) -> np.ndarray:
        """(cap,) antenna heights, m."""
        return self._height

    @property
    def alive(self) -> np.ndarray:
        """(cap,) True for radios currently present."""
        return self._alive

    # ------------------------------------------------------------------ physics
    def pathloss_db(self, d3d_m: np.ndarray, h_tx: np.ndarray, h_rx: np.ndarray) -> np.ndarray:
        """Path loss of the configured model for 3-D distances (and heights), dB."""
        c = self.cfg
        if c.pathloss == "umi-los":
            return pathloss_umi_los(d3d_m, c.carrier_ghz)
        if c.pathloss == "highway-los":
            return pathloss_highway_los(d3d_m, c.carrier_ghz)
        if c.pathloss == "winner-b1":
            return pathloss_winner_b1(d3d_m, c.carrier_ghz, h_tx, h_rx,
                                      c.winner_effective_height)
        raise ValueError(f"unknown path-loss model {c.pathloss!r}")

    def _dist2d(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Horizontal distances between the rows of ``a`` (n,2) and ``b`` (m,2): (n, m)."""
        dx = np.abs(a[:, None, 0] - b[None, :, 0])
        if self.wrap_length_m is not None:
            dx = np.mod(dx, self.wrap_length_m)
            dx = np.minimum(dx, self.wrap_length_m - dx)
        dy = a[:, None, 1] - b[None, :, 1]
        return np.hypot(dx, dy)

    def _pairs_of(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Radio indices ``(i, j)`` of every pair ``i < j`` of ``idx`` (cached for the last
        set asked, which changes only when a radio enters or leaves)."""
        key = idx.tobytes()
        if self._pair_key != key:
            iu, ju = np.triu_indices(idx.size, 1)
            self._pair_cache = (idx[iu], idx[ju])
            self._pair_key = key
        return self._pair_cache

    def _refresh_symmetric(self, idx: np.ndarray) -> None:
        """:meth:`_refresh` of the block ``idx x idx`` for a path loss of the distance alone
        (no heights, no blockage): each pair computed once, on the upper triangle, and
        mirrored. Bit-identical to the full block, whose entries are exactly symmetric there
        (``|a - b| = |b - a|``, ``(a - b)^2 = (b - a)^2``, ``S`` symmetric)."""
        c = self.cfg
        iu, ju = self._pairs_of(idx)
        x = np.ascontiguousarray(self._pos[:, 0])  # 1-D gathers are cheaper than row ones
        y = np.ascontiguousarray(self._pos[:, 1])
        dx = np.abs(x[iu] - x[ju])
        if self.wrap_length_m is not None:
            dx = np.mod(dx, self.wrap_length_m)
            dx = np.minimum(dx, self.wrap_length_m - dx)
        d2 = np.hypot(dx, y[iu] - y[ju])
        dh = self._height[iu] - self._height[ju]
        d3 = np.sqrt(d2 * d2 + dh ** 2)
        pl = self.pathloss_db(d3, self._height[iu], self._height[ju])
        gain = (-pl - self._shadow[iu, ju] + c.antenna_gain_tx_db + c.antenna_gain_rx_db)
        lin = np.power(10.0, gain / 10.0)
        for arr, v, diag in ((self._dist, d2, 0.0), (self._gain, gain, -np.inf),
                             (self._gain_lin, lin, 0.0)):
            arr[iu, ju] = v
            arr[ju, iu] = v
            arr[idx, idx] = diag

    def _refresh(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Recompute distance, path loss and mean gain on the block rows x cols (and its
        transpose), from the current positions and shadowing."""
        if rows.size == 0 or cols.size == 0:
            return
        c = self.cfg
        if (c.pathloss in ("umi-los", "highway-los") and not c.building_blockage
                and rows.size > 1 and np.array_equal(rows, cols)):
            self._refresh_symmetric(rows)
        else:
            self._refresh_block(rows, cols)

    def _refresh_block(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """:meth:`_refresh` computing every entry of the block (any path-loss model)."""
        c = self.cfg
        d2 = self._dist2d(self._pos[rows], self._pos[cols])
        hr = self._height[rows][:, None]
        hc = self._height[cols][None, :]
        d3 = np.sqrt(d2 * d2 + (hr - hc) ** 2)
        pl = self.pathloss_db(d3, np.broadcast_to(hr, d3.shape), np.broadcast_to(hc, d3.shape))
        if c.building_blockage and len(self._wall_a):
            p = np.broadcast_to(self._pos[rows][:, None, :], d3.shape + (2,))
            q = np.broadcast_to(self._pos[cols][None, :, :], d3.shape + (2,))
            blocked = segments_cross(p.reshape(-1, 2), q.reshape(-1, 2), self._wall_a,
                                     self._wall_b).reshape(d3.shape)
            if blocked.any():
                h_ut = np.minimum(np.broadcast_to(hr, d3.shape), np.broadcast_to(hc, d3.shape))
                pl = np.where(blocked, pathloss_umi_nlos(d3, c.carrier_ghz, h_ut), pl)
        ix = _block_index(rows, cols)
        gain = (-pl - self._shadow[ix] + c.antenna_gain_tx_db + c.antenna_gain_rx_db)
        same = rows[:, None] == cols[None, :]
        gain[same] = -np.inf
        lin = np.power(10.0, gain / 10.0)
        self._dist[ix] = d2
        self._gain[ix] = gain
        self._gain_lin[ix] = lin
        if not (rows.size == cols.size and np.array_equal(rows, cols)):
            # the block is not its own transpose: write the mirror too (reciprocal channel)
            ixt = _block_index(cols, rows)
            self._dist[ixt] = d2.T
            self._gain[ixt] = gain.T
            self._gain_lin[ixt] = lin.T
        self._dist[rows, rows] = 0.0

    # ------------------------------------------------------------------ radios
    def add(self, idx: int, xy: np.ndarray, height_m: float) -> None:
        """Add radio ``idx`` at ``xy`` (m) with antenna height ``height_m`` (m).

        Its shadowing towards every present radio is a fresh draw ``N(0, sigma^2)`` (dB).
        """
        idx = int(idx)
        if idx < 0:
            raise ValueError("radio index must be >= 0")
        self._ensure(idx)
        if self._alive[idx]:
            raise ValueError(f"radio {idx} already present")
        others = np.flatnonzero(self._alive)
        self._pos[idx] = np.asarray(xy, dtype=float)[:2]
        self._height[idx] = float(height_m)
        self._alive[idx] = True
        s = self._rng.normal(0.0, self.cfg.shadowing_std_db, size=others.size)
        self._shadow[idx, others] = s
        self._shadow[others, idx] = s
        self._shadow[idx, idx] = 0.0
        if self._compiled_refresh():
            c = self.cfg
            refresh_row(idx, others, self._pos, self._height, self._shadow,
                        *self._pl_args(), float(c.antenna_gain_tx_db),
                        float(c.antenna_gain_rx_db), self._dist, self._gain, self._gain_lin)
        else:
            self._refresh(np.array([idx]), np.append(others, idx))

    def remove(self, idx: int) -> None:
        """Remove radio ``idx``: its gains become ``-inf`` and its distances NaN."""
        idx = int(idx)
        if idx >= self._cap or not self._alive[idx]:
            raise ValueError(f"radio {idx} not present")
        self._alive[idx] = False
        self._gain[idx, :] = -np.inf
        self._gain[:, idx] = -np.inf
        self._gain_lin[idx, :] = 0.0
        self._gain_lin[:, idx] = 0.0
        self._dist[idx, :] = np.nan
        self._dist[:, idx] = np.nan
        self._shadow[idx, :] = 0.0
        self._shadow[:, idx] = 0.0
        self._pos[idx] = np.nan

    def update(self, idx: np.ndarray, xy: np.ndarray) -> None:
        """Move radios ``idx`` (n,) to ``xy`` (n, 2), m.

        Shadowing of every pair with a moved endpoint evolves as
        ``S <- a S + sqrt(1 - a^2) sigma N(0, 1)``, ``a = exp(-d_move / d_corr)`` where
        ``d_move = |dx_i| + |dx_j|`` is the movement of both endpoints since the last update
        (one symmetric draw per pair keeps ``S_ij = S_ji``); then path loss and mean gain are
        refreshed for all pairs involving a moved radio.
        """
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if idx.size == 0:
            return
        if idx.size != xy.shape[0]:
            raise ValueError("idx and xy lengths differ")
        if np.any(idx >= self._cap) or not np.all(self._alive[idx]):
            raise ValueError("update of a radio that is not present")
        alive = np.flatnonzero(self._alive)
        move = np.zeros(self._cap)
        step = self._pos[idx] - xy
        if self.wrap_length_m is not None:  # a wrap across the ring end is a short move
            L = self.wrap_length_m
            step[:, 0] = np.mod(step[:, 0] + L / 2.0, L) - L / 2.0
        move[idx] = np.hypot(step[:, 0], step[:, 1])
        self._pos[idx] = xy
        sigma = self.cfg.shadowing_std_db
        na = alive.size
        ma = move[alive]
        n_draw = 0
        if sigma > 0.0 and na > 1:
            # pairs (i < j) with a moved endpoint: all but those of two unmoved radios
            still = int(np.count_nonzero(ma == 0.0))
            n_draw = na * (na - 1) // 2 - still * (still - 1) // 2
        z = self._normals(n_draw)
        if self._compiled_refresh():
            self._refresh_moved(alive, ma, z, sigma, n_draw > 0)
            return
        if n_draw:
            evolve_shadowing(alive, ma, self._shadow, z, sigma,
                             float(self.cfg.shadowing_decorr_m))
        moved = np.unique(idx)
        self._refresh(moved, alive)

    def _normals(self, n: int) -> np.ndarray:
        """The next ``n`` standard normals of the shadowing stream (those of
        ``standard_normal(n)``, :func:`~sgcp_des.radio.normal_draws.standard_normal_into`), in
        a buffer the next call overwrites."""
        if n > self._z_buf.size:
            self._z_buf = np.empty(max(n, 2 * self._z_buf.size))
        z = self._z_buf[:n]
        normal_draws.standard_normal_into(self._rng, z)
        return z

    def _compiled_refresh(self) -> bool:
        """Whether :meth:`update` refreshes through the compiled one-pass kernel (path loss a
        function of the 3-D distance alone, no building blockage)."""
        return self.cfg.pathloss in _PL_SLOPE and not self.cfg.building_blockage

    def _refresh_moved(self, alive: np.ndarray, move: np.ndarray, normals: np.ndarray,
                       sigma: float, evolve: bool) -> None:
        """Shadowing update and refresh of every pair with a moved endpoint in one compiled
        pass (:func:`~sgcp_des.radio.gain_kernels.refresh_moved_pairs`; the same draws and
        bits as :func:`evolve_shadowing` followed by :meth:`_refresh`)."""
        c = self.cfg
        na = alive.size
        threads = self._threads if na * (na - 1) // 2 >= PARALLEL_MIN_PAIRS else 1
        refresh_moved_pairs(alive, move, self._pos, self._height, self._shadow, normals,
                            sigma, float(c.shadowing_decorr_m), evolve, *self._pl_args(),
                            float(c.antenna_gain_tx_db), float(c.antenna_gain_rx_db),
                            self._dist, self._gain, self._gain_lin, threads)

    def _pl_args(self) -> tuple[float, float, float, float]:
        """``(wrap_m, pl_slope, pl_fc_db, d_min_m)`` of the compiled refresh kernels."""
        c = self.cfg
        return (float(self.wrap_length_m or 0.0), _PL_SLOPE[c.pathloss],
                float(20.0 * np.log10(c.carrier_ghz)), MIN_DISTANCE_M)
