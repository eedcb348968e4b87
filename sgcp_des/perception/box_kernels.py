"""Compiled rotated-rectangle intersection (numba, ``cache=True``): the per-pair loop behind
:func:`~sgcp_des.perception.evaluation.intersection_area_pairs`.

The numpy formulation builds (P, 24) candidate-vertex arrays and a dozen temporaries per call;
late fusion and the evaluation call it thousands of times on a few hundred pairs, where the call
chain, not the arithmetic, is the cost. This kernel walks each pair once with the same
arithmetic in the same order, so its areas equal the numpy ones to the bit: the corners and
their cosines / sines come from numpy (:func:`~sgcp_des.perception.grid.box_corners`), and the
sums over the 24 vertex slots follow numpy's pairwise summation of a 24-element row (eight
running partial sums, then ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))``). The one
exception is a pair of coincident boxes, whose vertices tie in angle: numpy's unstable sort
orders such ties arbitrarily, this kernel stably, and the areas may then differ in the last
bits (relative 1e-15).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: candidate vertices per pair: 4 + 4 corners and 16 edge crossings
N_VERTS = 24


@njit(cache=True)
def _sum24(a):
    """numpy's pairwise sum of a 24-element row (``np.add.reduce`` on a contiguous axis)."""
    r0 = a[0] + a[8] + a[16]
    r1 = a[1] + a[9] + a[17]
    r2 = a[2] + a[10] + a[18]
    r3 = a[3] + a[11] + a[19]
    r4 = a[4] + a[12] + a[20]
    r5 = a[5] + a[13] + a[21]
    r6 = a[6] + a[14] + a[22]
    r7 = a[7] + a[15] + a[23]
    return ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))


@njit(cache=True)
def _inside(px, py, x, y, c, s, half_l, half_w, eps):
    """Whether point (px, py) lies inside (or on) the rectangle centred (x, y) with heading
    cosine / sine ``c``, ``s`` and half-extents ``half_l``, ``half_w`` (m)."""
    dx = px - x
    dy = py - y
    u = c * dx + s * dy
    v = -s * dx + c * dy
    return abs(u) <= half_l + eps and abs(v) <= half_w + eps


@njit(cache=True)
def _pair_area(a, b, ca, cb, cos_a, sin_a, cos_b, sin_b, i, j, vx, vy, ok, ang, idx, sx, sy,
               term):
    """Intersection area of rectangle ``a[i]`` with ``b[j]`` (arrays as in
    :func:`intersection_areas`; the rest is scratch of N_VERTS entries)."""
    eps = 1e-9
    hla = 0.5 * a[i, 3]
    hwa = 0.5 * a[i, 4]
    hlb = 0.5 * b[j, 3]
    hwb = 0.5 * b[j, 4]
    for k in range(4):
        vx[k] = ca[i, k, 0]
        vy[k] = ca[i, k, 1]
        ok[k] = _inside(ca[i, k, 0], ca[i, k, 1], b[j, 0], b[j, 1], cos_b[j], sin_b[j],
                        hlb, hwb, eps)
        vx[4 + k] = cb[j, k, 0]
        vy[4 + k] = cb[j, k, 1]
        ok[4 + k] = _inside(cb[j, k, 0], cb[j, k, 1], a[i, 0], a[i, 1], cos_a[i], sin_a[i],
                            hla, hwa, eps)
    _crossings(ca, cb, i, j, vx, vy, ok)
    nv = 0
    for q in range(N_VERTS):
        if ok[q]:
            idx[nv] = q
            nv += 1
        else:
            vx[q] = 0.0
            vy[q] = 0.0
    if nv < 3:
        return 0.0
    mx = _sum24(vx) / nv
    my = _sum24(vy) / nv
    # the present vertices by angle about their mean (stable); the absent ones would sort
    # last (angle inf) and are replaced by the first vertex: closing edges of zero area
    for q in range(nv):
        ang[q] = np.arctan2(vy[idx[q]] - my, vx[idx[q]] - mx)
    _argsort_small(ang, idx, nv)
    for q in range(N_VERTS):
        src = idx[q] if q < nv else idx[0]
        sx[q] = vx[src]
        sy[q] = vy[src]
    for q in range(N_VERTS):
        q1 = (q + 1) % N_VERTS
        term[q] = sx[q] * sy[q1] - sx[q1] * sy[q]
    return 0.5 * abs(_sum24(term))


