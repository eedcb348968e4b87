"""Room for many radios at once (``SensingDatabase.reserve``, ``Sidelink.reserve_nodes``):
the same capacity and the same row per radio as adding them one by one."""

from __future__ import annotations

import numpy as np
import pytest
import simpy

from sgcp_des.config import Scenario, scenario_from_dict
from sgcp_des.radio.mac import Sidelink
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.sensing_database import SensingDatabase
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks

SC = Scenario()
PHY = Phy(SC.phy)


def _history(db: SensingDatabase, reserve: bool, rng: np.random.Generator) -> list:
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
