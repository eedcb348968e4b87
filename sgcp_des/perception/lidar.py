"""Geometric LiDAR model: CARLA's default ray-cast sensor over BEV boxes and buildings.

Sensor (CARLA default as in the SGCP paper; REFERENCES "LiDAR geometry"; all from
:class:`~sgcp_des.config.PerceptionConfig`): ``C = 32`` channels at elevations
``theta_c = upper - c (upper - lower)/(C - 1)`` from +10 to -30 deg (CARLA's spacing),
``56 000`` points/s at 10 Hz, i.e. ``A = 56000 / (10 * 32) = 175`` azimuth steps per channel
(``dphi = 2 pi / 175`` = 2.06 deg), range 50 m (slant distance along the beam, as CARLA's
``range``), mounted ``h = 1.9`` m above the ground at the vehicle's box centre.

Ray geometry. Each azimuth ``phi`` defines a vertical half-plane; its trace on the ground is
the 2-D ray ``o + t (cos phi, sin phi)``, ``t >= 0`` the horizontal distance. The beam of
channel ``c`` is at height ``z(t) = h + t tan(theta_c)``. Along the 2-D ray:

* a vehicle box (rotated rectangle, height interval ``[0, h_k]``) is crossed on
  ``[t_in, t_out]`` (slab intersection in the box frame; this equals the first/last crossing
  of the 4 edges). The beam meets the box's solid at the
  smallest ``t`` in ``[t_in, t_out]`` with ``0 <= z(t) <= h_k``: the side face at ``t_in`` if
  ``z(t_in)`` is within ``[0, h_k]``; else, for a downward beam passing above the box at
  ``t_in``, the roof at ``t_roof = (h_k - h) / tan(theta)`` if ``t_roof <= t_out``; else it
  misses the box (it passes over a low car and may hit a truck behind it). A box that
  contains the sensor (``t_in < 0``, overlapping data) is ignored, as is the sensor's own box.
* a building wall (polygon edges) is met at its first crossing ``t_b``; it is solid on
  ``[0, building_height_m]``, so the beam stops there if ``0 <= z(t_b) <= H_b``.
* the ground: a downward beam reaches ``z = 0`` at ``t_g = h / tan(-theta)``.

The return is the nearest of these candidates along the beam; it is recorded when its slant
distance ``t / cos(theta)`` is within range, else the ray produces nothing. An object further
than the ground hit is never seen (the beam has ended on the road), and every candidate is a
first contact with a solid, so the nearest one is what a 3-D ray-cast against boxes with
vertical faces and flat roofs would return. Points per frame <= C x A = 5 600.

Computation: one compiled pass per frame (:func:`_cast`). Boxes farther than the range plus
their half-diagonal are culled, and each remaining box is intersected only with the rays of
its angular span as seen from the sensor (its circumscribed circle's, widened by a margin far
above rounding: every other ray misses the box), so the work is about (boxes x rays they
cover) rather than (boxes x rays); walls are culled by point-segment distance. The
trigonometry comes from numpy and the rest is the arithmetic of the array formulation, so a
frame equals that formulation's to the bit (tested).

Outputs per CAV and frame (:class:`LidarFrame`): point positions (global xyz), the id of what
each point hit (vehicle id, ``GROUND = -1``, ``BUILDING = -2``), the cell of each point, and
derived: points per cell as density ``rho_i,g`` (points/m^2, all returns counted: the paper
defines rho as LiDAR points per unit area) and points per object.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from ..config import PerceptionConfig
from .grid import _IX_MUL, _IY_OFF, Boxes, _table_counts, _window_bounds, count_cells

#: hit label of a ground return
GROUND = -1
#: hit label of a building return
BUILDING = -2


@dataclass(frozen=True)
class LidarGeometry:
    """Beam directions of one frame: elevations (C,) and azimuth step, from the config."""

    elevations_rad: np.ndarray
    n_azimuth: int
    range_m: float
    height_m: float

    @classmethod
    def from_config(cls, cfg: PerceptionConfig) -> LidarGeometry:
        """CARLA's channel layout: ``linspace(upper, lower, C)``; azimuth steps per channel
        ``floor(points_per_s / (rotation_hz * C))``."""
        c = cfg.lidar_channels
        elev = np.deg2rad(np.linspace(cfg.lidar_upper_fov_deg, cfg.lidar_lower_fov_deg, c))
        n_az = int(cfg.lidar_points_per_s // (cfg.lidar_rotation_hz * c))
        return cls(elev, max(n_az, 1), cfg.lidar_range_m, cfg.lidar_height_m)

    @property
    def dphi(self) -> float:
        """Azimuth step, rad."""
        return 2.0 * np.pi / self.n_azimuth

    @cached_property
    def channel_trig(self) -> tuple[np.ndarray, np.ndarray]:
        """``(tan, cos)`` of the channel elevations (numpy's, once per geometry)."""
        return np.tan(self.elevations_rad), np.cos(self.elevations_rad)

    @property
    def dtheta(self) -> float:
        """Elevation step, rad (0 for a single channel)."""
        e = self.elevations_rad
        return float(abs(e[0] - e[-1]) / (len(e) - 1)) if len(e) > 1 else 0.0


@dataclass(frozen=True)
class PointCloud:
    """A set of LiDAR points (one sensor's frame, or a fused union of several).

    ``points`` (n, 3) global x, y, z in m; ``hit`` (n,) int64: vehicle id, ``GROUND`` (-1) or
    ``BUILDING`` (-2); ``cell`` (n,) int64 packed grid cell of each point (grid side
    ``grid_m``); ``src_xy`` (n, 2) the x-y of the sensor each point came from, m (NaN where
    unknown; None: all unknown). The geometry-aware detector needs the viewpoints: a fused
    cloud holds points of several sensors."""

    points: np.ndarray
    hit: np.ndarray
    cell: np.ndarray
    grid_m: float
    src_xy: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.hit)

    def sources(self) -> np.ndarray:
        """(n, 2) sensor x-y per point, NaN where unknown."""
        if self.src_xy is None:
            return np.full((len(self), 2), np.nan)
        return self.src_xy

    def take(self, idx: np.ndarray) -> PointCloud:
        """The points ``idx`` (index array or boolean mask) as a plain :class:`PointCloud`."""
        if type(idx) is np.ndarray and idx.dtype.kind in "iu" and idx.ndim == 1:
            # an index array: np.take copies the same rows as indexing, in about half the
            # time of the fancy-indexing machinery (an upload gathers thousands of points)
            src = None if self.src_xy is None else self.src_xy.take(idx, axis=0)
            return PointCloud(self.points.take(idx, axis=0), self.hit.take(idx),
                              self.cell.take(idx), self.grid_m, src)
        src = None if self.src_xy is None else self.src_xy[idx]
        return PointCloud(self.points[idx], self.hit[idx], self.cell[idx], self.grid_m, src)

    def density(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cells, rho)``: sorted cells holding points and their density, points/m^2."""
        cells, counts = self.cell_counts()
        return cells, counts / float(self.grid_m) ** 2

    def cell_counts(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cells, counts)``: points per cell."""
        return count_cells(self.cell)

    def object_counts(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ids, counts)``: points on each vehicle (ground and building returns excluded)."""
        h = self.hit[self.hit >= 0]
        return np.unique(h, return_counts=True)

    def select_cells(self, cells: np.ndarray) -> PointCloud:
        """The points lying in ``cells`` (what a member uploads for granted cells)."""
        return self.take(np.isin(self.cell, np.asarray(cells, dtype=np.int64)))

    def ground_xy(self) -> np.ndarray:
        """x-y of the ground returns (n, 2), m (anchors for detector false positives)."""
        return self.points[np.flatnonzero(self.hit == GROUND), :2]

    @staticmethod
    def concat(clouds: Sequence[PointCloud], grid_m: float | None = None) -> PointCloud:
        """Union of point clouds (early fusion; points from different sensors are distinct)."""
        if not clouds:
            g = 10.0 if grid_m is None else grid_m
            return PointCloud(np.empty((0, 3)), np.empty(0, np.int64), np.empty(0, np.int64), g,
                              np.empty((0, 2)))
        return PointCloud(np.concatenate([c.points for c in clouds]),
                          np.concatenate([c.hit for c in clouds]),
                          np.concatenate([c.cell for c in clouds]),
                          clouds[0].grid_m if grid_m is None else grid_m,
                          np.concatenate([c.sources() for c in clouds]))


@dataclass(frozen=True)
class LidarFrame(PointCloud):
    """One CAV's LiDAR frame: a :class:`PointCloud` plus the sensor's id and position
    ``origin`` (3,) (x, y, mount height) in m. A frame of :func:`scan_many` also holds its
    points per cell, counted with the scan."""

    sensor_id: int = -1
    origin: np.ndarray | None = None
    #: ``(cells, counts)`` of the scan (:meth:`with_counts`); not an init field, so
    #: ``dataclasses.replace`` (new points) starts without it instead of a stale tally
    counts: tuple[np.ndarray, np.ndarray] | None = field(default=None, init=False,
                                                         repr=False, compare=False)

    def with_counts(self, counts: tuple[np.ndarray, np.ndarray] | None) -> LidarFrame:
        """This frame holding ``counts`` (its points per cell, counted with the scan)."""
        object.__setattr__(self, "counts", counts)
        return self

    def cell_counts(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cells, counts)``: points per cell (counted with the scan when it was)."""
        return count_cells(self.cell) if self.counts is None else self.counts