@njit(cache=True)
def _crossings(ca, cb, i, j, vx, vy, ok):
    """Edge crossings of ``ca[i]``'s edges ``e`` with ``cb[j]``'s edges ``f`` into vertex
    slots ``8 + 4 e + f`` (``ok`` where the segments cross)."""
    for e in range(4):
        e1 = (e + 1) % 4
        r0 = ca[i, e1, 0] - ca[i, e, 0]
        r1 = ca[i, e1, 1] - ca[i, e, 1]
        for f in range(4):
            f1 = (f + 1) % 4
            s0 = cb[j, f1, 0] - cb[j, f, 0]
            s1 = cb[j, f1, 1] - cb[j, f, 1]
            w0 = cb[j, f, 0] - ca[i, e, 0]
            w1 = cb[j, f, 1] - ca[i, e, 1]
            den = r0 * s1 - r1 * s0
            good = False
            t = 0.0
            if abs(den) > 1e-12:
                t = (w0 * s1 - w1 * s0) / den
                u = (w0 * r1 - w1 * r0) / den
                good = t >= 0 and t <= 1 and u >= 0 and u <= 1
                if not good:
                    t = 0.0
            q = 8 + 4 * e + f
            vx[q] = ca[i, e, 0] + t * r0
            vy[q] = ca[i, e, 1] + t * r1
            ok[q] = good


@njit(cache=True)
def _argsort_small(key, idx, n):
    """Reorder ``idx[:n]`` stably by ``key[:n]`` (``key[q]`` belongs to ``idx[q]``; insertion
    sort, both arrays permuted together)."""
    for q in range(1, n):
        k = key[q]
        v = idx[q]
        z = q - 1
        while z >= 0 and key[z] > k:
            key[z + 1] = key[z]
            idx[z + 1] = idx[z]
            z -= 1
        key[z + 1] = k
        idx[z + 1] = v


@njit(cache=True)
def _scratch():
    return (np.empty(N_VERTS), np.empty(N_VERTS), np.empty(N_VERTS, dtype=np.bool_),
            np.empty(N_VERTS), np.empty(N_VERTS, dtype=np.int64), np.empty(N_VERTS),
            np.empty(N_VERTS), np.empty(N_VERTS))


@njit(cache=True)
def intersection_areas(a, b, ca, cb, cos_a, sin_a, cos_b, sin_b):
    """BEV intersection area (P,) in m^2 of rectangles ``a[p]``, ``b[p]`` ((P, 5) ``x, y,
    yaw, length, width``) with corners ``ca``, ``cb`` (P, 4, 2) and heading cosines / sines
    (P,). Candidate vertices are the corners of either box inside the other and the edge
    crossings, ordered by angle about their mean (shoelace formula; fewer than 3: area 0)."""
    vx, vy, ok, ang, idx, sx, sy, term = _scratch()
    out = np.zeros(a.shape[0])
    for p in range(a.shape[0]):
        out[p] = _pair_area(a, b, ca, cb, cos_a, sin_a, cos_b, sin_b, p, p, vx, vy, ok, ang,
                            idx, sx, sy, term)
    return out


@njit(cache=True)
def corners(b, cos_b, sin_b):
    """Corners (n, 4, 2) of boxes ``b`` (n, 5) with heading cosines / sines ``cos_b``,
    ``sin_b``: :func:`~sgcp_des.perception.grid.box_corners`' arithmetic (front-left,
    rear-left, rear-right, front-right; ``x + c lx - s ly``, ``y + s lx + c ly``)."""
    out = np.empty((b.shape[0], 4, 2))
    for i in range(b.shape[0]):
        c = cos_b[i]
        s = sin_b[i]
        for k in range(4):
            lx = b[i, 3] * (0.5 if k == 0 or k == 3 else -0.5)
            ly = b[i, 4] * (0.5 if k < 2 else -0.5)
            out[i, k, 0] = b[i, 0] + c * lx - s * ly
            out[i, k, 1] = b[i, 1] + s * lx + c * ly
    return out


@njit(cache=True)
def _apart(c, i, j, ax, ay):
    """:func:`_apart2` of two boxes of the same corner array."""
    return _apart2(c, c, i, j, ax, ay)


