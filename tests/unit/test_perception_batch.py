"""The batched perception paths against the per-call formulations they replace, to the bit:
the LiDAR frames of a cycle in one call, the visible ids, the fused detector, the packed
detection lists and late fusion, the upload segments' decode."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception import payload
from sgcp_des.perception.box_kernels import _iou_lower_bound
from sgcp_des.perception.detector import Detections, detect_cloud, detect_geometry
from sgcp_des.perception.evaluation import iou_pairs
from sgcp_des.perception.fusion import late_fusion
from sgcp_des.perception.grid import count_cells
from sgcp_des.perception.lidar import (
    GROUND,
    PointCloud,
    corner_buildings,
    random_urban_boxes,
    scan,
    scan_many,
    visible_ids,
)
from sgcp_des.perception.shape import object_geometry
from tests.unit.test_perception_kernels import nms_reference

CFG = PerceptionConfig()
FRAME_FIELDS = ("points", "hit", "cell", "src_xy", "origin")


@pytest.mark.parametrize(("phase", "dropoff"), [(True, 0.0), (False, 0.0), (True, 0.3)])
def test_scan_many_equals_scan_per_cav(phase, dropoff):
    cfg = dataclasses.replace(CFG, lidar_random_phase=phase, lidar_dropoff_rate=dropoff)
    boxes = random_urban_boxes(80, np.random.default_rng(4), n_cav=12)
    cav = np.flatnonzero(boxes.is_cav)
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    many = scan_many(cav, boxes, corner_buildings(), cfg, rng_a)
    one = [scan(int(i), boxes, corner_buildings(), cfg, rng_b) for i in cav]
    assert rng_a.bit_generator.state == rng_b.bit_generator.state   # same draws, same order
    for got, ref in zip(many, one, strict=True):
        for k in FRAME_FIELDS:
            a, b = getattr(got, k), getattr(ref, k)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), k
        assert got.sensor_id == ref.sensor_id
        for a, b in zip(got.density(), ref.density(), strict=True):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_scan_many_of_no_cav_and_without_rng():
    boxes = random_urban_boxes(20, np.random.default_rng(1))
    assert scan_many([], boxes, None, CFG) == []
    got = scan_many([3], boxes, None, CFG)[0]
    ref = scan(3, boxes, None, CFG)
    assert got.points.tobytes() == ref.points.tobytes()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.integers(-2, 300), max_size=40), max_size=5), st.booleans())
def test_visible_ids_equal_unique_of_hits(hits, spread):
    clouds = []
    for h in hits:
        a = np.array(h, dtype=np.int64)
        if spread and len(a):
            a[0] = 10**12            # ids too spread for the marking table
        clouds.append(PointCloud(np.zeros((len(a), 3)), a, np.zeros(len(a), np.int64), 10.0))
    parts = [c.hit[c.hit >= 0] for c in clouds]
    ref = np.unique(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)
    got = visible_ids(clouds)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, ref)


def _box(xy, yaw, lw):
    return np.array([xy[0], xy[1], yaw, lw[0], lw[1]])


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), st.floats(-4, 4), st.floats(-4, 4),
       st.tuples(st.floats(0.5, 9), st.floats(0.5, 3)),
       st.tuples(st.floats(0.5, 9), st.floats(0.5, 3)))
def test_inscribed_disc_bound_is_below_the_iou(d, yaw_a, yaw_b, lw_a, lw_b):
    b = np.stack([_box((0.0, 0.0), yaw_a, lw_a), _box(d, yaw_b, lw_b)])
    exact = float(iou_pairs(b[:1], b[1:])[0])
    assert _iou_lower_bound(b, 0, 1) <= exact + 1e-12


def test_inscribed_disc_bound_of_coincident_boxes():
    b = np.stack([_box((0.0, 0.0), 0.3, (4.5, 1.8))] * 2)
    # the two inscribed discs coincide: pi r^2 over 2 A - pi r^2
    lens = np.pi * 0.9**2
    assert np.isclose(_iou_lower_bound(b, 0, 1), lens / (2 * 4.5 * 1.8 - lens))


def _dets(rng, n, source="own"):
    c = rng.uniform(-15, 15, (n, 2))
    return Detections(c[:, 0], c[:, 1], rng.normal(0, 0.2, n), rng.uniform(4, 5, n),
                      rng.uniform(1.6, 2, n), rng.random(n), rng.integers(-1, 9, n),
                      rng.integers(0, 50, n), np.full(n, source, dtype=object))


def test_packed_concat_and_subset_equal_the_columns():
    rng = np.random.default_rng(2)
    parts = [_dets(rng, n) for n in (3, 0, 5, 1)]
    parts[2] = Detections.from_packed(*parts[2].packed(), parts[2].source)
    got = Detections.concat(parts)
    for k in Detections._FIELDS:
        ref = np.concatenate([getattr(p, k) for p in parts])
        np.testing.assert_array_equal(getattr(got, k), ref)
        assert getattr(got, k).flags["C_CONTIGUOUS"]
    idx = np.array([7, 0, 3])
    for sel in (idx, np.isin(np.arange(len(got)), idx)):
        sub = got.subset(sel)
        for k in Detections._FIELDS:
            np.testing.assert_array_equal(getattr(sub, k), getattr(got, k)[sel])
    assert len(Detections.concat([])) == 0 and len(Detections.empty().subset([])) == 0


@pytest.mark.parametrize("thr", [0.1, 0.5])
def test_late_fusion_equals_brute_force_nms(thr):
    rng = np.random.default_rng(5)
    truth = rng.uniform(-40, 40, (12, 2))
    lists = []
    for j in range(15):            # 15 CAVs, each seeing the same vehicles with small errors
        xy = truth + rng.normal(0, 0.3, truth.shape)
        n = len(xy)
        lists.append(Detections(xy[:, 0], xy[:, 1], rng.normal(0, 0.1, n),
                                rng.uniform(4.2, 4.8, n), rng.uniform(1.7, 1.9, n),
                                rng.random(n), np.arange(n), np.full(n, 20),
                                np.full(n, "own" if j == 0 else "late", dtype=object)))
    allx = Detections.concat(lists)
    keep = nms_reference(allx.bev(), allx.score, thr)
    got = late_fusion(lists, thr)
    for k in Detections._FIELDS:
        np.testing.assert_array_equal(getattr(got, k), getattr(allx, k)[keep])
    assert set(late_fusion(lists, thr, "late").source) == {"late"}


@pytest.mark.parametrize("with_src", [True, False])
def test_fused_detector_equals_detect_geometry_on_a_fused_cloud(with_src):
    rng = np.random.default_rng(6)
    b = random_urban_boxes(70, rng, n_cav=4)
    frames = scan_many(np.flatnonzero(b.is_cav), b, corner_buildings(), CFG, rng)
    cloud = PointCloud.concat(frames)
    if not with_src:
        cloud = PointCloud(cloud.points, cloud.hit, cloud.cell, cloud.grid_m, None)
    cfg = dataclasses.replace(CFG, det_geo_fp_per_frame=3.0)
    for s in range(8):
        got = detect_cloud(cloud, b, np.random.default_rng(s), cfg, "early")
        ref = detect_geometry(object_geometry(cloud, b), b, np.random.default_rng(s), cfg,
                              cloud.points[cloud.hit == GROUND, :2], "early")
        for k in Detections._FIELDS:
            a, r = getattr(got, k), getattr(ref, k)
            assert a.dtype == r.dtype, k
            np.testing.assert_array_equal(a, r)


@pytest.mark.parametrize("enc", ["raw", "int16"])
def test_segment_decode_is_the_decode_of_its_bytes(enc):
    cfg = PerceptionConfig(payload_encoding=enc)
    rng = np.random.default_rng(3)
    cloud = scan(0, random_urban_boxes(60, rng), corner_buildings(), cfg, rng)
    segs = payload.encode_segments(cloud, np.array([0, 5, 5, 400, len(cloud)]), cfg)
    for seg in segs:
        got = seg.decode()
        pts, _ = payload.decode(seg.data, enc, cfg.payload_precision_m)
        assert got.points.tobytes() == np.ascontiguousarray(pts).tobytes()
        np.testing.assert_array_equal(got.hit, seg.hit)
        assert len(got) == len(seg.hit)
    assert count_cells(cloud.cell)[0].tobytes() == cloud.cell_counts()[0].tobytes()
