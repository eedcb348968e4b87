"""The compiled per-object features (:func:`cloud_features`) against a per-object loop, to
the bit, for dense vehicle ids (the id table) and for sparse, negative and repeated ones (the
binary search)."""

from __future__ import annotations

import numpy as np
import pytest

from sgcp_des.perception.grid import Boxes
from sgcp_des.perception.lidar import BUILDING, GROUND, PointCloud
from sgcp_des.perception.shape import FACE_TOL_M, _id_table, cloud_features


def features_reference(cloud: PointCloud, truth: Boxes, tol_m: float = FACE_TOL_M):
    """:func:`cloud_features`' columns object by object: each truth id hit by a point (in
    increasing id; a repeated truth id is its first row in stable id order), its points in
    order, the box frame with numpy's heading cosines / sines, the distinct sensors (x-y
    rounded to 1 mm) of its points in increasing (x, y)."""
    order = np.argsort(truth.ids, kind="stable")
    sid = truth.ids[order].astype(np.int64)
    tc, ts = np.cos(truth.heading), np.sin(truth.heading)
    hit = np.asarray(cloud.hit, dtype=np.int64)
    src = cloud.src_xy
    known = set(sid.tolist())
    ids = sorted({int(h) for h in hit.tolist() if h >= 0 and h in known})
    cols: dict[str, list] = {k: [] for k in ("row", "n", "cov_u", "cov_v", "faces", "spread",
                                             "range", "views")}
    for vid in ids:
        b = int(order[np.searchsorted(sid, vid)])
        pts = np.flatnonzero(hit == vid)
        dx = cloud.points[pts, 0] - truth.x[b]
        dy = cloud.points[pts, 1] - truth.y[b]
        u = tc[b] * dx + ts[b] * dy
        v = -ts[b] * dx + tc[b] * dy
        hl, hw = 0.5 * truth.length[b], 0.5 * truth.width[b]
        cols["row"].append(b)
        cols["n"].append(len(pts))
        cols["cov_u"].append(min(max((u.max() - u.min()) / truth.length[b], 0.0), 1.0))
        cols["cov_v"].append(min(max((v.max() - v.min()) / truth.width[b], 0.0), 1.0))
        cols["faces"].append(int((u >= hl - tol_m).any()) + int((u <= -hl + tol_m).any())
                             + int((v >= hw - tol_m).any()) + int((v <= -hw + tol_m).any()))
        sensors: set[tuple[float, float]] = set()
        if src is not None:
            s = src[pts]
            s = np.round(s[np.isfinite(s[:, 0]) & np.isfinite(s[:, 1])], 3)
            sensors = {(float(x), float(y)) for x, y in s}
        sum_x = sum_y = 0.0
        d_min = np.inf
        for x, y in sorted(sensors):
            bx, by = x - truth.x[b], y - truth.y[b]
            dist = np.hypot(bx, by)
            ex, ey = bx / dist, by / dist
            sum_x += ex if np.isfinite(ex) else 0.0
            sum_y += ey if np.isfinite(ey) else 0.0
            if dist < d_min or np.isnan(dist):
                d_min = dist
        k = len(sensors)
        cols["spread"].append(min(max(1.0 - np.hypot(sum_x, sum_y) / k, 0.0), 1.0) if k
                              else 0.0)
        cols["range"].append(d_min if np.isfinite(d_min) else np.nan)
        cols["views"].append(k)
    f = np.asarray
    return (f(ids, dtype=np.int64), f(cols["row"], dtype=np.int64),
            f(cols["n"], dtype=np.int64), f(cols["cov_u"], dtype=float),
            f(cols["cov_v"], dtype=float), f(cols["faces"], dtype=np.int64),
            f(cols["spread"], dtype=float), f(cols["range"], dtype=float),
            f(cols["views"], dtype=np.int64), int((hit == GROUND).sum()))


