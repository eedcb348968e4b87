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


def test_forecast_grows_once_to_the_length_doubling_reaches(monkeypatch) -> None:
    W = SensingDatabase(SC, PHY).window_slots
    calls = [[s, s + 1] for s in range(0, 3 * W, 2)]  # 1-3 TBs per slot, three windows
    out = []
    for forecast_min, log_min in ((sdb._FORECAST_MIN, 256), (0, 256), (16, 1 << 16)):
        monkeypatch.setattr(sdb, "_FORECAST_MIN", forecast_min)  # 0: never forecasts
        monkeypatch.setattr(sdb, "_LOG_MIN", log_min)  # 1 << 16: never compacts
        db = SensingDatabase(SC, PHY, capacity=RADIOS)
        for r in range(RADIOS):
            db.add_radio(r)
        answers: list = []
        out.append((_lengths(db, np.random.default_rng(3), calls, answers), answers,
                     db.rsrp_dbm))
    (fc, a_fc, r_fc), (dbl, a_dbl, r_dbl), (big, a_big, r_big) = out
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
