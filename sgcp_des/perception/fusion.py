"""Early fusion (points, densities) and late fusion (detection merge).

Early fusion at a leader ``h`` (SGCP paper Sec. III-A, eq. ``rho_hat``): the fused point set is
the union of the leader's own frame and the points of the cells each member ``m`` uploaded;
points from different sensors are distinct returns, so no de-duplication is done. Its density
per cell is

    rho_hat_h,g = rho_h,g + sum_{m in S_h \\ {h}} sum_k x^k_{m,h,g} rho_m,g ,

i.e. the leader's own density plus each member's density over the cells it delivered.
Non-leaders use their own ``rho_i,g``.

Late fusion (paper Sec. III-B; Arnold et al.'s NMS merge): an ego merges its own detection list
with the lists it received: boxes are taken in decreasing score and every box whose BEV IoU
with an already kept box exceeds ``late_fusion_iou`` joins that box's cluster; each cluster is
represented by its highest-scoring box. The paper's utility abstraction of this step is
``F_g^late = max_k f(rho_hat_k,g)`` (:func:`late_utility`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .box_kernels import corners, nms_groups, nms_packed, nms_suppress
from .detector import Detections
from .lidar import PointCloud


def early_fusion(own: PointCloud, received: Sequence[tuple[PointCloud, np.ndarray | None]],
                 ) -> PointCloud:
    """Fused point cloud of a leader: its own frame plus, for each ``(member_frame, cells)``,
    the member's points in ``cells`` (all of its points when ``cells`` is None)."""
    parts = [own]
    for frame, cells in received:
        parts.append(frame if cells is None else frame.select_cells(cells))
    return PointCloud.concat(parts, own.grid_m)


def sum_densities(maps: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray,
                                                                          np.ndarray]:
    """Cell-wise sum of sparse density maps ``[(cells, rho), ...]`` -> ``(cells, rho)``
    (cells sorted, unique)."""
    maps = [(np.asarray(c, dtype=np.int64), np.asarray(r, dtype=float)) for c, r in maps]
    if not maps:
        return np.empty(0, dtype=np.int64), np.empty(0)
    cells = np.concatenate([c for c, _ in maps])
    rho = np.concatenate([r for _, r in maps])
    u, inv = np.unique(cells, return_inverse=True)
    return u, np.bincount(inv, weights=rho, minlength=len(u))


