"""The radio registry: radio index <-> node id, and when a freed index may be reused."""

from __future__ import annotations

import numpy as np
import pytest
import simpy
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import scenario_from_dict
from sgcp_des.radio import BROADCAST, Packet, Sidelink
from sgcp_des.radio.registry import RADIO_REUSE_HOLD_US, RadioRegistry
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks


class Watch:
    """Pending items by serial (the MAC's messages stand-in)."""

    def __init__(self) -> None:
        self.serial = 0
        self.pending: set[int] = set()

    def issue(self) -> int:
        self.serial += 1
        self.pending.add(self.serial)
        return self.serial

    def issued_serial(self) -> int:
        return self.serial

    def oldest_pending_serial(self) -> int | None:
        return min(self.pending) if self.pending else None


def test_hold_then_reuse_longest_free_first():
    reg = RadioRegistry(hold_us=100)
    assert [reg.acquire(n, 0) for n in (7, 8, 9)] == [0, 1, 2]
    reg.release(1, 10)
    reg.release(0, 20)
    assert reg.radio_of(8) is None and reg.node_of(1) == 8
    assert reg.acquire(10, 109) == 3  # index 1 is free for 99 us only
    assert reg.acquire(11, 110) == 1 and reg.acquire(12, 119) == 4
    assert reg.acquire(13, 120) == 0
    assert list(reg.node_arr[:5]) == [13, 11, 9, 10, 12]
    with pytest.raises(ValueError):
        reg.acquire(13, 500)


def test_a_pending_item_older_than_the_release_holds_the_index():
    reg, w = RadioRegistry(hold_us=100), Watch()
    reg.set_watch(w)
    reg.acquire(1, 0)
    reg.acquire(2, 0)
    old = w.issue()  # e.g. a broadcast of radio 0 whose destinations include radio 1
    reg.release(1, 0)
    young = w.issue()  # issued after the release: cannot refer to index 1
    assert reg.acquire(3, 10_000) == 2  # held by the older item
    w.pending.discard(old)
    assert reg.acquire(4, 10_000) == 1  # only younger items pend
    del young


@settings(max_examples=40, deadline=None)
@given(ops=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 150)), min_size=1,
                    max_size=60))
def test_no_index_is_reused_while_held_brute_force(ops):
    """Random churn against the rule checked by brute force: an index is given again only
    after the hold and once every item issued up to its release is final, and a present
    node's index is never given to another node."""
    reg, w = RadioRegistry(hold_us=100), Watch()
    reg.set_watch(w)
    now, next_node = 0, 0
    released: dict[int, tuple[int, int]] = {}  # idx -> (time, serial at release)
    for op, dt in ops:
        now += dt
        if op == 0 or not reg.radio_of_node:
            idx = reg.acquire(next_node, now)
            next_node += 1
            if idx in released:
                t, s = released.pop(idx)
                assert now - t >= 100
                assert all(p > s for p in w.pending)
            assert list(reg.radio_of_node.values()).count(idx) == 1
        elif op == 1:
            node = min(reg.radio_of_node)
            idx = reg.radio_of_node[node]
            reg.release(idx, now)
            released[idx] = (now, w.serial)
        elif op == 2:
            w.issue()
        elif w.pending:
            w.pending.discard(min(w.pending))
    present = sorted(reg.radio_of_node.values())
    assert len(set(present)) == len(present) and all(reg.node_arr[i] >= 0 for i in present)


def test_sidelink_keeps_a_departed_receivers_index_until_its_messages_are_final():
    """A broadcast in flight for longer than the hold (granted resources 1.2 s apart) lists
    a receiver that left; a node entering after the hold does not take the departed
    receiver's index before the broadcast is final, so its message row still names the
    departed receiver (with the index reused, it would name the newcomer)."""
    env = simpy.Environment()
    sc = scenario_from_dict({"channel": {"fast_fading": False, "shadowing_std_db": 0.0}})
    sinks = TraceSinks()
    sl = Sidelink(env, sc, RngStreams(9), sinks)
    sl.add_node(10, (0.0, 0.0))
    sl.add_node(11, (50.0, 0.0))
    K = sl.phy.n_subch
    mcs = int(sc.phy.broadcast_mcs)
    size = int(sl.phy.tb_bytes(mcs, K)) + 10  # two segments
    late = 2400  # slot of the second segment: 1.2 s
    p = Packet(sl.new_msg_id(), "m", 10, BROADCAST, size, 0, 3_000_000)
    sl.send_on_grant([p], [(10, 0, K), (late, 0, K)], mcs=mcs)
    env.run(until=100_000)
    gone = sl.radio_of(11)
    sl.remove_node(11)
    env.run(until=100_000 + RADIO_REUSE_HOLD_US + 50_000)  # the hold has passed
    sl.add_node(12, (60.0, 0.0))
    assert sl.radio_of(12) != gone
    env.run(until=(late + 10) * sl.slot_us)
    frame = sinks["messages"].frame()
    assert list(frame.dst) == [11] and not np.isfinite(frame.t_delivered_us.iloc[0])
    sl.add_node(13, (70.0, 0.0))  # nothing pending any more: the index is reused
    assert sl.radio_of(13) == gone


def test_sidelink_medium_and_messages_share_one_registry():
    """One map radio index <-> node id: the medium's and the MAC's views agree under churn,
    and the message rows name the node that held the index when the message was sent."""
    env = simpy.Environment()
    sc = scenario_from_dict({"channel": {"fast_fading": False, "shadowing_std_db": 0.0}})
    sinks = TraceSinks()
    sl = Sidelink(env, sc, RngStreams(4), sinks)
    assert sl.medium.registry is sl.registry
    for k in range(4):
        sl.add_node(k, (10.0 * k, 0.0))
    sl.remove_node(1)
    env.run(until=RADIO_REUSE_HOLD_US + 1000)
    sl.add_node(7, (15.0, 0.0))
    assert sl.radio_of(7) == 1  # nothing pending: reused after the hold
    for nid in sl.node_ids():
        idx = sl.radio_of(nid)
        assert sl.registry.node_of(idx) == sl.medium.node_of(idx) == nid
        assert sl.medium.radio_of(nid) == idx
    sl.send(Packet(sl.new_msg_id(), "m", 7, BROADCAST, 100, int(env.now),
                   int(env.now) + 100_000))
    env.run(until=int(env.now) + 200_000)
    sl.flush_messages()
    assert sorted(sinks["messages"].frame().dst) == [0, 2, 3]
