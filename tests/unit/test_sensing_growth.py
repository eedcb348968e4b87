"""The reservation log's growth forecast (SensingDatabase._forecast): a log that grows to
the length its sensing window will need in one step (instead of doubling through the
lengths between) answers every selection as one that doubles, and as one that never
compacts."""

from __future__ import annotations

import numpy as np

import sgcp_des.radio.sensing_database as sdb
from sgcp_des.config import Scenario
from sgcp_des.radio.mode2 import SensingDatabase
from sgcp_des.radio.phy import Phy
from tests.unit.test_sensing_log import RADIOS, _answers, _record

SC = Scenario()
PHY = Phy(SC.phy)


def _lengths(db: SensingDatabase, rng: np.random.Generator, calls: list[list[int]],
             answers: list) -> list[int]:
    """Record ``calls``; the log lengths seen (in order, each once), the answers of every
    250th call appended to ``answers``."""
    seen = [db._e_int.shape[0]]
    for c, slots in enumerate(calls):
        _record(db, rng, slots)
        if db._e_int.shape[0] != seen[-1]:
            seen.append(db._e_int.shape[0])
        if c % 250 == 249:
            answers.append(_answers(db, slots[-1] + 5))
    return seen


def _grown(monkeypatch, calls: list[list[int]], seed: int,
           settings: list[dict[str, int]]) -> list[tuple[list[int], list, np.ndarray]]:
    """Per dict of module constants of ``settings`` (set in turn, the others as they
    are): the log lengths, answers (:func:`_lengths`) and ``rsrp_dbm`` of a database
    recording ``calls``."""
    base = {k: getattr(sdb, k) for c in settings for k in c}
    out = []
    for changes in settings:
        for k, v in {**base, **changes}.items():
            monkeypatch.setattr(sdb, k, v)
        db = SensingDatabase(SC, PHY, capacity=RADIOS)
        for r in range(RADIOS):
            db.add_radio(r)
        answers: list = []
        out.append((_lengths(db, np.random.default_rng(seed), calls, answers), answers,
                    db.rsrp_dbm))
    return out


def test_forecast_grows_once_to_the_length_doubling_reaches(monkeypatch) -> None:
    W = SensingDatabase(SC, PHY).window_slots
    calls = [[s, s + 1] for s in range(0, 3 * W, 2)]  # 1-3 TBs per slot, three windows
    (fc, a_fc, r_fc), (dbl, a_dbl, r_dbl), (big, a_big, r_big) = _grown(
        monkeypatch, calls, 3, [{}, {"_FORECAST_MIN": 0},  # 0: never forecasts
                                {"_LOG_MIN": 1 << 16}])  # never compacts
    assert big == [1 << 16]
    assert dbl == [256, 1024, 4096, 16384]  # doubling (x4 where more than half is kept)
    assert fc[-1] == dbl[-1] and len(fc) < len(dbl)  # the same length, fewer growths
    assert a_fc == a_dbl == a_big
    np.testing.assert_array_equal(r_fc, r_dbl)
    np.testing.assert_array_equal(r_fc, r_big)


def test_forecast_waits_for_a_sixteenth_of_the_window() -> None:
    db = SensingDatabase(SC, PHY)
    W = db.window_slots
    db._first_slot = 100
    for span, want in ((W // 16 - 1, 0), (W // 16 + 1, -(-750 * W // (W // 16 + 1))),
                       (W // 2, 1500), (W // 4, 3000), (W, 0), (2 * W, 0)):
        db._last_slot = 100 + span - 1
        assert db._forecast(500) == want, span


def test_a_burst_grows_at_most_the_cap_past_doubling(monkeypatch) -> None:
    # 1-3 TBs in slot 0, then ~300 TBs in one slot just past W/16 (the forecast reads 24 x
    # the entries kept), then one slot in 50: the window never holds what the burst forecasts
    W = SensingDatabase(SC, PHY).window_slots
    s = W // 16 + 1
    calls = [[0]] + [[s]] * 150 + [[t] for t in range(s + 1, 3 * W, 50)]
    cap_now = sdb._FORECAST_CAP
    (capped, a_cap, r_cap), (dbl, a_dbl, r_dbl), (free, a_free, r_free) = _grown(
        monkeypatch, calls, 1, [{}, {"_FORECAST_MIN": 0}, {"_FORECAST_CAP": 1 << 10}])
    assert dbl == [256, 1024]
    assert free == [256, 16384]  # uncapped: 16 x the doubling's length
    assert capped == [256, cap_now * 1024]
    assert a_cap == a_dbl == a_free
    np.testing.assert_array_equal(r_cap, r_dbl)
    np.testing.assert_array_equal(r_cap, r_free)
