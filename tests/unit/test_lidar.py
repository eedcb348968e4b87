"""LiDAR ray model (sgcp_des.perception.lidar) against hand geometry and a brute-force march."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception.grid import Boxes
from sgcp_des.perception.lidar import (
    BUILDING,
    GROUND,
    LidarFrame,
    LidarGeometry,
    PointCloud,
    bench_lidar,
    corner_buildings,
    random_urban_boxes,
    ray_box_interval,
    ray_segment_distance,
    scan,
    scan_all,
)

CFG = PerceptionConfig()
#: deterministic azimuths (phase 0) for the hand-geometry tests
CFG0 = dataclasses.replace(CFG, lidar_random_phase=False)


def boxes(rows):
    """Boxes from rows (id, x, y, heading, length, width, height)."""
    a = np.array(rows, dtype=float)
    return Boxes.from_arrays(a[:, 0].astype(int), a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5],
                             a[:, 6])


def elevation_of(frame):
    d = frame.points - frame.origin
    return np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))


def test_geometry_matches_carla_default():
    geo = LidarGeometry.from_config(CFG)
    assert geo.n_azimuth == 175
    assert len(geo.elevations_rad) == 32
    assert np.isclose(np.rad2deg(geo.elevations_rad[0]), 10.0)
    assert np.isclose(np.rad2deg(geo.elevations_rad[-1]), -30.0)
    assert np.isclose(geo.dtheta, np.deg2rad(40.0 / 31.0))
    assert np.isclose(geo.dphi, 2 * np.pi / 175)


def test_ray_box_interval_hand_computed():
    o = np.array([0.0, 0.0])
    d = np.array([[1.0, 0.0], [0.0, 1.0], [np.sqrt(0.5), np.sqrt(0.5)], [-1.0, 0.0]])
    # axis-aligned 4 x 2 box at (10, 0): +x ray enters at 8, leaves at 12; others miss
    t_in, t_out = ray_box_interval(o, d, np.array([10.0]), np.array([0.0]), np.array([0.0]),
                                   np.array([4.0]), np.array([2.0]))
    assert np.isclose(t_in[0, 0], 8.0) and np.isclose(t_out[0, 0], 12.0)
    assert np.all(np.isinf(t_in[1:, 0]))
    # box at (10, 10) heading 45 deg, length 4 along the diagonal ray: |c| -/+ 2
    t_in, t_out = ray_box_interval(o, d, np.array([10.0]), np.array([10.0]),
                                   np.array([np.pi / 4]), np.array([4.0]), np.array([2.0]))
    assert np.isclose(t_in[2, 0], np.hypot(10, 10) - 2.0)
    assert np.isclose(t_out[2, 0], np.hypot(10, 10) + 2.0)
    # oblique ray through an axis-aligned box: the +x face x = 9 is hit at t = 9 / cos(30)
    a = np.deg2rad(30.0)
    t_in, _ = ray_box_interval(o, np.array([[np.cos(a), np.sin(a)]]), np.array([11.0]),
                               np.array([5.0]), np.array([0.0]), np.array([4.0]),
                               np.array([6.0]))
    # y at x = 9 is 9 tan 30 = 5.196 within [2, 8]: entry through the x = 9 face
    assert np.isclose(t_in[0, 0], 9.0 / np.cos(a))


def test_ray_segment_distance():
    o = np.array([1.0, 1.0])
    d = np.array([[1.0, 0.0], [0.0, 1.0]])
    t = ray_segment_distance(o, d, np.array([[5.0, -1.0]]), np.array([[0.0, 4.0]]))
    assert np.isclose(t[0, 0], 4.0) and np.isinf(t[1, 0])


def test_empty_scene_ground_rings():
    """Only the sensor: every downward beam within range gives one ground point per azimuth."""
    b = boxes([[0, 0, 0, 0, 4.5, 1.8, 1.5]])
    f = scan(0, b, None, CFG0)
    geo = LidarGeometry.from_config(CFG)
    th = geo.elevations_rad
    tg = CFG.lidar_height_m / np.tan(-th[th < 0])
    n_rings = int(np.sum(tg / np.cos(th[th < 0]) <= CFG.lidar_range_m))
    assert len(f) == 175 * n_rings <= 5600
    assert np.all(f.hit == GROUND) and np.allclose(f.points[:, 2], 0.0)
    r = np.unique(np.round(np.hypot(f.points[:, 0], f.points[:, 1]), 6))
    np.testing.assert_allclose(r, np.sort(tg[tg / np.cos(th[th < 0]) <= 50.0]), atol=1e-6)


def test_ground_density_follows_geometry():
    """Annulus density of the ground rings ~ h / (d^3 dphi dtheta) for d >> h (REFERENCES)."""
    b = boxes([[0, 0, 0, 0, 4.5, 1.8, 1.5]])
    f = scan(0, b, None, CFG0)
    geo = LidarGeometry.from_config(CFG)
    h = CFG.lidar_height_m
    rings = np.unique(np.round(np.hypot(f.points[:, 0], f.points[:, 1]), 9))
    r = np.hypot(f.points[:, 0], f.points[:, 1])
    checked = 0
    for i in range(1, len(rings) - 1):
        d = rings[i]
        if not 10.0 < d < 21.0:
            # beyond ~20 m the ring spacing (dtheta / |theta| > 0.25) makes the local
            # estimate coarse; the law itself is continuous
            continue
        lo, hi = 0.5 * (rings[i - 1] + d), 0.5 * (d + rings[i + 1])
        n = np.sum((r > lo) & (r < hi))
        rho = n / (np.pi * (hi**2 - lo**2))
        want = h / (d**3 * geo.dphi * geo.dtheta)
        # ring-spacing error (dtheta/theta)^2 < 6 % and the d^2/(d^2+h^2) factor here
        assert abs(rho / want - 1.0) < 0.10, (d, rho, want)
        checked += 1
    assert checked >= 3
    # REFERENCES: about 2.3 points/m^2 at 10 m for h = 1.9 m
    assert abs(h / (10.0**3 * geo.dphi * geo.dtheta) - 2.3) < 0.1


def test_car_hidden_behind_truck_gets_no_points():
    # ego car at the origin; truck across the line of sight at 10 m; car behind at 20 m
    b = boxes([[0, 0, 0, 0, 4.5, 1.8, 1.5],
               [1, 10, 0, np.pi / 2, 12.0, 2.5, 3.5],
               [2, 20, 0, np.pi / 2, 4.5, 1.8, 1.5]])
    for seed in range(5):
        f = scan(0, b, None, CFG, np.random.default_rng(seed))
        ids, counts = f.object_counts()
        assert 2 not in ids
        assert 1 in ids and counts[ids.tolist().index(1)] > 20
        assert 0 not in ids                     # own vehicle never hit


def test_beam_over_low_car_hits_car_behind():
    """Hand check: channel 9 (-1.613 deg) passes 1.68 m over the first car's near face at
    7.75 m (roof t = 0.4 / tan 1.613 = 14.2 m > exit 12.25 m) and meets the second car's face
    at 19.75 m at height 1.34 m. Channel 8 (-0.32 deg) is 1.79 m high there (over the car);
    channel 10 (-2.90 deg) lands on the first car's roof at 7.89 m."""
    b = boxes([[0, 0, 0, 0, 4.5, 1.8, 1.5],
               [1, 10, 0, 0, 4.5, 1.8, 1.5],
               [2, 22, 0, 0, 4.5, 1.8, 1.5]])
    f = scan(0, b, None, CFG0)
    geo = LidarGeometry.from_config(CFG)
    el = elevation_of(f)
    m2 = f.hit == 2
    # azimuths 0 and +-2.057 deg cross the second car (|y| = 19.75 tan 2.057 = 0.71 < 0.9)
    assert m2.sum() == 3
    np.testing.assert_allclose(el[m2], geo.elevations_rad[9], atol=1e-9)
    np.testing.assert_allclose(f.points[m2, 0], 19.75, atol=1e-9)
    t2 = np.hypot(f.points[m2, 0], f.points[m2, 1])
    np.testing.assert_allclose(f.points[m2, 2], 1.9 + t2 * np.tan(geo.elevations_rad[9]))
    # roof returns of the first car at z = 1.5 (channel 10 at t = 0.4 / tan(2.903 deg))
    roof = (f.hit == 1) & np.isclose(f.points[:, 2], 1.5)
    assert roof.any()
    on_axis = roof & (np.abs(f.points[:, 1]) < 1e-9)
    np.testing.assert_allclose(f.points[on_axis, 0],
                               0.4 / np.tan(-geo.elevations_rad[10]), rtol=1e-9)


