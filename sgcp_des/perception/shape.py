"""What the points on each object reveal of its box: faces, outline coverage, viewpoints.

Pure geometry on a point set (one sensor's frame or a fused cloud) and the true boxes; used by
the geometry-aware surrogate detector (:mod:`sgcp_des.perception.detector`). For a vehicle
``k`` with true centre ``c``, heading ``psi``, length ``L`` and width ``W``, every point on it
is expressed in the box frame, ``u`` along the heading and ``v`` across it (m):

* **coverage** ``cov_u = (max u - min u) / L`` and ``cov_v = (max v - min v) / W`` in [0, 1]:
  how much of the outline's extent along each axis the points span. One long side seen head-on
  spans the length but not the width (``cov_v ~ 0``); an L-shape (side + end) spans both; roof
  returns of a near sensor also span the width.
* **faces**: how many of the four vertical faces carry a point (a side return lies on the
  outline, ``|u| = L/2`` or ``|v| = W/2`` within ``tol``; roof returns lie inside).
* **viewpoint spread** ``s = 1 - |mean_j e_j|`` over the *distinct* sensors ``j`` whose points
  hit the object, ``e_j`` the unit vector from the box centre to sensor ``j`` (the circular
  variance of the viewing directions): 0 for one sensor, 1 - cos(delta/2) for two sensors
  ``delta`` apart, 1 for two opposite sensors.
* **range**: the distance from the box centre to the nearest sensor that hit it, m.

Points whose sensor is unknown (NaN origin) count for coverage and faces, not for the
viewpoints; an object with no known sensor has spread 0 and range NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .grid import Boxes
from .lidar import PointCloud, _f64

#: distance within which a return counts as lying on a face of the box, m
FACE_TOL_M = 0.05


@dataclass(frozen=True)
class ObjectGeometry:
    """Per-object features of a point set, one row per vehicle with points (``ids`` sorted):
    ``n`` points, ``cov_u``/``cov_v`` outline coverage along length / width, ``faces`` (0-4),
    ``spread`` viewpoint circular variance in [0, 1], ``range_m``, ``n_views`` distinct
    sensors."""

    ids: np.ndarray
    n: np.ndarray
    cov_u: np.ndarray
    cov_v: np.ndarray
    faces: np.ndarray
    spread: np.ndarray
    range_m: np.ndarray
    n_views: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def coverage(self) -> np.ndarray:
        """Outline coverage ``(cov_u + cov_v) / 2`` in [0, 1]."""
        return 0.5 * (self.cov_u + self.cov_v)


def _empty() -> ObjectGeometry:
    z = np.zeros(0)
    zi = np.zeros(0, dtype=np.int64)
    return ObjectGeometry(zi, zi, z, z, zi, z, z, zi)


def viewpoint_spread(obj: np.ndarray, bearing_xy: np.ndarray, n_obj: int) -> np.ndarray:
    """``1 - |mean unit vector|`` per object over its distinct viewing directions.

    ``obj`` (m,) object index in [0, n_obj) of each distinct (object, sensor) pair,
    ``bearing_xy`` (m, 2) unit vectors from the object to that sensor. Objects without any
    pair get 0."""
    cnt = np.bincount(obj, minlength=n_obj).astype(float)
    sx = np.bincount(obj, weights=bearing_xy[:, 0], minlength=n_obj)
    sy = np.bincount(obj, weights=bearing_xy[:, 1], minlength=n_obj)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.hypot(sx, sy) / cnt
    return np.where(cnt > 0, np.clip(1.0 - r, 0.0, 1.0), 0.0)


@njit(cache=True)
def _point_objects(hit, sid):
    """Per point, its rank in the sorted truth ids ``sid`` (-1: ground, building or an id
    absent from the truth), and per rank whether any point is on it."""
    rank = np.full(hit.size, -1, dtype=np.int64)
    present = np.zeros(sid.size, dtype=np.bool_)
    for p in range(hit.size):
        h = hit[p]
        if h < 0:
            continue
        r = np.searchsorted(sid, h)
        if r < sid.size and sid[r] == h:
            rank[p] = r
            present[r] = True
    return rank, present


@njit(cache=True)
def _group_extents(points, obj, row, tx, ty, tc, ts, tl, tw, k, tol_m):
    """Per object ``g`` of the points ``obj == g`` (truth row ``row[g]``, centre ``tx, ty``,
    heading cosine / sine ``tc, ts``, length ``tl``, width ``tw``): count, span of ``u`` and
    of ``v`` (m, in the box frame) and the number of faces carrying a point (``u >= L/2 -
    tol``, ``u <= -L/2 + tol``, the same across with ``W``), in one pass over the points."""
    n = np.zeros(k, dtype=np.int64)
    hi_u = np.full(k, -np.inf)
    lo_u = np.full(k, np.inf)
    hi_v = np.full(k, -np.inf)
    lo_v = np.full(k, np.inf)
    face = np.zeros((k, 4), dtype=np.bool_)
    for p in range(obj.size):
        g = obj[p]
        if g < 0:
            continue
        b = row[g]
        dx = points[p, 0] - tx[b]
        dy = points[p, 1] - ty[b]
        u = tc[b] * dx + ts[b] * dy
        v = -ts[b] * dx + tc[b] * dy
        n[g] += 1
        hi_u[g] = max(hi_u[g], u)
        lo_u[g] = min(lo_u[g], u)
        hi_v[g] = max(hi_v[g], v)
        lo_v[g] = min(lo_v[g], v)
        hl = 0.5 * tl[b]
        hw = 0.5 * tw[b]
        if u >= hl - tol_m:
            face[g, 0] = True
        if u <= -hl + tol_m:
            face[g, 1] = True
        if v >= hw - tol_m:
            face[g, 2] = True
        if v <= -hw + tol_m:
            face[g, 3] = True
    faces = np.zeros(k, dtype=np.int64)
    for g in range(k):
        for f in range(4):
            faces[g] += face[g, f]
    return n, hi_u - lo_u, hi_v - lo_v, faces


@njit(cache=True)
def _sensor_runs(obj, src):
    """The points on an object with a known sensor, in order, as runs of equal sensor x-y:
    the point index of each run head and each point's run (-1 for the other points)."""
    run = np.full(obj.size, -1, dtype=np.int64)
    heads = np.empty(obj.size, dtype=np.int64)
    n_run = 0
    last = -1
    for p in range(obj.size):
        if obj[p] < 0 or not (np.isfinite(src[p, 0]) and np.isfinite(src[p, 1])):
            continue
        if last < 0 or src[p, 0] != src[last, 0] or src[p, 1] != src[last, 1]:
            heads[n_run] = p
            n_run += 1
        run[p] = n_run - 1
        last = p
    return heads[:n_run], run


