"""The receive path's cheaper steps against the formulations they replace: a block's TB
bounds, a unicast TB's destination test on lists, unicast message rows buffered with the
broadcast ones, and the receiver-side memo hits of the protocol."""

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
from sgcp_des.radio.reassembly import Reassembly, tb_bounds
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


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 6), dst=st.integers(-1, 4),
       traced=st.booleans())
def test_unicast_destination_test_on_lists_is_that_on_arrays(seed, n, dst, traced):
    """:meth:`Reassembly._at_dst` on the pair lists gives what it gives on the arrays: the
    same answer and the same ``fail_dst``."""
    rng = np.random.default_rng(seed)
    pad = int(rng.integers(0, 3))
    rx = rng.integers(0, 5, n + 2 * pad).astype(np.int64)
    ok = rng.random(n + 2 * pad) < 0.5
    cause = rng.integers(1, 6, n + 2 * pad).astype(np.int8)
    a, b = pad, pad + n
    got = []
    for args in ((rx, ok, cause), (rx.tolist(), ok.tolist(), cause.tolist())):
        msg = SimpleNamespace(dst_idx=dst, fail_dst=-1, traced=traced)
        got.append((Reassembly._at_dst(msg, *args, a, b), msg.fail_dst))
    assert got[0] == got[1]
    assert type(got[1][1]) is int


def _drive(rows: MessageRows, table, seed: int, n_msgs: int, now: bool) -> None:
    """Unicast and broadcast messages in a random order (types, drop reasons, delivery
    times, loss causes), ``now``: unicast rows through :meth:`MessageRows.unicast_now`
    (the reference), with reads of the table in between."""
    rng = np.random.default_rng(seed)
    for k in range(n_msgs):
        typ = ["beacon", "point_cloud", "grant", "odd_type"][int(rng.integers(4))]
        unicast = rng.random() < 0.6
        p = Packet(msg_id=k, msg_type=typ, src=int(rng.integers(5)),
                   dst=int(rng.integers(5, 9)) if unicast else BROADCAST,
                   size_bytes=100 + k, t_created_us=1000 * k, deadline_us=1000 * k + 500,
                   cycle=k // 10)
        drop = ["", "", "", "deadline", "node_left", "end_of_run", "odd_reason"][
            int(rng.integers(7))]
        if unicast:
            t_done = [math.nan, float(1000 * k + 300), float(1000 * k + 800)][
                int(rng.integers(3))]
            fail = int(rng.integers(-1, 5))
            (rows.unicast_now if now else rows.unicast)(p, t_done, drop, fail)
        else:
            if drop == "odd_reason":
                drop = ""
            n = int(rng.integers(0, 4))
            dst = np.arange(n, dtype=np.int64) + 10
            t = np.where(rng.random(n) < 0.5, 1000.0 * k + rng.integers(0, 900, n), np.nan)
            fail_b = rng.integers(-1, 5, n).astype(np.int16)
            if n:
                rows.broadcast(p, dst, t, drop, fail_b)
        if rng.random() < 0.05:  # a read in the middle writes the buffer first
            table.frame()


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("small", [False, True])
def test_buffered_unicast_rows_are_the_rows_written_at_once(monkeypatch, seed, small):
    """Unicast rows buffered as messages of one row: the same rows, order, dtypes and
    values as writing each unicast row to the sink at once (the reference), with broadcast
    rows, reads, reasons outside DROP_CAUSES and (``small``) a buffer written often."""
    from sgcp_des.radio import message_rows

    if small:
        monkeypatch.setattr(message_rows, "ROW_BUFFER_ROWS", 4)
    frames = []
    for now in (True, False):
        table = TraceSinks("full")["messages"]
        rows = MessageRows(table)
        _drive(rows, table, seed, 300, now)
        frames.append(table.frame())
    ref, got = frames
    assert len(ref) > 100
    assert list(got.dtypes) == list(ref.dtypes)
    assert got.astype(str).equals(ref.astype(str))


def test_buffered_unicast_row_by_hand():
    """One unicast row: delivered late, its drop cause ``delivered``; one lost at the
    destination by a collision (cause 4), no MAC reason: ``collision``."""
    table = TraceSinks("full")["messages"]
    rows = MessageRows(table)
    p = Packet(msg_id=1, msg_type="grant", src=2, dst=3, size_bytes=50, t_created_us=0,
               deadline_us=100, cycle=0)
    rows.unicast(p, 150.0, "", -1)
    q = Packet(msg_id=2, msg_type="grant", src=2, dst=4, size_bytes=50, t_created_us=0,
               deadline_us=100, cycle=0)
    rows.unicast(q, math.nan, "", 4)
    assert table.count == 0  # buffered
    df = table.frame()
    assert df["dst"].tolist() == [3, 4]
    assert df["late"].tolist() == [True, False]
    assert df["drop_cause"].astype(str).tolist() == ["delivered", "collision"]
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