@dataclass(frozen=True)
class BuildingEdges:
    """Edges of closed building polygons: start points ``a`` (E, 2) and vectors ``d`` (E, 2),
    m. Build once per map with :func:`building_edges` and pass to :func:`scan`."""

    a: np.ndarray
    d: np.ndarray

    def near(self, xy: np.ndarray, radius: float) -> BuildingEdges:
        """The edges passing within ``radius`` m of point ``xy`` (point-segment distance)."""
        if len(self.a) == 0:
            return self
        w = np.asarray(xy, dtype=float) - self.a
        dd = np.einsum("ij,ij->i", self.d, self.d)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.clip(np.einsum("ij,ij->i", w, self.d) / dd, 0.0, 1.0)
        u = np.where(dd > 0, u, 0.0)
        dist = np.hypot(*(w - u[:, None] * self.d).T)
        m = dist <= radius
        return BuildingEdges(self.a[m], self.d[m])


def visible_ids(clouds: Iterable[PointCloud]) -> np.ndarray:
    """Sorted ids of the vehicles with at least one point in any of ``clouds`` (OPV2V's
    labelling rule for ground truth): each cloud's vehicle ids marked in a table over the
    id range (compiled), or sorted when the ids are spread wider than the points."""
    parts = [np.ascontiguousarray(c.hit, dtype=np.int64) for c in clouds]
    ranges = [_id_range(p) for p in parts]
    ranges = [r for r in ranges if r[2] > 0]
    if not ranges:
        return np.zeros(0, dtype=np.int64)
    lo = min(r[0] for r in ranges)
    hi = max(r[1] for r in ranges)
    if hi - lo > 4 * sum(r[2] for r in ranges) + 1024:
        return np.unique(np.concatenate([p[p >= 0] for p in parts]))
    seen = np.zeros(int(hi - lo) + 1, dtype=np.bool_)
    for p in parts:
        _mark_ids(p, lo, seen)
    return np.flatnonzero(seen).astype(np.int64) + lo


