"""Compiled box intersection, NMS and per-object geometry against independent references."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.perception.box_kernels import _circles_meet, _diagonals, _meets2
from sgcp_des.perception.evaluation import candidate_pairs, intersection_area_pairs, iou_pairs
from sgcp_des.perception.fusion import nms_keep
from sgcp_des.perception.grid import Boxes, box_corners
from sgcp_des.perception.lidar import PointCloud
from sgcp_des.perception.shape import object_geometry


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def _inside(px: np.ndarray, py: np.ndarray, box: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Whether points (P, k) lie inside (or on) rotated rectangles ``box`` (P, 5)."""
    c, s = np.cos(box[:, 2:3]), np.sin(box[:, 2:3])
    dx, dy = px - box[:, 0:1], py - box[:, 1:2]
    u = c * dx + s * dy
    v = -s * dx + c * dy
    return (np.abs(u) <= 0.5 * box[:, 3:4] + eps) & (np.abs(v) <= 0.5 * box[:, 4:5] + eps)


def intersection_area_pairs_numpy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`intersection_area_pairs` as array operations over all pairs at once (the
    reference the compiled kernel is tested against; the simulator's formulation before it
    was compiled)."""
    a = np.asarray(a, dtype=float).reshape(-1, 5)
    b = np.asarray(b, dtype=float).reshape(-1, 5)
    p = len(a)
    if p == 0:
        return np.zeros(0)
    ca = box_corners(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])        # (P, 4, 2)
    cb = box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4])
    in_a = _inside(cb[..., 0], cb[..., 1], a)                            # b's corners in a
    in_b = _inside(ca[..., 0], ca[..., 1], b)
    # edge crossings: edges i of a (P, 4, 1) against edges j of b (P, 1, 4)
    ea = np.roll(ca, -1, axis=1) - ca
    eb = np.roll(cb, -1, axis=1) - cb
    r = ea[:, :, None, :]
    s = eb[:, None, :, :]
    w = cb[:, None, :, :] - ca[:, :, None, :]
    den = _cross(r[..., 0], r[..., 1], s[..., 0], s[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(w[..., 0], w[..., 1], s[..., 0], s[..., 1]) / den
        u = _cross(w[..., 0], w[..., 1], r[..., 0], r[..., 1]) / den
    ok = (np.abs(den) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    t = np.where(ok, t, 0.0)
    ix = ca[:, :, None, 0] + t * r[..., 0]
    iy = ca[:, :, None, 1] + t * r[..., 1]
    vx = np.concatenate([ca[..., 0], cb[..., 0], ix.reshape(p, 16)], axis=1)   # (P, 24)
    vy = np.concatenate([ca[..., 1], cb[..., 1], iy.reshape(p, 16)], axis=1)
    valid = np.concatenate([in_b, in_a, ok.reshape(p, 16)], axis=1)
    nv = valid.sum(axis=1)
    vx = np.where(valid, vx, 0.0)
    vy = np.where(valid, vy, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = vx.sum(axis=1, keepdims=True) / nv[:, None]
        my = vy.sum(axis=1, keepdims=True) / nv[:, None]
    ang = np.where(valid, np.arctan2(vy - my, vx - mx), np.inf)
    order = np.argsort(ang, axis=1)
    vx = np.take_along_axis(vx, order, axis=1)
    vy = np.take_along_axis(vy, order, axis=1)
    vs = np.take_along_axis(valid, order, axis=1)
    # absent vertices -> the first vertex: the closing edges then add zero area
    vx = np.where(vs, vx, vx[:, :1])
    vy = np.where(vs, vy, vy[:, :1])
    area = 0.5 * np.abs(np.sum(vx * np.roll(vy, -1, axis=1) - np.roll(vx, -1, axis=1) * vy,
                               axis=1))
    return np.where(nv >= 3, area, 0.0)


def _boxes(rng: np.random.Generator, n: int, spread: float = 2.0) -> np.ndarray:
    return np.column_stack([rng.normal(0, spread, n), rng.normal(0, spread, n),
                            rng.uniform(-4, 4, n), rng.uniform(0.5, 6, n),
                            rng.uniform(0.5, 3, n)])


def test_kernel_equals_the_array_formulation_to_the_bit() -> None:
    rng = np.random.default_rng(0)
    a, b = _boxes(rng, 3000), _boxes(rng, 3000)
    b[:300] = a[:300] + rng.normal(0, 0.05, (300, 5))   # near-duplicates
    a[300:600, 2] = 0.0
    b[300:600, 2] = 0.0                                  # axis-aligned, parallel edges
    b[600:900, 2] = a[600:900, 2] + np.pi / 2            # perpendicular
    got = intersection_area_pairs(a, b)
    ref = intersection_area_pairs_numpy(a, b)
    assert np.array_equal(got.view(np.int64), ref.view(np.int64))


def test_coincident_boxes_agree_to_rounding() -> None:
    """Coincident boxes tie in vertex angle; the array formulation orders ties as numpy's
    sort happens to, so only rounding may differ there."""
    rng = np.random.default_rng(1)
    a = _boxes(rng, 500)
    got = intersection_area_pairs(a, a)
    np.testing.assert_allclose(got, a[:, 3] * a[:, 4], rtol=1e-13)
    np.testing.assert_allclose(got, intersection_area_pairs_numpy(a, a), rtol=1e-14)


def test_closed_forms() -> None:
    # two axis-aligned rectangles overlapping by 1 x 0.5 m; a square and itself rotated 45 deg
    a = np.array([[0.0, 0.0, 0.0, 2.0, 1.0], [0.0, 0.0, 0.0, 2.0, 2.0]])
    b = np.array([[1.0, 0.5, 0.0, 2.0, 1.0], [0.0, 0.0, np.pi / 4, 2.0, 2.0]])
    octagon = 8.0 * (np.sqrt(2.0) - 1.0)   # regular octagon of inradius 1
    np.testing.assert_allclose(intersection_area_pairs(a, b), [0.5, octagon], rtol=1e-12)
    far = np.array([[10.0, 0.0, 0.3, 2.0, 1.0]])
    assert intersection_area_pairs(a[:1], far)[0] == 0.0


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 60),
       st.sampled_from([0.05, 0.1, 0.3, 0.5, 0.9]))
def test_nms_equals_a_brute_force_greedy(seed: int, n: int, thr: float) -> None:
    rng = np.random.default_rng(seed)
    boxes = np.column_stack([rng.uniform(0, 15, n), rng.uniform(0, 15, n),
                             rng.uniform(-4, 4, n), rng.uniform(3, 5, n),
                             rng.uniform(1.5, 2, n)])
    scores = np.round(rng.random(n), 1)   # ties: the stable order decides
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    for i in order:
        if all(iou_pairs(boxes[[i]], boxes[[k]])[0] <= thr for k in keep):
            keep.append(int(i))
    assert nms_keep(boxes, scores, thr).tolist() == keep


def _geometry_by_loop(cloud: PointCloud, truth: Boxes, tol: float) -> dict[int, tuple]:
    """Per vehicle id: (n, cov_u, cov_v, faces, n_views, range) by a plain loop."""
    out = {}
    src = cloud.sources()
    for r, vid in enumerate(truth.ids):
        m = cloud.hit == vid
        if not m.any():
            continue
        c, s = np.cos(truth.heading[r]), np.sin(truth.heading[r])
        dx = cloud.points[m, 0] - truth.x[r]
        dy = cloud.points[m, 1] - truth.y[r]
        u, v = c * dx + s * dy, -s * dx + c * dy
        hl, hw = truth.length[r] / 2, truth.width[r] / 2
        faces = sum(bool(f.any()) for f in (u >= hl - tol, u <= -hl + tol, v >= hw - tol,
                                            v <= -hw + tol))
        views = {tuple(np.round(p, 3)) for p in src[m] if np.all(np.isfinite(p))}
        rng_m = min((np.hypot(p[0] - truth.x[r], p[1] - truth.y[r]) for p in views),
                    default=np.nan)
        out[int(vid)] = (int(m.sum()), min((u.max() - u.min()) / truth.length[r], 1.0),
                         min((v.max() - v.min()) / truth.width[r], 1.0), faces, len(views),
                         rng_m)
    return out


def test_object_geometry_equals_a_loop_over_vehicles() -> None:
    rng = np.random.default_rng(5)
    k = 6
    truth = Boxes(np.array([40, 7, 12, 3, 99, 5]), rng.uniform(-20, 20, k),
                  rng.uniform(-20, 20, k), rng.uniform(-3, 3, k), np.full(k, 4.5),
                  np.full(k, 1.8), np.full(k, 1.5), np.zeros(k, dtype=bool))
    n = 400
    row = rng.integers(0, k, n)
    u = rng.uniform(-2.3, 2.3, n)
    v = rng.uniform(-0.95, 0.95, n)
    c, s = np.cos(truth.heading[row]), np.sin(truth.heading[row])
    pts = np.column_stack([truth.x[row] + c * u - s * v, truth.y[row] + s * u + c * v,
                           np.ones(n)])
    hit = truth.ids[row].copy()
    hit[:20] = -1                      # ground
    hit[20:30] = 1234                  # an id absent from the truth
    sensors = np.array([[0.0, 0.0], [10.0, -5.0], [10.0004, -5.0], [np.nan, np.nan]])
    src = sensors[np.sort(rng.integers(0, 4, n))]   # runs of points per sensor
    cloud = PointCloud(pts, hit, np.zeros(n, dtype=np.int64), 10.0, src)
    geo = object_geometry(cloud, truth)
    ref = _geometry_by_loop(cloud, truth, 0.05)
    assert geo.ids.tolist() == sorted(ref)
    for i, vid in enumerate(geo.ids):
        n_, cu, cv, faces, views, rng_m = ref[int(vid)]
        assert (geo.n[i], geo.faces[i], geo.n_views[i]) == (n_, faces, views)
        np.testing.assert_allclose([geo.cov_u[i], geo.cov_v[i]], [cu, cv], rtol=1e-12)
        np.testing.assert_allclose(geo.range_m[i], rng_m, rtol=1e-12)


def test_iou_lower_bound_of_centres_a_subnormal_apart():
    """Centres 5e-324 m apart (the law of cosines' denominators underflow): the bound is the
    coincident discs' limit, not a division by zero (hypothesis found it)."""
    from sgcp_des.perception.box_kernels import _iou_lower_bound
    b = np.array([[0.0, 0.0, 0.0, 1.0, 0.5], [0.0, 5e-324, 0.0, 1.0, 0.5]])
    lens = np.pi * 0.25 ** 2
    assert _iou_lower_bound(b, 0, 1) == lens / (2 * 0.5 - lens)


def _candidate_pairs_loop(det_frame, det, gt_frame, gt):
    """:func:`candidate_pairs` as a plain loop: every (detection, ground truth) pair of one
    frame (ground truths in stable frame order) whose circumscribed circles overlap (the
    diagonals taken per pair) and whose IoU (:func:`iou_pairs`) is above 0."""
    go = np.argsort(gt_frame, kind="stable")
    out_d, out_g, pairs = [], [], []
    for d in range(len(det)):
        for g in go[gt_frame[go] == det_frame[d]]:
            reach = 0.5 * (np.hypot(det[d, 3], det[d, 4]) + np.hypot(gt[g, 3], gt[g, 4]))
            if np.hypot(det[d, 0] - gt[g, 0], det[d, 1] - gt[g, 1]) < reach:
                out_d.append(d)
                out_g.append(g)
                pairs.append((det[d], gt[g]))
    iou = iou_pairs(np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]))
    keep = iou > 0.0
    return (np.array(out_d, dtype=np.int64)[keep], np.array(out_g, dtype=np.int64)[keep],
            iou[keep])