@njit(cache=True)
def _apart2(ca, cb, i, j, ax, ay):
    """Whether the corners ``ca[i]`` and ``cb[j]`` ((n, 4, 2) arrays) project onto the axis
    (ax, ay) or its normal as intervals more than 1e-6 m apart (a separating axis: the
    rectangles are disjoint by far more than the 1e-9 m inside tolerance of
    :func:`_pair_area`, which then finds no vertex and an area of exactly 0)."""
    for axis in range(2):
        px = ax if axis == 0 else -ay
        py = ay if axis == 0 else ax
        lo_i = hi_i = ca[i, 0, 0] * px + ca[i, 0, 1] * py
        lo_j = hi_j = cb[j, 0, 0] * px + cb[j, 0, 1] * py
        for k in range(1, 4):
            pi = ca[i, k, 0] * px + ca[i, k, 1] * py
            pj = cb[j, k, 0] * px + cb[j, k, 1] * py
            lo_i = min(lo_i, pi)
            hi_i = max(hi_i, pi)
            lo_j = min(lo_j, pj)
            hi_j = max(hi_j, pj)
        if lo_j > hi_i + 1e-6 or lo_i > hi_j + 1e-6:
            return True
    return False


@njit(cache=True)
def nms_suppress(b, c, cos_b, sin_b, iou_threshold):
    """Greedy NMS over boxes ``b`` (n, 5) already in decreasing score, corners ``c``
    (n, 4, 2): ``keep`` (n,) bool. Box ``j`` is suppressed by a kept ``i < j`` whose
    circumscribed circle overlaps its own (:func:`_circles_meet`) and whose IoU with it
    exceeds ``iou_threshold``; the IoU is computed only for such pairs while ``j`` is still
    alive, not for pairs with a separating axis (for a threshold >= 0), and not where the
    overlap of the inscribed discs alone decides it (:func:`_iou_lower_bound`). Whether
    ``i`` suppresses ``j`` depends on that pair alone, so each kept ``i`` visits only the
    boxes of its own and the eight neighbouring cells of a square grid whose side is the
    largest sum of half-diagonals (no box farther can meet it)."""
    n = b.shape[0]
    vx, vy, ok, ang, idx, sx, sy, term = _scratch()
    half = np.empty(n)
    h_max = 0.0
    for i in range(n):
        half[i] = 0.5 * np.hypot(b[i, 3], b[i, 4])
        h_max = max(h_max, half[i])
    side = 2.0 * h_max * (1.0 + 1e-6) + 1e-6       # far above _circles_meet's own margin
    start, by_cell, gx, gy, nx, ny = _grid_cells(b, side)
    alive = np.ones(n, dtype=np.bool_)
    for i in range(n):
        if not alive[i]:
            continue
        for cx in range(max(gx[i] - 1, 0), min(gx[i] + 2, nx)):
            for cy in range(max(gy[i] - 1, 0), min(gy[i] + 2, ny)):
                q = cx * ny + cy
                for t in range(start[q], start[q + 1]):
                    j = by_cell[t]
                    if (j > i and alive[j] and _meets(b, i, j, half[i] + half[j])
                            and _suppresses(b, c, cos_b, sin_b, i, j, iou_threshold, vx, vy,
                                            ok, ang, idx, sx, sy, term)):
                        alive[j] = False
    return alive


@njit(cache=True)
def _grid_cells(b, side):
    """The box centres binned on a square grid of side ``side`` m over their bounding box
    (one cell when that grid would be large against the number of boxes): ``(start,
    boxes, gx, gy, nx, ny)`` with the boxes of cell ``q = gx ny + gy`` at ``boxes[start[q]:
    start[q + 1]]`` (counting sort)."""
    n = b.shape[0]
    gx = np.zeros(n, dtype=np.int64)
    gy = np.zeros(n, dtype=np.int64)
    nx = ny = 1
    if n > 0:
        x0, y0 = b[:, 0].min(), b[:, 1].min()
        wx = np.floor((b[:, 0].max() - x0) / side) + 1.0
        wy = np.floor((b[:, 1].max() - y0) / side) + 1.0
        if np.isfinite(wx) and np.isfinite(wy) and wx * wy <= 16.0 * n + 1024.0:
            nx, ny = int(wx), int(wy)
            for i in range(n):
                gx[i] = min(int(np.floor((b[i, 0] - x0) / side)), nx - 1)
                gy[i] = min(int(np.floor((b[i, 1] - y0) / side)), ny - 1)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        start[gx[i] * ny + gy[i] + 1] += 1
    for q in range(nx * ny):
        start[q + 1] += start[q]
    fill = start[:-1].copy()
    boxes = np.empty(n, dtype=np.int64)
    for i in range(n):
        q = gx[i] * ny + gy[i]
        boxes[fill[q]] = i
        fill[q] += 1
    return start, boxes, gx, gy, nx, ny


