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
from .lidar import GROUND, PointCloud, _f64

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
def _group_extents(points, obj, on, row, tx, ty, tc, ts, tl, tw, k, tol_m):
    """Per object ``g`` of the points ``on[t]`` with ``obj[t] == g`` (truth row ``row[g]``,
    centre ``tx, ty``, heading cosine / sine ``tc, ts``, length ``tl``, width ``tw``): count,
    span of ``u`` and of ``v`` (m, in the box frame) and the number of faces carrying a point
    (``u >= L/2 - tol``, ``u <= -L/2 + tol``, the same across with ``W``), in one pass over
    the points on an object (``on``: their indices, increasing; ``obj``: the object of
    each)."""
    n = np.zeros(k, dtype=np.int64)
    hi_u = np.full(k, -np.inf)
    lo_u = np.full(k, np.inf)
    hi_v = np.full(k, -np.inf)
    lo_v = np.full(k, np.inf)
    face = np.zeros((k, 4), dtype=np.bool_)
    for t in range(on.size):
        p = on[t]
        g = obj[t]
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
def _sensor_runs(on, src):
    """The points on an object (``on``: their indices, increasing) with a known sensor, in
    order, as runs of equal sensor x-y: the point index of each run head and the run of
    each point of ``on`` (-1: its sensor is unknown)."""
    run = np.full(on.size, -1, dtype=np.int64)
    heads = np.empty(on.size, dtype=np.int64)
    n_run = 0
    last = -1
    for t in range(on.size):
        p = on[t]
        if not (np.isfinite(src[p, 0]) and np.isfinite(src[p, 1])):
            continue
        if last < 0 or src[p, 0] != src[last, 0] or src[p, 1] != src[last, 1]:
            heads[n_run] = p
            n_run += 1
        run[t] = n_run - 1
        last = p
    return heads[:n_run], run


@njit(cache=True)
def _object_sensor_pairs(obj, run, run_sensor, k, n_src):
    """Distinct (object, sensor) pairs of the points on an object (object ``obj``, run
    ``run`` of each: :func:`_sensor_runs`), sorted by object then sensor rank: ``(obj,
    sensor)`` arrays (``run_sensor`` the sensor rank of each run)."""
    seen = np.zeros((k, n_src), dtype=np.bool_)
    for t in range(obj.size):
        if run[t] >= 0:
            seen[obj[t], run_sensor[run[t]]] = True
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


@njit(cache=True)
def _id_table(sid):
    """Rank of each id in the sorted ids ``sid`` by id offset from ``sid[0]``
    (-1: absent), when they are non-negative and span at most ``4 n + 1024`` values (a
    run's vehicle ids are numbered densely); else an empty table (binary search)."""
    if sid.size == 0 or sid[0] < 0 or sid[sid.size - 1] - sid[0] >= 4 * sid.size + 1024:
        return np.empty(0, dtype=np.int64)
    table = np.full(sid[sid.size - 1] - sid[0] + 1, -1, dtype=np.int64)
    for r in range(sid.size - 1, -1, -1):   # a repeated id: its first rank, as a search
        table[sid[r] - sid[0]] = r
    return table


@njit(cache=True)
def _object_index(hit, sid, order):
    """The points on an object (a vehicle of the sorted truth ids ``sid``; not ground,
    building or an absent id): ``(obj, on, ids, row, n_ground)`` with ``on`` their indices
    (increasing) and ``obj`` the object of each, objects numbered in id order, their ids
    and truth rows (``order`` the truth row of each sorted id), and the number of ground
    returns: a table lookup (dense ids, :func:`_id_table`) or a binary search per point and
    a mark per truth vehicle instead of a sort of every point."""
    rank = np.empty(hit.size, dtype=np.int64)
    on = np.empty(hit.size, dtype=np.int64)
    slot = np.zeros(sid.size, dtype=np.int64)
    table = _id_table(sid)
    lo = sid[0] if sid.size else 0
    n_on = 0
    n_ground = 0
    for p in range(hit.size):
        h = hit[p]
        if h < 0:
            n_ground += h == GROUND
            continue
        if table.size:
            q = h - lo              # h >= 0 and lo >= 0: no overflow
            r = table[q] if q >= 0 and q < table.size else -1
        else:
            r = np.searchsorted(sid, h)
            if not (r < sid.size and sid[r] == h):
                r = -1
        if r >= 0:
            rank[n_on] = r
            on[n_on] = p
            n_on += 1
            slot[r] = 1
    k = 0
    for r in range(sid.size):
        if slot[r]:
            slot[r] = k
            k += 1
        else:
            slot[r] = -1
    ids = np.empty(k, dtype=np.int64)
    row = np.empty(k, dtype=np.int64)
    for r in range(sid.size):
        if slot[r] >= 0:
            ids[slot[r]] = sid[r]
            row[slot[r]] = order[r]
    obj = np.empty(n_on, dtype=np.int64)
    for t in range(n_on):
        obj[t] = slot[rank[t]]
    return obj, on[:n_on], ids, row, n_ground


