"""The recording kernels against the ones they replaced: the own ring cleared through the
rows listed per ring row (``own_tx``) instead of a column over every radio row, and the log
appended into entries kept at ``-inf`` instead of an ``-inf`` pass over every row per call.
A database recording through straight Python copies of the former kernels holds the same
rings, the same log and gives the same selections after every call (many transmitters per
slot, so that the list overflows; radios leaving and coming back; the rows growing with a
log in use; compactions in place, by growing and out of slot order)."""

from __future__ import annotations

import numpy as np
import pytest

import sgcp_des.radio.sensing_database as sdb
from sgcp_des.config import Scenario
from sgcp_des.radio import sensing_kernels as sk
from sgcp_des.radio.mode2 import SensingDatabase, select_candidates
from sgcp_des.radio.phy import Phy
from tests.unit.test_sensing_log import random_tb

SC = Scenario()
PHY = Phy(SC.phy)
RADIOS = 14  # > OWN_LISTED transmitters in one slot now and then


def _old_rings(slots, tags, own_tags, own_subch, own_any, own_tx, rssi_tags, rssi_mw, cv,
               rows, rssi_src, tb_slot, fields, row_of_radio):
    """The former ``record_rings``: a stale own-ring row cleared for every radio row
    (``own_tx`` not read)."""
    v_of = []
    for b, s in enumerate(slots.tolist()):
        tags[s % tags.size] = s
        v = s % own_tags.size
        if own_tags[v] != s:
            own_subch[v] = 0
            own_any[:, v] = False
        own_tags[v] = s
        v_of.append(v)
        u = s % rssi_tags.size
        if rssi_tags[u] != s:
            rssi_mw[u] = 0.0
        rssi_tags[u] = s
        rssi_mw[u, rows] = rssi_src[b, cv]
    for i in range(tb_slot.size):
        tx, _, count, prio, slot = fields[i, :5].tolist()
        if tx < 0 or tx >= row_of_radio.size:
            continue
        r = row_of_radio[tx]
        if r < 0 or slot != slots[tb_slot[i]]:
            continue
        v = v_of[tb_slot[i]]
        own_subch[v, r, min(max(prio, 1), 8) - 1] += np.uint8(count)
        own_any[r, v] = True


def _old_log(e0, slots, tb_slot, fields, batch, rtx_slot, rtx_first, rsrp_dbm, sci_ok, cv,
             rows, e_int, e_rtx, e_rsrp):
    """The former ``log_tbs``: the new entries set to ``-inf`` in every row first."""
    n = tb_slot.size
    rri_max = 0
    for i in range(n):
        f = fields[i]
        rri = int(f[5]) if (f[6] != 0 and f[5] > 0) else 0
        rri_max = max(rri_max, rri)
        e_int[e0 + i] = (slots[tb_slot[i]], f[1], f[2], rri, min(max(f[3], 1), 8), f[4], batch)
        e_rtx[e0 + i] = (rtx_slot[i, 0], rtx_first[i, 0], rtx_slot[i, 1], rtx_first[i, 1])
    e_rsrp[:, e0:e0 + n] = -np.inf
    for c in range(cv.size):
        for i in range(n):
            v = rsrp_dbm[i, cv[c]]
            if sci_ok[i, cv[c]] and np.isfinite(v):
                e_rsrp[rows[c], e0 + i] = np.float32(v)
    return rri_max


def _old_block(slots, tags, own_tags, own_subch, own_any, own_tx, rssi_tags, rssi_mw, cv,
               rows, rssi_src, tb_slot, fields, row_of_radio, ann, e0, batch, rtx_slot,
               rtx_first, rsrp_dbm, sci_ok, e_int, e_rtx, e_rsrp):
    _old_rings(slots, tags, own_tags, own_subch, own_any, own_tx, rssi_tags, rssi_mw, cv,
               rows, rssi_src, tb_slot, fields, row_of_radio)
    if ann.size:
        ann = sk.prune_announced(e_rtx, ann, slots[0])
    return _old_log(e0, slots, tb_slot, fields, batch, rtx_slot, rtx_first, rsrp_dbm, sci_ok,
                    cv, rows, e_int, e_rtx, e_rsrp), ann


class _OldDb(SensingDatabase):
    """A database whose recording calls go through the former kernels."""

    def record_batch(self, *args, **kwargs) -> None:  # type: ignore[override]
        saved = sdb.record_block, sdb.record_rings, sdb.log_tbs
        sdb.record_block, sdb.record_rings, sdb.log_tbs = _old_block, _old_rings, _old_log
        try:
            super().record_batch(*args, **kwargs)
        finally:
            sdb.record_block, sdb.record_rings, sdb.log_tbs = saved


def _call(rng: np.random.Generator, slots: list[int], crowd: bool) -> tuple:
    """One recording call's arguments: 1-3 TBs per slot (``crowd``: up to 12, most radios
    transmitting in one slot), decoded at random."""
    tbs, tb_slot = [], []
    for b, s in enumerate(slots):
        for _ in range(int(rng.integers(1, 13 if crowd else 4))):
            tx = int(rng.integers(0, RADIOS + 2))  # two radios the database never knows
            tbs.append(random_tb(rng, tx, s, priorities=(0, 10), late=0.05))
            tb_slot.append(b)
    m = len(tbs)
    rsrp = np.round(rng.uniform(-125, -80, (m, RADIOS))) + 0.5
    rsrp[rng.random(rsrp.shape) < 0.05] = -np.inf
    ok = rng.random((m, RADIOS)) < rng.random()
    rssi = rng.uniform(1e-13, 1e-9, (len(slots), RADIOS, PHY.n_subch)).astype(np.float32)
    return (np.asarray(slots), tbs, np.asarray(tb_slot), np.arange(RADIOS), rsrp, ok, rssi)