@njit(cache=True)
def _suppresses(b, c, cos_b, sin_b, i, j, iou_threshold, vx, vy, ok, ang, idx, sx, sy, term):
    """Whether kept box ``i`` suppresses ``j`` (their circles meet): IoU above the
    threshold, decided without the polygon clipping where a separating axis (IoU 0) or the
    inscribed discs' overlap (IoU clearly above) settle it."""
    if iou_threshold >= 0.0 and (_apart(c, i, j, cos_b[i], sin_b[i])
                                 or _apart(c, i, j, cos_b[j], sin_b[j])):
        return False            # disjoint: IoU 0, never above the threshold
    if _iou_lower_bound(b, i, j) > iou_threshold + 1e-7:
        return True
    return _pair_iou(b, b, c, c, cos_b, sin_b, cos_b, sin_b, i, j, vx, vy, ok, ang, idx, sx,
                     sy, term) > iou_threshold


@njit(cache=True)
def _iou_lower_bound(b, i, j):
    """A lower bound of the IoU of boxes ``b[i]`` and ``b[j]``: the overlap of their
    inscribed discs (radius half the width, at the centre; a lens) over the largest union
    that overlap allows. Far below the exact IoU for a partial overlap, but above a low
    threshold for two detections of one vehicle, which then need no polygon clipping (the
    decision, hence the kept boxes, are the same: the caller asks it to exceed the
    threshold by a margin far above the rounding of either computation)."""
    r1 = 0.5 * min(b[i, 3], b[i, 4])
    r2 = 0.5 * min(b[j, 3], b[j, 4])
    d = np.hypot(b[i, 0] - b[j, 0], b[i, 1] - b[j, 1])
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2) or 2.0 * d * min(r1, r2) == 0.0:  # (a NaN d keeps the lens path)
        # one disc inside the other; or centres so close (d subnormal) that the law of
        # cosines' denominators underflow to 0: the limit d -> 0 of the lens
        lens = np.pi * min(r1, r2) ** 2
    else:
        c1 = min(max((d * d + r1 * r1 - r2 * r2) / (2.0 * d * r1), -1.0), 1.0)
        c2 = min(max((d * d + r2 * r2 - r1 * r1) / (2.0 * d * r2), -1.0), 1.0)
        k = (-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2)
        lens = r1 * r1 * np.arccos(c1) + r2 * r2 * np.arccos(c2) - 0.5 * np.sqrt(max(k, 0.0))
    union = b[i, 3] * b[i, 4] + b[j, 3] * b[j, 4] - lens
    if not union > 0.0:
        return 0.0
    return max(lens, 0.0) / union


@njit(cache=True)
def nms_packed(fl, cos_y, sin_y, iou_threshold):
    """:func:`~sgcp_des.perception.fusion.nms_keep` in one call on packed detections ``fl``
    (6, n) (rows ``x, y, yaw, length, width, score``) with heading cosines / sines (n,):
    the rows in decreasing score (stable), their corners, :func:`nms_suppress`; returns the
    kept indices in that order."""
    return _nms_columns(fl, cos_y, sin_y, np.arange(fl.shape[1]), iou_threshold)


@njit(cache=True)
def _nms_columns(fl, cos_y, sin_y, cols, iou_threshold):
    """:func:`nms_packed` of the columns ``cols`` of ``fl`` (as if they were packed alone, in
    that order), gathered once in decreasing score (stable); returns the kept positions
    into ``cols``, in that order."""
    k = cols.size
    neg = np.empty(k)
    for q in range(k):
        neg[q] = -fl[5, cols[q]]
    order = np.argsort(neg, kind="mergesort")
    b = np.empty((k, 5))
    cb = np.empty(k)
    sb = np.empty(k)
    for q in range(k):
        r = cols[order[q]]
        for f in range(5):
            b[q, f] = fl[f, r]
        cb[q] = cos_y[r]
        sb[q] = sin_y[r]
    alive = nms_suppress(b, corners(b, cb, sb), cb, sb, iou_threshold)
    return order[alive]