def _scene(rng: np.random.Generator, ids: np.ndarray, with_src: bool,
           absent: list[int]) -> tuple[PointCloud, Boxes]:
    """Boxes with ``ids`` and 1 500 points: on random boxes (half of them near a face),
    ground, building, and hits on ids ``absent`` from the truth; sensors at three places,
    two of them 0.2 mm apart (one after rounding), some unknown."""
    k = len(ids)
    truth = Boxes.from_arrays(ids, rng.uniform(-60, 60, k), rng.uniform(-60, 60, k),
                              rng.uniform(-np.pi, np.pi, k), rng.uniform(3.5, 12.0, k),
                              rng.uniform(1.6, 2.6, k))
    n = 1500
    rows = rng.integers(0, k, n)
    u = rng.uniform(-0.5, 0.5, n) * truth.length[rows]
    v = rng.uniform(-0.5, 0.5, n) * truth.width[rows]
    face = rng.random(n) < 0.5
    v[face] = np.sign(v[face]) * 0.5 * truth.width[rows][face]
    c, s = np.cos(truth.heading[rows]), np.sin(truth.heading[rows])
    x = truth.x[rows] + c * u - s * v
    y = truth.y[rows] + s * u + c * v
    hit = truth.ids[rows].astype(np.int64)
    kind = rng.random(n)
    hit[kind < 0.3] = GROUND
    hit[(kind >= 0.3) & (kind < 0.35)] = BUILDING
    if absent:
        odd = (kind >= 0.35) & (kind < 0.4)
        hit[odd] = rng.choice(absent, int(odd.sum()))
    pts = np.column_stack([x, y, rng.uniform(0.0, 1.5, n)])
    src = None
    if with_src:
        places = np.array([[0.0, 0.0], [30.0, -20.0], [30.0002, -20.0], [np.nan, np.nan]])
        src = places[rng.integers(0, 4, n)]
    return PointCloud(pts, hit, np.zeros(n, dtype=np.int64), 10.0, src), truth


@pytest.mark.parametrize("with_src", [True, False])
@pytest.mark.parametrize("kind", ["dense", "dense_offset", "sparse", "negative", "repeated"])
def test_cloud_features_equal_a_loop_per_object(kind: str, with_src: bool) -> None:
    rng = np.random.default_rng(5)
    k = 60
    if kind == "dense":              # a run's ids: 0 .. k-1 in any order, some never hit
        ids, absent = rng.permutation(k), [k, k + 3, 10 * k]
    elif kind == "dense_offset":     # dense above an offset, with holes
        ids = rng.choice(np.arange(1000, 1000 + 2 * k), k, replace=False)
        absent = sorted(set(range(1000, 1000 + 2 * k)) - set(ids.tolist()))[:5] + [3]
    elif kind == "sparse":           # spread too wide for a table
        ids, absent = rng.choice(10 ** 12, k, replace=False), [7, 10 ** 13]
    elif kind == "negative":         # a negative id among the truth: no table
        ids, absent = np.concatenate([[-5], rng.permutation(k - 1)]), [k + 1]
    else:                            # an id twice: its first row
        ids = rng.permutation(k)
        ids[7] = ids[3]
        absent = [k]
    cloud, truth = _scene(rng, np.asarray(ids, dtype=np.int64), with_src, absent)
    got = cloud_features(cloud, truth)
    ref = features_reference(cloud, truth)
    assert len(ref[0]) > 20
    for a, b in zip(got[:-1], ref[:-1], strict=True):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    assert got[-1] == ref[-1]


@pytest.mark.parametrize("ids", [[4, 4, 6, 9], [0, 1031], [7], list(range(0, 40, 3))])
def test_id_table_holds_the_first_search_rank_of_dense_ids(ids: list[int]) -> None:
    # the dense cases above go through this table only if it is built for them
    sid = np.asarray(ids, dtype=np.int64)
    table = _id_table(sid)
    assert table.size == sid[-1] - sid[0] + 1
    for q in range(table.size):
        r = int(np.searchsorted(sid, sid[0] + q))
        assert table[q] == (r if sid[r] == sid[0] + q else -1)


@pytest.mark.parametrize("ids", [[], [0, 1032], [-5, 0, 1], [3, 10 ** 12]])
def test_id_table_is_empty_for_sparse_or_negative_ids(ids: list[int]) -> None:
    assert _id_table(np.asarray(ids, dtype=np.int64)).size == 0