@njit(cache=True)
def _object_sensor_pairs(obj, run, run_sensor, k, n_src):
    """Distinct (object, sensor) pairs of the points, sorted by object then sensor rank:
    ``(obj, sensor)`` arrays (``run_sensor`` the sensor rank of each run)."""
    seen = np.zeros((k, n_src), dtype=np.bool_)
    for p in range(obj.size):
        if run[p] >= 0:
            seen[obj[p], run_sensor[run[p]]] = True
    m = 0
    for g in range(k):
        for j in range(n_src):
            m += seen[g, j]
    po = np.empty(m, dtype=np.int64)
    ps = np.empty(m, dtype=np.int64)
    q = 0
    for g in range(k):
        for j in range(n_src):
            if seen[g, j]:
                po[q] = g
                ps[q] = j
                q += 1
    return po, ps


def _object_rows(hit: np.ndarray, truth: Boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the points' hit labels: ``(obj, ids, row)`` with ``obj`` each point's object index
    (-1 for points on no vehicle of ``truth``), ``ids`` the sorted distinct vehicle ids with
    points and ``row`` the truth row of each (through the sorted truth ids: a count over the
    ~100 vehicles instead of a sort of every point)."""
    order = np.argsort(truth.ids, kind="stable")
    sid = np.ascontiguousarray(truth.ids[order], dtype=np.int64)
    if len(sid) == 0:
        z = np.zeros(0, dtype=np.int64)
        return np.full(len(hit), -1, dtype=np.int64), z, z
    rank, present = _point_objects(np.ascontiguousarray(hit, dtype=np.int64), sid)
    slot = np.cumsum(present) - 1
    ranks = np.flatnonzero(present)
    obj = np.where(rank >= 0, slot[rank], -1)
    return obj, sid[ranks], order[ranks]


def _unique_rows(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(xy, axis=0, return_inverse=True)`` of finite (n, 2) rows, by a lexsort
    (rows sorted by x, then y)."""
    order = np.lexsort((xy[:, 1], xy[:, 0]))
    srt = xy[order]
    new = np.ones(len(srt), dtype=bool)
    new[1:] = (srt[1:, 0] != srt[:-1, 0]) | (srt[1:, 1] != srt[:-1, 1])
    inv = np.empty(len(xy), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    return srt[new], inv


def _view_pairs(obj: np.ndarray, src: np.ndarray, k: int,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct (object, sensor x-y rounded to 1 mm) pairs of the points on an object with a
    known sensor, sorted by object then sensor x, y: ``(obj, sensor_x, sensor_y)``. A cloud
    holds each sensor's points as runs, so the sensors are found among the run heads."""
    heads, run = _sensor_runs(obj, src)
    sensors, run_sensor = _unique_rows(np.round(src[heads], 3))
    po, ps = _object_sensor_pairs(obj, run, run_sensor, k, len(sensors))
    return po, sensors[ps, 0], sensors[ps, 1]


def object_geometry(cloud: PointCloud, truth: Boxes, tol_m: float = FACE_TOL_M,
                    ) -> ObjectGeometry:
    """:class:`ObjectGeometry` of every vehicle of ``truth`` with points in ``cloud``
    (definitions in the module docstring; hits on ids absent from ``truth`` are ignored).
    The per-point passes run compiled; the box frame uses numpy's cosines and sines of the
    headings, so the features equal the array formulation's to the bit."""
    obj, ids, row = _object_rows(cloud.hit, truth)
    k = len(ids)
    if k == 0:
        return _empty()
    pts = np.ascontiguousarray(cloud.points, dtype=np.float64)
    n, span_u, span_v, faces = _group_extents(
        pts, obj, row, _f64(truth.x), _f64(truth.y), np.cos(truth.heading),
        np.sin(truth.heading), _f64(truth.length), _f64(truth.width), k, float(tol_m))
    length, width = truth.length[row], truth.width[row]
    cov_u = np.clip(span_u / length, 0.0, 1.0)
    cov_v = np.clip(span_v / width, 0.0, 1.0)

    spread = np.zeros(k)
    rng_m = np.full(k, np.nan)
    n_views = np.zeros(k, dtype=np.int64)
    if cloud.src_xy is not None:
        # distinct (object, sensor position) pairs: one viewing direction per sensor
        pobj, sx, sy = _view_pairs(obj, np.ascontiguousarray(cloud.src_xy, dtype=np.float64),
                                   k)
        if len(pobj):
            spread, n_views, rng_m = _view_features(pobj, sx, sy, truth.x[row],
                                                    truth.y[row], k)
    return ObjectGeometry(ids, n, cov_u, cov_v, faces, spread, rng_m, n_views)


def _view_features(pobj: np.ndarray, sx: np.ndarray, sy: np.ndarray, cx: np.ndarray,
                   cy: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Viewpoint spread, distinct sensors and range (m) per object from its (object, sensor
    x-y) pairs; objects centred ``cx, cy``."""
    bx = sx - cx[pobj]
    by = sy - cy[pobj]
    dist = np.hypot(bx, by)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.column_stack([bx, by]) / dist[:, None]
    e = np.where(np.isfinite(e), e, 0.0)
    spread = viewpoint_spread(pobj, e, k)
    n_views = np.bincount(pobj, minlength=k)
    dmin = np.full(k, np.inf)
    np.minimum.at(dmin, pobj, dist)
    return spread, n_views, np.where(np.isfinite(dmin), dmin, np.nan)


def warm_up() -> None:
    """Load (or compile, the first time) the per-point kernels for their argument types."""
    truth = Boxes.from_arrays([3, 5], [0.0, 9.0], [0.0, 0.0], [0.0, 0.5], 4.5, 1.8)
    pts = np.array([[2.25, 0.0, 1.0], [9.0, 0.9, 1.0], [0.0, 0.0, 0.0]])
    src = np.array([[0.0, 5.0], [0.0, 5.0], [np.nan, np.nan]])
    object_geometry(PointCloud(pts, np.array([3, 5, -1]), np.zeros(3, dtype=np.int64), 10.0,
                               src), truth)