@njit(cache=True)
def _id_range(hit):
    """Smallest and largest non-negative label of ``hit`` and how many there are."""
    lo = np.int64(9223372036854775807)
    hi = -1
    n = 0
    for h in hit:
        if h >= 0:
            lo = min(lo, h)
            hi = max(hi, h)
            n += 1
    return lo, hi, n


@njit(cache=True)
def _mark_ids(hit, lo, seen):
    """``seen[h - lo] = True`` for every non-negative label ``h``."""
    for h in hit:
        if h >= 0:
            seen[h - lo] = True


def building_edges(buildings: Sequence[np.ndarray] | BuildingEdges | None) -> BuildingEdges:
    """Edges of closed building polygons (each (k, 2) in m; a repeated closing vertex is
    allowed); a :class:`BuildingEdges` is returned unchanged."""
    if isinstance(buildings, BuildingEdges):
        return buildings
    a, d = [], []
    for poly in buildings or ():
        p = np.asarray(poly, dtype=float).reshape(-1, 2)
        if len(p) >= 2 and np.allclose(p[0], p[-1]):
            p = p[:-1]
        if len(p) < 2:
            continue
        a.append(p)
        d.append(np.roll(p, -1, axis=0) - p)
    if not a:
        return BuildingEdges(np.empty((0, 2)), np.empty((0, 2)))
    return BuildingEdges(np.concatenate(a), np.concatenate(d))


