"""PPS's compiled front (``scheduling._pps_wanted`` / ``_pps_front``) against the numpy
path it replaces: the same members in the same order with the same masks and gains, and
the same schedules from :func:`~sgcp_des.protocol.scheduling.pps`."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgcp_des.protocol import dataplane as dp
from sgcp_des.protocol import scheduling as sc

RHO_TH = 2.0
RHO0 = RHO_TH / math.log(20.0)


def f(rho):
    return 1.0 - np.exp(-np.asarray(rho, dtype=float) / RHO0)


def numpy_wanted(ms, key, rho, sens, cand, gains_all):
    """The numpy path of pps (perception_scores, lexsort)."""
    scores, gains = sc.perception_scores(0, ms, rho, sens, cand, f, gains_all)
    order = np.lexsort((key, -scores))
    return [(int(ms[j]), gains[j] > 0.0, gains[j]) for j in order if scores[j] > 0.0]


def game(seed: int):
    """A random cluster game: 2-12 vehicles, 1-400 cells (pairwise sums above 128), ties in
    the scores (copied rows) and in the keys, negative gains and empty members."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 13))
    c = int(rng.integers(1, 401))
    rho = np.where(rng.random((n, c)) < 0.6, rng.uniform(0.0, 3.0, (n, c)), 0.0)
    rho = np.rint(rho * 100.0) / 100.0
    sens = rng.random((n, c)) < 0.7
    if n > 3 and seed % 2:
        rho[2], sens[2] = rho[1], sens[1]  # equal scores: the keys decide
    if seed % 5 == 0:
        rho[n - 1] = 0.0  # a member with nothing to give
    gains = sc.upload_gains(0, rho, f)
    if seed % 3 == 0:
        gains[:, : c // 3] *= -1.0  # a gain model with losses on some cells
    others = np.where(rng.random(c) < 0.3, rng.uniform(0.0, 4.0, c), 0.0)
    ms = np.arange(1, n, dtype=np.int64)
    ids = rng.permutation(1000)[:n].astype(np.int64)
    if seed % 4 == 0:
        ids[:] = 7  # all keys tie: the positions decide
    cand = sc.candidate_cells(0, rho, others, np.ones(c, bool), RHO_TH)
    return rho, sens, gains, others, ms, ids, cand


@pytest.mark.parametrize("seed", range(40))
def test_front_equals_numpy_path(seed):
    rho, sens, gains, _, ms, ids, cand = game(seed)
    got_w = sc._pps_wanted(ms, ids[ms], rho, sens, cand, gains)
    assert got_w is not None
    want_w = numpy_wanted(ms, ids[ms], rho, sens, cand, gains)
    assert [m for m, _, _ in got_w] == [m for m, _, _ in want_w]
    for (_, mask_a, g_a), (_, mask_b, g_b) in zip(got_w, want_w, strict=True):
        assert mask_a.tolist() == mask_b.tolist()
        assert g_a.tobytes() == g_b.tobytes()  # the same floats to the bit


def test_front_leaves_nan_scores_to_numpy():
    rho, sens, gains, _, ms, ids, cand = game(1)
    gains[:, :] = np.nan
    assert sc._pps_wanted(ms, ids[ms], rho, sens, cand, gains) is None
    # other dtypes than the kernel's, members outside rho: the numpy path
    assert sc._pps_wanted(ms, ids[ms], rho.astype(np.float32), sens, cand, gains) is None
    assert sc._pps_wanted(ms + 1, ids[ms], rho, sens, cand, gains) is None


@pytest.mark.parametrize("seed", range(40))
def test_pps_same_schedule_with_and_without_front(seed, monkeypatch):
    rho, sens, gains, others, ms, ids, _ = game(seed)
    c = rho.shape[1]
    n = rho.shape[0]
    rng = np.random.default_rng(seed + 1000)
    tb = np.zeros((n, 4), dtype=np.int64)
    tb[1:, 1:] = np.sort(rng.integers(0, 20000, (n - 1, 3)), axis=1)
    links = dp.LinkBudget(tb, np.zeros_like(tb), 1, dp.UploadFormat())
    delay = sc.DelayModel(cell_area_m2=100.0, t_budget_s=0.055, n_bit=5000.0, f_flops=1e12,
                          base_s=0.005, window_s=0.030)
    kw = dict(rho_th=RHO_TH, budget=int(rng.integers(1, 5)), subchannels=np.arange(10),
              links=links, delay=delay, priority=ids, gains_all=gains,
              previous={1: 3} if seed % 2 else None)
    req = np.ones(c, bool)
    calls = []
    real = sc._pps_wanted
    monkeypatch.setattr(sc, "_pps_wanted", lambda *a: calls.append(1) or real(*a))
    new = sc.pps(0, ms, rho, others, req, sens, f, **kw)
    monkeypatch.setattr(sc, "_pps_wanted", lambda *a: None)
    old = sc.pps(0, ms, rho, others, req, sens, f, **kw)
    assert new == old
    if sc.candidate_cells(0, rho, others, req, RHO_TH).any():
        assert calls  # the compiled front ran