def fused_density(own: tuple[np.ndarray, np.ndarray],
                  uploads: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``rho_hat_h,g`` of a leader (paper eq. rho_hat): own ``(cells, rho)`` plus, for each
    member upload ``(member_cells, member_rho, uploaded_cells)``, the member's densities over
    ``uploaded_cells`` (all its cells when None). Returns ``(cells, rho_hat)``, points/m^2."""
    maps = [own]
    for cells, rho, up in uploads:
        cells = np.asarray(cells, dtype=np.int64)
        rho = np.asarray(rho, dtype=float)
        if up is not None:
            m = np.isin(cells, np.asarray(up, dtype=np.int64))
            cells, rho = cells[m], rho[m]
        maps.append((cells, rho))
    return sum_densities(maps)


def late_utility(maps: Sequence[tuple[np.ndarray, np.ndarray]],
                 f: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``F_g^late = max_k f(rho_hat_k,g)`` over the vehicles' density maps ``[(cells,
    rho_hat), ...]`` (paper Sec. III-B); cells absent from every map have F = f(0) = 0 and
    are not returned."""
    if not maps:
        return np.empty(0, dtype=np.int64), np.empty(0)
    cells = np.concatenate([np.asarray(c, dtype=np.int64) for c, _ in maps])
    val = np.concatenate([np.asarray(f(np.asarray(r, dtype=float)), dtype=float)
                          for _, r in maps])
    u, inv = np.unique(cells, return_inverse=True)
    out = np.full(len(u), -np.inf)
    np.maximum.at(out, inv, val)
    return u, out


def nms_keep(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Indices kept by greedy BEV NMS (in decreasing score): a box is suppressed when its
    IoU with a kept box exceeds ``iou_threshold``. ``boxes`` (n, 5) ``x, y, yaw, l, w``.

    Only pairs whose circumscribed circles overlap can have IoU > 0, so the exact rotated IoU
    is computed for those pairs only, and only while the lower-scored box is still alive (a
    late-fusion merge of 20 lists has a few hundred boxes but only a few overlapping pairs
    per box); the greedy pass runs compiled (:func:`~.box_kernels.nms_suppress`)."""
    n = len(scores)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-np.asarray(scores), kind="stable")
    b = np.ascontiguousarray(np.asarray(boxes, dtype=float).reshape(-1, 5)[order])
    cos_b, sin_b = np.cos(b[:, 2]), np.sin(b[:, 2])
    alive = nms_suppress(b, corners(b, cos_b, sin_b), cos_b, sin_b, float(iou_threshold))
    return order[alive].astype(np.int64)


def late_fusion(lists: Sequence[Detections], iou_threshold: float,
                source: str | None = None) -> Detections:
    """Merge of detection lists (own first, then received) by BEV IoU clustering / NMS,
    keeping the highest-scoring box of each cluster; ``source`` relabels the result. The
    lists are merged packed (:meth:`Detections.packed`: one concatenation for all float and
    one for all integer columns) and :func:`nms_keep`'s greedy pass runs on them in one
    compiled call (:func:`~.box_kernels.nms_packed`; the headings' cosines and sines are
    numpy's)."""
    allx = Detections.concat(list(lists))
    if len(allx) == 0:
        return allx if source is None else allx.with_source(source)
    fl, it = allx.packed()
    keep = nms_packed(fl, np.cos(fl[2]), np.sin(fl[2]), float(iou_threshold))
    src = allx.source[keep] if source is None else np.full(len(keep), source, dtype=object)
    return Detections.from_packed(np.take(fl, keep, axis=1), np.take(it, keep, axis=1), src)


def late_fusion_many(groups: Sequence[Sequence[Detections]], iou_threshold: float,
                     ) -> tuple[Detections, np.ndarray]:
    """What many egos hold at once: ``groups[k]`` with one list is held as it is, with more
    it is merged by :func:`late_fusion` (own first, then received). Returns the rows of all
    held lists, ego after ego, and the number of rows per ego: the same floats and integers
    as ``Detections.concat`` of each group's result, bit for bit, and the same labels after
    :meth:`Detections.columns` (the label array's dtype may differ where labels are text
    arrays: here it is that of all distinct lists' labels), unless at most one group holds rows
    (then ``Detections.concat`` returns that list itself, whose columns need not be float64;
    the caller keeps that path).

    Every distinct list (a broadcast is one object shared by all its receivers) is packed
    once, the headings' cosines and sines are taken once over all of them, and the greedy
    NMS of every merged group runs in one compiled call (:func:`~.box_kernels.nms_groups`).
    Bit for bit rests on two machine facts, true here (numpy 2.4.6 on AVX2, numba 0.68)
    and guarded by the bitwise unit test against :func:`late_fusion`: numpy's ``cos`` /
    ``sin`` give the same bits for an element whatever its position and the array's length
    (SIMD body or remainder loop), and :func:`~.box_kernels.nms_packed` compiled inside
    ``nms_groups`` gives the same floats as its own dispatch (no ``fastmath``, numba's SVML
    off)."""
    index: dict[int, int] = {}
    parts: list[Detections] = []
    part_ids: list[int] = []
    bounds = [0]
    merge = np.zeros(len(groups), dtype=np.bool_)
    for g, lists in enumerate(groups):
        merge[g] = len(lists) > 1
        for d in lists:
            p = index.get(id(d))
            if p is None:
                p = index[id(d)] = len(parts)
                parts.append(d)
            part_ids.append(p)
        bounds.append(len(part_ids))
    n_rows = np.array([len(d) for d in parts], dtype=np.int64)
    start = np.zeros(len(parts), dtype=np.int64)
    if len(parts) > 1:
        np.cumsum(n_rows[:-1], out=start[1:])
    packs = [d.packed() for d in parts]
    if packs:
        fl = np.concatenate([f for f, _ in packs], axis=1)
        it = np.concatenate([i for _, i in packs], axis=1)
        src = np.concatenate([d.source for d in parts])
    else:
        fl, it, src = np.zeros((6, 0)), np.zeros((2, 0), dtype=np.int64), np.zeros(0, object)
    keep, counts = nms_groups(fl, np.cos(fl[2]), np.sin(fl[2]), start, n_rows,
                              np.array(part_ids, dtype=np.int64),
                              np.array(bounds, dtype=np.int64), merge, float(iou_threshold))
    return (Detections.from_packed(np.take(fl, keep, axis=1), np.take(it, keep, axis=1),
                                   src[keep]), counts)
