"""Compiled perception kernels against their array formulations, to the bit.

Each reference below is the numpy formulation the package used before the kernel replaced it
(the LiDAR frame, the cell regions, the AP matching loop); the kernels promise the same
arithmetic in the same order, so the outputs must be equal, not close."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception.box_kernels import corners, greedy_true_positives
from sgcp_des.perception.detector import detect_cloud
from sgcp_des.perception.evaluation import iou_pairs
from sgcp_des.perception.fusion import nms_keep
from sgcp_des.perception.grid import Boxes, Grid, box_corners, count_cells, pack_cells
from sgcp_des.perception.lidar import (
    BUILDING,
    GROUND,
    LidarGeometry,
    building_edges,
    corner_buildings,
    random_urban_boxes,
    ray_box_interval,
    ray_segment_distance,
    scan,
)

CFG = PerceptionConfig()


# ----------------------------------------------------------------------- LiDAR frame


def _first_box_contact(t_in, t_out, tan_t, h, heights, ids):
    """Nearest first contact per (channel, azimuth) and its box id, ties to the box entered
    first (the loop the compiled frame replaced)."""
    t_obj = np.full((len(tan_t), t_in.shape[0]), np.inf)
    id_obj = np.full(t_obj.shape, GROUND, dtype=np.int64)
    for a, b in zip(*np.nonzero(np.isfinite(t_in)), strict=True):
        ti, hk = t_in[a, b], heights[b]
        for ch, tt in enumerate(tan_t):
            z_in = h + tt * ti
            if 0.0 <= z_in <= hk:
                cand = ti
            elif z_in > hk and tt < 0.0 and (hk - h) / tt <= t_out[a, b]:
                cand = (hk - h) / tt
            else:
                continue
            best = t_obj[ch, a]
            first = np.flatnonzero(ids == id_obj[ch, a])
            entry = t_in[a, first[0]] if len(first) else np.inf
            if cand < best or (cand == best and ti < entry):
                t_obj[ch, a] = cand
                id_obj[ch, a] = ids[b]
    return t_obj, id_obj


def scan_reference(sensor_index, boxes, buildings, cfg, rng):
    """The LiDAR frame as array operations over (azimuth, box) and (channel, azimuth)."""
    geo = LidarGeometry.from_config(cfg)
    edges = building_edges(buildings)
    h = geo.height_m
    sx, sy = float(boxes.x[sensor_index]), float(boxes.y[sensor_index])
    origin = np.array([sx, sy])
    phase = float(rng.uniform(0.0, geo.dphi)) if rng is not None and cfg.lidar_random_phase \
        else 0.0
    phi = phase + geo.dphi * np.arange(geo.n_azimuth)
    dirs = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    tan_t = np.tan(geo.elevations_rad)
    half_diag = 0.5 * np.hypot(boxes.length, boxes.width)
    near = np.hypot(boxes.x - sx, boxes.y - sy) - half_diag <= geo.range_m
    near[sensor_index] = False
    idx = np.flatnonzero(near)
    t_in, t_out = ray_box_interval(origin, dirs, boxes.x[idx], boxes.y[idx],
                                   boxes.heading[idx], boxes.length[idx], boxes.width[idx])
    t_in = np.where(t_in < 0.0, np.inf, t_in)
    t_obj, id_obj = _first_box_contact(t_in, t_out, tan_t, h, boxes.height[idx],
                                       boxes.ids[idx])
    ne = edges.near(origin, geo.range_m)
    if len(ne.a):
        t_b = ray_segment_distance(origin, dirs, ne.a, ne.d).min(axis=1)
        with np.errstate(invalid="ignore"):
            z_b = h + tan_t[:, None] * t_b[None]
        t_bld = np.where((z_b >= 0.0) & (z_b <= cfg.building_height_m), t_b[None], np.inf)
    else:
        t_bld = np.full((len(tan_t), geo.n_azimuth), np.inf)
    with np.errstate(divide="ignore"):
        t_gnd = np.where(tan_t < 0.0, -h / tan_t, np.inf)[:, None]
    t_best = np.minimum(np.minimum(t_obj, t_bld), t_gnd)
    label = np.where(t_obj <= np.minimum(t_bld, t_gnd), id_obj,
                     np.where(t_bld <= t_gnd, BUILDING, GROUND)).astype(np.int64)
    valid = np.isfinite(t_best) & (t_best / np.cos(geo.elevations_rad)[:, None] <= geo.range_m)
    if rng is not None and cfg.lidar_dropoff_rate > 0.0:
        valid &= rng.random(valid.shape) >= cfg.lidar_dropoff_rate
    ci, ai = np.nonzero(valid)
    t = t_best[ci, ai]
    lab = label[ci, ai]
    z = np.where(lab == GROUND, 0.0, h + tan_t[ci] * t)
    pts = np.stack([sx + t * dirs[ai, 0], sy + t * dirs[ai, 1], z], axis=-1)
    return pts, lab, Grid(cfg.grid_m).cell_of(pts[:, :2])


def _assert_frames_equal(frame, ref):
    pts, lab, cell = ref
    assert frame.points.tobytes() == pts.tobytes()
    np.testing.assert_array_equal(frame.hit, lab)
    np.testing.assert_array_equal(frame.cell, cell)
    assert frame.src_xy.shape == (len(pts), 2)
    assert np.all(frame.src_xy == frame.origin[:2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_frame_equals_array_formulation(seed):
    rng = np.random.default_rng(seed)
    b = random_urban_boxes(70, rng, half_extent_m=80.0)
    # a vehicle overlapping the sensor's box (the sensor inside it) and a tall truck
    b = Boxes.from_arrays(np.append(b.ids, [900, 901]), np.append(b.x, [b.x[0] + 0.5, 5.0]),
                          np.append(b.y, [b.y[0], 5.0]), np.append(b.heading, [0.3, 1.0]),
                          np.append(b.length, [4.5, 12.0]), np.append(b.width, [1.8, 2.5]),
                          np.append(b.height, [1.5, 4.0]))
    cfg = dataclasses.replace(CFG, lidar_dropoff_rate=0.2 if seed == 2 else 0.0)
    for i in (0, 3, 17):
        for bld in (corner_buildings(), None):
            s = int(rng.integers(0, 2**31))
            got = scan(i, b, bld, cfg, np.random.default_rng(s))
            _assert_frames_equal(got, scan_reference(i, b, bld, cfg, np.random.default_rng(s)))
    got = scan(5, b, corner_buildings(), cfg)
    _assert_frames_equal(got, scan_reference(5, b, corner_buildings(), cfg, None))


def test_compiled_frame_ties_and_grazing_rays():
    # boxes on the azimuth grid: rays along the box edges and equal entry distances
    cfg = dataclasses.replace(CFG, lidar_random_phase=False)
    geo = LidarGeometry.from_config(cfg)
    az = geo.dphi * np.arange(0, geo.n_azimuth, 7)
    x = 10.0 * np.cos(az)
    y = 10.0 * np.sin(az)
    n = len(az)
    b = Boxes.from_arrays(np.r_[0, np.arange(1, n + 1)], np.r_[0.0, x], np.r_[0.0, y],
                          np.r_[0.0, az], 4.0, 2.0, np.r_[1.5, np.full(n, 1.5)])
    _assert_frames_equal(scan(0, b, None, cfg), scan_reference(0, b, None, cfg, None))
    # two boxes with the same footprint: the first one entered (row order) wins the tie
    b2 = Boxes.from_arrays([0, 7, 3], [0.0, 8.0, 8.0], [0.0, 0.0, 0.0], 0.0, 4.0, 2.0,
                           [1.5, 2.0, 2.0])
    f = scan(0, b2, None, cfg)
    _assert_frames_equal(f, scan_reference(0, b2, None, cfg, None))
    assert 7 in f.hit and 3 not in f.hit


def test_compiled_wall_culling_equals_near():
    from sgcp_des.perception.lidar import _near_edges

    rng = np.random.default_rng(3)
    polys = [rng.uniform(-80, 80, (int(rng.integers(3, 7)), 2)) for _ in range(30)]
    e = building_edges(polys)
    for xy in rng.uniform(-60, 60, (50, 2)):
        got = _near_edges(float(xy[0]), float(xy[1]), e.a, e.d, 50.0)
        ref = e.near(xy, 50.0)
        np.testing.assert_array_equal(e.a[got], ref.a)


# ------------------------------------------------------------------------ grid cells


def cells_within_many_reference(grid, xy, radius):
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    st_ = grid._stencil(radius)
    ix, iy = grid.index_of(pts)
    cx = ix[:, None] + st_[None, :, 0]
    cy = iy[:, None] + st_[None, :, 1]
    ddx = (cx + 0.5) * grid.cell_m - pts[:, 0:1]
    ddy = (cy + 0.5) * grid.cell_m - pts[:, 1:2]
    inside = ddx**2 + ddy**2 <= radius**2
    owner = np.broadcast_to(np.arange(len(pts))[:, None], inside.shape)[inside]
    return owner.astype(np.int64), pack_cells(cx[inside], cy[inside])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500)), min_size=1,
                max_size=4),
       st.sampled_from([5.0, 10.0, 7.5]), st.floats(0.0, 120.0))
def test_cells_within_equals_array_formulation(pts, cell_m, radius):
    g = Grid(cell_m)
    xy = np.array(pts)
    owner, cells = g.cells_within_many(xy, radius)
    r_owner, r_cells = cells_within_many_reference(g, xy, radius)
    np.testing.assert_array_equal(owner, r_owner)
    np.testing.assert_array_equal(cells, r_cells)
    np.testing.assert_array_equal(g.cells_within(xy, radius), np.unique(r_cells))
    np.testing.assert_array_equal(g.cells_within(xy[0], radius), np.unique(r_cells[r_owner == 0]))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(-40, 40), st.integers(-40, 40)), max_size=200),
       st.booleans())
def test_count_cells_equals_unique(ij, spread):
    a = np.array(ij, dtype=np.int64).reshape(-1, 2)
    if spread and len(a):
        a[0] = [10**6, -10**5]          # one far cell: the window is too wide for a table
    cells = pack_cells(a[:, 0], a[:, 1])
    got_c, got_n = count_cells(cells)
    ref_c, ref_n = np.unique(cells, return_counts=True)
    assert got_c.dtype == ref_c.dtype and got_n.dtype == ref_n.dtype
    np.testing.assert_array_equal(got_c, ref_c)
    np.testing.assert_array_equal(got_n, ref_n)


# ------------------------------------------------------------------------ point clouds


def test_lazy_anchors_equal_eager_ones():
    from sgcp_des.perception.detector import detect_geometry
    from sgcp_des.perception.shape import object_geometry

    rng = np.random.default_rng(8)
    b = random_urban_boxes(60, rng)
    f = scan(0, b, corner_buildings(), CFG, rng)
    for s in range(12):
        lazy = detect_cloud(f, b, np.random.default_rng(s), CFG)
        eager = detect_geometry(object_geometry(f, b), b, np.random.default_rng(s), CFG,
                                f.points[f.hit == GROUND, :2])
        for k in ("x", "y", "yaw", "length", "width", "score", "truth_id"):
            np.testing.assert_array_equal(getattr(lazy, k), getattr(eager, k))


# ------------------------------------------------------------------ boxes, NMS and AP


def box_corners_reference(x, y, yaw, length, width):
    """The array formulation of the corners (front-left, rear-left, rear-right,
    front-right: ``x + c lx - s ly``, ``y + s lx + c ly``)."""
    sx = np.array([0.5, -0.5, -0.5, 0.5])
    sy = np.array([0.5, 0.5, -0.5, -0.5])
    lx = length[:, None] * sx[None, :]
    ly = width[:, None] * sy[None, :]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([x[:, None] + c * lx - s * ly, y[:, None] + s * lx + c * ly], axis=-1)


def test_corners_equal_box_corners():
    rng = np.random.default_rng(9)
    b = np.column_stack([rng.uniform(-50, 50, (40, 2)), rng.uniform(-4, 4, 40),
                         rng.uniform(1, 9, (40, 2))])
    got = corners(b, np.cos(b[:, 2]), np.sin(b[:, 2]))
    assert got.tobytes() == box_corners_reference(*b.T).tobytes()
    assert box_corners(*b.T).tobytes() == got.tobytes()
    assert box_corners(1.0, 2.0, 0.5, 4.0, 2.0).shape == (1, 4, 2)   # scalars broadcast


def nms_reference(boxes, scores, thr):
    order = np.argsort(-scores, kind="stable")
    alive = np.ones(len(order), dtype=bool)
    for a in range(len(order)):
        if not alive[a]:
            continue
        rest = np.arange(a + 1, len(order))
        rest = rest[alive[rest]]
        if len(rest):
            iou = iou_pairs(np.repeat(boxes[order[a]][None], len(rest), 0), boxes[order[rest]])
            alive[rest[iou > thr]] = False
    return order[alive]


@pytest.mark.parametrize("thr", [0.0, 0.1, 0.5])
def test_nms_equals_brute_force(thr):
    rng = np.random.default_rng(10)
    centres = rng.uniform(-20, 20, (25, 2))
    k = rng.integers(0, 25, 150)
    b = np.column_stack([centres[k] + rng.normal(0, 0.6, (150, 2)), rng.normal(0, 0.3, 150),
                         rng.uniform(3.5, 5.0, 150), rng.uniform(1.5, 2.0, 150)])
    b[:10, :2] = b[10:20, :2] + [4.5, 0.0]          # bumper to bumper: circles meet, disjoint
    s = rng.random(150)
    np.testing.assert_array_equal(nms_keep(b, s, thr), nms_reference(b, s, thr))


def greedy_reference(order, first, last, gl, il, n_gt, thr):
    free = [True] * n_gt
    tp = np.zeros(len(first), dtype=bool)
    for d in order:
        for k in range(first[d], last[d]):
            if free[gl[k]]:
                if il[k] >= thr:
                    tp[d] = True
                    free[gl[k]] = False
                break
    return tp


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 30), st.integers(1, 12), st.integers(0, 2**32 - 1),
       st.sampled_from([0.3, 0.5, 0.7]))
def test_greedy_matching_equals_loop(n_det, n_gt, seed, thr):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(0, n_det * n_gt + 1))
    i_det = np.sort(rng.integers(0, n_det, m))
    i_gt = rng.integers(0, n_gt, m)
    iou = rng.random(m)
    po = np.lexsort((-iou, i_det))
    i_det, i_gt, iou = i_det[po], i_gt[po], iou[po]
    first = np.searchsorted(i_det, np.arange(n_det), side="left")
    last = np.searchsorted(i_det, np.arange(n_det), side="right")
    order = rng.permutation(n_det)
    got = greedy_true_positives(order, first, last, i_gt, iou, n_gt, thr)
    np.testing.assert_array_equal(got, greedy_reference(order, first, last, i_gt, iou, n_gt,
                                                         thr))


def test_raw_upload_bytes_equal_encode():
    from sgcp_des.perception.payload import encode, encode_cloud, intensity

    rng = np.random.default_rng(12)
    f = scan(0, random_urban_boxes(40, rng), None, CFG, rng)
    for cloud in (f, dataclasses.replace(f, src_xy=None), f.take(np.zeros(0, dtype=int))):
        got = encode_cloud(cloud, CFG)
        ref = encode(cloud.points, intensity(cloud.points, cloud.src_xy, CFG.lidar_height_m),
                     "raw")
        assert got.data == ref and got.size_bytes == 16 * len(cloud)
