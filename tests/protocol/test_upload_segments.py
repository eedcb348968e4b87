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
