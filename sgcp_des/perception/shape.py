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
from .lidar import PointCloud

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
def _group_extents(inv, u, v, length, width, k, tol_m):
    """Per object ``g`` of the points ``inv == g``: count, span of ``u`` and of ``v`` (m) and
    the number of faces carrying a point (``u >= L/2 - tol``, ``u <= -L/2 + tol``, the same
    across with ``W``), in one pass over the points."""
    n = np.zeros(k, dtype=np.int64)
    hi_u = np.full(k, -np.inf)
    lo_u = np.full(k, np.inf)
    hi_v = np.full(k, -np.inf)
    lo_v = np.full(k, np.inf)
    face = np.zeros((k, 4), dtype=np.bool_)
    for p in range(inv.size):
        g = inv[p]
        n[g] += 1
        hi_u[g] = max(hi_u[g], u[p])
        lo_u[g] = min(lo_u[g], u[p])
        hi_v[g] = max(hi_v[g], v[p])
        lo_v[g] = min(lo_v[g], v[p])
        hl = 0.5 * length[g]
        hw = 0.5 * width[g]
        if u[p] >= hl - tol_m:
            face[g, 0] = True
        if u[p] <= -hl + tol_m:
            face[g, 1] = True
        if v[p] >= hw - tol_m:
            face[g, 2] = True
        if v[p] <= -hw + tol_m:
            face[g, 3] = True
    faces = np.zeros(k, dtype=np.int64)
    for g in range(k):
        for f in range(4):
            faces[g] += face[g, f]
    return n, hi_u - lo_u, hi_v - lo_v, faces


def _object_rows(hit: np.ndarray, truth: Boxes,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For the vehicle points ``hit`` (ids): ``(keep, ids, inv, row)`` with ``keep`` the points
    on a vehicle of ``truth``, ``ids`` the sorted distinct ids among them, ``inv`` each kept
    point's index into ``ids`` and ``row`` the truth row of each id (``np.unique`` of the ids
    through the sorted truth ids, as a count over the ~100 vehicles instead of a sort of every
    point)."""
    order = np.argsort(truth.ids, kind="stable")
    sid = truth.ids[order]
    if len(sid) == 0:
        z = np.zeros(0, dtype=np.int64)
        return np.zeros(len(hit), dtype=bool), z, z, z
    pos = np.clip(np.searchsorted(sid, hit), 0, len(sid) - 1)
    keep = sid[pos] == hit
    rank = pos[keep]
    present = np.bincount(rank, minlength=len(sid)) > 0
    ranks = np.flatnonzero(present)
    inv = (np.cumsum(present) - 1)[rank]
    return keep, sid[ranks].astype(np.int64), inv.astype(np.int64), order[ranks]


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


def _view_pairs(inv: np.ndarray, src: np.ndarray, k: int,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct (object, sensor x-y rounded to 1 mm) pairs of points with a known sensor,
    sorted by object then sensor x, y (``np.unique(..., axis=0)`` of the triples): ``(obj,
    sensor_x, sensor_y)``. A cloud holds each sensor's points as runs, so the sensors are
    found among the run heads and each point's pair is a small integer key."""
    change = np.ones(len(src), dtype=bool)
    change[1:] = (src[1:, 0] != src[:-1, 0]) | (src[1:, 1] != src[:-1, 1])
    heads, h_inv = _unique_rows(np.round(src[change], 3))
    n_src = len(heads)
    srank = h_inv[np.cumsum(change) - 1]
    key = inv * n_src + srank
    if k * n_src <= 4 * len(key) + 1024:
        pk = np.flatnonzero(np.bincount(key, minlength=k * n_src))
    else:
        pk = np.unique(key)
    ps = pk % n_src
    return pk // n_src, heads[ps, 0], heads[ps, 1]


def object_geometry(cloud: PointCloud, truth: Boxes, tol_m: float = FACE_TOL_M,
                    ) -> ObjectGeometry:
    """:class:`ObjectGeometry` of every vehicle of ``truth`` with points in ``cloud``
    (definitions in the module docstring; hits on ids absent from ``truth`` are ignored)."""
    on = cloud.hit >= 0
    if not on.any():
        return _empty()
    keep, ids, inv, row = _object_rows(cloud.hit[on], truth)
    if not keep.any():
        return _empty()
    k = len(ids)
    row_all = row[inv]
    pts = cloud.points[on][keep]
    src = cloud.sources()[on][keep]
    cx, cy, hd = truth.x[row_all], truth.y[row_all], truth.heading[row_all]
    c, s = np.cos(hd), np.sin(hd)
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    u = c * dx + s * dy
    v = -s * dx + c * dy
    length, width = truth.length[row], truth.width[row]
    n, span_u, span_v, faces = _group_extents(inv, u, v, np.ascontiguousarray(length),
                                              np.ascontiguousarray(width), k, float(tol_m))
    cov_u = np.clip(span_u / length, 0.0, 1.0)
    cov_v = np.clip(span_v / width, 0.0, 1.0)

    known = np.all(np.isfinite(src), axis=1)
    spread = np.zeros(k)
    rng_m = np.full(k, np.nan)
    n_views = np.zeros(k, dtype=np.int64)
    if known.any():
        # distinct (object, sensor position) pairs: one viewing direction per sensor
        pobj, sx, sy = _view_pairs(inv[known], src[known], k)
        bx = sx - truth.x[row][pobj]
        by = sy - truth.y[row][pobj]
        dist = np.hypot(bx, by)
        with np.errstate(invalid="ignore", divide="ignore"):
            e = np.column_stack([bx, by]) / dist[:, None]
        e = np.where(np.isfinite(e), e, 0.0)
        spread = viewpoint_spread(pobj, e, k)
        n_views = np.bincount(pobj, minlength=k)
        dmin = np.full(k, np.inf)
        np.minimum.at(dmin, pobj, dist)
        rng_m = np.where(np.isfinite(dmin), dmin, np.nan)
    return ObjectGeometry(ids, n, cov_u, cov_v, faces, spread, rng_m, n_views)


def warm_up() -> None:
    """Load (or compile, the first time) :func:`_group_extents` for its argument types."""
    i = np.zeros(1, dtype=np.int64)
    f = np.zeros(1)
    _group_extents(i, f, f, f + 1.0, f + 1.0, 1, FACE_TOL_M)