@njit(cache=True)
def nms_groups(fl, cos_y, sin_y, part_start, part_len, part_ids, group_bounds, merge,
               iou_threshold):
    """:func:`nms_packed` of many groups of packed detections in one call. The columns of
    ``fl`` (6, n) (with their heading cosines / sines (n,)) hold parts one after another,
    part ``p`` at columns ``[part_start[p], part_start[p] + part_len[p])``; group ``g``
    is the parts ``part_ids[group_bounds[g]:group_bounds[g + 1]]`` in that order (a part
    may be in many groups). A group with ``merge[g]`` keeps :func:`nms_packed`'s columns of
    its parts' union (gathered in group order: the same floats as that union packed by one
    concatenation, so the same kept rows in the same order), one without keeps all its
    columns; ``iou_threshold`` is the BEV IoU (dimensionless) above which a box is
    suppressed. Returns the kept columns (of ``fl``) of all groups, group after group, and
    the number kept per group."""
    n_g = group_bounds.size - 1
    total = 0
    for t in range(part_ids.size):
        total += part_len[part_ids[t]]
    out = np.empty(total, dtype=np.int64)
    counts = np.zeros(n_g, dtype=np.int64)
    cols = np.empty(total, dtype=np.int64)
    m = 0
    for g in range(n_g):
        k = 0
        for t in range(group_bounds[g], group_bounds[g + 1]):
            p = part_ids[t]
            for q in range(part_len[p]):
                cols[k] = part_start[p] + q
                k += 1
        if not merge[g]:
            out[m:m + k] = cols[:k]
            counts[g] = k
            m += k
            continue
        if k == 0:
            continue
        keep = _nms_columns(fl, cos_y, sin_y, cols[:k], iou_threshold)
        for q in range(keep.size):
            out[m + q] = cols[keep[q]]
        counts[g] = keep.size
        m += keep.size
    return out[:m], counts


@njit(cache=True)
def _pair_iou(a, b, ca, cb, cos_a, sin_a, cos_b, sin_b, i, j, vx, vy, ok, ang, idx, sx, sy,
              term):
    """Rotated BEV IoU of ``a[i]`` and ``b[j]`` (as numpy's ``iou_pairs``: clipped to [0, 1],
    0 for an empty union)."""
    inter = _pair_area(a, b, ca, cb, cos_a, sin_a, cos_b, sin_b, i, j, vx, vy, ok, ang, idx,
                       sx, sy, term)
    union = a[i, 3] * a[i, 4] + b[j, 3] * b[j, 4] - inter
    if not union > 0:
        return 0.0
    return min(max(inter / union, 0.0), 1.0)


@njit(cache=True)
def _circles_meet(a, b, i, j):
    """Whether the circumscribed circles of ``a[i]`` and ``b[j]`` overlap (centre distance
    below the sum of the half-diagonals, as ``0.5 (diag_a + diag_b)``; :func:`_within`)."""
    reach = 0.5 * (np.hypot(a[i, 3], a[i, 4]) + np.hypot(b[j, 3], b[j, 4]))
    return _within(a[i, 0] - b[j, 0], a[i, 1] - b[j, 1], reach)


@njit(cache=True)
def _meets(b, i, j, reach):
    """:func:`_circles_meet` of two boxes of ``b`` with the sum of their half-diagonals
    ``reach`` known (``0.5 d_i + 0.5 d_j``, equal to ``0.5 (d_i + d_j)`` to the bit)."""
    return _within(b[i, 0] - b[j, 0], b[i, 1] - b[j, 1], reach)


@njit(cache=True)
def _within(dx, dy, reach):
    """``hypot(dx, dy) < reach``; offsets beyond ``reach`` along x or y (with a margin far
    above rounding) are decided first, without the hypot (which is >= max(|dx|, |dy|))."""
    far = reach * (1.0 + 1e-9)
    if abs(dx) >= far or abs(dy) >= far:
        return False
    return np.hypot(dx, dy) < reach