def ray_box_interval(origin: np.ndarray, directions: np.ndarray, cx: np.ndarray,
                     cy: np.ndarray, heading: np.ndarray, length: np.ndarray,
                     width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit distances of 2-D rays against rotated rectangles (slab method).

    ``origin`` (2,), ``directions`` (A, 2) unit vectors; boxes (n,). Returns ``t_in, t_out``
    (A, n) in m along the ray; a ray misses a box where ``t_in > t_out`` or ``t_out < 0``
    (both set to +inf there)."""
    c, s = np.cos(heading), np.sin(heading)
    ox, oy = origin[0] - cx, origin[1] - cy
    # ray origin in each box frame (n,); the directions are rotated per (ray, box) below
    u0 = c * ox + s * oy
    v0 = -s * ox + c * oy
    t_in = np.empty((len(directions), len(cx)))
    t_out = np.empty_like(t_in)
    _slab_intervals(np.ascontiguousarray(directions, dtype=float), c, s, u0, v0,
                    0.5 * length, 0.5 * width, t_in, t_out)
    return t_in, t_out


@njit(cache=True)
def _slab(u0: float, du: float, half: float) -> tuple[float, float]:
    """Interval of ``t`` where ``|u0 + t du| <= half`` (one slab); a ray parallel to the slab
    is inside it for all t (-inf, inf) or never (inf, -inf)."""
    if du == 0.0:
        if abs(u0) <= half:
            return -np.inf, np.inf
        return np.inf, -np.inf
    iu = 1.0 / du
    t1 = (-half - u0) * iu
    t2 = (half - u0) * iu
    return min(t1, t2), max(t1, t2)


@njit(cache=True)
def _slab_intervals(dirs, c, s, u0, v0, hl, hw, t_in, t_out):
    """Slab method of :func:`ray_box_interval` per (ray, box), compiled: the ray direction
    in the box frame ``du = d_x c + d_y s``, ``dv = -d_x s + d_y c``, the two slabs, their
    intersection; +inf for both bounds where the ray misses the box."""
    for a in range(dirs.shape[0]):
        dx = dirs[a, 0]
        dy = dirs[a, 1]
        for b in range(c.size):
            du = dx * c[b] + dy * s[b]
            dv = -dx * s[b] + dy * c[b]
            lo_u, hi_u = _slab(u0[b], du, hl[b])
            lo_v, hi_v = _slab(v0[b], dv, hw[b])
            lo = max(lo_u, lo_v)
            hi = min(hi_u, hi_v)
            if lo > hi or hi < 0.0:
                t_in[a, b] = np.inf
                t_out[a, b] = np.inf
            else:
                t_in[a, b] = lo
                t_out[a, b] = hi


def ray_segment_distance(origin: np.ndarray, directions: np.ndarray, seg_a: np.ndarray,
                         seg_d: np.ndarray) -> np.ndarray:
    """Distance along 2-D rays (A,) to segments ``a + u d``, ``u in [0, 1]`` (E,): (A, E) m,
    +inf where a ray misses a segment (parallel rays miss)."""
    if len(seg_a) == 0:
        return np.full((len(directions), 0), np.inf)
    rx, ry = directions[:, 0:1], directions[:, 1:2]
    wx, wy = seg_a[:, 0] - origin[0], seg_a[:, 1] - origin[1]
    den = rx * seg_d[:, 1] - ry * seg_d[:, 0]          # cross(r, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * seg_d[:, 1] - wy * seg_d[:, 0]) / den  # cross(w, d) / cross(r, d)
        u = (wx * ry - wy * rx) / den                    # cross(w, r) / cross(r, d)
    ok = (den != 0.0) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    return np.where(ok, t, np.inf)


def scan(sensor_index: int, boxes: Boxes,
         buildings: Sequence[np.ndarray] | BuildingEdges | None,
         cfg: PerceptionConfig, rng: np.random.Generator | None = None,
         geometry: LidarGeometry | None = None) -> LidarFrame:
    """One LiDAR frame of the vehicle in row ``sensor_index`` of ``boxes``.

    Geometry in the module docstring; ``buildings`` are closed polygons (k, 2) in m, or
    their :func:`building_edges` (precompute them once per map when scanning often).
    ``rng`` draws the azimuth phase (when ``cfg.lidar_random_phase``) and the random drop-off
    (``cfg.lidar_dropoff_rate``); without it the phase is 0 and nothing is dropped. Returns
    points in global coordinates."""
    return _scan(sensor_index, boxes, building_edges(buildings), cfg, rng,
                 geometry or LidarGeometry.from_config(cfg))


def _scan(sensor_index: int, boxes: Boxes, edges: BuildingEdges,
          cfg: PerceptionConfig, rng: np.random.Generator | None,
          geo: LidarGeometry) -> LidarFrame:
    """:func:`scan` with the building edges precomputed (shared by :func:`scan_all`).

    The trigonometry (azimuth directions, channel tangents and cosines, box headings) is
    numpy's; everything after it, from the culling of boxes and walls to the packed cells of
    the returns, runs in one compiled pass (:func:`_cast`) with the arithmetic of the array
    formulation in the module docstring, so a frame is the same to the bit."""
    h = float(geo.height_m)
    sx, sy = float(boxes.x[sensor_index]), float(boxes.y[sensor_index])
    phase = 0.0
    if rng is not None and cfg.lidar_random_phase:
        phase = float(rng.uniform(0.0, geo.dphi))
    phi = phase + geo.dphi * np.arange(geo.n_azimuth)
    shape = (len(geo.elevations_rad), geo.n_azimuth)
    if rng is not None and cfg.lidar_dropoff_rate > 0.0:
        kept = rng.random(shape) >= cfg.lidar_dropoff_rate
    else:
        kept = np.ones((1, 1), dtype=np.bool_)      # broadcast: nothing dropped
    tan_t, cos_t = geo.channel_trig
    c_hd, s_hd = boxes.heading_trig
    pts, lab, cell = _cast(
        phase, float(geo.dphi), np.cos(phi), np.sin(phi), tan_t, cos_t, h,
        float(geo.range_m),
        _f64(boxes.x), _f64(boxes.y), _f64(c_hd), _f64(s_hd),
        _f64(boxes.length), _f64(boxes.width), _f64(boxes.height),
        np.ascontiguousarray(boxes.ids, dtype=np.int64), int(sensor_index),
        _f64(edges.a).reshape(-1, 2), _f64(edges.d).reshape(-1, 2),
        float(cfg.building_height_m), kept, sx, sy, float(cfg.grid_m))
    src = np.empty((len(lab), 2))
    src[:, 0] = sx
    src[:, 1] = sy
    return LidarFrame(pts, lab, cell, cfg.grid_m, src,
                      sensor_id=int(boxes.ids[sensor_index]), origin=np.array([sx, sy, h]))


def _f64(a: np.ndarray) -> np.ndarray:
    """``a`` as a contiguous float64 array (no copy when it already is one)."""
    return np.ascontiguousarray(a, dtype=np.float64)


@njit(cache=True)
def _near_boxes(sx, sy, bx, by, length, width, sensor, t_max):
    """Rows of the boxes that can be reached within ``t_max`` m of the sensor at (sx, sy):
    centre distance minus half-diagonal ``<= t_max`` (the sensor's own row excluded)."""
    out = np.empty(bx.size, dtype=np.int64)
    n = 0
    for b in range(bx.size):
        half_diag = 0.5 * np.hypot(length[b], width[b])
        if b != sensor and np.hypot(bx[b] - sx, by[b] - sy) - half_diag <= t_max:
            out[n] = b
            n += 1
    return out[:n]


@njit(cache=True)
def _near_edges(sx, sy, seg_a, seg_d, radius):
    """Indices of the wall edges passing within ``radius`` m of (sx, sy) (point-segment
    distance, :meth:`BuildingEdges.near`'s arithmetic)."""
    out = np.empty(seg_a.shape[0], dtype=np.int64)
    n = 0
    for e in range(seg_a.shape[0]):
        w0 = sx - seg_a[e, 0]
        w1 = sy - seg_a[e, 1]
        d0 = seg_d[e, 0]
        d1 = seg_d[e, 1]
        dd = d0 * d0 + d1 * d1
        u = 0.0
        if dd > 0:
            u = min(max((w0 * d0 + w1 * d1) / dd, 0.0), 1.0)
        if np.hypot(w0 - u * d0, w1 - u * d1) <= radius:
            out[n] = e
            n += 1
    return out[:n]


@njit(cache=True)
def _wall_distance(ox, oy, rx, ry, seg_a, seg_d, near):
    """Distance along the 2-D ray ``o + t r`` to its first crossing of the edges ``near``
    (:func:`ray_segment_distance`'s arithmetic), +inf when it crosses none."""
    best = np.inf
    for k in range(near.size):
        e = near[k]
        d0 = seg_d[e, 0]
        d1 = seg_d[e, 1]
        den = rx * d1 - ry * d0
        if den == 0.0:
            continue
        wx = seg_a[e, 0] - ox
        wy = seg_a[e, 1] - oy
        t = (wx * d1 - wy * d0) / den
        u = (wx * ry - wy * rx) / den
        if t >= 0.0 and u >= 0.0 and u <= 1.0 and t < best:
            best = t
    return best


@njit(cache=True)
def _ray_box(ox, oy, dx, dy, bx, by, c, s, hl, hw, b):
    """Entry and exit distance of the 2-D ray from (ox, oy) along (dx, dy) through box ``b``
    (slab method of :func:`ray_box_interval`, same arithmetic); entry +inf where the ray
    misses the box or starts inside it (the sensor within overlapping data)."""
    ux = ox - bx[b]
    uy = oy - by[b]
    u0 = c[b] * ux + s[b] * uy
    v0 = -s[b] * ux + c[b] * uy
    du = dx * c[b] + dy * s[b]
    dv = -dx * s[b] + dy * c[b]
    lo_u, hi_u = _slab(u0, du, 0.5 * hl[b])
    lo_v, hi_v = _slab(v0, dv, 0.5 * hw[b])
    lo = max(lo_u, lo_v)
    hi = min(hi_u, hi_v)
    if lo > hi or hi < 0.0:
        return np.inf, np.inf
    return (np.inf if lo < 0.0 else lo), hi


@njit(cache=True)
def _azimuth_span(ox, oy, bx, by, half_diag, phase, dphi, n_az):
    """First and last azimuth index (unwrapped, ``last - first < n_az``) of the rays that can
    meet a box of circumscribed radius ``half_diag`` centred (bx, by): those within the
    circle's angular half-width of its bearing, widened by a margin far above rounding
    (every other ray misses the circle, hence the box, by more than 1e-5 m); all rays when
    the sensor is at the circle."""
    d = np.hypot(bx - ox, by - oy)
    if d <= half_diag * (1.0 + 1e-6) + 1e-6:
        return 0, n_az - 1
    half = np.arcsin(half_diag / d) + 1e-6
    bearing = np.arctan2(by - oy, bx - ox)
    first = int(np.floor((bearing - half - phase) / dphi)) - 1
    last = int(np.ceil((bearing + half - phase) / dphi)) + 1
    if last - first >= n_az:
        return 0, n_az - 1
    return first, last


@njit(cache=True)
def _box_contacts(a, k, ti, to, tan_t, h, heights, ids, rows, t_in, t_obj, id_obj):
    """Per channel, whether the beam of azimuth ``a`` first meets box ``rows[k]`` (entry
    ``ti``, exit ``to`` along its ray) nearer than the boxes before it, into column ``a`` of
    ``t_obj`` / ``id_obj`` (C, A) (module doc: the side face at ``t_in`` when ``0 <= z(t_in)
    <= h_k``, else the roof at ``t_roof = (h_k - h) / tan(theta)`` for a downward beam, when
    ``t_roof <= t_out``). Among equal distances the box entered first wins (``t_in`` (A, n)
    the entries of the boxes before ``k``). Only the channels :func:`_channel_span` leaves
    can meet the box; the others are not visited."""
    hk = heights[rows[k]]
    c0, c1 = _channel_span(tan_t, ti, to, h, hk)
    for ch in range(c0, c1):
        tt = tan_t[ch]
        z_in = h + tt * ti
        if z_in >= 0.0 and z_in <= hk:
            cand = ti
        elif z_in > hk and tt < 0.0 and (hk - h) / tt <= to:
            cand = (hk - h) / tt
        else:
            continue
        best = t_obj[ch, a]
        if cand < best or (cand == best and ti < _entry_in_row(t_in, a, id_obj[ch, a], ids,
                                                               rows)):
            t_obj[ch, a] = cand
            id_obj[ch, a] = ids[rows[k]]


@njit(cache=True)
def _channel_span(tan_t, ti, to, h, hk):
    """Channels ``c0 .. c1 - 1`` of the descending tangents ``tan_t`` that can meet a box of
    height ``hk`` entered at ``ti > 0`` and left at ``to`` (m): a side hit needs ``-h / ti
    <= tan <= (hk - h) / ti``, a roof hit (``hk < h``) ``tan <= (hk - h) / to``; the bounds
    are widened by a margin far above rounding, so every channel outside them fails
    :func:`_box_contacts`' exact tests. All channels when the entry is at the sensor or the
    tangents are not descending."""
    n = tan_t.size
    if not ti > 1e-6 or n < 2 or tan_t[0] < tan_t[n - 1]:
        return 0, n
    lo = -h / ti
    hi = (hk - h) / to if hk < h else (hk - h) / ti
    lo -= 1e-6 * (1.0 + abs(lo))
    hi += 1e-6 * (1.0 + abs(hi))
    c0 = 0                      # first channel with tan <= hi
    c1 = n                      # one past the last channel with tan >= lo
    a, b = 0, n
    while a < b:
        m = (a + b) // 2
        if tan_t[m] <= hi:
            b = m
        else:
            a = m + 1
    c0 = a
    a, b = c0, n
    while a < b:
        m = (a + b) // 2
        if tan_t[m] >= lo:
            a = m + 1
        else:
            b = m
    c1 = a
    return c0, c1


@njit(cache=True)
def _entry_in_row(t_in, a, box_id, ids, rows):
    """Entry distance along ray ``a`` of the first box ``rows[k]`` whose id is ``box_id``
    (tie-breaks)."""
    for k in range(rows.size):
        if ids[rows[k]] == box_id:
            return t_in[a, k]
    return np.inf


@njit(cache=True)
def _cast(phase, dphi, cos_p, sin_p, tan_t, cos_t, h, range_m, bx, by, c, s, length, width,
          heights, ids, sensor, seg_a, seg_d, bld_h, kept, sx, sy, cell_m):
    """One frame (module docstring) of the sensor in box row ``sensor`` at (sx, sy), mount
    height ``h``: beams ``(channel, azimuth)`` with azimuth cosines / sines (A,) and channel
    tangents / cosines (C,); ``kept`` (C, A) or (1, 1) the returns not dropped. Returns the
    points (n, 3), hit labels (n,) and packed cells (n,) of the valid returns in
    (channel, azimuth) order. Azimuth ``a`` is ``phase + a dphi`` (rad)."""
    n_beam = tan_t.size * cos_p.size
    pts = np.empty((n_beam, 3))
    lab = np.empty(n_beam, dtype=np.int64)
    cell = np.empty(n_beam, dtype=np.int64)
    t_obj = np.empty((tan_t.size, cos_p.size))
    id_obj = np.empty((tan_t.size, cos_p.size), dtype=np.int64)
    n = _cast_into(phase, dphi, cos_p, sin_p, tan_t, cos_t, h, range_m, bx, by, c, s, length,
                   width, heights, ids, sensor, seg_a, seg_d, bld_h, kept, sx, sy, cell_m,
                   pts, lab, cell, 0, t_obj, id_obj, np.empty(cos_p.size * bx.size))
    return pts[:n], lab[:n], cell[:n]


@njit(cache=True)
def _cast_into(phase, dphi, cos_p, sin_p, tan_t, cos_t, h, range_m, bx, by, c, s, length,
               width, heights, ids, sensor, seg_a, seg_d, bld_h, kept, sx, sy, cell_m, pts,
               lab, cell, n0, t_obj, id_obj, t_in_buf):
    """:func:`_cast` writing the returns into ``pts, lab, cell`` from row ``n0`` on
    (returns the row after the last), with scratch ``t_obj``, ``id_obj`` (C, A) and
    ``t_in_buf`` (A x boxes) supplied (a cycle's frames reuse them)."""
    n_az = cos_p.size
    rows = _near_boxes(sx, sy, bx, by, length, width, sensor, range_m)
    near = _near_edges(sx, sy, seg_a, seg_d, range_m)
    t_obj[:] = np.inf
    id_obj[:] = GROUND
    # box-major: each box meets only the rays of its angular span; for a given beam the boxes
    # still come in row order, as the tie-break needs
    t_in = t_in_buf[:n_az * rows.size].reshape(n_az, rows.size)
    t_in[:] = np.inf
    for k in range(rows.size):
        b = rows[k]
        half_diag = 0.5 * np.hypot(length[b], width[b])
        first, last = _azimuth_span(sx, sy, bx[b], by[b], half_diag, phase, dphi, n_az)
        for q in range(first, last + 1):
            a = q % n_az
            ti, to = _ray_box(sx, sy, cos_p[a], sin_p[a], bx, by, c, s, length, width, b)
            if not np.isfinite(ti):
                continue
            t_in[a, k] = ti
            _box_contacts(a, k, ti, to, tan_t, h, heights, ids, rows, t_in, t_obj, id_obj)
    t_wall = np.full(n_az, np.inf)
    if near.size:
        for a in range(n_az):
            t_wall[a] = _wall_distance(sx, sy, cos_p[a], sin_p[a], seg_a, seg_d, near)
    return _returns_into(t_obj, id_obj, t_wall, cos_p, sin_p, tan_t, cos_t, h, range_m,
                         bld_h, kept, sx, sy, cell_m, pts, lab, cell, n0)


@njit(cache=True)
def _returns_into(t_obj, id_obj, t_wall, cos_p, sin_p, tan_t, cos_t, h, range_m, bld_h,
                  kept, sx, sy, cell_m, pts, lab, cell, n0):
    """The nearest of box, wall and ground contact per beam, the valid returns (in range,
    not dropped) as points, labels and packed cells (:mod:`.grid`'s packing) into rows
    ``n0, n0 + 1, ...`` of ``pts, lab, cell``, in one pass over the beams; returns the row
    after the last."""
    n_ch, n_az = t_obj.shape
    per_beam = kept.shape[0] > 1
    n = n0
    for ch in range(n_ch):
        tt = tan_t[ch]
        t_gnd = -h / tt if tt < 0.0 else np.inf
        for a in range(n_az):
            tw = t_wall[a]
            z_b = h + tt * tw
            t_bld = tw if (z_b >= 0.0 and z_b <= bld_h) else np.inf
            to = t_obj[ch, a]
            t = min(min(to, t_bld), t_gnd)
            if not (np.isfinite(t) and t / cos_t[ch] <= range_m):
                continue
            if per_beam and not kept[ch, a]:
                continue
            if to <= min(t_bld, t_gnd):
                lb = id_obj[ch, a]
            elif t_bld <= t_gnd:
                lb = BUILDING
            else:
                lb = GROUND
            px = sx + t * cos_p[a]
            py = sy + t * sin_p[a]
            pts[n, 0] = px
            pts[n, 1] = py
            pts[n, 2] = 0.0 if lb == GROUND else h + tt * t
            lab[n] = lb
            cell[n] = (np.int64(np.floor(px / cell_m)) * _IX_MUL
                       + (np.int64(np.floor(py / cell_m)) + _IY_OFF))
            n += 1
    return n


def scan_all(cav_indices: Sequence[int] | np.ndarray, boxes: Boxes,
             buildings: Sequence[np.ndarray] | BuildingEdges | None, cfg: PerceptionConfig,
             rng: np.random.Generator | None = None) -> list[LidarFrame]:
    """Frames of every CAV in ``cav_indices`` (rows of ``boxes``), in that order."""
    return scan_many(cav_indices, boxes, buildings, cfg, rng)


def scan_many(cav_indices: Sequence[int] | np.ndarray, boxes: Boxes,
              buildings: Sequence[np.ndarray] | BuildingEdges | None, cfg: PerceptionConfig,
              rng: np.random.Generator | None = None,
              geometry: LidarGeometry | None = None,
              buffers: ScanBuffers | None = None) -> list[LidarFrame]:
    """:func:`scan` of every CAV in ``cav_indices`` (rows of ``boxes``) at once, frames in
    that order and equal to :func:`scan`'s to the bit: the draws per CAV in its order (phase,
    then drop-off), the azimuth trigonometry for all CAVs in one numpy call, then one
    compiled call casting every frame, setting its points' sensor position and counting its
    points per cell (the frames' arrays are views of that call's buffers: new ones, or a
    free set of ``buffers``, a run's pool)."""
    geo = geometry or LidarGeometry.from_config(cfg)
    edges = building_edges(buildings)
    rows = np.asarray(cav_indices, dtype=np.int64).reshape(-1)
    k, n_az, n_ch = len(rows), geo.n_azimuth, len(geo.elevations_rad)
    phase = np.zeros(k)
    per_beam = rng is not None and cfg.lidar_dropoff_rate > 0.0
    kept = np.ones((k, n_ch, n_az) if per_beam else (k, 1, 1), dtype=np.bool_)
    for q in range(k):
        if rng is not None and cfg.lidar_random_phase:
            phase[q] = float(rng.uniform(0.0, geo.dphi))
        if per_beam:
            assert rng is not None
            kept[q] = rng.random((n_ch, n_az)) >= cfg.lidar_dropoff_rate
    phi = phase[:, None] + (geo.dphi * np.arange(n_az))[None, :]
    tan_t, cos_t = geo.channel_trig
    c_hd, s_hd = boxes.heading_trig
    h = float(geo.height_m)
    n_rows = k * n_ch * n_az
    bufs = buffers.take(n_rows) if buffers is not None else ScanBuffers.new_set(n_rows)
    pts, lab, cell, cells, counts, src = bufs
    off, c_off = _cast_many(
        rows, phase, float(geo.dphi), np.cos(phi), np.sin(phi), tan_t, cos_t, h,
        float(geo.range_m), _f64(boxes.x), _f64(boxes.y), _f64(c_hd), _f64(s_hd),
        _f64(boxes.length), _f64(boxes.width), _f64(boxes.height),
        np.ascontiguousarray(boxes.ids, dtype=np.int64), _f64(edges.a).reshape(-1, 2),
        _f64(edges.d).reshape(-1, 2), float(cfg.building_height_m), kept,
        float(cfg.grid_m), pts, lab, cell, cells, counts, src)
    bounds = off.tolist()
    c_bounds = c_off.tolist()
    frames = []
    for q, r in enumerate(rows.tolist()):
        a, z = bounds[q], bounds[q + 1]
        sx, sy = float(boxes.x[r]), float(boxes.y[r])
        ca, cz = c_bounds[q], c_bounds[q + 1]
        tally = (cells[ca:cz], counts[ca:cz]) if cz >= ca else None
        frames.append(LidarFrame(pts[a:z], lab[a:z], cell[a:z], cfg.grid_m, src[a:z],
                                 sensor_id=int(boxes.ids[r]), origin=np.array([sx, sy, h])
                                 ).with_counts(tally))
    return frames


class ScanBuffers:
    """A run's pool of :func:`scan_many` output buffers: the frames of a cycle are views of
    one set of six flat arrays (points, labels, cells, per-cell tallies, sensor positions);
    a set is handed out again once nothing outside the pool refers to any of its arrays
    (every frame, tally and slice of that cycle dropped: a view holds its base array), so
    the scans of a run write into memory already mapped instead of fresh pages each cycle
    (new buffers' page faults were about half of a scan's CPU time). A set in use is
    never written. At most ``keep`` sets are kept; when none is free a new one is made
    (pooled while there is room, else a plain new set)."""

    def __init__(self, keep: int = 4) -> None:
        self.keep = int(keep)
        self._sets: list[tuple[np.ndarray, ...]] = []
        #: references to an array of a set that nothing else holds, as :meth:`_refs` counts
        #: them (the pool's tuple, the loop name, the call's argument: measured once)
        probe = self.new_set(0)
        self._sets.append(probe)
        self._idle_refs = self._refs(probe)
        self._sets.clear()

    @staticmethod
    def new_set(n_rows: int) -> tuple[np.ndarray, ...]:
        """Buffers for ``n_rows`` beams: points (n, 3), labels, cells, tally cells, tally
        counts (n,) int64 and sensor x-y (n, 2)."""
        n = max(0, int(n_rows))
        return (np.empty((n, 3)), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64),
                np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64), np.empty((n, 2)))

    @staticmethod
    def _refs(bufs: tuple[np.ndarray, ...]) -> int:
        """The largest reference count among the arrays of ``bufs``."""
        most = 0
        for a in bufs:
            most = max(most, sys.getrefcount(a))
        return most

    def take(self, n_rows: int) -> tuple[np.ndarray, ...]:
        """A set of at least ``n_rows`` beams that nothing refers to (a free pooled one, else
        a new one)."""
        for q, bufs in enumerate(self._sets):
            if self._refs(bufs) <= self._idle_refs:
                if len(bufs[1]) >= n_rows:
                    return bufs
                del self._sets[q]  # free but too small: make room for a larger one
                break
        # headroom: the CAV count changes by a few between cycles
        bufs = self.new_set(n_rows + n_rows // 4)
        if len(self._sets) < self.keep:
            self._sets.append(bufs)
        return bufs


@njit(cache=True)
def _cast_many(rows, phase, dphi, cos_p, sin_p, tan_t, cos_t, h, range_m, bx, by, c, s,
               length, width, heights, ids, seg_a, seg_d, bld_h, kept, cell_m, pts, lab,
               cell, cells, counts, src):
    """:func:`_cast` of the sensors in box rows ``rows`` (azimuth cosines / sines (K, A),
    ``kept`` (K, C, A) or (K, 1, 1)), the frames one after another in the flat buffers
    ``pts``, ``lab``, ``cell`` (at least K C A rows) with each point's sensor x-y in ``src``,
    and each frame's points per cell (:func:`~.grid.count_cells`' table, in id order)
    likewise in ``cells``, ``counts``; returns the offsets (K + 1,) of both. A frame whose
    cells spread too wide for the table gets the tally offsets ``(m + 1, m)`` (its cells are
    counted when asked for)."""
    k = rows.size
    off = np.zeros(k + 1, dtype=np.int64)
    c_off = np.zeros(k + 1, dtype=np.int64)
    t_obj = np.empty((tan_t.size, cos_p.shape[1]))
    id_obj = np.empty((tan_t.size, cos_p.shape[1]), dtype=np.int64)
    t_in_buf = np.empty(cos_p.shape[1] * bx.size)
    n = 0
    m = 0
    for q in range(k):
        b = rows[q]
        n0 = n
        n = _cast_into(phase[q], dphi, cos_p[q], sin_p[q], tan_t, cos_t, h, range_m, bx, by,
                       c, s, length, width, heights, ids, b, seg_a, seg_d, bld_h, kept[q],
                       bx[b], by[b], cell_m, pts, lab, cell, n, t_obj, id_obj, t_in_buf)
        for p in range(n0, n):
            src[p, 0] = bx[b]
            src[p, 1] = by[b]
        z = n - n0
        cl = cell[n0:n]
        off[q + 1] = n
        c_off[q] = m
        if z > 0:
            ix0, ix1, iy0, iy1 = _window_bounds(cl)
            nx, ny = ix1 - ix0 + 1, iy1 - iy0 + 1
            if nx * ny <= 4 * z + 1024:
                u, cnt = _table_counts(cl, ix0, iy0, nx, ny)
                cells[m:m + u.size] = u
                counts[m:m + u.size] = cnt
                m += u.size
            else:
                c_off[q] = m + 1        # marks "not counted" (cz < ca below)
        c_off[q + 1] = m
    return off, c_off


def _place_on_segment(length: np.ndarray, start: float, span: float,
                      rng: np.random.Generator, gap_m: float = 1.0) -> np.ndarray:
    """Centres of vehicles of ``length`` (k,) placed in random order along ``[start,
    start + span]`` without overlap (bumper gap ``gap_m``), the free space split uniformly
    (sorted uniform order statistics)."""
    need = length + gap_m
    free = span - need.sum()
    if free < 0:
        raise ValueError("too many vehicles for the street length")
    order = rng.permutation(len(length))
    gaps = np.sort(rng.uniform(0.0, free, len(length)))
    starts = start + gaps + np.concatenate([[0.0], np.cumsum(need[order])[:-1]])
    out = np.empty(len(length))
    out[order] = starts + 0.5 * length[order]
    return out


def random_urban_boxes(n_vehicles: int, rng: np.random.Generator, n_cav: int = 0,
                       half_extent_m: float = 150.0, lane_width_m: float = 3.5,
                       lanes_per_direction: int = 2, truck_share: float = 0.1) -> Boxes:
    """A random vehicle layout on two crossing streets (a ``+`` intersection at the origin).

    Streets run along x and y over ``[-half_extent_m, half_extent_m]`` with
    ``lanes_per_direction`` lanes each way; the junction box is kept free. Vehicles are
    placed uniformly along the lanes without overlap (bumper gap 1 m). Cars are
    4.5 x 1.8 x 1.5 m (the mobility defaults), a ``truck_share`` of vehicles are
    8.0 x 2.5 x 3.2 m trucks; the first ``n_cav`` vehicles are CAVs. Used by the benchmark and
    the calibration."""
    lanes = []
    for axis in (0, 1):
        for side in (-1, 1):
            for k in range(lanes_per_direction):
                off = side * (k + 0.5) * lane_width_m
                heading = (0.0 if side < 0 else np.pi) + axis * np.pi / 2
                lanes.append((axis, off, heading))
    lane = rng.integers(0, len(lanes), n_vehicles)
    truck = rng.random(n_vehicles) < truck_share
    length = np.where(truck, 8.0, 4.5)
    width = np.where(truck, 2.5, 1.8)
    height = np.where(truck, 3.2, 1.5)
    jb = lanes_per_direction * lane_width_m + 1.0          # half-size of the junction box
    span = half_extent_m - jb
    half = rng.integers(0, 2, n_vehicles)                  # which side of the junction
    pos = np.empty(n_vehicles)
    for li in range(len(lanes)):
        for hs in (0, 1):
            m = np.flatnonzero((lane == li) & (half == hs))
            if len(m):
                p = _place_on_segment(length[m], jb, span, rng)
                pos[m] = p if hs else -p
    on_x = np.array([a == 0 for a, _, _ in lanes])[lane]
    lateral = np.array([o for _, o, _ in lanes])[lane]
    hd = np.array([h for _, _, h in lanes])[lane]
    x = np.where(on_x, pos, lateral)
    y = np.where(on_x, lateral, pos)
    ids = np.arange(n_vehicles, dtype=np.int64)
    return Boxes.from_arrays(ids, x, y, hd, length, width, height, ids < n_cav)


def corner_buildings(setback_m: float = 12.0, size_m: float = 60.0) -> list[np.ndarray]:
    """Four square building blocks at the corners of the ``+`` intersection of
    :func:`random_urban_boxes` (``setback_m`` from the street axes, side ``size_m``)."""
    out = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            x0, x1 = sorted((sx * setback_m, sx * (setback_m + size_m)))
            y0, y1 = sorted((sy * setback_m, sy * (setback_m + size_m)))
            out.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    return out


def bench_lidar(n_vehicles: int = 100, n_cav: int = 20, repeats: int = 20,
                seed: int = 0, cfg: PerceptionConfig | None = None,
                buildings: bool = True) -> dict[str, float]:
    """Wall and CPU time of :func:`scan_all` for ``n_cav`` CAVs among ``n_vehicles`` on the
    crossing streets of :func:`random_urban_boxes` (with corner buildings). Returns
    milliseconds per frame (wall mean and min, CPU mean over ``repeats``) and the mean points
    per CAV."""
    cfg = cfg or PerceptionConfig()
    rng = np.random.default_rng(seed)
    bld = corner_buildings() if buildings else None
    times, cpu, pts = [], [], []
    for _ in range(repeats):
        boxes = random_urban_boxes(n_vehicles, rng, n_cav=n_cav)
        cav = np.flatnonzero(boxes.is_cav)
        t0, c0 = time.perf_counter(), time.process_time()
        frames = scan_all(cav, boxes, bld, cfg, rng)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        pts.append(np.mean([len(f) for f in frames]))
    t = np.array(times) * 1e3
    return {"frame_ms_mean": float(t.mean()), "frame_ms_min": float(t.min()),
            "frame_cpu_ms_mean": float(1e3 * np.mean(cpu)),
            "points_per_cav": float(np.mean(pts)), "n_vehicles": float(n_vehicles),
            "n_cav": float(n_cav)}