def test_candidate_pairs_equal_a_loop_over_pairs_to_the_bit() -> None:
    """The frame pairs (diagonals taken once per box) against the pair loop: the same pairs
    in the same order with the same IoU bits, with frames interleaved, empty frames,
    near-duplicates, boxes whose circles touch exactly (centre distance = reach: out),
    zero-size and NaN boxes (no pair with a NaN: both compare False)."""
    rng = np.random.default_rng(7)
    det, gt = _boxes(rng, 400, spread=4.0), _boxes(rng, 300, spread=4.0)
    det[:100] = gt[:100] + rng.normal(0, 0.1, (100, 5))          # near-duplicates
    det[100:110, 3:5] = gt[100:110, 3:5] = [3.0, 4.0]            # diagonal 5: reach 5
    det[100:110, :2] = gt[100:110, :2] + [5.0, 0.0]              # circles touching
    det[110:115, 3] = gt[110:115, 4] = 0.0                      # zero-size sides
    det[115:118, 3:5] = gt[115:118, 3:5] = 0.0                  # points
    det[118:121, 0] = gt[118:121, 1] = np.nan                   # NaN centres
    det[121:124, 4] = gt[121:124, 3] = np.nan                   # NaN sizes
    det_frame = rng.integers(0, 12, 400)
    gt_frame = rng.integers(0, 11, 300)                          # frame 11: no ground truth
    det_frame[:124] = gt_frame[:124]
    got = candidate_pairs(det_frame, det, gt_frame, gt)
    ref = _candidate_pairs_loop(det_frame, det, gt_frame, gt)
    assert len(ref[0]) > 100
    for a, b in zip(got, ref, strict=True):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_meets_with_known_diagonals_is_circles_meet() -> None:
    """:func:`_meets2` (diagonals taken once per box, what :func:`frame_pair_ious` uses)
    decides every pair as :func:`_circles_meet` (two hypot per test) does, with NaN, zero,
    inf and subnormal sizes and centres among the boxes."""
    rng = np.random.default_rng(11)
    a, b = _boxes(rng, 300, spread=3.0), _boxes(rng, 300, spread=3.0)
    b[:50, :2] = a[:50, :2] + 0.5 * (np.hypot(a[:50, 3], a[:50, 4])  # circles touching
                                     + np.hypot(b[:50, 3], b[:50, 4]))[:, None] * [1.0, 0.0]
    odd = np.array([np.nan, 0.0, -0.0, np.inf, -np.inf, 5e-324])
    for m in (a, b):
        rows = rng.integers(0, 300, 120)
        cols = rng.choice([0, 1, 3, 4], 120)
        m[rows, cols] = rng.choice(odd, 120)
    da, db = _diagonals(a), _diagonals(b)
    met = 0
    with np.errstate(invalid="ignore"):  # inf - inf under NUMBA_DISABLE_JIT=1
        for i in range(300):
            for j in range(300):
                got = _meets2(a, b, i, j, da, db)
                assert got == _circles_meet(a, b, i, j), (i, j)
                met += bool(got)
    assert 0 < met < 300 * 300
