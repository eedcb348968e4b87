"""Room for many radios at once (``SensingDatabase.reserve``, ``Sidelink.reserve_nodes``):
the same capacity and the same row per radio as adding them one by one."""

from __future__ import annotations

import numpy as np
import pytest
import simpy

import sgcp_des as sd
from sgcp_des.config import Scenario, scenario_from_dict
from sgcp_des.mobility.base import sorted_snapshot
from sgcp_des.radio.mac import Sidelink
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.sensing_database import SensingDatabase
from sgcp_des.radio.types import BROADCAST, TB, Packet
from sgcp_des.rng import RngStreams
from sgcp_des.sim import Simulation
from sgcp_des.trace import TraceSinks

SC = Scenario()
PHY = Phy(SC.phy)


def _history(db: SensingDatabase, reserve: bool,
             rng: np.random.Generator) -> list[tuple[int, dict[int, int]]]:
    """Waves of radios entering (``reserve`` first, or not) with some leaving between them;
    returns (capacity, rows of every radio present) after each wave."""
    out = []
    nxt = 0
    present: list[int] = []
    for wave in (3, 1, 9, 40, 2, 75, 0, 130):
        if reserve:
            db.reserve(wave)
        for _ in range(wave):
            db.add_radio(nxt)
            present.append(nxt)
            nxt += 1
        for r in rng.choice(present, size=len(present) // 4, replace=False).tolist():
            db.remove_radio(r)
            present.remove(r)
        out.append((db.capacity, {r: db.row_of(r) for r in present}))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reserve_gives_the_capacity_and_rows_of_one_by_one(seed):
    plain = _history(SensingDatabase(SC, PHY, capacity=2), False, np.random.default_rng(seed))
    ahead = _history(SensingDatabase(SC, PHY, capacity=2), True, np.random.default_rng(seed))
    assert ahead == plain
    assert plain[-1][0] >= 128  # it grew several times


def test_reserve_grows_once():
    db = SensingDatabase(SC, PHY, capacity=4)
    grown: list[int] = []
    alloc = db._alloc

    def counted(cap: int) -> None:
        grown.append(cap)
        alloc(cap)

    db._alloc = counted  # type: ignore[method-assign]
    db.reserve(0)
    db.reserve(3)
    assert grown == []  # fits
    db.reserve(100)
    assert grown == [128] and db.capacity == 128
    for r in range(100):
        db.add_radio(r)
    assert grown == [128]
    assert [db.row_of(r) for r in range(100)] == list(range(100))


def test_sidelink_reserve_nodes():
    env = simpy.Environment()
    sc = scenario_from_dict({"channel": {"fast_fading": False}})
    sl = Sidelink(env, sc, RngStreams(1), TraceSinks())
    cap0 = sl.sensing.capacity
    sl.reserve_nodes(3 * cap0)
    assert sl.sensing.capacity == 4 * cap0
    for i in range(3 * cap0):
        sl.add_node(i, (10.0 * i, 0.0))
    assert sl.sensing.capacity == 4 * cap0


def _sense_history(db: SensingDatabase, radios: list[int], rng: np.random.Generator,
                   first: int, last: int) -> None:
    """Slots ``[first, last)`` with random S-RSSI and TBs of ``radios`` (radio indices
    0 .. 5 as columns, unknown ones ignored)."""
    cols = np.arange(6)
    for s in range(first, last):
        tbs = []
        if radios and s % 3 == 0:
            tx = radios[s % len(radios)]
            pkt = Packet(s, "t", tx, BROADCAST, 100, 0, 10**9)
            tbs.append(TB(tx=tx, slot=s, subch_first=s % 5, subch_count=2, mcs=11,
                          tb_bytes=100, packet=pkt, rri_slots=200, reserved_next=True))
        n = len(tbs)
        rsrp = rng.normal(-90.0, 10.0, size=(n, cols.size))
        dbm = rng.normal(-95.0, 8.0, size=(cols.size, PHY.n_subch)).astype(np.float32)
        db.record_batch(np.array([s]), tbs, np.zeros(n, np.int64), cols, rsrp,
                        np.ones((n, cols.size), bool), dbm[None])


def test_growth_before_any_radio_skips_the_copy_and_changes_nothing():
    """Slots recorded while no radio is sensing, then a growth (the rings' rows are as
    allocated: not copied), then radios: the same state and CBR as a database that had the
    capacity from the start."""
    small = SensingDatabase(SC, PHY, capacity=2)
    large = SensingDatabase(SC, PHY, capacity=8)
    for db in (small, large):
        # TBs of radio 5 (never sensing) while no radio senses: rings only, no log entry
        _sense_history(db, [5], np.random.default_rng(7), 100, 160)
        db.reserve(5)
        for r in range(5):
            db.add_radio(r)
        _sense_history(db, [0, 3, 4], np.random.default_rng(8), 160, 400)
    assert small.capacity == large.capacity == 8
    assert np.array_equal(small.own_subch, large.own_subch)
    assert np.array_equal(small._own_any, large._own_any)
    assert np.array_equal(small.rssi_mw, large.rssi_mw, equal_nan=True)
    assert np.array_equal(small.rsrp_dbm, large.rsrp_dbm)
    assert small.cbr_many(list(range(5)), 400) == large.cbr_many(list(range(5)), 400)
    assert any(x > 0.0 for x in small.cbr_many(list(range(5)), 400))
    assert small.own_subch.any() and small.rsrp_dbm.size


def test_growth_after_a_radio_copies_the_rows():
    db = SensingDatabase(SC, PHY, capacity=2)
    db.add_radio(0)
    _sense_history(db, [0], np.random.default_rng(3), 100, 200)
    own, rssi = db.own_subch.copy(), db.rssi_mw.copy()
    db.reserve(10)
    assert db.capacity == 16
    assert np.array_equal(db.own_subch[:, :2], own)
    assert np.array_equal(db.rssi_mw[:, :2], rssi, equal_nan=True)
    assert own.any()


def test_beacons_reserve_room_for_the_vehicles_with_a_radio():
    """BeaconsMethod.vehicles_entered (beacon_senders "cav") reserves one node per CAV
    entering, not per vehicle: the capacity adding the CAVs one by one reaches."""
    sim = Simulation(sd.tiny_scene([[0.0, 0.0]], method="beacons", duration_s=0.1))
    assert sim.scenario.traffic.beacon_senders == "cav"
    ids = np.arange(1000, 1200, dtype=np.int64)
    cav = ids % 3 == 0  # 66 CAVs of 200
    n = ids.size
    snap = sorted_snapshot(0, ids, x=np.arange(n) * 5.0, y=np.zeros(n), speed=np.zeros(n),
                           heading=np.zeros(n), length=np.full(n, 4.5), width=np.full(n, 1.8),
                           height=np.full(n, 1.5), vtype=np.full(n, "car"), is_cav=cav)
    sl = sim.sidelink
    reserved: list[int] = []
    reserve = sl.reserve_nodes

    def spy(n_more: int) -> None:
        reserved.append(n_more)
        reserve(n_more)

    sl.reserve_nodes = spy  # type: ignore[method-assign]
    one_by_one = SensingDatabase(sim.scenario, sl.phy, capacity=sl.sensing.capacity)
    for r in range(int(cav.sum())):
        one_by_one.add_radio(r)
    sim.method.vehicles_entered(ids, snap)
    assert reserved == [int(cav.sum())]
    assert sl.node_ids() == ids[cav].tolist()
    assert sl.sensing.capacity == one_by_one.capacity == 128