@njit(cache=True)
def _unique_sensors(src, heads):
    """Distinct sensor x-y (rounded to 1 mm, as ``np.round(.., 3)``) of the run heads, sorted
    by x then y (stable; the first of equal rows kept, as a lexsort and unique would), and
    the sensor rank of each run."""
    n = heads.size
    xy = np.empty((n, 2))
    for q in range(n):
        xy[q, 0] = np.round(src[heads[q], 0], 3)
        xy[q, 1] = np.round(src[heads[q], 1], 3)
    order = np.arange(n)
    for q in range(1, n):          # insertion sort: a frame holds a few sensors' runs
        v = order[q]
        z = q - 1
        while z >= 0 and (xy[order[z], 0] > xy[v, 0] or (xy[order[z], 0] == xy[v, 0]
                                                         and xy[order[z], 1] > xy[v, 1])):
            order[z + 1] = order[z]
            z -= 1
        order[z + 1] = v
    run_sensor = np.empty(n, dtype=np.int64)
    sensors = np.empty((n, 2))
    m = -1
    for q in range(n):
        a = order[q]
        if m < 0 or xy[a, 0] != sensors[m, 0] or xy[a, 1] != sensors[m, 1]:
            m += 1
            sensors[m, 0] = xy[a, 0]
            sensors[m, 1] = xy[a, 1]
        run_sensor[a] = m
    return sensors[:m + 1], run_sensor


@njit(cache=True)
def _view_features(obj, on, src, cx, cy, k):
    """Viewpoint spread, distinct sensors and range (m) per object (module docstring) from
    the sensors ``src`` (n, 2) (NaN: unknown) of the points ``on`` (objects ``obj``:
    :func:`_object_index`), objects centred ``cx, cy``: one pass
    over the distinct (object, sensor) pairs in object, then sensor order, with the
    arithmetic of the array form (unit vectors ``b / |b|``, 0 where not finite; sums in pair
    order; ``1 - hypot(sum) / count`` clipped to [0, 1])."""
    heads, run = _sensor_runs(on, src)
    spread = np.zeros(k)
    rng_m = np.full(k, np.nan)
    n_views = np.zeros(k, dtype=np.int64)
    if heads.size == 0:
        return spread, n_views, rng_m
    sensors, run_sensor = _unique_sensors(src, heads)
    po, ps = _object_sensor_pairs(obj, run, run_sensor, k, sensors.shape[0])
    sum_x = np.zeros(k)
    sum_y = np.zeros(k)
    dmin = np.full(k, np.inf)
    for q in range(po.size):
        g = po[q]
        bx = sensors[ps[q], 0] - cx[g]
        by = sensors[ps[q], 1] - cy[g]
        dist = np.hypot(bx, by)
        ex = bx / dist
        ey = by / dist
        sum_x[g] += ex if np.isfinite(ex) else 0.0
        sum_y[g] += ey if np.isfinite(ey) else 0.0
        n_views[g] += 1
        if dist < dmin[g] or np.isnan(dist):
            dmin[g] = dist
    for g in range(k):
        if n_views[g] > 0:
            r = np.hypot(sum_x[g], sum_y[g]) / n_views[g]
            spread[g] = min(max(1.0 - r, 0.0), 1.0)
        if np.isfinite(dmin[g]):
            rng_m[g] = dmin[g]
    return spread, n_views, rng_m