@njit(cache=True)
def frame_pair_ious(start, stop, go, det, gt, cd, cg, cos_d, sin_d, cos_g, sin_g):
    """(detection, ground truth) pairs of the same frame whose circumscribed circles overlap,
    with their IoU: detection ``d`` meets the ground truths ``go[start[d]:stop[d]]`` (rows of
    ``gt`` sorted by frame), pairs in that order. Returns ``(i_det, i_gt, iou)``; pairs with a
    separating axis get IoU 0 without the clipping (which gives exactly 0 for them). The
    diagonals are taken once per box (a run's evaluation tests ~10^6 pairs twice, and two
    ``hypot`` per test were most of its cost): :func:`_circles_meet`'s test on the same
    floats."""
    diag_d = _diagonals(det)
    diag_g = _diagonals(gt)
    n = 0
    for d in range(det.shape[0]):
        for k in range(start[d], stop[d]):
            if _meets2(det, gt, d, go[k], diag_d, diag_g):
                n += 1
    i_det = np.empty(n, dtype=np.int64)
    i_gt = np.empty(n, dtype=np.int64)
    iou = np.empty(n)
    vx, vy, ok, ang, idx, sx, sy, term = _scratch()
    m = 0
    for d in range(det.shape[0]):
        for k in range(start[d], stop[d]):
            g = go[k]
            if _meets2(det, gt, d, g, diag_d, diag_g):
                i_det[m] = d
                i_gt[m] = g
                if _apart2(cd, cg, d, g, cos_d[d], sin_d[d]) or _apart2(cd, cg, d, g, cos_g[g],
                                                                        sin_g[g]):
                    iou[m] = 0.0        # disjoint: the polygon clipping finds no vertex
                else:
                    iou[m] = _pair_iou(det, gt, cd, cg, cos_d, sin_d, cos_g, sin_g, d, g, vx,
                                       vy, ok, ang, idx, sx, sy, term)
                m += 1
    return i_det, i_gt, iou


@njit(cache=True)
def _diagonals(b):
    """Diagonal ``hypot(length, width)`` (n,) of boxes ``b`` (n, 5), m."""
    out = np.empty(b.shape[0])
    for i in range(b.shape[0]):
        out[i] = np.hypot(b[i, 3], b[i, 4])
    return out


@njit(cache=True)
def _meets2(a, b, i, j, diag_a, diag_b):
    """:func:`_circles_meet` of ``a[i]`` and ``b[j]`` with their diagonals known (the same
    ``0.5 (diag_a + diag_b)``, hence the same decision)."""
    return _within(a[i, 0] - b[j, 0], a[i, 1] - b[j, 1], 0.5 * (diag_a[i] + diag_b[j]))


@njit(cache=True)
def greedy_true_positives(order, first, last, cand_gt, cand_iou, n_gt, threshold):
    """OpenCOOD's greedy matching over many frames: detections in ``order``; detection ``d``
    has candidate ground truths ``cand_gt[first[d]:last[d]]`` by decreasing IoU
    (``cand_iou``); the first still free one decides: a true positive when its IoU >=
    ``threshold`` (that ground truth is then taken). Returns ``tp`` (n_det,) bool."""
    free = np.ones(n_gt, dtype=np.bool_)
    tp = np.zeros(first.size, dtype=np.bool_)
    for q in range(order.size):
        d = order[q]
        for k in range(first[d], last[d]):
            g = cand_gt[k]
            if free[g]:
                if cand_iou[k] >= threshold:
                    tp[d] = True
                    free[g] = False
                break
    return tp


def warm_up() -> None:
    """Load (or compile, the first time) the kernels for their argument types with two boxes,
    so that no compilation lands inside a run."""
    b = np.array([[0.0, 0.0, 0.0, 4.5, 1.8], [0.5, 0.2, 0.1, 4.5, 1.8]])
    c = np.zeros((2, 4, 2))
    cs, sn = np.cos(b[:, 2]), np.sin(b[:, 2])
    intersection_areas(b, b, c, c, cs, sn, cs, sn)
    nms_suppress(b, corners(b, cs, sn), cs, sn, 0.5)
    nms_packed(np.ascontiguousarray(np.vstack([b.T, [[0.9, 0.8]]])), cs, sn, 0.5)
    z = np.zeros(1, dtype=np.int64)
    nms_groups(np.ascontiguousarray(np.vstack([b.T, [[0.9, 0.8]]])), cs, sn, z, z + 2, z,
               np.arange(2), np.ones(1, dtype=np.bool_), 0.5)
    i = np.zeros(2, dtype=np.int64)
    frame_pair_ious(i, i + 2, np.arange(2), b, b, c, c, cs, sn, cs, sn)
    greedy_true_positives(i, i, i + 1, i, np.ones(2), 2, 0.5)