def test_building_blocks_view():
    b = boxes([[0, 0, 0, 0, 4.5, 1.8, 1.5], [1, 30, 0, 0, 4.5, 1.8, 1.5]])
    wall = [np.array([[15.0, -10.0], [16.0, -10.0], [16.0, 10.0], [15.0, 10.0]])]
    f = scan(0, b, wall, CFG)
    assert 1 not in f.hit
    bp = f.hit == BUILDING
    assert bp.any()
    np.testing.assert_allclose(f.points[bp & (np.abs(f.points[:, 1]) < 1), 0], 15.0)
    f2 = scan(0, b, None, CFG)
    assert 1 in f2.hit


def test_range_limit_and_counts():
    rng = np.random.default_rng(4)
    b = random_urban_boxes(100, rng, n_cav=20)
    frames = scan_all(np.flatnonzero(b.is_cav), b, corner_buildings(), CFG, rng)
    assert len(frames) == 20
    for f in frames:
        assert len(f) <= 5600
        d = np.linalg.norm(f.points - f.origin, axis=1)
        assert d.max() <= CFG.lidar_range_m + 1e-9
        assert f.sensor_id not in f.hit
        assert np.all(f.points[:, 2] >= -1e-12)
        cells, rho = f.density()
        assert np.isclose(rho.sum() * CFG.grid_m**2, len(f))
        ids, counts = f.object_counts()
        assert counts.sum() == np.sum(f.hit >= 0)