@njit(cache=True)
def _cloud_features(points, hit, src, has_src, sid, order, tx, ty, tc, ts, tl, tw, tol_m):
    """All per-object features of a point set in one compiled call (:func:`object_geometry`):
    ``(ids, row, n, cov_u, cov_v, faces, spread, range_m, n_views, n_ground)``."""
    obj, on, ids, row, n_ground = _object_index(hit, sid, order)
    k = ids.size
    n, span_u, span_v, faces = _group_extents(points, obj, on, row, tx, ty, tc, ts, tl, tw, k,
                                              tol_m)
    cov_u = np.empty(k)
    cov_v = np.empty(k)
    cx = np.empty(k)
    cy = np.empty(k)
    for g in range(k):
        b = row[g]
        cov_u[g] = min(max(span_u[g] / tl[b], 0.0), 1.0)
        cov_v[g] = min(max(span_v[g] / tw[b], 0.0), 1.0)
        cx[g] = tx[b]
        cy[g] = ty[b]
    if has_src:
        spread, n_views, rng_m = _view_features(obj, on, src, cx, cy, k)
    else:
        spread = np.zeros(k)
        rng_m = np.full(k, np.nan)
        n_views = np.zeros(k, dtype=np.int64)
    return ids, row, n, cov_u, cov_v, faces, spread, rng_m, n_views, n_ground


#: stand-in for the sensor positions of a point set without them (never read)
_NO_SRC = np.zeros((0, 2))


def cloud_features(cloud: PointCloud, truth: Boxes, tol_m: float = FACE_TOL_M,
                   ) -> tuple[np.ndarray, ...]:
    """:func:`object_geometry`'s columns ``(ids, row, n, cov_u, cov_v, faces, spread,
    range_m, n_views)`` with ``row`` the truth row of each object, and the number of ground
    returns, in one compiled call (the headings' cosines and sines are numpy's, once per
    truth)."""
    order, sid = truth.id_order
    tc, ts = truth.heading_trig
    src = cloud.src_xy
    return _cloud_features(
        _f64(cloud.points).reshape(-1, 3), np.ascontiguousarray(cloud.hit, dtype=np.int64),
        _NO_SRC if src is None else _f64(src).reshape(-1, 2), src is not None, sid,
        np.ascontiguousarray(order, dtype=np.int64), _f64(truth.x), _f64(truth.y),
        _f64(tc), _f64(ts), _f64(truth.length), _f64(truth.width), float(tol_m))


def object_geometry(cloud: PointCloud, truth: Boxes, tol_m: float = FACE_TOL_M,
                    ) -> ObjectGeometry:
    """:class:`ObjectGeometry` of every vehicle of ``truth`` with points in ``cloud``
    (definitions in the module docstring; hits on ids absent from ``truth`` are ignored).
    The per-point passes run compiled (:func:`cloud_features`); the box frame uses numpy's
    cosines and sines of the headings, so the features equal the array formulation's to the
    bit."""
    ids, _, n, cov_u, cov_v, faces, spread, rng_m, n_views, _ = cloud_features(cloud, truth,
                                                                               tol_m)
    if len(ids) == 0:
        return _empty()
    return ObjectGeometry(ids, n, cov_u, cov_v, faces, spread, rng_m, n_views)


def warm_up() -> None:
    """Load (or compile, the first time) the per-point kernels for their argument types."""
    truth = Boxes.from_arrays([3, 5], [0.0, 9.0], [0.0, 0.0], [0.0, 0.5], 4.5, 1.8)
    pts = np.array([[2.25, 0.0, 1.0], [9.0, 0.9, 1.0], [0.0, 0.0, 0.0]])
    src = np.array([[0.0, 5.0], [0.0, 5.0], [np.nan, np.nan]])
    object_geometry(PointCloud(pts, np.array([3, 5, -1]), np.zeros(3, dtype=np.int64), 10.0,
                               src), truth)
