"""The CBR of many radios in one pass (``SensingDatabase.cbr_many``, ``Sidelink.cbr_many``)
against one ``cbr`` call per radio, the reference."""

from __future__ import annotations

import numpy as np
import pytest
import simpy

from sgcp_des.config import Scenario, scenario_from_dict
from sgcp_des.radio.mac import Sidelink
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.sensing_database import SensingDatabase
from sgcp_des.radio.types import BROADCAST, Packet
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks

SC = Scenario()
PHY = Phy(SC.phy)
K = PHY.n_subch


def _loaded_db(seed: int, n_radios: int, sc: Scenario = SC) -> tuple[SensingDatabase, int]:
    """A database whose radios measured S-RSSI around the CBR threshold in most slots of
    the last 1.5 CBR windows (some slots never recorded, some radios transmitting: NaN),
    with a removed radio and a reused row; returns it and the slot after the last one."""
    db = SensingDatabase(sc, PHY, capacity=4)  # grows while radios are added
    for r in range(n_radios):
        db.add_radio(r)
    db.remove_radio(1)
    db.add_radio(n_radios)  # reuses row 1
    rng = np.random.default_rng(seed)
    U, n = db.cbr_slots, 5_000
    thr = sc.mode2.cbr_rssi_threshold_dbm
    cols = np.arange(n_radios + 1)
    for s in range(n - U - U // 2, n):
        if rng.random() < 0.15:  # an idle slot: nothing recorded
            continue
        dbm = thr + rng.normal(0.0, 3.0, size=(cols.size, K))
        dbm[rng.random(cols.size) < 0.1] = np.nan  # transmitting radios measure nothing
        db.record_batch(np.array([s]), [], np.zeros(0, np.int64), cols,
                        np.zeros((0, cols.size)), np.zeros((0, cols.size), bool),
                        dbm.astype(np.float32)[None])
    return db, n


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cbr_many_equals_cbr_per_radio(seed):
    db, n = _loaded_db(seed, 9)
    radios = [0, 8, 2, 9, 5, 3]  # any order, the reused row's radio among them
    for slot in (n, n - 37, n + db.cbr_slots // 2, n + 3 * db.cbr_slots):
        want = [db.cbr(r, slot) for r in radios]
        got = db.cbr_many(radios, slot)
        assert got == want
        assert all(type(x) is float for x in got)
    assert any(0.0 < x < 1.0 for x in db.cbr_many(radios, n))  # the load is not trivial
    assert db.cbr_many([], n) == []
    with pytest.raises(KeyError):
        db.cbr_many([0, 1], n)  # radio 1 left


def _busy_count(db: SensingDatabase, x: float) -> int:
    """The busy cells behind a CBR value (the denominator is ``100 ms x K``)."""
    den = float(db.cbr_slots * db.n_subch)
    c = round(x * den)
    assert float(c) / den == x
    return c


def _put_threshold_edge(db: SensingDatabase, n: int, radio: int) -> int:
    """In a slot of the CBR window of ``n`` held by the S-RSSI ring, give ``radio`` the
    least busy S-RSSI (the exact mW threshold) on subchannel 0 and the float32 just below
    it on subchannel 1; returns how many of those two cells were busy before."""
    u = next(m % db.rssi_slots for m in range(n - 1, n - db.cbr_slots - 1, -1)
             if db.rssi_tags[m % db.rssi_slots] == m)
    cell = db.rssi_mw[u, db.row_of(radio)]
    thr = db._busy_mw
    assert thr is not None
    before = int(np.count_nonzero(cell[:2] >= thr))
    cell[0] = thr
    cell[1] = np.nextafter(thr, np.float32(0.0))
    return before


@pytest.mark.parametrize("seed", [0, 3])
def test_cbr_many_at_the_threshold_edge(seed):
    """A cell exactly at the busy threshold is busy, the float32 below it is not: in
    ``cbr_many`` as in ``cbr``, one more busy cell than with both below."""
    db, n = _loaded_db(seed, 6)
    radios = [0, 2, 6, 4]
    base = db.cbr_many(radios, n)
    before = _put_threshold_edge(db, n, 2)
    got = db.cbr_many(radios, n)
    assert got == [db.cbr(r, n) for r in radios]
    assert _busy_count(db, got[1]) == _busy_count(db, base[1]) - before + 1
    assert got[0] == base[0] and got[2:] == base[2:]


def test_cbr_many_through_dbm_when_no_exact_mw_threshold():
    """The dBm fallback (``_busy_mw`` None: no exact threshold in mW) of both ``cbr`` and
    ``cbr_many`` against the exact-mW kernel path, threshold edge included."""
    db, n = _loaded_db(5, 6)
    _put_threshold_edge(db, n, 2)
    radios = [0, 2, 6]
    want = db.cbr_many(radios, n)  # the compiled mW path
    assert any(0.0 < x < 1.0 for x in want)
    db._busy_mw = None
    assert db.cbr_many(radios, n) == want
    assert [db.cbr(r, n) for r in radios] == want


def test_sidelink_cbr_many():
    env = simpy.Environment()
    sc = scenario_from_dict({"channel": {"fast_fading": False, "shadowing_std_db": 0.0}})
    sl = Sidelink(env, sc, RngStreams(3), TraceSinks())
    for i, x in enumerate((0.0, 40.0, 90.0)):
        sl.add_node(i + 1, (x, 0.0))
    flows = [sl.open_sps(i, 300, 100.0) for i in (1, 2, 3)]

    def app():
        for _ in range(6):
            for i, f in zip((1, 2, 3), flows, strict=True):
                f.submit(Packet(sl.new_msg_id(), "beacon", i, BROADCAST, 300, int(env.now),
                                int(env.now) + 100_000))
            yield env.timeout(30_000)

    env.process(app())
    env.run(until=170_250)
    assert sl.medium.pending_slots()  # slots still to resolve: cbr_many resolves them first
    got = sl.cbr_many([3, 1, 2])
    assert got == [sl.cbr(3), sl.cbr(1), sl.cbr(2)]
    assert any(x > 0.0 for x in got)
    assert sl.cbr_many([]) == []
    assert sl.cbr_many(np.array([3, 1, 2], dtype=np.int64)) == got  # ids as an ndarray
    with pytest.raises(KeyError):
        sl.cbr_many([1, 99])


def test_empty_cbr_many_resolves_nothing():
    env = simpy.Environment()
    sl = Sidelink(env, Scenario(), RngStreams(3), TraceSinks())
    sl.add_node(1, (0.0, 0.0))
    flow = sl.open_sps(1, 300, 100.0)

    def app():
        flow.submit(Packet(sl.new_msg_id(), "beacon", 1, BROADCAST, 300, int(env.now),
                           int(env.now) + 100_000))
        yield env.timeout(60_000)

    env.process(app())
    env.run(until=61_000)  # past the end of the TB's slot: a sync would resolve it
    pending = sl.medium.pending_slots()
    assert pending and pending[0] < sl.now_slot()
    assert sl.cbr_many([]) == []
    assert sl.medium.pending_slots() == pending
    assert sl.cbr_many(np.zeros(0, dtype=np.int64)) == []  # nor an empty ndarray
    assert sl.medium.pending_slots() == pending
    sl.cbr_many([1])  # a non-empty list does resolve it
    assert sl.medium.pending_slots() == []