def first_contact_reference(b: Boxes, sensor: int, buildings_h: float, walls, phi, theta):
    """Brute force: march along one beam in 1 mm steps; first sample inside a solid."""
    h = CFG.lidar_height_m
    t = np.arange(0.0, CFG.lidar_range_m + 1e-3, 1e-3)
    x = b.x[sensor] + t * np.cos(phi)
    y = b.y[sensor] + t * np.sin(phi)
    z = h + t * np.tan(theta)
    inside = np.zeros(len(t), dtype=int) - 10            # -10: nothing
    inside[z <= 0] = GROUND
    for k in range(len(b)):
        if k == sensor:
            continue
        c, s = np.cos(b.heading[k]), np.sin(b.heading[k])
        u = c * (x - b.x[k]) + s * (y - b.y[k])
        v = -s * (x - b.x[k]) + c * (y - b.y[k])
        m = (np.abs(u) <= b.length[k] / 2) & (np.abs(v) <= b.width[k] / 2) & (z <= b.height[k])
        inside[m & (inside == -10)] = b.ids[k]
    hit = np.flatnonzero((inside != -10) & (t / np.cos(theta) <= CFG.lidar_range_m))
    if len(hit) == 0:
        return None, None
    return t[hit[0]], inside[hit[0]]


def test_scan_matches_brute_force_march():
    rng = np.random.default_rng(11)
    b = random_urban_boxes(40, rng, half_extent_m=60.0)
    cfg = CFG0
    geo = LidarGeometry.from_config(cfg)
    f = scan(0, b, None, cfg)
    az = np.arctan2(f.points[:, 1] - b.y[0], f.points[:, 0] - b.x[0]) % (2 * np.pi)
    el = elevation_of(f)
    ai = np.round(az / geo.dphi).astype(int) % geo.n_azimuth
    ci = np.argmin(np.abs(el[:, None] - geo.elevations_rad[None, :]), axis=1)
    got = {(int(c), int(a)): (np.hypot(*(f.points[i, :2] - [b.x[0], b.y[0]])), int(f.hit[i]))
           for i, (c, a) in enumerate(zip(ci, ai, strict=True))}
    for _ in range(150):
        c = int(rng.integers(0, 32))
        a = int(rng.integers(0, geo.n_azimuth))
        t_ref, lab_ref = first_contact_reference(b, 0, 0.0, None, a * geo.dphi,
                                                 geo.elevations_rad[c])
        if t_ref is None:
            assert (c, a) not in got
            continue
        assert (c, a) in got
        t, lab = got[(c, a)]
        assert lab == lab_ref and abs(t - t_ref) < 2e-3


