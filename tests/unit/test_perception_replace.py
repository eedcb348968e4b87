"""``dataclasses.replace`` of the perception records never carries a cache of the old
values: the packed rows of :class:`Detections` and the scan tally of a :class:`LidarFrame`
are not init fields, so a replaced object recomputes them from its own columns."""

from __future__ import annotations

import dataclasses

import numpy as np

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception.detector import Detections
from sgcp_des.perception.grid import count_cells
from sgcp_des.perception.lidar import LidarGeometry, corner_buildings, random_urban_boxes, scan_many


def _dets(n: int, seed: int) -> Detections:
    rng = np.random.default_rng(seed)
    fl = np.ascontiguousarray(rng.uniform(0.5, 5.0, (6, n)))
    it = np.ascontiguousarray(rng.integers(0, 100, (2, n)))
    return Detections.from_packed(fl, it, np.full(n, "own", dtype=object))


def test_replaced_detections_pack_their_own_columns():
    d = _dets(7, 1)
    assert d.packed()[0] is not None
    new_x = np.arange(7, dtype=float)
    r = dataclasses.replace(d, x=new_x, truth_id=np.arange(7, dtype=np.int64))
    fl, it = r.packed()
    np.testing.assert_array_equal(fl[0], new_x)
    np.testing.assert_array_equal(fl[1:], d.packed()[0][1:])
    np.testing.assert_array_equal(it[0], np.arange(7))
    np.testing.assert_array_equal(it[1], d.n_points)
    # the relabelled copy keeps the rows (and its own pack is consistent with them)
    s = d.with_source("late")
    np.testing.assert_array_equal(s.packed()[0], d.packed()[0])
    assert list(s.source) == ["late"] * 7
    assert Detections.concat([r, d]).x[:7].tolist() == new_x.tolist()


def test_replaced_frame_counts_its_own_points():
    cfg = PerceptionConfig()
    rng = np.random.default_rng(2)
    boxes = random_urban_boxes(40, rng)
    frame = scan_many(np.array([0]), boxes, _edges(), cfg, rng, LidarGeometry.from_config(cfg))[0]
    assert frame.counts is not None
    ref = count_cells(frame.cell)
    for a, b in zip(frame.cell_counts(), ref, strict=True):
        np.testing.assert_array_equal(a, b)
    keep = np.arange(0, len(frame), 3)
    r = dataclasses.replace(frame, points=frame.points[keep], hit=frame.hit[keep],
                            cell=frame.cell[keep], src_xy=frame.src_xy[keep])
    assert r.counts is None
    for a, b in zip(r.cell_counts(), count_cells(r.cell), strict=True):
        np.testing.assert_array_equal(a, b)


def _edges():
    from sgcp_des.perception.lidar import building_edges
    return building_edges(corner_buildings())
