"""The reservation log across compactions: a database that compacts its log (in place, by
growing, out of slot order) answers every selection as one whose log never fills."""

from __future__ import annotations

import numpy as np
import pytest

import sgcp_des.radio.sensing_database as sdb
from sgcp_des.config import Scenario
from sgcp_des.radio.mode2 import SensingDatabase, select_candidates
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.types import BROADCAST, TB, Packet

SC = Scenario()
PHY = Phy(SC.phy)
RADIOS = 6


def random_tb(rng: np.random.Generator, tx: int, s: int, priorities: tuple[int, int] = (1, 9),
              late: float = 0.0) -> TB:
    """A random broadcast TB of radio ``tx`` in slot ``s`` (with probability ``late`` in
    ``s - 1``): 1-2 subchannels, priority in ``[priorities)``, a retransmission announced
    30 % of the time, a random RRI, reserving the next period 80 % of the time."""
    cnt = int(rng.integers(1, 3))
    pkt = Packet(1, "t", tx, BROADCAST, 100, 0, 10**9, priority=int(rng.integers(*priorities)))
    rtx = (s + int(rng.integers(1, 31)),) if rng.random() < 0.3 else ()
    slot = s - 1 if late and rng.random() >= 1.0 - late else s
    return TB(tx=tx, slot=slot, subch_first=int(rng.integers(0, PHY.n_subch - cnt)),
              subch_count=cnt, mcs=11, tb_bytes=100, packet=pkt,
              rri_slots=int(rng.choice([0, 100, 200])), reserved_next=bool(rng.random() < 0.8),
              rtx_slots=rtx, rtx_first=(0,) * len(rtx))


def _record(db: SensingDatabase, rng: np.random.Generator, slots: list[int]) -> None:
    """One recording call: 1-3 TBs per slot from random radios, decoded at random."""
    tbs, tb_slot = [], []
    for b, s in enumerate(slots):
        for _ in range(int(rng.integers(1, 4))):
            tbs.append(random_tb(rng, int(rng.integers(0, RADIOS)), s))
            tb_slot.append(b)
    m = len(tbs)
    rsrp = np.round(rng.uniform(-125, -80, (m, RADIOS))) + 0.5
    ok = rng.random((m, RADIOS)) < 0.7
    rssi = rng.uniform(1e-13, 1e-9, (len(slots), RADIOS, PHY.n_subch)).astype(np.float32)
    db.record_batch(np.asarray(slots), tbs, np.asarray(tb_slot), np.arange(RADIOS), rsrp, ok,
                    rssi, rssi_linear=True)


def _answers(db: SensingDatabase, n: int) -> list:
    out = []
    for radio in range(RADIOS):
        cs = select_candidates(db, radio, n, 2, 2, 100, 200, -110.0, c_resel=3,
                               prio_tx=3)
        out.append((cs.mask.tolist(), cs.steps, cs.threshold_dbm))
    return out


@pytest.mark.parametrize("shuffle", [False, True])
def test_compactions_keep_every_selection(monkeypatch, shuffle) -> None:
    dbs = []
    for log_min in (sdb._LOG_MIN, 1 << 15):
        monkeypatch.setattr(sdb, "_LOG_MIN", log_min)
        db = SensingDatabase(SC, PHY, capacity=2)
        for r in range(RADIOS):  # the rows grow (doubling) beside the log
            db.add_radio(r)
        dbs.append(db)
    rngs = [np.random.default_rng(7), np.random.default_rng(7)]
    answers: list[list] = [[], []]
    calls = [[s, s + 1] for s in range(0, 6000, 2)]
    if shuffle:  # now and then a call of older slots (the log goes out of slot order)
        for i in range(40, len(calls), 97):
            calls[i], calls[i - 3] = calls[i - 3], calls[i]
    for c, slots in enumerate(calls):
        for k, db in enumerate(dbs):
            _record(db, rngs[k], slots)
            if c % 250 == 249:
                answers[k].append(_answers(db, slots[-1] + 5))
        if c == 1500:  # a radio leaves and a new one takes its row
            for db in dbs:
                db.remove_radio(2)
                db.add_radio(2)
    assert dbs[0]._e_int.shape[0] < dbs[1]._e_int.shape[0]  # the first one compacted
    assert answers[0] == answers[1]
    np.testing.assert_array_equal(dbs[0].rsrp_dbm, dbs[1].rsrp_dbm)


def test_shared_arrays_handed_out_are_read_only() -> None:
    """The pool rows and the per-priority thresholds the selections share cannot be written
    by a caller (one selection cannot change another's inputs)."""
    import dataclasses

    db = SensingDatabase(SC, PHY, capacity=2)
    db.add_radio(0)
    rows = db.all_rows(7)
    assert rows.all() and rows.size == 7
    with pytest.raises(ValueError):
        rows[0] = False
    with pytest.raises(ValueError):
        db.pool_rows(0, 9)[0] = False
    select_candidates(db, 0, 1000, 2, 2, 100, 200, -110.0, prio_tx=3)
    for th in db.threshold_vectors.values():
        with pytest.raises(ValueError):
            th[1] = 0.0
    bitmap = dataclasses.replace(SC, mode2=dataclasses.replace(SC.mode2, sl_bitmap=(1, 0)))
    pooled = SensingDatabase(bitmap, PHY, capacity=2)
    got = pooled.pool_rows(10, 13)
    assert got.tolist() == [True, False, True, False]
    with pytest.raises(ValueError):
        got[1] = True
