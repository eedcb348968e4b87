"""The segments of one upload (``payload.encode_segments``) are exactly what encoding each
segment's points on its own gives (:func:`payload.encode_cloud`), for every encoding."""

from __future__ import annotations

import numpy as np
import pytest

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception import payload
from sgcp_des.perception.lidar import corner_buildings, random_urban_boxes, scan


@pytest.mark.parametrize("enc", payload.ENCODINGS)
@pytest.mark.parametrize("with_src", [True, False])
def test_segments_equal_per_segment_encoding(enc, with_src):
    cfg = PerceptionConfig(payload_encoding=enc)
    rng = np.random.default_rng(3)
    cloud = scan(0, random_urban_boxes(60, rng), corner_buildings(), cfg, rng)
    if not with_src:
        cloud = type(cloud)(cloud.points, cloud.hit, cloud.cell, cloud.grid_m, None)
    cloud = cloud.take(rng.permutation(len(cloud))[:900])
    bounds = np.array([0, 1, 250, 250, 600, 900])  # an empty and a one-point segment too
    segs = payload.encode_segments(cloud, bounds, cfg)
    assert len(segs) == len(bounds) - 1
    for seg, a, z in zip(segs, bounds[:-1], bounds[1:], strict=True):
        ref = payload.encode_cloud(cloud.take(np.arange(a, z)), cfg)
        assert seg.data == ref.data and seg.size_bytes == ref.size_bytes
        assert (seg.encoding, seg.precision_m, seg.grid_m) == (ref.encoding, ref.precision_m,
                                                               ref.grid_m)
        np.testing.assert_array_equal(seg.hit, ref.hit)
        np.testing.assert_array_equal(seg.cell, ref.cell)
        if ref.src_xy is None:
            assert seg.src_xy is None
        else:
            np.testing.assert_array_equal(seg.src_xy, ref.src_xy)


@pytest.mark.parametrize("enc", payload.ENCODINGS)
def test_decode_received_equals_per_segment_decodes(enc):
    """The receiver's decode of runs of received segments (:func:`payload.decode_received`)
    is the concatenation of the segments' own decodes, whatever is lost or reordered."""
    from sgcp_des.perception.lidar import PointCloud
    cfg = PerceptionConfig(payload_encoding=enc)
    rng = np.random.default_rng(5)
    cloud = scan(0, random_urban_boxes(60, rng), corner_buildings(), cfg, rng)
    cloud = cloud.take(np.arange(min(len(cloud), 700)))
    bounds = np.array([0, 100, 101, 300, 300, 520, 700])
    other_bounds = np.array([0, 50, 120])
    segs = payload.encode_segments(cloud, bounds, cfg)
    other = payload.encode_segments(cloud, other_bounds, cfg)
    # the reference decodes each segment's points encoded on their own (not through the
    # upload's shared decode): the decoder before run-wise decoding
    alone = {id(s): payload.encode_cloud(cloud.take(np.arange(a, z)), cfg).decode()
             for segments, bb in ((segs, bounds), (other, other_bounds))
             for s, a, z in zip(segments, bb[:-1], bb[1:], strict=True)}
    plain = other[1].decode()
    for parts in ([], segs, segs[:2] + segs[3:], [segs[2], segs[1], segs[3]],
                  [segs[0], plain, segs[1], other[0], segs[2]],
                  [segs[1], segs[1], segs[2]]):  # a segment received twice
        got = PointCloud.concat(payload.decode_received(parts), cfg.grid_m)
        ref = PointCloud.concat([p if isinstance(p, PointCloud) else alone[id(p)]
                                 for p in parts], cfg.grid_m)
        for name in ("points", "hit", "cell", "src_xy"):
            a, b = getattr(got, name), getattr(ref, name)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
        assert len(got) == sum(len(p) if isinstance(p, PointCloud) else p.n_points
                               for p in parts)


