"""Surrogate 3-D object detectors: geometry-aware (default) and point-count only.

A learned detector (PointPillars in the SGCP paper and OPV2V) is replaced by a statistical
model of its output given the point set it sees (own frame or fused cloud).
``perception.detector`` selects the model.

**Geometry-aware model** (``"geometry"``, :func:`detect_geometry`). Per object the features of
:mod:`sgcp_des.perception.shape`: points ``n``, outline coverage ``cov_u, cov_v`` (share of the
length / width the points span; ``coverage`` their mean), faces hit, the viewpoint spread
``s`` (circular variance of the directions to the distinct sensors whose points hit it) and
range ``r`` (to the nearest sensor that hit it). Range acts through ``n`` and the coverage
(beam spacing grows with distance) and, beyond 30 m, through its own term.

* **detection probability** ``p = p_max sigmoid(z)``, ``z = slope ln(n / n50)
  + g_cov (coverage - 1/2) + g_view s + g_r ln(max(r, 30 m) / 30 m)``
  (:func:`geometry_logit`, :func:`range_logit`): a complete outline and several viewpoints are
  evidence beyond the point count, and the same points are weaker evidence far away;
* **box** error in the object frame (:func:`box_sigmas`): along each axis, a point term
  ``max(sigma_min, sigma0 / sqrt(n))`` and a shape-prior term ``kappa (1 - cov) D`` for the
  extent ``D`` no point spans (``kappa = det_unseen_sigma_rel = 0.1``, an assumption: the
  spread of passenger-car dimensions around a detector's prior). One long side seen gives a
  precise length and centre along it but an uncertain width and lateral centre; an L-shape
  (two faces) or a second viewpoint closes the outline and removes the prior term. Size errors
  grow the same way, heading error by ``1 + g_yaw (1 - max(cov_u, cov_v))``; an optional
  range term ``det_range_sigma_rel r`` joins the point term in quadrature (fitted to 0);
* **score** ``sigmoid(z + sigma_s Z)``; false positives as in the count model with their own
  rate ``det_geo_fp_per_frame`` and score ceiling ``det_geo_fp_score_max`` (fitted: the
  ghosts every CAV passes on are what late fusion accumulates and early fusion does not).

``n50 = 2.1``, ``slope = 3.4``, ``g_cov = 3.8``, ``g_view = 6.5``, ``sigma0 = 0.27 m``,
``sigma_min = 0.08 m``, false positives 1.0 per pass with scores up to 0.6 (``det_geo_*``,
``det_coverage_gain``, ``det_view_gain``) were fitted (Nelder-Mead, 60 scenes) so that this
simulator's LiDAR reproduces OPV2V's PointPillars late / early fusion AP@0.5 / AP@0.7
(0.858 / 0.781, 0.891 / 0.800; Xu et al., ICRA 2022) and early fusion's gain over late under
OPV2V's protocol (:mod:`sgcp_des.perception.anchors`); the README gives the residuals.
``g_r = det_range_gain = -5`` was fitted afterwards, the rest held, to the same figures plus
Waymo's single-agent AP at 0-30 m and 30-50 m under its LEVEL_1 protocol.

**Point-count model** (``"count"``, :func:`detect`). For an object with ``n`` points:

* **detection probability** ``p(n) = p_max / (1 + (n50 / n)^slope)`` for
  ``n >= det_min_points`` (else 0): a logistic curve in ``log n`` with ``p(n50) = p_max / 2``.
  ``det_pmax = 0.98``: even well-observed cars are occasionally missed (OPV2V early fusion tops
  out at AP@0.5 = 0.891 including occluded cars, REFERENCES). ``det_n50 = 8`` points and
  ``det_slope = 1.5`` are an assumption chosen so that a car with ~5 points is found about a
  third of the time and rarely with IoU >= 0.7, while a car with hundreds of points is found
  at ``p_max``; with this simulator's LiDAR they give a single-vehicle recall falling with
  range as a strong detector's does (REFERENCES: AP 0.93 at 0-30 m, 0.79 at 30-50 m).
* **box** = truth + noise. Centre: isotropic Gaussian with per-axis std
  ``sigma(n) = max(sigma_min, sigma0 / sqrt(n))`` (``det_sigma0_m = 0.8``,
  ``det_sigma_min_m = 0.12``): the ``1/sqrt(n)`` law of a centroid estimate; the floor is below
  OPV2V's "realistic" localisation noise of 0.2 m (REFERENCES) so that detector error alone
  keeps IoU >= 0.7 for well-seen cars (a 4.5 x 1.8 m box tolerates 0.32 m lateral, 0.79 m
  longitudinal shift at IoU 0.7). Heading: Gaussian, std
  ``max(det_yaw_sigma_min_deg, det_yaw_sigma0_deg / sqrt(n))`` (15 deg at one point, floor
  1 deg). Size: relative Gaussian, std ``max(det_size_sigma_min_rel,
  det_size_sigma_rel / sqrt(n))`` (10 % at one point, floor 2 %). ``sigma0`` and the heading
  law were tuned (assumption) so that single-vehicle AP@0.7 / AP@0.5 within 50 m comes out at
  about 0.83 with this LiDAR, between the SGCP paper's Table II ratios (0.10/0.12 for NC,
  0.69/0.84 for SGCP) and OPV2V's 0.90-0.91 (0.781/0.858 late, 0.800/0.891 early fusion).
* **score**: ``1 / (1 + (n50/n)^slope exp(-sigma_s Z))``, ``Z ~ N(0, 1)``: the detection
  probability's logistic curve with logit noise ``det_score_sigma = 0.3``, so ranking by score
  follows point count but is not a deterministic function of it.
* **false positives**: ``Poisson(det_fp_per_frame)`` per detector run (0.3, assumption: a
  tuned detector at its operating threshold produces few confident ghosts), placed on random
  ground returns of the point set (with 0.5 m jitter), car-sized (4.5 x 1.8 m), random heading,
  scores uniform in ``[0.05, det_fp_score_max]`` (low, as ghost boxes are).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
import pandas as pd
from numba import njit

from ..config import PerceptionConfig
from .grid import Boxes
from .lidar import GROUND, PointCloud, _f64
from .shape import ObjectGeometry, cloud_features

#: columns of a run's held-detection table (``detections.parquet`` plus ``truth_id``)
DET_COLUMNS = ("cycle", "ego", "x", "y", "yaw", "length", "width", "score", "source",
               "truth_id")
#: range beyond which the detector's range term acts, m (the 0-30 / 30-50 m boundary of the
#: by-range AP it is calibrated to)
RANGE_REF_M = 30.0
#: false-positive box size, m (the car size of the mobility defaults)
FP_LENGTH_M = 4.5
FP_WIDTH_M = 1.8
#: false-positive centre jitter around its ground-point anchor, m
FP_JITTER_M = 0.5
#: false-positive anchors: ground returns (k, 2) in m, none, or a callable giving them
Anchors: TypeAlias = "np.ndarray | None | Callable[[], np.ndarray]"


@dataclass(frozen=True)
class Detections:
    """A list of BEV detections as arrays (one row each).

    ``x, y`` centre (m), ``yaw`` (rad), ``length, width`` (m), ``score`` in (0, 1),
    ``truth_id`` the vehicle a detection came from (-1 for a false positive; evaluation does
    not use it), ``n_points`` the points it was detected from, ``source`` a label per row
    (e.g. ``"own"``, ``"early"``, ``"late"``).

    The rows are also held packed (:meth:`packed`: the six float columns as one (6, n) array,
    the two integer columns as one (2, n) array), so that merging lists and selecting rows are
    a few array operations however many lists there are; the detector and the fusion build
    detections from packed arrays (:meth:`from_packed`), whose rows are then the columns."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    length: np.ndarray
    width: np.ndarray
    score: np.ndarray
    truth_id: np.ndarray
    n_points: np.ndarray
    source: np.ndarray
    #: the packed rows (:meth:`packed`); not an init field, so ``dataclasses.replace``
    #: (new columns) starts without it instead of carrying the old rows' pack
    _pack: tuple[np.ndarray, np.ndarray] | None = field(default=None, init=False,
                                                        repr=False, compare=False)

    _FIELDS = ("x", "y", "yaw", "length", "width", "score", "truth_id", "n_points", "source")

    @classmethod
    def empty(cls) -> Detections:
        """No detections."""
        return cls.from_packed(np.zeros((6, 0)), np.zeros((2, 0), dtype=np.int64),
                               np.zeros(0, dtype=object))

    @classmethod
    def from_packed(cls, floats: np.ndarray, ints: np.ndarray, source: np.ndarray,
                    ) -> Detections:
        """Detections whose columns are the rows of ``floats`` (6, n) C-contiguous float64
        (``x, y, yaw, length, width, score``) and ``ints`` (2, n) int64 (``truth_id,
        n_points``), with labels ``source`` (n,) object."""
        out = cls(floats[0], floats[1], floats[2], floats[3], floats[4], floats[5], ints[0],
                  ints[1], source)
        object.__setattr__(out, "_pack", (floats, ints))
        return out

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """``(floats (6, n), ints (2, n))`` of :meth:`from_packed` (stacked once when the
        detections were built column by column)."""
        if self._pack is None:
            fl = np.stack([np.asarray(getattr(self, k), dtype=np.float64) for k in
                           self._FIELDS[:6]]).reshape(6, -1)
            it = np.stack([np.asarray(self.truth_id, dtype=np.int64),
                           np.asarray(self.n_points, dtype=np.int64)]).reshape(2, -1)
            object.__setattr__(self, "_pack", (fl, it))
        assert self._pack is not None
        return self._pack

    def __len__(self) -> int:
        return len(self.x)

    def subset(self, idx: np.ndarray) -> Detections:
        """Rows ``idx`` (index array or boolean mask)."""
        sel = np.asarray(idx)
        sel = np.flatnonzero(sel) if sel.dtype == np.bool_ else sel.astype(np.intp, copy=False)
        fl, it = self.packed()
        return Detections.from_packed(np.take(fl, sel, axis=1), np.take(it, sel, axis=1),
                                      np.asarray(self.source)[sel])

    def with_source(self, source: str) -> Detections:
        """The same detections relabelled ``source`` (the same rows: packed ones stay packed)."""
        labels = np.full(len(self), source, dtype=object)
        if self._pack is not None:
            return Detections.from_packed(*self._pack, labels)
        return dataclasses.replace(self, source=labels)

    @staticmethod
    def concat(parts: Sequence[Detections]) -> Detections:
        """Rows of all ``parts`` in order."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return Detections.empty()
        if len(parts) == 1:
            return parts[0]     # immutable rows: the one non-empty part is the union
        packs = [p.packed() for p in parts]
        return Detections.from_packed(np.concatenate([f for f, _ in packs], axis=1),
                                      np.concatenate([i for _, i in packs], axis=1),
                                      np.concatenate([p.source for p in parts]))

    def bev(self) -> np.ndarray:
        """(n, 5) ``x, y, yaw, length, width`` for the IoU functions."""
        return np.stack([self.x, self.y, self.yaw, self.length, self.width], axis=-1)

    def columns(self, cycle: int, ego: int | np.ndarray) -> dict[str, np.ndarray]:
        """Rows of ``detections.parquet`` plus ``truth_id`` as column arrays (``ego``: one id
        for every row, or one per row)."""
        n = len(self)
        return {"cycle": np.full(n, cycle, dtype=np.int64),
                "ego": (np.full(n, ego, dtype=np.int64) if np.ndim(ego) == 0
                        else np.asarray(ego, dtype=np.int64)),
                "x": self.x, "y": self.y, "yaw": self.yaw,
                "length": self.length, "width": self.width, "score": self.score,
                "source": _labels(self.source), "truth_id": self.truth_id}

    def to_frame(self, cycle: int, ego: int) -> pd.DataFrame:
        """:meth:`columns` as a table."""
        return pd.DataFrame(self.columns(cycle, ego))


def _labels(source: np.ndarray) -> np.ndarray:
    """``source.astype(str).astype(object)``: the labels as Python strings in an object
    array. Labels that already are such strings (no trailing NUL, which the text dtype would
    strip) are taken as they are: the round trip through a text array would make a new
    string per row (a cycle's table has thousands of rows and three distinct labels)."""
    if source.dtype == object:
        vals = source.tolist()
        if (set(map(type, vals)) <= {str}
                and not any(v.endswith("\x00") for v in set(vals))):
            return source.copy()  # the same str objects in a new array
    return source.astype(str).astype(object)


def held_columns(cycle: int, held: Sequence[tuple[int, Detections]],
                 ) -> dict[str, np.ndarray]:
    """Column arrays (:meth:`Detections.columns`) of the lists ``(ego, detections)`` the egos
    hold in one cycle, in order: one concatenation per cycle instead of a table per ego."""
    egos = [np.full(len(d), ego, dtype=np.int64) for ego, d in held]
    ego_col = np.concatenate(egos) if egos else np.zeros(0, dtype=np.int64)
    return Detections.concat([d for _, d in held]).columns(cycle, ego_col)


def frame_of(parts: Sequence[dict[str, np.ndarray]], columns: Sequence[str],
             ) -> pd.DataFrame:
    """One table of column-array parts (all with ``columns``), built once: the per-cycle
    parts of a run become a table at the end only."""
    if not parts:
        return pd.DataFrame(columns=list(columns))
    return pd.DataFrame({c: np.concatenate([p[c] for p in parts]) for c in columns})


def detection_probability(n_points: np.ndarray, cfg: PerceptionConfig) -> np.ndarray:
    """``p(n) = p_max / (1 + (n50/n)^slope)`` for ``n >= det_min_points``, else 0."""
    n = np.asarray(n_points, dtype=float)
    with np.errstate(divide="ignore"):
        p = cfg.det_pmax / (1.0 + (cfg.det_n50 / np.maximum(n, 1e-12)) ** cfg.det_slope)
    return np.where(n >= cfg.det_min_points, p, 0.0)


def range_logit(range_m: np.ndarray | None, cfg: PerceptionConfig) -> np.ndarray | float:
    """Range term of the geometry-aware detector's evidence, logit units:
    ``det_range_gain ln(max(r, RANGE_REF_M) / RANGE_REF_M)`` for the distance ``r`` (m) to
    the nearest sensor that hit the object: 0 within RANGE_REF_M, and where the range is
    unknown (NaN, None) or the gain is 0."""
    if range_m is None or cfg.det_range_gain == 0.0:
        return 0.0
    r = np.asarray(range_m, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        term = cfg.det_range_gain * np.log(np.maximum(r, RANGE_REF_M) / RANGE_REF_M)
    return np.where(np.isfinite(term), term, 0.0)


def geometry_logit(n_points: np.ndarray, coverage: np.ndarray, spread: np.ndarray,
                   cfg: PerceptionConfig, range_m: np.ndarray | None = None) -> np.ndarray:
    """Evidence of the geometry-aware detector, logit units: ``slope ln(n / n50)
    + g_cov (coverage - 1/2) + g_view spread + g_r ln(max(r, 30 m) / 30 m)``
    (``det_geo_slope``, ``det_geo_n50``, ``det_coverage_gain``, ``det_view_gain``,
    ``det_range_gain``; :func:`range_logit`)."""
    n = np.maximum(np.asarray(n_points, dtype=float), 1e-12)
    z = (cfg.det_geo_slope * np.log(n / cfg.det_geo_n50)
         + cfg.det_coverage_gain * (np.asarray(coverage, dtype=float) - 0.5)
         + cfg.det_view_gain * np.asarray(spread, dtype=float))
    if cfg.det_range_gain == 0.0:
        return z
    return z + range_logit(range_m, cfg)


def geometry_probability(n_points: np.ndarray, coverage: np.ndarray, spread: np.ndarray,
                         cfg: PerceptionConfig, range_m: np.ndarray | None = None,
                         ) -> np.ndarray:
    """``p = p_max sigmoid(logit)`` (:func:`geometry_logit`) for ``n >= det_min_points``,
    else 0; :func:`detection_probability` with ``det_geo_n50`` / ``det_geo_slope`` when the
    gains are 0."""
    return _probability_of_logit(geometry_logit(n_points, coverage, spread, cfg, range_m),
                                 n_points, cfg)


def _probability_of_logit(z: np.ndarray, n_points: np.ndarray,
                          cfg: PerceptionConfig) -> np.ndarray:
    """:func:`geometry_probability` from its logit ``z``."""
    p = cfg.det_pmax / (1.0 + np.exp(-z))
    return np.where(np.asarray(n_points) >= cfg.det_min_points, p, 0.0)


def box_sigmas(n_points: np.ndarray, cov_u: np.ndarray, cov_v: np.ndarray,
               length: np.ndarray, width: np.ndarray, cfg: PerceptionConfig,
               range_m: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Box error std of the geometry-aware detector per object.

    ``u`` (along the heading) and ``v`` (across) centre std, m:
    ``sqrt(max(sigma_min, sigma0/sqrt n)^2 + (kappa (1 - cov) D)^2)`` (``det_geo_sigma_min_m``,
    ``det_geo_sigma0_m``) with ``D`` the true
    length or width and ``kappa = det_unseen_sigma_rel``: the part of the outline no point
    spans is filled in from the detector's shape prior, with an error proportional to the
    unseen extent. Size (relative): ``sqrt(max(s_min, s0/sqrt n)^2 + (kappa (1 - cov))^2)``
    per axis. Heading (rad): ``max(yaw_min, yaw0/sqrt n) (1 + g_yaw (1 - max(cov_u,
    cov_v)))``: a face spanning its extent fixes the orientation. With
    ``det_range_sigma_rel = c`` the point term of the centre std becomes
    ``hypot(max(sigma_min, sigma0/sqrt n), c r)`` for range ``r`` (m; unknown range: no
    term): localisation degrades with distance beyond what the point count says (beam
    divergence, range noise, the outline's ends quantised by the beam spacing)."""
    n = np.maximum(np.asarray(n_points, dtype=float), 1.0)
    rs = np.sqrt(n)
    k = cfg.det_unseen_sigma_rel
    pt = np.maximum(cfg.det_geo_sigma_min_m, cfg.det_geo_sigma0_m / rs)
    if cfg.det_range_sigma_rel > 0.0 and range_m is not None:
        r = np.nan_to_num(np.asarray(range_m, dtype=float), nan=0.0)
        pt = np.hypot(pt, cfg.det_range_sigma_rel * r)
    size = np.maximum(cfg.det_size_sigma_min_rel, cfg.det_size_sigma_rel / rs)
    yaw = np.deg2rad(np.maximum(cfg.det_yaw_sigma_min_deg, cfg.det_yaw_sigma0_deg / rs))
    return {"u": np.hypot(pt, k * (1.0 - cov_u) * length),
            "v": np.hypot(pt, k * (1.0 - cov_v) * width),
            "length": np.hypot(size, k * (1.0 - cov_u)),
            "width": np.hypot(size, k * (1.0 - cov_v)),
            "yaw": yaw * (1.0 + cfg.det_yaw_unseen_gain
                          * (1.0 - np.maximum(cov_u, cov_v)))}


def _false_positives(rng: np.random.Generator, rate: float, score_max: float,
                     anchors: Anchors, source: str) -> Detections:
    """``Poisson(rate)`` ghost boxes on random ground returns, scores uniform in
    ``[0.05, score_max]`` (module docstring). ``anchors``: the ground returns (k, 2), or a
    callable giving them, asked only when a false positive is drawn."""
    n_fp = int(rng.poisson(rate)) if rate > 0 else 0
    if n_fp == 0:
        return Detections.empty()
    fp_anchors_xy = anchors() if callable(anchors) else anchors
    if fp_anchors_xy is None or len(fp_anchors_xy) == 0:
        return Detections.empty()
    anchors = np.asarray(fp_anchors_xy, dtype=float)[rng.integers(0, len(fp_anchors_xy), n_fp)]
    jit = rng.normal(0.0, FP_JITTER_M, (n_fp, 2))
    fyaw = rng.uniform(-np.pi, np.pi, n_fp)
    fsc = rng.uniform(0.05, score_max, n_fp)
    return Detections(anchors[:, 0] + jit[:, 0], anchors[:, 1] + jit[:, 1], fyaw,
                      np.full(n_fp, FP_LENGTH_M), np.full(n_fp, FP_WIDTH_M), fsc,
                      np.full(n_fp, -1, dtype=np.int64), np.zeros(n_fp, dtype=np.int64),
                      np.full(n_fp, source, dtype=object))


def detect(object_ids: np.ndarray, object_counts: np.ndarray, truth: Boxes,
           rng: np.random.Generator, cfg: PerceptionConfig,
           fp_anchors_xy: Anchors = None, source: str = "own") -> Detections:
    """Detections of the point-count model from the point counts of objects (module
    docstring).

    ``object_ids`` / ``object_counts``: vehicles with points in the point set and how many
    (ids absent from ``truth`` are ignored); ``truth``: true boxes; ``fp_anchors_xy`` (k, 2):
    ground returns on which false positives may appear (none without anchors), or a callable
    giving them (asked only when a false positive is drawn). Draws from
    ``rng`` in a fixed order for a given input, so the same seed gives the same output."""
    ids = np.asarray(object_ids, dtype=np.int64)
    cnt = np.asarray(object_counts, dtype=float)
    row = truth.index_of(ids)
    ok = row >= 0
    ids, cnt, row = ids[ok], cnt[ok], row[ok]
    m = len(ids)
    u = rng.random(m)
    z = rng.standard_normal((m, 6))
    p = detection_probability(cnt, cfg)
    keep = u < p
    n = np.maximum(cnt, 1.0)
    rs = np.sqrt(n)
    sig = np.maximum(cfg.det_sigma_min_m, cfg.det_sigma0_m / rs)
    sig_yaw = np.deg2rad(np.maximum(cfg.det_yaw_sigma_min_deg, cfg.det_yaw_sigma0_deg / rs))
    sig_size = np.maximum(cfg.det_size_sigma_min_rel, cfg.det_size_sigma_rel / rs)
    tl, tw = truth.length[row], truth.width[row]
    x = truth.x[row] + sig * z[:, 0]
    y = truth.y[row] + sig * z[:, 1]
    yaw = truth.heading[row] + sig_yaw * z[:, 2]
    length = tl * np.maximum(1.0 + sig_size * z[:, 3], 0.2)
    width = tw * np.maximum(1.0 + sig_size * z[:, 4], 0.2)
    score = 1.0 / (1.0 + (cfg.det_n50 / n) ** cfg.det_slope * np.exp(-cfg.det_score_sigma
                                                                     * z[:, 5]))
    tp = Detections(x[keep], y[keep], yaw[keep], length[keep], width[keep], score[keep],
                    ids[keep], cnt[keep].astype(np.int64),
                    np.full(int(keep.sum()), source, dtype=object))
    fp = _false_positives(rng, cfg.det_fp_per_frame, cfg.det_fp_score_max, fp_anchors_xy,
                          source)
    return Detections.concat([tp, fp])


def detect_geometry(geo: ObjectGeometry, truth: Boxes, rng: np.random.Generator,
                    cfg: PerceptionConfig, fp_anchors_xy: Anchors = None,
                    source: str = "own") -> Detections:
    """Detections of the geometry-aware model from the per-object features ``geo``
    (:func:`~sgcp_des.perception.shape.object_geometry`; model in the module docstring).
    Same draw order contract as :func:`detect`."""
    row = truth.index_of(geo.ids)
    ok = row >= 0
    # features of this truth's vehicles; usually all of them (no copies then)
    sel: slice | np.ndarray = slice(None) if ok.all() else ok
    tp = _geometry_true_positives(geo.ids[sel], row[sel], geo.n[sel], geo.cov_u[sel],
                                  geo.cov_v[sel], geo.spread[sel], geo.range_m[sel], truth,
                                  rng, cfg)
    fp = _false_positives(rng, cfg.det_geo_fp_per_frame, cfg.det_geo_fp_score_max,
                          fp_anchors_xy, source)
    return Detections.concat([Detections.from_packed(*tp, np.full(tp[0].shape[1], source,
                                                                  dtype=object)), fp])


def _geometry_true_positives(ids: np.ndarray, row: np.ndarray, n: np.ndarray,
                             cov_u: np.ndarray, cov_v: np.ndarray, spread: np.ndarray,
                             range_m: np.ndarray, truth: Boxes, rng: np.random.Generator,
                             cfg: PerceptionConfig) -> tuple[np.ndarray, np.ndarray]:
    """The detected vehicles of the geometry-aware model as packed arrays ``(floats (6, k),
    ints (2, k))`` (:meth:`Detections.from_packed`), from per-object features (truth rows
    ``row``): the draws (``rng.random(m)``, ``rng.standard_normal((m, 6))``), then three
    compiled passes around numpy's logarithms and exponentials, with the arithmetic of
    :func:`geometry_logit`, :func:`_probability_of_logit` and :func:`box_sigmas` in their
    order (equal to them to the bit)."""
    cnt = np.asarray(n).astype(float)
    m = len(cnt)
    u = rng.random(m)
    z = rng.standard_normal((m, 6))
    rng_m = _f64(range_m)
    use_range = cfg.det_range_gain != 0.0
    logs = np.log(_log_args(cnt, rng_m, float(cfg.det_geo_n50), use_range, RANGE_REF_M))
    ex = np.exp(_exp_args(logs, cnt, _f64(cov_u), _f64(cov_v), _f64(spread), z,
                          float(cfg.det_geo_slope), float(cfg.det_coverage_gain),
                          float(cfg.det_view_gain), float(cfg.det_range_gain), use_range,
                          float(cfg.det_score_sigma)))
    tc, ts = truth.heading_trig
    return _geometry_boxes(
        ex, u, z, cnt, _f64(cov_u), _f64(cov_v), rng_m, np.ascontiguousarray(ids, np.int64),
        np.ascontiguousarray(row, np.int64), _f64(truth.x), _f64(truth.y),
        _f64(truth.heading), _f64(tc), _f64(ts), _f64(truth.length), _f64(truth.width),
        (float(cfg.det_pmax), float(cfg.det_min_points), float(cfg.det_unseen_sigma_rel),
         float(cfg.det_geo_sigma_min_m), float(cfg.det_geo_sigma0_m),
         float(cfg.det_range_sigma_rel), float(cfg.det_size_sigma_min_rel),
         float(cfg.det_size_sigma_rel), float(cfg.det_yaw_sigma_min_deg),
         float(cfg.det_yaw_sigma0_deg), float(cfg.det_yaw_unseen_gain)))


@njit(cache=True)
def _log_args(cnt, rng_m, n50, use_range, ref_m):
    """Arguments of the logarithms of :func:`geometry_logit` and :func:`range_logit`:
    ``max(n, 1e-12) / n50`` per object, then (with the range term) ``max(r, ref) / ref``
    (NaN stays NaN, as np.maximum)."""
    m = cnt.size
    out = np.empty(2 * m if use_range else m)
    for i in range(m):
        c = cnt[i]
        out[i] = (c if c >= 1e-12 else 1e-12) / n50
        if use_range:
            r = rng_m[i]
            out[m + i] = (r if (r >= ref_m or np.isnan(r)) else ref_m) / ref_m
    return out


@njit(cache=True)
def _exp_args(logs, cnt, cov_u, cov_v, spread, z, slope, g_cov, g_view, g_r, use_range,
              s_score):
    """Arguments of the exponentials: ``-logit`` (detection probability) then ``-(logit +
    sigma_s Z_5)`` (score) per object, the logit as :func:`geometry_logit` sums it."""
    m = cnt.size
    out = np.empty(2 * m)
    for i in range(m):
        lg = slope * logs[i] + g_cov * (0.5 * (cov_u[i] + cov_v[i]) - 0.5) + g_view * spread[i]
        if use_range:
            term = g_r * logs[m + i]
            lg = lg + (term if np.isfinite(term) else 0.0)
        out[i] = -lg
        out[m + i] = -(lg + s_score * z[i, 5])
    return out


@njit(cache=True)
def _geometry_boxes(ex, u, z, cnt, cov_u, cov_v, rng_m, ids, row, tx, ty, hd, tc, ts, tl,
                    tw, par):
    """The kept detections (``u < p``) as packed arrays (:func:`_geometry_true_positives`;
    ``par`` the config numbers in its order)."""
    pmax, min_pts, kap, s_min, s0, s_rng = par[0], par[1], par[2], par[3], par[4], par[5]
    z_min, z0, y_min, y0, g_yaw = par[6], par[7], par[8], par[9], par[10]
    m = cnt.size
    keep = np.zeros(m, dtype=np.bool_)
    nk = 0
    for i in range(m):
        p = pmax / (1.0 + ex[i]) if cnt[i] >= min_pts else 0.0
        if u[i] < p:
            keep[i] = True
            nk += 1
    fl = np.empty((6, nk))
    it = np.empty((2, nk), dtype=np.int64)
    q = 0
    for i in range(m):
        if not keep[i]:
            continue
        b = row[i]
        rs = np.sqrt(cnt[i] if cnt[i] >= 1.0 else 1.0)
        a = s0 / rs
        pt = s_min if s_min >= a else a
        if s_rng > 0.0:
            r = rng_m[i]
            pt = np.hypot(pt, s_rng * (0.0 if np.isnan(r) else r))
        a = z0 / rs
        size = z_min if z_min >= a else a
        a = y0 / rs
        yaw = (y_min if y_min >= a else a) * (np.pi / 180.0)
        cu, cv = cov_u[i], cov_v[i]
        su = np.hypot(pt, kap * (1.0 - cu) * tl[b])
        sv = np.hypot(pt, kap * (1.0 - cv) * tw[b])
        sl = np.hypot(size, kap * (1.0 - cu))
        sw = np.hypot(size, kap * (1.0 - cv))
        sy = yaw * (1.0 + g_yaw * (1.0 - (cu if cu >= cv else cv)))
        du = su * z[i, 0]
        dv = sv * z[i, 1]
        c, s = tc[b], ts[b]
        fl[0, q] = tx[b] + c * du - s * dv
        fl[1, q] = ty[b] + s * du + c * dv
        fl[2, q] = hd[b] + sy * z[i, 2]
        a = 1.0 + sl * z[i, 3]
        fl[3, q] = tl[b] * (a if a >= 0.2 else 0.2)
        a = 1.0 + sw * z[i, 4]
        fl[4, q] = tw[b] * (a if a >= 0.2 else 0.2)
        fl[5, q] = 1.0 / (1.0 + ex[m + i])
        it[0, q] = ids[i]
        it[1, q] = np.int64(cnt[i])
        q += 1
    return fl, it


def detect_cloud(cloud: PointCloud, truth: Boxes, rng: np.random.Generator,
                 cfg: PerceptionConfig, source: str = "own") -> Detections:
    """The configured detector (``perception.detector``) on a point cloud (own frame or an
    early-fusion union): per-object points (``count``) or geometry (``geometry``) from
    ``cloud.hit`` and the points themselves, false-positive anchors on its ground returns.
    The geometry path is :func:`detect_geometry` of
    :func:`~sgcp_des.perception.shape.object_geometry`, fused: one compiled pass for the
    features, three for the detections, the false positives placed by index on the ground
    returns (no per-object Python, no table of the features)."""
    if cfg.detector == "count":
        ids, counts = cloud.object_counts()
        return detect(ids, counts, truth, rng, cfg, cloud.ground_xy, source)
    ids, row, n, cov_u, cov_v, _, spread, rng_m, _, n_ground = cloud_features(cloud, truth)
    fl, it = _geometry_true_positives(ids, row, n, cov_u, cov_v, spread, rng_m, truth, rng,
                                      cfg)
    rate = cfg.det_geo_fp_per_frame
    n_fp = int(rng.poisson(rate)) if rate > 0 else 0
    if n_fp and n_ground:
        pick = rng.integers(0, n_ground, n_fp)
        jit = rng.normal(0.0, FP_JITTER_M, (n_fp, 2))
        fyaw = rng.uniform(-np.pi, np.pi, n_fp)
        fsc = rng.uniform(0.05, cfg.det_geo_fp_score_max, n_fp)
        ffl, fit = _ghost_rows(_f64(cloud.points).reshape(-1, 3),
                               np.ascontiguousarray(cloud.hit, dtype=np.int64), n_ground,
                               pick, jit, fyaw, fsc, FP_LENGTH_M, FP_WIDTH_M)
        fl = np.concatenate([fl, ffl], axis=1)
        it = np.concatenate([it, fit], axis=1)
    return Detections.from_packed(fl, it, np.full(fl.shape[1], source, dtype=object))


@njit(cache=True)
def _ghost_rows(points, hit, n_ground, pick, jit, fyaw, fsc, length, width):
    """Packed false positives (:func:`_false_positives`' arithmetic) on the ground returns
    ``pick`` (indices among the ``n_ground`` ground returns, in point order)."""
    ground = np.empty(n_ground, dtype=np.int64)
    g = 0
    for p in range(hit.size):
        if hit[p] == GROUND:
            ground[g] = p
            g += 1
    k = pick.size
    fl = np.empty((6, k))
    it = np.empty((2, k), dtype=np.int64)
    for q in range(k):
        p = ground[pick[q]]
        fl[0, q] = points[p, 0] + jit[q, 0]
        fl[1, q] = points[p, 1] + jit[q, 1]
        fl[2, q] = fyaw[q]
        fl[3, q] = length
        fl[4, q] = width
        fl[5, q] = fsc[q]
        it[0, q] = -1
        it[1, q] = 0
    return fl, it


def warm_up(cfg: PerceptionConfig) -> None:
    """Load (or compile, the first time) the detector kernels for their argument types."""
    truth = Boxes.from_arrays([3, 5], [0.0, 9.0], [0.0, 0.0], [0.0, 0.5], 4.5, 1.8)
    pts = np.array([[2.25, 0.0, 1.0], [9.0, 0.9, 1.0], [0.0, 3.0, 0.0]])
    cloud = PointCloud(pts, np.array([3, 5, GROUND]), np.zeros(3, dtype=np.int64), 10.0,
                       np.array([[0.0, 5.0], [0.0, 5.0], [0.0, 5.0]]))
    rng = np.random.default_rng(0)
    for _ in range(4):
        detect_cloud(cloud, truth, rng, dataclasses.replace(cfg, detector="geometry",
                                                            det_geo_fp_per_frame=2.0))
