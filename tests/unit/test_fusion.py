"""Early / late fusion (sgcp_des.perception.fusion)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception.detector import Detections, detect_cloud
from sgcp_des.perception.fusion import (
    early_fusion,
    fused_density,
    late_fusion,
    late_fusion_many,
    late_utility,
    nms_keep,
    sum_densities,
)
from sgcp_des.perception.grid import Boxes
from sgcp_des.perception.lidar import PointCloud, scan
from sgcp_des.perception.utility import Utility

CFG = PerceptionConfig()


def dets(rows, source="own"):
    """Detections from rows (x, y, yaw, l, w, score)."""
    a = np.array(rows, dtype=float).reshape(-1, 6)
    n = len(a)
    return Detections(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5],
                      np.full(n, -1, np.int64), np.zeros(n, np.int64),
                      np.full(n, source, dtype=object))


def two_sensor_scene():
    # target car between two CAVs on opposite sides: each sees one face
    return Boxes.from_arrays([1, 2, 3], [0.0, 30.0, 15.0], [0.0, 0.0, 4.0], [0.0, np.pi, 0.5],
                             4.5, 1.8, 1.5, [True, True, False])


def test_early_fusion_union_and_counts():
    b = two_sensor_scene()
    f1 = scan(0, b, None, CFG, np.random.default_rng(1))
    f2 = scan(1, b, None, CFG, np.random.default_rng(2))
    cells2, _ = f2.density()
    up = cells2[: len(cells2) // 2]
    fused = early_fusion(f1, [(f2, up)])
    assert len(fused) == len(f1) + np.isin(f2.cell, up).sum()
    full = early_fusion(f1, [(f2, None)])
    ids, counts = full.object_counts()
    i1, c1 = f1.object_counts()
    i2, c2 = f2.object_counts()
    n3 = dict(zip(ids.tolist(), counts.tolist(), strict=True))[3]
    assert n3 == dict(zip(i1.tolist(), c1.tolist(), strict=True)).get(3, 0) + \
        dict(zip(i2.tolist(), c2.tolist(), strict=True)).get(3, 0)
    # the fused density over cells equals the sum of the two frames' densities
    c, rho = full.density()
    cs, rs = sum_densities([f1.density(), f2.density()])
    np.testing.assert_array_equal(c, cs)
    np.testing.assert_allclose(rho, rs)


def test_fused_detection_finds_more():
    """Fusion adds the other side's points; detection rate follows p(n) of the fused count."""
    b = two_sensor_scene()
    cfg = PerceptionConfig(det_fp_per_frame=0.0)
    own = fus = 0
    rng = np.random.default_rng(0)
    n = 300
    for _ in range(n):
        f1 = scan(0, b, None, cfg, rng)
        f2 = scan(1, b, None, cfg, rng)
        fused = early_fusion(f1, [(f2, None)])
        n1 = dict(zip(*f1.object_counts(), strict=True)).get(3, 0)
        nf = dict(zip(*fused.object_counts(), strict=True)).get(3, 0)
        assert nf > n1
        own += 3 in detect_cloud(f1, b, rng, cfg).truth_id
        fus += 3 in detect_cloud(fused, b, rng, cfg).truth_id
    # both near p_max here; the fused rate is not lower beyond sampling error
    assert fus >= own - 4.5 * np.sqrt(2 * n * 0.05)


def test_fused_density_hand_case():
    own = (np.array([1, 2, 5]), np.array([0.5, 1.0, 2.0]))
    m1 = (np.array([2, 3, 5]), np.array([0.25, 0.75, 1.0]), np.array([2, 3]))
    m2 = (np.array([5, 9]), np.array([0.1, 0.2]), None)
    cells, rho = fused_density(own, [m1, m2])
    assert cells.tolist() == [1, 2, 3, 5, 9]
    np.testing.assert_allclose(rho, [0.5, 1.25, 0.75, 2.1, 0.2])


def test_late_utility_is_max():
    u = Utility(1.0, 0.5)
    cells, F = late_utility([(np.array([1, 2]), np.array([0.1, 3.0])),
                             (np.array([2, 4]), np.array([0.5, 0.2]))], u.f)
    assert cells.tolist() == [1, 2, 4]
    np.testing.assert_allclose(F, u.f(np.array([0.1, 3.0, 0.2])))


def test_late_fusion_nms_hand_lists():
    own = dets([[0, 0, 0, 4.5, 1.8, 0.6],      # same car as the received 0.9 box
                [50, 0, 0, 4.5, 1.8, 0.5]])    # only seen by the ego
    rec = dets([[0.3, 0.1, 0.05, 4.5, 1.8, 0.9],
                [20, 0, 0, 4.5, 1.8, 0.4]], source="late")
    out = late_fusion([own, rec], iou_threshold=0.1)
    assert sorted(out.score.tolist()) == [0.4, 0.5, 0.9]
    assert out.source[np.argmax(out.score)] == "late"
    relab = late_fusion([own, rec], 0.1, source="fused")
    assert set(relab.source) == {"fused"}