def test_determinism_and_phase():
    rng_b = np.random.default_rng(2)
    b = random_urban_boxes(60, rng_b)
    f1 = scan(3, b, corner_buildings(), CFG, np.random.default_rng(7))
    f2 = scan(3, b, corner_buildings(), CFG, np.random.default_rng(7))
    np.testing.assert_array_equal(f1.points, f2.points)
    np.testing.assert_array_equal(f1.hit, f2.hit)
    f3 = scan(3, b, corner_buildings(), CFG, np.random.default_rng(8))
    assert not np.array_equal(f1.points, f3.points)


def test_dropoff_rate():
    cfg = dataclasses.replace(CFG, lidar_dropoff_rate=0.45)
    b = boxes([[0, 0, 0, 0, 4.5, 1.8, 1.5]])
    full = len(scan(0, b, None, CFG0))
    n = np.array([len(scan(0, b, None, cfg, np.random.default_rng(s))) for s in range(20)])
    # binomial mean 0.55 full per frame; 20 frames: 5-sigma band
    sd = np.sqrt(full * 20 * 0.45 * 0.55)
    assert abs(n.sum() - 0.55 * full * 20) < 5 * sd


def test_select_cells_and_concat():
    rng = np.random.default_rng(5)
    b = random_urban_boxes(50, rng)
    f = scan(0, b, None, CFG, rng)
    cells, _ = f.density()
    part = f.select_cells(cells[:3])
    assert np.all(np.isin(part.cell, cells[:3]))
    assert len(part) == np.isin(f.cell, cells[:3]).sum()
    both = type(f).concat([f, part])
    assert len(both) == len(f) + len(part)


@pytest.mark.parametrize("buildings", [True, False])
def test_bench_lidar_runs(buildings):
    out = bench_lidar(n_vehicles=30, n_cav=3, repeats=2, buildings=buildings)
    assert out["points_per_cav"] > 0 and out["frame_ms_mean"] > 0


def test_precomputed_building_edges_and_culling():
    from sgcp_des.perception.lidar import building_edges

    rng = np.random.default_rng(6)
    b = random_urban_boxes(60, rng)
    polys = corner_buildings() + [np.array([[500.0, 500], [510, 500], [510, 510], [500, 510]])]
    e = building_edges(polys)
    # from the junction centre only the two inner walls of each block are within 50 m
    assert len(e.a) == 20 and len(e.near(np.array([0.0, 0.0]), 50.0).a) == 8
    f1 = scan(2, b, polys, CFG0)
    f2 = scan(2, b, e, CFG0)
    f3 = scan(2, b, corner_buildings(), CFG0)
    for f in (f2, f3):
        np.testing.assert_array_equal(f1.points, f.points)
        np.testing.assert_array_equal(f1.hit, f.hit)


@pytest.mark.parametrize("with_src", [True, False])
def test_take_with_index_arrays_equals_indexing(with_src):
    """:meth:`PointCloud.take` of an index array (np.take path) is the cloud indexed by it
    (repeats, any order, empty, unsigned) and a boolean mask still selects by indexing;
    LidarFrame inherits it and gives a plain PointCloud."""
    rng = np.random.default_rng(4)
    n = 500
    src = rng.normal(size=(n, 2)) if with_src else None
    cloud = PointCloud(rng.normal(size=(n, 3)) * 30, rng.integers(-2, 40, n),
                       rng.integers(-10**12, 10**12, n), 5.0, src)
    cases = [rng.integers(0, n, 900), np.arange(n)[::-1].copy(), np.empty(0, np.int64),
             rng.integers(0, n, 50).astype(np.uint32), rng.integers(0, n, 50).astype(np.int32),
             rng.random(n) < 0.3]
    for idx in cases:
        got = cloud.take(idx)
        assert type(got) is PointCloud and got.grid_m == 5.0
        for name in ("points", "hit", "cell", "src_xy"):
            ref = getattr(cloud, name)
            a = getattr(got, name)
            if ref is None:
                assert a is None
                continue
            want = ref[idx]
            assert a.dtype == want.dtype and a.shape == want.shape
            assert a.tobytes() == want.tobytes() and a.flags.c_contiguous
    frame = LidarFrame(cloud.points, cloud.hit, cloud.cell, 5.0, src, sensor_id=3,
                       origin=np.zeros(3))
    sub = frame.take(np.array([4, 2, 2]))
    assert type(sub) is PointCloud and sub.hit.tolist() == cloud.hit[[4, 2, 2]].tolist()
    with pytest.raises(IndexError):
        cloud.take(np.array([n]))
