"""Surrogate detector statistics (sgcp_des.perception.detector)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception.detector import (
    DET_COLUMNS,
    Detections,
    detect,
    detection_probability,
    frame_of,
    held_columns,
)
from sgcp_des.perception.evaluation import iou_pairs
from sgcp_des.perception.grid import Boxes

CFG = PerceptionConfig()


def cars(n: int) -> Boxes:
    """n cars 4.5 x 1.8 m in a row, 20 m apart, random-looking headings."""
    ids = np.arange(100, 100 + n)
    return Boxes.from_arrays(ids, 20.0 * np.arange(n), 5.0, 0.3 * np.arange(n), 4.5, 1.8)


def binomial_ok(k: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(k - n * p) <= z * np.sqrt(n * p * (1 - p)) + 1


def test_probability_formula():
    n = np.array([0, 1, 8, 100, 1e6])
    p = detection_probability(n, CFG)
    assert p[0] == 0.0
    assert np.isclose(p[2], CFG.det_pmax / 2)
    assert np.isclose(p[1], CFG.det_pmax / (1 + CFG.det_n50**CFG.det_slope))
    assert np.all(np.diff(p) > 0) and np.isclose(p[-1], CFG.det_pmax, atol=1e-6)


@pytest.mark.parametrize("npts", [3, 8, 40])
def test_detection_rate_within_binomial_ci(npts):
    truth = cars(3000)
    cfg = PerceptionConfig(det_fp_per_frame=0.0)
    d = detect(truth.ids, np.full(3000, npts), truth, np.random.default_rng(npts), cfg)
    assert binomial_ok(len(d), 3000, float(detection_probability(npts, cfg)))
    assert np.all(d.truth_id >= 0) and np.all(d.n_points == npts)


def test_min_points():
    truth = cars(50)
    cfg = PerceptionConfig(det_min_points=5, det_fp_per_frame=0.0)
    d = detect(truth.ids, np.full(50, 4), truth, np.random.default_rng(0), cfg)
    assert len(d) == 0


def test_centre_noise_std():
    """Centre error std per axis = max(sigma_min, sigma0 / sqrt(n)): chi-square band."""
    truth = cars(4000)
    cfg = PerceptionConfig(det_fp_per_frame=0.0, det_pmax=1.0)
    for npts in (4, 400):
        d = detect(truth.ids, np.full(4000, npts), truth, np.random.default_rng(1), cfg)
        row = truth.index_of(d.truth_id)
        err = np.concatenate([d.x - truth.x[row], d.y - truth.y[row]])
        want = max(cfg.det_sigma_min_m, cfg.det_sigma0_m / np.sqrt(npts))
        k = len(err)
        assert abs(np.std(err) / want - 1.0) < 5.0 / np.sqrt(2 * k)


def test_iou_quality_by_point_count():
    """A well-observed car is detected with IoU >= 0.7 nearly always; a 5-point car rarely."""
    truth = cars(2000)
    cfg = PerceptionConfig(det_fp_per_frame=0.0)
    rng = np.random.default_rng(2)
    d = detect(truth.ids, np.full(2000, 300), truth, rng, cfg)
    iou = iou_pairs(d.bev(), truth.bev()[truth.index_of(d.truth_id)])
    assert len(d) / 2000 > 0.95 and np.mean(iou >= 0.7) > 0.95
    d5 = detect(truth.ids, np.full(2000, 5), truth, rng, cfg)
    iou5 = iou_pairs(d5.bev(), truth.bev()[truth.index_of(d5.truth_id)])
    assert np.sum(iou5 >= 0.7) / 2000 < 0.2


def test_scores_rank_point_counts():
    """Scores are logistic in log n with N(0, det_score_sigma) logit noise: between 5- and
    8-point objects P(score_8 > score_5) = Phi(slope ln(8/5) / (sigma sqrt 2))."""
    from scipy.stats import norm

    truth = cars(4000)
    cfg = PerceptionConfig(det_fp_per_frame=0.0, det_pmax=1.0)
    counts = np.where(np.arange(4000) % 2 == 0, 5, 8)
    d = detect(truth.ids, counts, truth, np.random.default_rng(3), cfg)
    s5, s8 = d.score[d.n_points == 5], d.score[d.n_points == 8]
    assert np.all((d.score > 0) & (d.score < 1))
    auc = np.mean(s8[:, None] > s5[None, :])
    want = norm.cdf(cfg.det_slope * np.log(8 / 5) / (cfg.det_score_sigma * np.sqrt(2)))
    assert abs(auc - want) < 0.03
    d2 = detect(truth.ids, np.where(np.arange(4000) % 2 == 0, 5, 80), truth,
                np.random.default_rng(3), cfg)
    assert np.median(d2.score[d2.n_points == 80]) > np.median(d2.score[d2.n_points == 5]) + 0.3


def test_false_positives_poisson_rate_and_labels():
    cfg = PerceptionConfig(det_fp_per_frame=0.8)
    truth = cars(1)
    anchors = np.array([[50.0, 50.0], [60.0, 40.0]])
    rng = np.random.default_rng(4)
    runs = [detect(np.zeros(0, np.int64), np.zeros(0), truth, rng, cfg, anchors)
            for _ in range(2000)]
    n = np.array([len(r) for r in runs])
    # Poisson mean 0.8: 2000 runs, 5-sigma band
    assert abs(n.mean() - 0.8) < 5 * np.sqrt(0.8 / 2000)
    allfp = Detections.concat(runs)
    assert np.all(allfp.truth_id == -1)
    assert np.all((allfp.score >= 0.05) & (allfp.score <= cfg.det_fp_score_max))
    near = np.min(np.hypot(allfp.x[:, None] - anchors[:, 0], allfp.y[:, None] - anchors[:, 1]),
                  axis=1)
    assert np.percentile(near, 99) < 2.0
    # no anchors: no false positives
    none = detect(np.zeros(0, np.int64), np.zeros(0), truth, rng, cfg, None)
    assert len(none) == 0


def test_unknown_ids_ignored_and_deterministic():
    truth = cars(10)
    ids = np.concatenate([truth.ids, [999]])
    counts = np.full(11, 50)
    a = detect(ids, counts, truth, np.random.default_rng(9), CFG, np.array([[0.0, 0.0]]))
    b = detect(ids, counts, truth, np.random.default_rng(9), CFG, np.array([[0.0, 0.0]]))
    assert 999 not in a.truth_id
    for k in Detections._FIELDS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    df = a.to_frame(cycle=3, ego=7)
    assert isinstance(df, pd.DataFrame) and len(df) == len(a)
    assert {"cycle", "ego", "x", "y", "yaw", "length", "width", "score", "source"} <= set(df)


def test_held_columns_equal_a_table_per_ego():
    """The per-cycle arrays and the one table built at the end hold exactly the rows (values
    and dtypes) that one table per ego and cycle, concatenated, held."""
    truth = cars(12)
    rng = np.random.default_rng(4)
    cycles = []
    for cycle in range(3):
        held = [(ego, detect(truth.ids, rng.integers(0, 60, 12), truth, rng, CFG,
                             np.array([[0.0, 0.0]]), "own"))
                for ego in (3, 5, 8)]
        held.append((9, Detections.empty()))
        cycles.append((cycle, held))
    parts = [held_columns(c, h) for c, h in cycles]
    got = frame_of(parts, DET_COLUMNS)
    want = pd.concat([d.to_frame(c, e) for c, h in cycles for e, d in h], ignore_index=True)
    # source: text either way (pandas may infer its string dtype for one and not the other)
    pd.testing.assert_frame_equal(got.astype({"source": object}),
                                  want[list(DET_COLUMNS)].astype({"source": object}))
    assert list(frame_of([], DET_COLUMNS).columns) == list(DET_COLUMNS)


class _Label(str):
    """A str subclass (not a plain string: the labels' round trip makes it one)."""


@pytest.mark.parametrize("labels", [
    np.array(["own", "late", "early", "late"], dtype=object),
    np.array([np.str_("own"), "late"], dtype=object),   # numpy strings become str
    np.array(["own\x00", "late"], dtype=object),        # a trailing NUL the text dtype drops
    np.array([None, 3, "late"], dtype=object),           # not strings: their str()
    np.array(["own", "late"]),                           # a text array
    np.array([b"own", "late"], dtype=object),            # bytes among strings: their str()
    np.array([_Label("own"), "late"], dtype=object),     # a str subclass becomes str
    np.zeros(0, dtype=object),
])
def test_columns_source_labels_as_the_text_round_trip(labels):
    """The ``source`` column is ``source.astype(str).astype(object)``: the same strings
    (type and value) whichever labels the rows hold."""
    n = len(labels)
    d = Detections(np.zeros(n), np.zeros(n), np.zeros(n), np.ones(n), np.ones(n),
                   np.full(n, 0.5), np.full(n, -1), np.zeros(n, dtype=np.int64), labels)
    got = d.columns(0, 1)["source"]
    want = labels.astype(str).astype(object)
    assert got.dtype == want.dtype and got.shape == want.shape
    assert [(type(v), v) for v in got.tolist()] == [(type(v), v) for v in want.tolist()]