def test_shared_raw_decode_is_read_only():
    """Every receiver's segment is a view of one decode of the upload: nobody can write it."""
    cfg = PerceptionConfig(payload_encoding="raw")
    rng = np.random.default_rng(6)
    cloud = scan(0, random_urban_boxes(30, rng), corner_buildings(), cfg, rng)
    segs = payload.encode_segments(cloud, np.array([0, 10, len(cloud)]), cfg)
    pts = segs[1].decode().points
    with pytest.raises(ValueError):
        pts[0, 0] = 1.0


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
@pytest.mark.parametrize("with_src", [True, False])
def test_raw_segments_are_the_raw_encoding_of_the_points(with_src):
    """The ``raw`` bytes of an upload (:func:`payload.raw_records`, one compiled pass) are
    :func:`payload.encode` ``raw`` of its points and their :func:`payload.intensity` (numpy's
    float32 casts and clip), byte for byte: a scanned frame and points far away, huge (float32
    overflow), sub-normal, non-finite or at the sensor; :func:`payload.intensity` itself still
    is the array form ``exp(-a d)``."""
    cfg = PerceptionConfig(payload_encoding="raw")
    rng = np.random.default_rng(11)
    cloud = scan(0, random_urban_boxes(60, rng), corner_buildings(), cfg, rng)
    pts = np.concatenate([cloud.points, rng.normal(size=(200, 3)) * 1e4,
                          [[1e39, -1e39, 3.0], [1e-42, 0.1, cfg.lidar_height_m],
                           [np.nan, 0.0, 0.0], [np.inf, 1.0, 2.0], [0.0, 0.0, 0.0]]])
    src = np.concatenate([cloud.sources(), rng.normal(size=(200, 2)) * 50,
                          [[0.0, 0.0], [1e-42, 0.1], [0.0, 0.0], [0.0, 0.0], [np.nan, 0.0]]])
    if not with_src:
        src = None
    inten = payload.intensity(pts, src, cfg.lidar_height_m)
    ref = payload.encode(pts, inten, "raw")
    got = payload.raw_records(pts, src, cfg.lidar_height_m)
    assert got.dtype == np.float32 and got.shape == (len(pts), 4)
    assert got.tobytes() == ref
    if with_src:
        d = np.sqrt(((pts[:, :2] - src) ** 2).sum(axis=1) + (pts[:, 2] - cfg.lidar_height_m) ** 2)
        want = np.where(np.isfinite(d), np.exp(-payload.ATTENUATION_PER_M * d), 1.0)
        finite = np.isfinite(d)
        np.testing.assert_allclose(inten[finite], want[finite], rtol=1e-15)
        assert (inten[~finite] == 1.0).all()
    # an upload's bytes: the same records cut at the segment boundaries
    sub = type(cloud)(pts, np.zeros(len(pts), np.int64), np.zeros(len(pts), np.int64),
                      cloud.grid_m, src)
    segs = payload.encode_segments(sub, np.array([0, 7, len(pts)]), cfg)
    assert b"".join(s.data for s in segs) == ref


def test_raw_records_clip_the_intensity_as_encode():
    """:func:`payload._raw_records` clips what exceeds 1 as :func:`payload.encode` does
    (CARLA's attenuation never gives more than 1: a negative rate here) and keeps 1 where
    the distance is not finite."""
    rng = np.random.default_rng(5)
    pts = np.concatenate([rng.normal(size=(50, 3)) * 20, [[np.nan, 0.0, 0.0]]])
    src = np.concatenate([rng.normal(size=(50, 2)) * 5, [[0.0, 0.0]]])
    inten = payload._intensity(pts, src, 1.7, -0.01)
    assert (inten[:-1] > 1.0).all() and inten[-1] == 1.0
    got = payload._raw_records(pts, src, True, 1.7, -0.01)
    assert got.tobytes() == payload.encode(pts, inten, "raw")