def _same(new: SensingDatabase, old: SensingDatabase) -> None:
    for name in ("tags", "own_tags", "rssi_tags", "own_subch", "_own_any", "rssi_mw", "_ann"):
        np.testing.assert_array_equal(getattr(new, name), getattr(old, name), err_msg=name)
    n = new._n_e
    assert n == old._n_e and new.rri_max == old.rri_max
    np.testing.assert_array_equal(new._e_int[:n], old._e_int[:n])
    np.testing.assert_array_equal(new._e_rtx[:n], old._e_rtx[:n])
    np.testing.assert_array_equal(new._e_rsrp[:, :n].view(np.uint32),
                                  old._e_rsrp[:, :n].view(np.uint32))
    # the invariant the appends rely on: every row -inf from the entries in use on
    assert (new._e_rsrp[:, n:] == -np.inf).all()
    # the listed rows cover every marked cell (or the count exceeds the list)
    marked = new._own_any.T | new.own_subch.any(axis=2)
    for v in np.flatnonzero(marked.any(axis=1)):
        c = new._own_tx[v, 0]
        if c <= sk.OWN_LISTED:
            assert set(np.flatnonzero(marked[v]).tolist()) <= set(new._own_tx[v, 1:c + 1])


def _selections(db: SensingDatabase, n: int) -> list:
    out = []
    for radio in range(RADIOS):
        if db.has_radio(radio):
            cs = select_candidates(db, radio, n, 2, 2, 100, 200, -110.0, c_resel=3,
                                   prio_tx=3)
            out.append((cs.mask.tolist(), cs.steps, cs.threshold_dbm))
    return out


@pytest.mark.parametrize("seed", range(3))
def test_recording_matches_the_former_kernels(monkeypatch, seed) -> None:
    monkeypatch.setattr(sdb, "_LOG_MIN", 64)  # compactions early and often
    rng = np.random.default_rng(seed)
    new, old = SensingDatabase(SC, PHY, capacity=2), _OldDb(SC, PHY, capacity=2)
    for db in (new, old):
        for r in range(RADIOS):  # the rows grow beside the log
            db.add_radio(r)
    slot = 0
    overflowed = 0
    for c in range(700):
        crowd = rng.random() < 0.2
        slots = [slot, slot + 1 + int(rng.integers(0, 3))]
        slot = slots[-1] + 1 + int(rng.integers(0, 40))  # ring rows reused across turns
        if c % 61 == 60:  # now and then an older slot (the log out of slot order)
            slots = [slots[0] - 150]
        args = _call(rng, slots, crowd)
        new.record_batch(*args, rssi_linear=True)
        old.record_batch(*args, rssi_linear=True)
        overflowed = max(overflowed, int(new._own_tx[:, 0].max()))
        if c % 97 == 50:  # a radio leaves; later one takes its row
            gone = int(rng.integers(0, RADIOS))
            for db in (new, old):
                if db.has_radio(gone):
                    db.remove_radio(gone)
        if c % 97 == 80:
            for db in (new, old):
                for r in range(RADIOS):
                    if not db.has_radio(r):
                        db.add_radio(r)
        if c == 350:  # the rows grow with a log in use (the new rows: -inf, unlisted)
            for db in (new, old):
                db.grow(2 * db.capacity)
        _same(new, old)
        if c % 50 == 49:
            assert _selections(new, slot + 3) == _selections(old, slot + 3)
    assert overflowed > sk.OWN_LISTED  # the whole-column clear was taken too
    assert new._e_int.shape[0] > 64  # the log grew (compactions by growing and in place)
    assert new.capacity == 32  # the rows grew once more (14 radios: 16 rows, then 32)


def _old_own_slots(own_any_row: np.ndarray, own_tags: np.ndarray, lo: int,
                   hi: int) -> np.ndarray:
    """The former scan of ``select_mask``: every ring row's mark and tag, in ring order."""
    pairs = zip(own_any_row.tolist(), own_tags.tolist(), strict=True)
    return np.array([m for a, m in pairs if a and lo <= m < hi], dtype=np.int64)


@pytest.mark.parametrize("seed", range(6))
def test_own_slots_match_the_former_scan(seed) -> None:
    rng = np.random.default_rng(seed)
    V = int(rng.integers(1, 300))
    own_any_row = rng.random(V) < rng.choice([0.0, 0.02, 0.5, 1.0])
    own_tags = rng.integers(-1, 5 * V, V).astype(np.int64)
    for _ in range(5):
        lo = int(rng.integers(-2, 5 * V))
        hi = lo + int(rng.integers(0, 3 * V))
        got = sk._own_slots(own_any_row, own_tags, lo, hi)
        np.testing.assert_array_equal(got, _old_own_slots(own_any_row, own_tags, lo, hi))
