"""The receive path's cheaper steps against the formulations they replace: a block's TB
bounds, a unicast TB's destination test on lists, message-row batches of many types in one
extend, and the receiver-side steps of the protocol (memo hits, ``hear``)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.protocol.agent import CavAgent, neighbour_of
from sgcp_des.protocol.messages import DensityQuantizer, StatusBeacon
from sgcp_des.radio.message_rows import DROP_CAUSES, MessageRows, drop_cause_index
from sgcp_des.radio.reassembly import tb_bounds
from sgcp_des.radio.types import BROADCAST, Packet
from sgcp_des.trace import TraceSinks


@settings(max_examples=200, deadline=None)
@given(counts=st.lists(st.integers(0, 4), min_size=1, max_size=8))
def test_tb_bounds_is_searchsorted(counts):
    """The first pair of each TB of a TB-major pair list, as ``np.searchsorted`` finds it
    (TBs with no pair included, one TB alone included)."""
    pair_tb = np.repeat(np.arange(len(counts)), counts).astype(np.int64)
    want = np.searchsorted(pair_tb, np.arange(len(counts) + 1)).tolist()
    assert tb_bounds(pair_tb.tolist(), len(counts)) == want


def _drive(rows: MessageRows, table, seed: int, n_msgs: int, types: list[str],
           each: bool) -> None:
    """Unicast and broadcast messages of ``types`` in a random order (drop reasons, delivery
    times, loss causes) and reads of the table in between; ``each``: the buffer written
    after every message (the reference: each message written at once)."""
    rng = np.random.default_rng(seed)
    for k in range(n_msgs):
        typ = types[int(rng.integers(len(types)))]
        unicast = rng.random() < 0.3
        p = Packet(msg_id=k, msg_type=typ, src=int(rng.integers(5)),
                   dst=int(rng.integers(5, 9)) if unicast else BROADCAST,
                   size_bytes=100 + k, t_created_us=1000 * k, deadline_us=1000 * k + 500,
                   cycle=k // 10 - 1)
        drop = ["", "", "", "deadline", "node_left", "end_of_run"][int(rng.integers(6))]
        if unicast:
            t_done = [math.nan, float(1000 * k + 300), float(1000 * k + 800)][
                int(rng.integers(3))]
            rows.unicast(p, t_done, drop, int(rng.integers(-1, 5)))
        else:
            n = int(rng.integers(0, 4))
            dst = np.arange(n, dtype=np.int64) + 10
            t = np.where(rng.random(n) < 0.5, 1000.0 * k + rng.integers(0, 900, n), np.nan)
            if n:
                rows.broadcast(p, dst, t, drop, rng.integers(-1, 5, n).astype(np.int16))
        if each:
            rows.write()
        if rng.random() < 0.03:  # a read in the middle writes the buffer first
            table.frame()


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("types", [["beacon", "point_cloud", "grant", "density_claim"],
                                   ["beacon", "cam", "grant", "cpm"], ["beacon"]])
@pytest.mark.parametrize("small", [False, True])
def test_batched_rows_are_the_rows_of_writing_each_message_at_once(monkeypatch, seed, types,
                                                                   small):
    """A batch of several message types written in one extend (codes per row) or, with a
    type new to the table (``cam``, ``cpm``), in runs of one type: the same rows, order,
    dtypes, values and category vocabularies as writing every message at once, with
    unicast rows, reads and (``small``) a buffer written often."""
    from sgcp_des.radio import message_rows

    if small:
        monkeypatch.setattr(message_rows, "ROW_BUFFER_ROWS", 4)
    frames, vocabs = [], []
    for each in (True, False):
        table = TraceSinks("full")["messages"]
        rows = MessageRows(table)
        _drive(rows, table, seed, 300, types, each)
        frames.append(table.frame())
        vocabs.append(table.categories("msg_type"))
    ref, got = frames
    assert len(ref) > 100
    assert list(got.dtypes) == list(ref.dtypes)
    assert got.astype(str).equals(ref.astype(str))
    assert vocabs[0] == vocabs[1]


@pytest.mark.parametrize("buffer_rows", [3, 1 << 16])
@pytest.mark.parametrize("seed", [4, 5])
def test_unicast_row_is_a_broadcast_of_one_row(monkeypatch, seed, buffer_rows):
    """A unicast message's row (:meth:`MessageRows.unicast`) is the row of a
    one-destination :meth:`MessageRows.broadcast` of it: the same table, with broadcasts
    between, the buffer grown from empty and (3 rows) written often."""
    from sgcp_des.radio import message_rows

    monkeypatch.setattr(message_rows, "ROW_BUFFER_ROWS", buffer_rows)
    frames = []
    for as_broadcast in (True, False):
        rng = np.random.default_rng(seed)
        table = TraceSinks("full")["messages"]
        rows = MessageRows(table)
        for k in range(200):
            p = Packet(msg_id=k, msg_type=["beacon", "grant"][k % 2], src=1,
                       dst=int(rng.integers(5, 9)) if rng.random() < 0.6 else BROADCAST,
                       size_bytes=50 + k, t_created_us=1000 * k, deadline_us=1000 * k + 500)
            drop = ["", "", "deadline", "end_of_run"][int(rng.integers(4))]
            fail = int(rng.integers(-1, 5))
            t_done = [math.nan, 1000.0 * k + 100, 1000.0 * k + 900][int(rng.integers(3))]
            if p.dst == BROADCAST:
                n = int(rng.integers(1, 4))
                rows.broadcast(p, np.arange(n, dtype=np.int64) + 20, np.full(n, t_done), drop,
                               np.full(n, fail, dtype=np.int16))
            elif as_broadcast:
                rows.broadcast(p, np.array([p.dst], dtype=np.int64), np.array([t_done]), drop,
                               np.array([fail], dtype=np.int16))
            else:
                rows.unicast(p, t_done, drop, fail)
            assert rows.dst.size >= rows._end
        frames.append(table.frame())
    ref, got = frames
    assert len(ref) > 200
    assert list(got.dtypes) == list(ref.dtypes)
    assert got.astype(str).equals(ref.astype(str))


def test_mixed_batch_by_hand():
    """Two broadcasts of two types and one with a drop reason, written in one extend: types,
    destinations and drop causes row by row."""
    table = TraceSinks("full")["messages"]
    rows = MessageRows(table)
    for k, typ in enumerate(("beacon", "density_claim", "beacon")):
        p = Packet(msg_id=k, msg_type=typ, src=1, dst=BROADCAST, size_bytes=50,
                   t_created_us=0, deadline_us=100, cycle=0)
        rows.broadcast(p, np.array([10 + k, 20 + k]), np.array([50.0, np.nan]),
                       "deadline" if k == 2 else "", np.array([-1, 4], dtype=np.int16))
    df = table.frame()
    assert df["msg_type"].astype(str).tolist() == ["beacon"] * 2 + ["density_claim"] * 2 + [
        "beacon"] * 2
    assert df["dst"].tolist() == [10, 20, 11, 21, 12, 22]
    assert df["msg_id"].tolist() == [0, 0, 1, 1, 2, 2]
    assert df["drop_cause"].astype(str).tolist() == ["delivered", "collision"] * 2 + [
        "delivered", "deadline"]
    assert DROP_CAUSES[int(drop_cause_index("", np.array([False]), np.array([4]))[0])] == \
        "collision"


def _beacon(seed: int) -> StatusBeacon:
    rng = np.random.default_rng(seed)
    cells = np.sort(rng.choice(1000, 20, replace=False)).astype(np.int64)
    return StatusBeacon(src=3, cycle=5, t_created_us=0, x_m=1.5, y_m=-2.0, vx_mps=0.5,
                        vy_mps=0.0, cells=cells,
                        density_code=rng.integers(0, 256, 20).astype(np.uint8))


def test_neighbour_record_is_decoded_once_per_quantiser():
    """Every receiver gets the first record (one object); another quantiser decodes anew,
    with its own densities."""
    q1, q2 = DensityQuantizer(), DensityQuantizer(0.1, 100.0)
    msg = _beacon(1)
    a = neighbour_of(msg, q1)
    assert neighbour_of(msg, q1) is a
    assert neighbour_of(msg, DensityQuantizer()) is a  # an equal quantiser hits too
    b = neighbour_of(msg, q2)
    assert np.array_equal(b.rho, q2.decode(msg.density_code))
    assert not np.array_equal(b.rho, a.rho)
    assert np.array_equal(neighbour_of(msg, q1).rho, a.rho)


def _hear_reference(heard: dict, vid: int, src, cycle) -> None:
    """The formulation :meth:`CavAgent.hear` had (conversions first)."""
    if src != vid:
        src, cycle = int(src), int(cycle)
        last = heard.get(src)
        if last is None or last < cycle:
            heard[src] = max(-1, cycle)


@settings(max_examples=100, deadline=None)
@given(events=st.lists(st.tuples(st.integers(0, 4), st.integers(-3, 6), st.booleans()),
                       max_size=30))
def test_hear_keeps_the_latest_cycle_of_each_sender(events):
    """:meth:`CavAgent.hear` against its former formulation (own messages ignored, the
    latest cycle kept, cycles below -1 stored as -1, numpy integers stored as ints)."""
    agent = SimpleNamespace(vid=2, state=SimpleNamespace(heard={}))
    ref: dict = {}
    for src, cycle, as_numpy in events:
        s, c = (np.int64(src), np.int64(cycle)) if as_numpy else (src, cycle)
        CavAgent.hear(agent, s, c)  # type: ignore[arg-type]
        _hear_reference(ref, 2, s, c)
    assert agent.state.heard == ref
    assert all(type(k) is int and type(v) is int for k, v in agent.state.heard.items())


def test_large_blocks_take_the_numpy_bounds_and_the_tb_slices(monkeypatch) -> None:
    """With every block counted as large (``FEW_PAIRS`` 0: the TB bounds by
    ``np.searchsorted``, each unicast TB reading its own slice of the pair arrays) the SGCP
    reference case gives its reference tables."""
    import json

    from sgcp_des.radio import reassembly
    from tests.perf.test_reference_hashes import CASES, REF, run_hashes

    ref = json.loads(REF.read_text()) if REF.exists() else {}
    if "sgcp-intersection" not in ref:
        pytest.skip("no reference hashes recorded")
    monkeypatch.setattr(reassembly, "FEW_PAIRS", 0)
    assert run_hashes(*CASES["sgcp-intersection"]) == ref["sgcp-intersection"]
