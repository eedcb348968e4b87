"""Detection evaluation: rotated BEV IoU and VOC all-points AP at IoU 0.3 / 0.5 / 0.7.

IoU. Two rotated rectangles intersect in a convex polygon whose vertices are (i) corners of
either box inside the other and (ii) crossings of their edges. :func:`iou_pairs` collects
these (up to 4 + 4 + 16) candidate vertices for many pairs at once, orders each pair's
vertices by angle about their mean and applies the shoelace formula; absent vertices are
replaced by the pair's first vertex, which adds zero area. This is exact (up to floating
point) and vectorized; no shapely.

AP (the protocol of OpenCOOD, REFERENCES "Perception anchors"). Per (cycle, ego) the ego's
detections are taken in decreasing score; each is matched greedily to the unmatched ground
truth box of highest IoU; it is a true positive when that IoU >= the threshold (each ground
truth matched at most once), else a false positive. The (score, tp) list of all frames and
egos is then ranked either

* ``"global"`` (default): by score across all cycles and egos, the usual definition of AP
  over a data set, or
* ``"per_frame"``: frame after frame in (cycle, ego) order with each frame's detections in
  decreasing score, which is what OpenCOOD's evaluation does by default (its "local sort";
  users have questioned it, as the resulting precision-recall curve depends on frame order);

and AP is the VOC all-points interpolated area under the precision-recall curve (precision
made monotone from the right, summed over recall steps), with recall relative to the number of
ground-truth boxes.

Ground truth: per cycle and ego, every *other* vehicle whose centre lies
within ``R_req`` of the ego. Detections whose centre is farther than ``R_req`` from the ego are
not scored (OpenCOOD likewise crops both to its evaluation range), and detections of the ego's
own vehicle (BEV IoU > 0.1 with it, which late fusion may deliver) are dropped: the ego knows
its own footprint. ``visible_only`` restricts the ground truth to vehicles with at least one
LiDAR point in the ego's fused view (OPV2V's labelling), from a table of visible pairs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .box_kernels import frame_pair_ious, greedy_true_positives, intersection_areas
from .grid import box_corners

if TYPE_CHECKING:
    from ..config import PerceptionConfig

#: the IoU thresholds of the metrics (map_03, map_05, map_07)
IOU_THRESHOLDS: tuple[float, ...] = (0.3, 0.5, 0.7)


# --------------------------------------------------------------------------------- IoU


def intersection_area_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """BEV intersection area (P,) in m^2 of rotated rectangles ``a[i]`` and ``b[i]``.

    ``a``, ``b``: (P, 5) rows ``x, y, yaw, length, width`` (m, rad). The corners come from
    :func:`box_corners`; the per-pair polygon clipping runs compiled
    (:func:`~sgcp_des.perception.box_kernels.intersection_areas`, the module docstring's
    construction; tested to the bit against the same construction as array operations)."""
    a = np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, 5))
    b = np.ascontiguousarray(np.asarray(b, dtype=float).reshape(-1, 5))
    if len(a) == 0:
        return np.zeros(0)
    return intersection_areas(a, b, _corners(a), _corners(b), np.cos(a[:, 2]), np.sin(a[:, 2]),
                              np.cos(b[:, 2]), np.sin(b[:, 2]))


def iou_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotated BEV IoU (P,) of box pairs ``a[i]``, ``b[i]`` given as (P, 5) ``x, y, yaw, l, w``."""
    a = np.asarray(a, dtype=float).reshape(-1, 5)
    b = np.asarray(b, dtype=float).reshape(-1, 5)
    inter = intersection_area_pairs(a, b)
    union = a[:, 3] * a[:, 4] + b[:, 3] * b[:, 4] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, np.clip(inter / union, 0.0, 1.0), 0.0)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotated BEV IoU (m, k) between every box of ``a`` (m, 5) and of ``b`` (k, 5).

    Only pairs whose circumscribed circles overlap are computed; the others are 0."""
    a = np.asarray(a, dtype=float).reshape(-1, 5)
    b = np.asarray(b, dtype=float).reshape(-1, 5)
    out = np.zeros((len(a), len(b)))
    if len(a) == 0 or len(b) == 0:
        return out
    ra = 0.5 * np.hypot(a[:, 3], a[:, 4])
    rb = 0.5 * np.hypot(b[:, 3], b[:, 4])
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    i, j = np.nonzero(d < ra[:, None] + rb[None, :])
    if len(i):
        out[i, j] = iou_pairs(a[i], b[j])
    return out


# ---------------------------------------------------------------------------------- AP


def voc_ap(tp: np.ndarray, n_gt: int) -> float:
    """VOC all-points interpolated AP of a ranked list of true/false positives.

    ``tp`` (n,) bool in rank order (best first); ``n_gt`` ground-truth boxes. Precision is
    made non-increasing from the right and integrated over the recall steps. Returns 0 when
    there is no ground truth."""
    tp = np.asarray(tp, dtype=float)
    if n_gt <= 0:
        return 0.0
    ctp = np.cumsum(tp)
    cfp = np.cumsum(1.0 - tp)
    rec = ctp / n_gt
    prec = ctp / np.maximum(ctp + cfp, 1e-12)
    mrec = np.concatenate([[0.0], rec, [1.0]])
    mpre = np.concatenate([[0.0], prec, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    i = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def greedy_assign(iou: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """Ground-truth index matched to each detection of one frame (-1: false positive).

    Detections in decreasing score, each matched to the unmatched ground truth of highest
    IoU; a match needs IoU >= ``threshold`` (OpenCOOD's rule). ``iou`` (n_det, n_gt)."""
    n_det, n_gt = iou.shape
    match = np.full(n_det, -1, dtype=np.int64)
    if n_det == 0 or n_gt == 0:
        return match
    free = np.ones(n_gt, dtype=bool)
    for d in np.argsort(-np.asarray(scores), kind="stable"):
        row = np.where(free, iou[d], -1.0)
        g = int(np.argmax(row))
        if row[g] >= threshold:
            match[d] = g
            free[g] = False
    return match


def greedy_match(iou: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """True positives (n_det,) bool of one frame under :func:`greedy_assign`."""
    return greedy_assign(iou, scores, threshold) >= 0


def candidate_pairs(det_frame: np.ndarray, det_boxes: np.ndarray, gt_frame: np.ndarray,
                    gt_boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (detection, ground truth) pairs of the same frame with IoU > 0.

    ``det_frame`` / ``gt_frame``: integer frame id of each row. Returns ``(i_det, i_gt, iou)``
    (row indices into the inputs). Pairs are enumerated per frame (frames sorted by id) and
    kept when the circumscribed circles overlap, with the exact IoU, in one compiled pass
    (:func:`~.box_kernels.frame_pair_ious`)."""
    det_frame = np.asarray(det_frame, dtype=np.int64)
    gt_frame = np.asarray(gt_frame, dtype=np.int64)
    det_boxes = np.ascontiguousarray(np.asarray(det_boxes, dtype=float).reshape(-1, 5))
    gt_boxes = np.ascontiguousarray(np.asarray(gt_boxes, dtype=float).reshape(-1, 5))
    go = np.argsort(gt_frame, kind="stable")
    gf = gt_frame[go]
    start = np.searchsorted(gf, det_frame, side="left")
    stop = np.searchsorted(gf, det_frame, side="right")
    cd = _corners(det_boxes)
    cg = _corners(gt_boxes)
    i_det, i_gt, iou = frame_pair_ious(start, stop, go, det_boxes, gt_boxes, cd, cg,
                                       np.cos(det_boxes[:, 2]), np.sin(det_boxes[:, 2]),
                                       np.cos(gt_boxes[:, 2]), np.sin(gt_boxes[:, 2]))
    pos = iou > 0.0
    return i_det[pos], i_gt[pos], iou[pos]


def _corners(boxes: np.ndarray) -> np.ndarray:
    """:func:`box_corners` (n, 4, 2) of (n, 5) boxes."""
    return box_corners(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3], boxes[:, 4])


def average_precision(det_frame: np.ndarray, det_boxes: np.ndarray, det_scores: np.ndarray,
                      gt_frame: np.ndarray, gt_boxes: np.ndarray,
                      thresholds: tuple[float, ...] = IOU_THRESHOLDS,
                      ranking: str = "global") -> dict[float, float]:
    """AP per IoU threshold over many frames (numpy API; module docstring for the rules).

    Detections ``det_boxes`` (n, 5) with ``det_scores`` (n,) and ground truth ``gt_boxes``
    (k, 5) (``x, y, yaw, length, width``) carry an integer frame id (one frame = one
    (cycle, ego)); ``ranking="per_frame"`` orders frames by id."""
    if ranking not in ("global", "per_frame"):
        raise ValueError(f"ranking: {ranking!r} is not global or per_frame")
    det_frame = np.asarray(det_frame, dtype=np.int64)
    det_scores = np.asarray(det_scores, dtype=float)
    det_boxes = np.asarray(det_boxes, dtype=float).reshape(-1, 5)
    gt_boxes = np.asarray(gt_boxes, dtype=float).reshape(-1, 5)
    n_gt = len(gt_boxes)
    i_det, i_gt, iou = candidate_pairs(det_frame, det_boxes, gt_frame, gt_boxes)
    # per detection, its candidate ground truths by decreasing IoU
    po = np.lexsort((-iou, i_det))
    i_det, i_gt, iou = i_det[po], i_gt[po], iou[po]
    first = np.searchsorted(i_det, np.arange(len(det_frame)), side="left")
    last = np.searchsorted(i_det, np.arange(len(det_frame)), side="right")
    # matching order: per frame, decreasing score (frames are independent)
    order = np.lexsort((-det_scores, det_frame))
    out = {}
    for thr in thresholds:
        # the free ground truth of highest IoU decides (OpenCOOD's greedy rule)
        tp = greedy_true_positives(order.astype(np.int64), first.astype(np.int64),
                                   last.astype(np.int64), i_gt.astype(np.int64),
                                   iou.astype(np.float64), int(n_gt), float(thr))
        rank = np.argsort(-det_scores, kind="stable") if ranking == "global" else order
        out[thr] = voc_ap(tp[rank], n_gt)
    return out


def average_precision_frames(frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                             thresholds: tuple[float, ...] = IOU_THRESHOLDS,
                             ranking: str = "global") -> dict[float, float]:
    """AP per IoU threshold over a list of frames ``(det (n, 5), scores (n,), gt (k, 5))``,
    one per (cycle, ego), in the order used by ``ranking="per_frame"``."""
    def cat(parts, width):
        parts = [np.asarray(p, dtype=float).reshape(-1, width) for p in parts]
        return np.concatenate(parts) if parts else np.zeros((0, width))

    dfr = np.concatenate([np.full(len(f[1]), i) for i, f in enumerate(frames)]
                         or [np.zeros(0)])
    gfr = np.concatenate([np.full(len(f[2]), i) for i, f in enumerate(frames)]
                         or [np.zeros(0)])
    return average_precision(dfr.astype(np.int64), cat([f[0] for f in frames], 5),
                             cat([f[1] for f in frames], 1).ravel(), gfr.astype(np.int64),
                             cat([f[2] for f in frames], 5), thresholds, ranking)


# ----------------------------------------------------------------------- table interface


_BOX_COLS = ["x", "y", "yaw", "length", "width"]


def ground_truth_for_egos(ground_truth: pd.DataFrame, egos: pd.DataFrame,
                          r_req_m: float) -> pd.DataFrame:
    """Rows (cycle, ego, vehicle, x, y, yaw, length, width): every other vehicle within
    ``r_req_m`` of each ego. ``egos`` has columns cycle, ego, ego_x, ego_y."""
    m = egos.merge(ground_truth, on="cycle", how="inner")
    m = m[m["vehicle"] != m["ego"]]
    d = np.hypot(m["x"].to_numpy() - m["ego_x"].to_numpy(),
                 m["y"].to_numpy() - m["ego_y"].to_numpy())
    return m[d <= r_req_m].reset_index(drop=True)


def evaluate(detections: pd.DataFrame, ground_truth: pd.DataFrame, r_req_m: float,
             egos: pd.DataFrame | None = None, ranking: str = "global",
             visible: pd.DataFrame | None = None, visible_only: bool = False,
             drop_ego_detections: bool = True,
             thresholds: tuple[float, ...] = IOU_THRESHOLDS) -> dict:
    """mAP of an ego's held detections against ground truth.

    ``detections``: cycle, ego, x, y, yaw, length, width, score (source ignored);
    ``ground_truth``: cycle, vehicle, x, y, yaw, length, width, is_cav. ``egos``: cycle, ego
    and optionally ego_x, ego_y; by default the egos are the CAVs of the ground truth of each
    cycle, placed at their ground-truth position. ``visible`` (cycle, ego, vehicle) lists the
    vehicles with >= 1 point in the ego's fused view, used when ``visible_only``.

    Returns ``map_03, map_05, map_07`` (for the default thresholds), ``ap`` {threshold: AP},
    ``n_gt``, ``n_det`` (scored detections), ``n_frames``, ``ranking``."""
    gt = ground_truth
    if egos is None:
        egos = gt.loc[gt["is_cav"].astype(bool), ["cycle", "vehicle"]].rename(
            columns={"vehicle": "ego"})
    egos = egos[["cycle", "ego"] + [c for c in ("ego_x", "ego_y") if c in egos.columns]]
    if "ego_x" not in egos.columns:
        pos = gt[["cycle", "vehicle", "x", "y"]].rename(
            columns={"vehicle": "ego", "x": "ego_x", "y": "ego_y"})
        egos = egos.merge(pos, on=["cycle", "ego"], how="inner")
    egos = egos.drop_duplicates(["cycle", "ego"]).sort_values(["cycle", "ego"])
    g = ground_truth_for_egos(gt, egos, r_req_m)
    if visible_only:
        if visible is None:
            raise ValueError("visible_only needs the visible (cycle, ego, vehicle) table")
        g = g.merge(visible[["cycle", "ego", "vehicle"]].drop_duplicates(),
                    on=["cycle", "ego", "vehicle"], how="inner")
    det = detections.merge(egos, on=["cycle", "ego"], how="inner")
    dd = np.hypot(det["x"].to_numpy() - det["ego_x"].to_numpy(),
                  det["y"].to_numpy() - det["ego_y"].to_numpy())
    det = det[dd <= r_req_m]
    if drop_ego_detections and len(det):
        own = gt[["cycle", "vehicle"] + _BOX_COLS].rename(
            columns={"vehicle": "ego", **{c: "own_" + c for c in _BOX_COLS}})
        det = det.merge(own, on=["cycle", "ego"], how="left")
        has = det["own_x"].notna().to_numpy()
        iou_own = np.zeros(len(det))
        if has.any():
            iou_own[has] = iou_pairs(det.loc[has, _BOX_COLS].to_numpy(float),
                                     det.loc[has, ["own_" + c for c in _BOX_COLS]]
                                     .to_numpy(float))
        det = det[iou_own <= 0.1]
    # frame id of each (cycle, ego) in sorted order
    fid = pd.Series(np.arange(len(egos)),
                    index=pd.MultiIndex.from_frame(egos[["cycle", "ego"]]))
    d_f = fid.reindex(pd.MultiIndex.from_frame(det[["cycle", "ego"]])).to_numpy()
    g_f = fid.reindex(pd.MultiIndex.from_frame(g[["cycle", "ego"]])).to_numpy()
    ap = average_precision(d_f.astype(np.int64), det[_BOX_COLS].to_numpy(float),
                           det["score"].to_numpy(float), g_f.astype(np.int64),
                           g[_BOX_COLS].to_numpy(float), thresholds, ranking)
    out = {"ap": ap, "n_gt": int(len(g)), "n_det": int(len(det)), "n_frames": int(len(egos)),
           "ranking": ranking}
    for thr in thresholds:
        out[f"map_{int(round(thr * 10)):02d}"] = ap[thr]
    return out


def evaluate_held(detections: pd.DataFrame, ground_truth: pd.DataFrame,
                  cfg: PerceptionConfig) -> dict:
    """:func:`evaluate` of a run's held detections with the scenario's evaluation keys, and
    the evaluation made explicit for ``run.json`` / ``metrics.json`` (``evaluation``: region,
    egos, ranking, ground-truth rule and counts).

    Egos: every CAV present in a measured cycle, at its true position. Region: a disc of
    ``r_req_m`` around the ego for both ground truth and detections. With
    ``cfg.eval_visible_only`` the ground truth keeps only vehicles with at least one LiDAR
    point in any CAV's frame of that cycle (``ground_truth.visible``, OPV2V's labelling)."""
    gt = ground_truth
    egos = gt.loc[gt["is_cav"].astype(bool), ["cycle", "vehicle", "x", "y"]].rename(
        columns={"vehicle": "ego", "x": "ego_x", "y": "ego_y"})
    visible = None
    if cfg.eval_visible_only:
        vis = gt.loc[gt["visible"].astype(bool), ["cycle", "vehicle"]]
        visible = egos[["cycle", "ego"]].merge(vis, on="cycle", how="inner")
    ev = evaluate(detections, gt, cfg.r_req_m, egos=egos, ranking=cfg.eval_ranking,
                  visible=visible, visible_only=cfg.eval_visible_only)
    ev["evaluation"] = {
        "region": {"shape": "disc around each ego", "radius_m": float(cfg.r_req_m),
                   "applies_to": "ground truth and detections (centres)"},
        "egos": "every CAV present in a measured cycle (ground-truth position)",
        "ground_truth": ("vehicles with >= 1 LiDAR point in any CAV's frame (OPV2V)"
                         if cfg.eval_visible_only else "every other vehicle in the region"),
        "ranking": ev["ranking"], "visible_only": bool(cfg.eval_visible_only),
        "iou_thresholds": list(IOU_THRESHOLDS),
        "n_gt": ev["n_gt"], "n_det": ev["n_det"], "n_frames": ev["n_frames"]}
    return ev