def test_nms_chain():
    """A (0.9) overlaps B (0.8), B overlaps C (0.7), A does not overlap C: keep A and C."""
    boxes = np.array([[0, 0, 0, 4, 2, ], [2.5, 0, 0, 4, 2], [5, 0, 0, 4, 2]], dtype=float)
    keep = nms_keep(boxes, np.array([0.9, 0.8, 0.7]), 0.1)
    assert sorted(keep.tolist()) == [0, 2]
    keep_hi = nms_keep(boxes, np.array([0.9, 0.8, 0.7]), 0.5)   # IoU(A, B) = 1.5/6.5 < 0.5
    assert sorted(keep_hi.tolist()) == [0, 1, 2]
    assert nms_keep(np.zeros((0, 5)), np.zeros(0), 0.1).size == 0


def test_concat_empty():
    assert len(late_fusion([], 0.1)) == 0
    pc = PointCloud.concat([])
    assert len(pc) == 0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 40), st.integers(0, 10_000), st.floats(0.0, 0.9))
def test_nms_keep_equals_the_all_pairs_reference(n, seed, thr):
    from sgcp_des.perception.evaluation import iou_matrix
    from sgcp_des.perception.fusion import nms_keep

    rng = np.random.default_rng(seed)
    boxes = np.column_stack([rng.uniform(0, 20, n), rng.uniform(0, 20, n),
                             rng.uniform(-np.pi, np.pi, n), rng.uniform(2, 6, n),
                             rng.uniform(1, 2.5, n)])
    scores = rng.random(n)
    order = np.argsort(-scores, kind="stable")
    iou = iou_matrix(boxes[order], boxes[order])
    alive = np.ones(n, dtype=bool)
    ref = []
    for i in range(n):
        if alive[i]:
            ref.append(order[i])
            alive &= ~(iou[i] > thr)
    assert list(nms_keep(boxes, scores, thr)) == ref


def _noisy_views(rng, cars, n_lists):
    """``n_lists`` detection lists of the same ``cars`` (x, y) with jittered boxes, a few
    missed, a few ghosts, equal scores here and there (the stable order matters)."""
    out = []
    for k in range(n_lists):
        rows = [[x + rng.normal(0, 0.4), y + rng.normal(0, 0.4), rng.normal(0, 0.2),
                 4.5 + rng.normal(0, 0.2), 1.8 + rng.normal(0, 0.1),
                 round(rng.uniform(0.1, 0.95), 1)]
                for x, y in cars if rng.random() < 0.8]
        rows += [[rng.uniform(-60, 60), rng.uniform(-60, 60), 0.0, 4.5, 1.8, 0.2]
                 for _ in range(rng.integers(0, 3))]
        d = dets(rows, source="late" if k else "own")
        out.append(Detections(d.x, d.y, d.yaw, d.length, d.width, d.score,
                              rng.integers(-1, 9, len(d)), rng.integers(0, 99, len(d)),
                              d.source))
    return out


def _with_nan_rows(rng, d):
    """``d`` with a NaN heading on one row and a NaN score on another (boxes the detector
    never makes; the merge must still treat them as late_fusion does)."""
    if len(d) < 2:
        return d
    yaw, score = d.yaw.copy(), d.score.copy()
    i, j = rng.choice(len(d), size=2, replace=False)
    yaw[i], score[j] = np.nan, np.nan
    return Detections(d.x, d.y, yaw, d.length, d.width, score, d.truth_id, d.n_points,
                      d.source)


def test_late_fusion_many_equals_one_merge_per_ego():
    """Many egos' held lists at once = each ego's late_fusion (or its own list when it has
    received none), concatenated: the same floats, integers and labels in the same order,
    with lists shared between egos (a broadcast), a list twice in one group (a repeated
    delivery), NaN headings and scores, and empty lists."""
    rng = np.random.default_rng(7)
    cars = rng.uniform(-50, 50, (12, 2))
    views = _noisy_views(rng, cars, 9)
    lists = views + [_with_nan_rows(rng, d) for d in views[:3]] + [dets([]), dets([])]
    repeated = cut = False
    for trial in range(30):
        groups = []
        for _ in range(int(rng.integers(2, 8))):
            k = int(rng.integers(0, 5))
            pick = rng.choice(len(lists), size=k + 1, replace=trial % 2 == 1).tolist()
            repeated |= len(set(pick)) < len(pick)
            groups.append([lists[i] for i in pick])
        if trial % 4 == 0:
            groups.append([lists[0]])  # a list held as it is
        iou = float(rng.choice([0.05, 0.1, 0.5]))
        rows, counts = late_fusion_many(groups, iou)
        ref = [late_fusion(g, iou) if len(g) > 1 else g[0] for g in groups]
        cut |= any(len(r) < sum(map(len, g)) for r, g in zip(ref, groups, strict=True))
        assert counts.tolist() == [len(d) for d in ref]
        want = Detections.concat(ref)
        for name in ("x", "y", "yaw", "length", "width", "score"):
            a, b = getattr(rows, name), np.asarray(getattr(want, name), dtype=np.float64)
            assert a.tobytes() == b.tobytes(), name
        for name in ("truth_id", "n_points"):
            assert getattr(rows, name).tolist() == getattr(want, name).tolist()
        assert rows.source.tolist() == want.source.tolist()
    assert repeated and cut  # a list twice in a group; NMS did merge boxes (at its iou)


def test_late_fusion_many_no_groups_and_empty_lists():
    rows, counts = late_fusion_many([], 0.1)
    assert len(rows) == 0 and counts.size == 0
    rows, counts = late_fusion_many([[dets([])], [dets([]), dets([])]], 0.1)
    assert len(rows) == 0 and counts.tolist() == [0, 0]
