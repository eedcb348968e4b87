"""The sidelink MAC and the :class:`Sidelink` facade.

Most tests run over a small fake medium whose losses the test decides (so HARQ, grants and
drops can be checked exactly); the last ones use the real medium end to end.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
import simpy
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import Scenario, scenario_from_dict
from sgcp_des.radio import BROADCAST, TB, Packet, Sidelink, SlotOutcome
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks

SLOT = 500  # us at mu = 1


class FakeMedium:
    """Medium stand-in: radios, per-slot resolution at the slot end, losses by a rule.

    ``lose(tb, rx_idx) -> bool`` decides each (TB, receiver) pair; unicast TBs are evaluated
    at the destination only, broadcast TBs at every other listening radio. Sensing records
    an RSSI of ``rssi_dbm`` on every subchannel for non-transmitting radios.
    """

    def __init__(self, env, scenario, phy, gains, rng, sinks, sensing=None, listener=None,
                 registry=None):
        self.env, self.phy, self.gains = env, phy, gains
        self.registry = registry
        self.sensing, self.listener = sensing, listener
        self.slot_us = phy.slot_us
        self.nodes: list[int] = []
        self.alive: dict[int, bool] = {}
        self.listening: dict[int, bool] = {}
        self.slots: dict[int, list[TB]] = {}
        self.sent: list[TB] = []
        self.lose: Callable[[TB, int], bool] = lambda tb, rx: False
        self.rssi_dbm = -120.0
        self.dropped = 0

    def add_radio(self, node_id, xy, height_m, listening=True):
        idx = self.registry.acquire(int(node_id), int(self.env.now))
        if idx == len(self.nodes):
            self.nodes.append(int(node_id))
        self.nodes[idx] = int(node_id)
        self.gains.add(idx, np.asarray(xy, float), float(height_m))
        self.alive[idx] = True
        self.listening[idx] = listening
        return idx

    def remove_radio(self, idx):
        self.registry.release(idx, int(self.env.now))
        self.alive[idx] = False
        self.gains.remove(idx)
        for s, lst in self.slots.items():
            keep = [t for t in lst if t.tx != idx]
            self.dropped += len(lst) - len(keep)
            self.slots[s] = keep

    def update_positions(self, idx, xy):
        self.gains.update(idx, xy)

    def set_listening(self, idx, on):
        self.listening[idx] = on

    def node_of(self, idx):
        return self.nodes[idx]

    def link_sinr_db(self, tx, rx):
        return 20.0

    def link_mean_sinr_db(self, tx, rx, n_subch):  # the tests set link_sinr_db only
        return self.link_sinr_db(tx, rx)

    def flush(self):  # every slot is resolved at its end
        return 0

    def expedite(self):
        pass

    def counters(self):
        return {"tbs_total": len(self.sent)}

    def submit(self, tb, urgent=True):
        cur = int(self.env.now) // self.slot_us
        assert tb.slot >= cur, (tb.slot, cur)
        assert 0 <= tb.subch_first and tb.subch_first + tb.subch_count <= self.phy.n_subch
        if tb.slot not in self.slots:
            self.slots[tb.slot] = []
            ev = self.env.timeout((tb.slot + 1) * self.slot_us - int(self.env.now),
                                  value=tb.slot)
            ev.callbacks.append(lambda e: self._resolve(int(e.value)))
        self.slots[tb.slot].append(tb)

    def _resolve(self, slot):
        tbs = self.slots.pop(slot, [])
        if not tbs:
            return
        self.sent.extend(tbs)
        cap = self.gains.capacity
        alive = [i for i, a in self.alive.items() if a]
        tx = {t.tx for t in tbs}
        ti, rx, ok = [], [], []
        for i, tb in enumerate(tbs):
            if tb.packet.dst == BROADCAST:
                targets = [r for r in alive if r != tb.tx and self.listening[r]]
            else:
                targets = [r for r in alive if self.nodes[r] == tb.packet.dst]
            for r in targets:
                ti.append(i)
                rx.append(r)
                ok.append(r not in tx and not self.lose(tb, r))
        rssi = np.full((cap, self.phy.n_subch), self.rssi_dbm)
        for t in tx:
            rssi[t] = np.nan
        self.sensing.record(slot, tbs, np.full((len(tbs), cap), np.nan),
                            np.zeros((len(tbs), cap), bool), rssi)
        n = len(ti)
        self.listener.on_slot(SlotOutcome(slot=slot, tbs=tbs, tb_index=np.array(ti, int),
                                          rx=np.array(rx, int), sinr_db=np.zeros(n),
                                          delivered=np.array(ok, bool),
                                          cause=np.zeros(n, np.int8)))


def make(scenario: Scenario | None = None, nodes=((1, (0.0, 0.0)), (2, (50.0, 0.0)))):
    env = simpy.Environment()
    sc = scenario or Scenario()
    sinks = TraceSinks()
    sl = Sidelink(env, sc, RngStreams(3), sinks, medium_factory=FakeMedium)
    for nid, xy in nodes:
        sl.add_node(nid, xy)
    return env, sl, sinks


def pkt(sl, src, dst, size, t0=0, budget_us=100_000, **kw):
    return Packet(sl.new_msg_id(), kw.pop("msg_type", "m"), src, dst, size, t0, t0 + budget_us,
                  **kw)


# ------------------------------------------------------------------------- segmentation


@settings(max_examples=30, deadline=None)
@given(size=st.integers(1, 12000))
def test_segmentation_sizes(size):
    env, sl, _ = make()
    phy = sl.phy
    mcs = sl.scenario.phy.broadcast_mcs
    sl.send(pkt(sl, 1, BROADCAST, size))
    env.run(until=200_000)
    tbs = sl.medium.sent
    K = phy.n_subch
    cap_k = phy.tb_bytes(mcs, K)
    if size <= cap_k:
        L = min(l for l in range(1, K + 1) if phy.tb_bytes(mcs, l) >= size)
        assert len(tbs) == 1 and tbs[0].subch_count == L and tbs[0].tb_bytes == size
    else:
        n = math.ceil(size / cap_k)
        assert len(tbs) == n and {t.subch_count for t in tbs} == {K}
        by_seg = sorted(tbs, key=lambda t: t.seg)
        assert [t.tb_bytes for t in by_seg] == [cap_k] * (n - 1) + [size - cap_k * (n - 1)]
        assert len({t.slot for t in tbs}) == n  # distinct slots
        assert all(t.n_seg == n for t in tbs)
    assert all(2 <= t.slot <= 199 for t in tbs)  # [n + T1, deadline]


def test_blind_retransmissions_in_distinct_slots():
    sc = scenario_from_dict({"mac": {"blind_retx": 2}})
    env, sl, sinks = make(sc)
    sl.send(pkt(sl, 1, BROADCAST, 300))
    env.run(until=200_000)
    tbs = sorted(sl.medium.sent, key=lambda t: t.slot)
    assert [t.retx for t in tbs] == [0, 1, 2] and len({t.slot for t in tbs}) == 3
    assert sl.stats["tbs_retx_blind"] == 2
    rows = sinks["messages"].frame()
    assert len(rows) == 1 and rows.t_delivered_us.iloc[0] == (tbs[0].slot + 1) * SLOT


# ------------------------------------------------------------------------- HARQ


def test_harq_retransmits_after_loss_and_stops_at_max():
    sc = scenario_from_dict({"mac": {"harq_max_retx": 3, "harq_feedback_slots": 4}})
    env, sl, sinks = make(sc)
    sl.medium.lose = lambda tb, rx: True  # every attempt fails
    sl.send(pkt(sl, 1, 2, 300))
    env.run(until=200_000)
    tbs = sorted(sl.medium.sent, key=lambda t: t.slot)
    assert [t.retx for t in tbs] == [0, 1, 2, 3]
    assert all(b.slot - a.slot >= 4 for a, b in zip(tbs, tbs[1:], strict=False))
    assert sl.stats["tbs_retx_harq"] == 3
    rows = sinks["messages"].frame()
    assert len(rows) == 1 and np.isnan(rows.t_delivered_us.iloc[0])


def test_harq_recovers_a_single_loss():
    env, sl, sinks = make()
    sl.medium.lose = lambda tb, rx: tb.retx == 0
    got = []
    sl.set_receiver(2, lambda p, t: got.append((p.msg_id, t)))
    p = pkt(sl, 1, 2, 300)
    sl.send(p)
    env.run(until=200_000)
    tbs = sorted(sl.medium.sent, key=lambda t: t.slot)
    assert [t.retx for t in tbs] == [0, 1]
    assert got == [(p.msg_id, (tbs[1].slot + 1) * SLOT)]
    rows = sinks["messages"].frame()
    assert rows.t_delivered_us.iloc[0] == got[0][1] and rows.dst.iloc[0] == 2


# ------------------------------------------------------------------------- grants


def test_grant_resources_used_in_order():
    env, sl, _ = make()
    phy = sl.phy
    mcs = sl.scenario.phy.la_default_mcs
    grant = [(40 + 3 * k, 2, 4) for k in range(6)]
    size = 2 * phy.tb_bytes(mcs, 4) + 10  # 3 segments
    sl.medium.link_sinr_db = lambda a, b: float("nan")  # LA falls back to la_default_mcs
    sl.send(pkt(sl, 1, 2, size), grant=grant)
    env.run(until=200_000)
    tbs = sorted(sl.medium.sent, key=lambda t: t.slot)
    assert [(t.slot, t.subch_first, t.subch_count) for t in tbs] == grant[:3]
    assert [t.seg for t in tbs] == [0, 1, 2]


def test_grant_harq_takes_next_resource_after_feedback():
    sc = scenario_from_dict({"mac": {"harq_feedback_slots": 2}})
    env, sl, sinks = make(sc)
    sl.medium.link_sinr_db = lambda a, b: float("nan")
    mcs = sl.scenario.phy.la_default_mcs
    size = 2 * sl.phy.tb_bytes(mcs, 4)  # 2 segments
    sl.medium.lose = lambda tb, rx: tb.seg == 0 and tb.retx == 0
    grant = [(40, 0, 4), (41, 0, 4), (42, 0, 4), (43, 0, 4)]
    sl.send(pkt(sl, 1, 2, size), grant=grant)
    env.run(until=200_000)
    tbs = sorted(sl.medium.sent, key=lambda t: t.slot)
    # seg 0 fails at 40; its feedback is usable from 42: 41 carries seg 1, 42 the retx
    assert [(t.slot, t.seg, t.retx) for t in tbs] == [(40, 0, 0), (41, 1, 0), (42, 0, 1)]
    assert np.isfinite(sinks["messages"].frame().t_delivered_us.iloc[0])


def test_send_on_grant_fills_multi_subchannel_tbs_with_several_packets():
    # regression (one subchannel per member): three packets of one TB each of a 3-subchannel
    # grant at a given MCS; one TB per slot spans the whole grant, HARQ of packet 0 comes
    # before packet 2 once its feedback is there, and the capacity is what the TBs carry
    sc = scenario_from_dict({"mac": {"harq_feedback_slots": 2}})
    env, sl, sinks = make(sc)
    mcs = 20
    tb = sl.phy.tb_bytes(mcs, 3)
    grant = [(40 + k, 5, 3) for k in range(6)]
    assert sl.grant_capacity_bytes(grant, mcs, reserve_slots=2) == 4 * tb
    sl.medium.lose = lambda t, rx: t.packet.msg_id == p0.msg_id and t.retx == 0
    p0, p1, p2 = (pkt(sl, 1, 2, tb) for _ in range(3))
    sl.send_on_grant([p0, p1, p2], grant, mcs=mcs)
    env.run(until=200_000)
    tbs = sorted(sl.medium.sent, key=lambda t: t.slot)
    assert all(t.mcs == mcs and (t.subch_first, t.subch_count) == (5, 3) for t in tbs)
    assert all(t.tb_bytes <= tb and t.n_seg == 1 for t in tbs)
    order = [(t.slot, t.packet.msg_id, t.retx) for t in tbs]
    assert order == [(40, p0.msg_id, 0), (41, p1.msg_id, 0), (42, p0.msg_id, 1),
                     (43, p2.msg_id, 0)]
    assert sinks["messages"].frame().t_delivered_us.notna().all()


def test_grant_after_deadline_is_not_used():
    env, sl, sinks = make()
    sl.medium.link_sinr_db = lambda a, b: float("nan")
    mcs = sl.scenario.phy.la_default_mcs
    size = 3 * sl.phy.tb_bytes(mcs, 2)
    grant = [(10, 0, 2), (20, 0, 2), (300, 0, 2)]  # the last is after the 100 ms deadline
    sl.send(pkt(sl, 1, 2, size, budget_us=100_000), grant=grant)
    env.run(until=300_000)
    assert [t.slot for t in sl.medium.sent] == [10, 20]
    assert sl.stats["dropped_deadline"] == 1 and sl.stats["segments_unsent"] == 1
    assert np.isnan(sinks["messages"].frame().t_delivered_us.iloc[0])


# ------------------------------------------------------------------------- drops


def test_packets_of_removed_node_are_dropped_and_counted():
    env, sl, sinks = make()
    sl.send(pkt(sl, 1, BROADCAST, 300))
    sl.send(pkt(sl, 1, 2, 300))
    assert sl.remove_node(1) == 2
    assert sl.stats["dropped_on_leave"] == 2 and not sl.has_node(1)
    env.run(until=200_000)
    # TBs already handed to the medium are dropped there; those awaiting their re-evaluation
    # in slot m - T3 never leave the MAC
    assert sl.medium.sent == [] and sl.medium.dropped <= 2
    sl.send(pkt(sl, 1, BROADCAST, 300))  # a late send of the departed node
    assert sl.stats["dropped_on_leave"] == 3
    with pytest.raises(ValueError):
        sl.send(pkt(sl, 77, BROADCAST, 300))  # never existed: a programming error
    rows = sinks["messages"].frame()
    assert len(rows) == 2 and rows.t_delivered_us.isna().all()




def _sps_submissions(monkeypatch, one_pass: bool):
    """(TB fields, MacMessage fields at submission) of every TB of an SB-SPS beacon flow
    over 12 periods, with the one pass on or off (the general path for every packet)."""
    import dataclasses

    from sgcp_des.radio.flows import SpsScheduler
    from sgcp_des.radio.ue_mac import MacMessage
    taken = [0]
    with monkeypatch.context() as mp:
        if one_pass:
            one = SpsScheduler._on_occasion

            def counted(self, flow, node, packet):
                done = one(self, flow, node, packet)
                taken[0] += done
                return done

            mp.setattr(SpsScheduler, "_on_occasion", counted)
        else:
            mp.setattr(SpsScheduler, "_on_occasion", lambda self, flow, node, packet: False)
        env, sl, _ = make(scenario_from_dict({"mode2": {"p_keep": 0.5}}))
        seen = []
        medium = sl.medium
        submit = medium.submit

        def spy(tb, urgent=True):
            msg = sl._ctx.msgs[tb.packet]
            fields = {f.name: getattr(msg, f.name) for f in dataclasses.fields(MacMessage)
                      if f.name not in ("packet", "node")}
            tbf = {f.name: getattr(tb, f.name) for f in dataclasses.fields(tb)
                   if f.name not in ("packet", "tb_id")}
            seen.append((tbf, fields, msg.node.node_id, tb.packet.msg_id, bool(urgent)))
            return submit(tb, urgent)

        medium.submit = spy
        flow = sl.open_sps(1, 300, 100.0)

        def app():
            yield env.timeout(777)
            for k in range(12):
                flow.submit(pkt(sl, 1, BROADCAST, 300 if k != 5 else 280,
                                t0=int(env.now), msg_type="beacon"))
                yield env.timeout(100_000)

        env.process(app())
        env.run(until=12 * 100_000 + 1000)
        return seen, dict(sl.stats), taken[0]


def test_sps_one_pass_builds_the_general_paths_messages_and_tbs(monkeypatch):
    """The SB-SPS one pass (SpsScheduler._on_occasion writes out new_msg, the counter step,
    _account and _send) hands the medium the same TBs, with the same message state (serial,
    HARQ budget, traced flag, segments ...), as the general path, field by field."""
    fast, stats_fast, taken = _sps_submissions(monkeypatch, True)
    slow, stats_slow, none = _sps_submissions(monkeypatch, False)
    assert taken >= 6 and none == 0  # most packets took the one pass; none in the reference
    assert len(fast) == 12 and fast == slow and stats_fast == stats_slow

def test_sps_submit_of_a_closed_flow_or_a_departed_node():
    """A closed flow of a present node refuses the packet (ValueError) before any counter
    moves; a packet of a departed node's flow is dropped and counted only as such."""
    env, sl, _ = make()
    flow = sl.open_sps(1, 300, 100.0)
    flow.close()
    before = dict(sl.stats)
    with pytest.raises(ValueError):
        flow.submit(pkt(sl, 1, BROADCAST, 300, msg_type="beacon"))
    assert dict(sl.stats) == before
    flow2 = sl.open_sps(2, 300, 100.0)
    sl.remove_node(2)
    before = dict(sl.stats)
    flow2.submit(pkt(sl, 2, BROADCAST, 300, msg_type="beacon"))
    changed = {k: v - before.get(k, 0) for k, v in sl.stats.items() if v != before.get(k, 0)}
    assert changed == {"dropped_on_leave": 1}
    env.run(until=200_000)
    assert sl.medium.sent == []

def test_deadline_drop():
    env, sl, _ = make()
    sl.send(pkt(sl, 1, BROADCAST, 300, budget_us=SLOT))  # ends before n + T1
    env.run(until=10_000)
    assert sl.stats["dropped_deadline"] == 1 and sl.medium.sent == []


def test_warmup_packets_are_not_traced():
    sc = scenario_from_dict({"sim": {"warmup_s": 0.05}})
    env, sl, sinks = make(sc)
    sl.send(pkt(sl, 1, BROADCAST, 300, t0=0))

    def later():
        yield env.timeout(60_000)
        sl.send(pkt(sl, 1, BROADCAST, 300, t0=60_000))

    env.process(later())
    env.run(until=300_000)
    rows = sinks["messages"].frame()
    assert len(rows) == 1 and rows.t_created_us.iloc[0] == 60_000


# ------------------------------------------------------------------------- congestion


def _prime_busy_channel(sl, n_slots=200):
    """Every subchannel busy for every radio over the last ``n_slots`` slots."""
    cap = sl.gains.capacity
    for s in range(n_slots):
        sl.sensing.record(s, [], np.zeros((0, cap)), np.zeros((0, cap), bool),
                          np.full((cap, sl.phy.n_subch), -50.0))


def test_cr_limit_drops_above_the_limit():
    sc = scenario_from_dict({"mode2": {"congestion_control": True}})
    env, sl, _ = make(sc)
    _prime_busy_channel(sl)
    env.run(until=200 * SLOT)
    assert sl.cbr(1) == 1.0
    # PPPP 5 at CBR > 0.8: CR_limit 0.003 of 2000 slots x 10 subchannels = 60 subchannels
    size = sl.phy.tb_bytes(sl.scenario.phy.broadcast_mcs, 10)  # one TB of 10 subchannels
    t0 = int(env.now)
    for _ in range(10):
        sl.send(pkt(sl, 1, BROADCAST, size, t0=t0, priority=5))
    assert sl.stats["cr_drops"] == 4
    env.run(until=t0 + 200_000)
    assert len(sl.medium.sent) == 6


def test_cr_reduce_retx_first_removes_retransmissions():
    sc = scenario_from_dict({"mode2": {"congestion_control": True, "cr_action": "reduce_retx"},
                             "mac": {"blind_retx": 1}})
    env, sl, _ = make(sc)
    _prime_busy_channel(sl)
    env.run(until=200 * SLOT)
    mcs = sl.scenario.phy.broadcast_mcs
    size = sl.phy.tb_bytes(mcs, 4)
    assert sl.phy.tb_bytes(mcs, 3) < size  # the packet needs exactly 4 subchannels
    t0 = int(env.now)
    for _ in range(10):
        sl.send(pkt(sl, 1, BROADCAST, size, t0=t0, priority=5))
    # limit 60 subchannels, 8 per packet with its retransmission: 7 full packets (56), the
    # 8th without its retransmission (60), the rest dropped
    assert sl.stats["cr_reduced"] == 1 and sl.stats["cr_drops"] == 2
    env.run(until=t0 + 200_000)
    assert len(sl.medium.sent) == 7 * 2 + 1


# ------------------------------------------------------------------------- SB-SPS


def test_sps_resource_recurs_every_rri_until_reselection():
    sc = scenario_from_dict({"mode2": {"p_keep": 0.4}})
    env, sl, _ = make(sc)
    flow = sl.open_sps(1, 300, 100.0)
    n_pk = 120

    def app():
        yield env.timeout(777)
        for _ in range(n_pk):
            flow.submit(pkt(sl, 1, BROADCAST, 300, t0=int(env.now), msg_type="beacon"))
            yield env.timeout(100_000)

    env.process(app())
    env.run(until=n_pk * 100_000 + 1000)
    tbs = sorted(sl.medium.sent, key=lambda t: t.slot)
    assert len(tbs) == n_pk and all(t.rri_slots == 200 for t in tbs)
    starts = [h[0] for h in flow.history]
    assert len(starts) == sl.stats["sps_reselections"] >= 2
    runs: list[list[TB]] = []
    for t in tbs:
        if t.slot in starts:
            runs.append([])
        runs[-1].append(t)
    assert len(runs) == len(flow.history)
    for run, (s0, f0, c0) in zip(runs, flow.history, strict=True):
        assert [t.slot for t in run] == [s0 + 200 * k for k in range(len(run))]
        assert {(t.subch_first, t.subch_count) for t in run} == {(f0, c0)}
        assert all(t.reserved_next for t in run[:-1])
    for run in runs[:-1]:  # every finished reservation lasted >= 5 and ended unannounced
        assert len(run) >= 5 and not run[-1].reserved_next


def test_sps_size_reselection():
    env, sl, _ = make()
    flow = sl.open_sps(1, 300, 100.0)
    flow.submit(pkt(sl, 1, BROADCAST, 300))
    env.run(until=100_000)
    c0 = flow.state.subch_count
    flow.submit(pkt(sl, 1, BROADCAST, 1500, t0=100_000))
    env.run(until=200_000)
    assert sl.stats["sps_size_reselections"] == 1 and flow.state.subch_count > c0
    assert len(flow.history) == 2


def test_sps_oversized_packet_uses_extra_dynamic_tbs():
    env, sl, _ = make()
    flow = sl.open_sps(1, 300, 100.0)
    size = 3 * sl.phy.tb_bytes(sl.scenario.phy.broadcast_mcs, 10)
    got = []
    sl.set_receiver(2, lambda p, t: got.append(t))
    flow.submit(pkt(sl, 1, BROADCAST, size))
    env.run(until=200_000)
    tbs = sl.medium.sent
    assert len(tbs) == 3 and sum(t.tb_bytes for t in tbs) == size
    assert sum(t.rri_slots > 0 for t in tbs) == 1  # only the first rides the reservation
    assert len(got) == 1


# ------------------------------------------------------------------------- real medium


def _real(scenario_dict):
    env = simpy.Environment()
    sc = scenario_from_dict(scenario_dict)
    sinks = TraceSinks()
    sl = Sidelink(env, sc, RngStreams(9), sinks)
    return env, sl, sinks


def test_end_to_end_real_medium_broadcast_and_unicast():
    env, sl, sinks = _real({"channel": {"fast_fading": False, "shadowing_std_db": 0.0}})
    sl.add_node(10, (0.0, 0.0))
    sl.add_node(11, (50.0, 0.0))
    sl.add_node(12, (20.0, 0.0), listening=False)  # not a traced broadcast destination
    sl.add_node(13, (1000.0, 0.0))  # beyond the 300 m reporting range
    got: dict[int, list] = {10: [], 11: []}
    sl.set_receiver(10, lambda p, t: got[10].append((p, t)))
    sl.set_receiver(11, lambda p, t: got[11].append((p, t)))
    bc = Packet(sl.new_msg_id(), "detections", 10, BROADCAST, 400, 0, 100_000, cycle=0)
    uc = Packet(sl.new_msg_id(), "upload", 11, 10, 9000, 0, 100_000, cycle=0)
    sl.send(bc)
    sl.send(uc)
    env.run(until=150_000)
    assert [p for p, _ in got[11]] == [bc] and [p for p, _ in got[10]] == [uc]
    msgs = sinks["messages"].frame().sort_values("msg_id").reset_index(drop=True)
    assert msgs[["msg_id", "src", "dst", "bytes"]].values.tolist() == [
        [bc.msg_id, 10, 11, 400], [uc.msg_id, 11, 10, 9000]]
    assert list(msgs.msg_type) == ["detections", "upload"]
    assert (msgs.t_delivered_us.to_numpy() == [got[11][0][1], got[10][0][1]]).all()
    assert (msgs.t_delivered_us <= 100_000).all() and not msgs.late.any()
    tx = sinks["transmissions"].frame()
    assert set(tx.msg_id) == {bc.msg_id, uc.msg_id}
    n_up = int((tx.msg_id == uc.msg_id).sum())
    assert n_up == math.ceil(9000 / sl.phy.tb_bytes(int(tx[tx.msg_id == uc.msg_id].mcs.iloc[0]),
                                                       10))
    last_slot = int(tx[tx.msg_id == uc.msg_id].slot.max())
    assert msgs.t_delivered_us.iloc[1] == (last_slot + 1) * sl.slot_us


def test_end_to_end_real_medium_sps_and_cbr():
    env, sl, sinks = _real({"channel": {"fast_fading": False, "shadowing_std_db": 0.0}})
    sl.add_node(1, (0.0, 0.0))
    sl.add_node(2, (50.0, 0.0))
    flow = sl.open_sps(1, 300, 100.0)

    def app():
        for _ in range(20):
            flow.submit(Packet(sl.new_msg_id(), "beacon", 1, BROADCAST, 300, int(env.now),
                               int(env.now) + 100_000))
            yield env.timeout(100_000)

    env.process(app())
    env.run(until=2_050_000)
    msgs = sinks["messages"].frame()
    assert len(msgs) == 20 and msgs.t_delivered_us.notna().all()
    assert 0.0 <= sl.cbr(2) <= 1.0
    with pytest.raises(KeyError):
        sl.cbr(99)


def test_flush_messages_writes_in_flight_packets_as_lost():
    env, sl, sinks = make()
    assert sl.node_ids() == [1, 2]
    sl.send(pkt(sl, 1, 2, 300))
    env.run(until=SLOT)  # scheduled, not yet on the air
    assert sl.flush_messages() == 1
    rows = sinks["messages"].frame()
    assert len(rows) == 1 and np.isnan(rows.t_delivered_us.iloc[0])
    env.run(until=200_000)  # its TB still resolves; no second row
    assert len(sinks["messages"].frame()) == 1


# ------------------------------------------------------------------------- lazy resolution


def _beacon_world(batch: int, seed: int = 4, reevaluation: bool = True):
    """Six nodes with jittered SB-SPS beacons, moving every 100 ms, one leaving mid-run."""
    env = simpy.Environment()
    sc = scenario_from_dict({"mac": {"resolve_batch_slots": batch},
                             "mode2": {"reevaluation": reevaluation},
                             "sim": {"report_range_m": 2000.0}})
    sinks = TraceSinks()
    sl = Sidelink(env, sc, RngStreams(seed), sinks)
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 600, size=(6, 2))
    for i in range(6):
        sl.add_node(i, xy[i])
    flows = {i: sl.open_sps(i, 300, 100.0) for i in range(6)}

    def app(i):
        # generation times never fall on a slot boundary (offsets of 137 + i us)
        yield env.timeout(137 + i + int(rng.integers(0, 199)) * SLOT)
        while sl.has_node(i):
            flows[i].submit(Packet(sl.new_msg_id(), "beacon", i, BROADCAST, 300, int(env.now),
                                   int(env.now) + 100_000))
            yield env.timeout(100_000)

    def mover():
        for k in range(1, 15):
            yield env.timeout(100_000)
            ids = [i for i in range(6) if sl.has_node(i)]
            xy[ids] += rng.normal(0, 2.0, size=(len(ids), 2))
            sl.update_positions(np.array(ids), xy[ids])
            if k == 8:
                sl.remove_node(5)

    for i in range(6):
        env.process(app(i))
    env.process(mover())
    env.run(until=1_520_137)
    sl.flush_messages()
    return sl, sinks


@pytest.mark.parametrize("reevaluation", [False, True])
def test_lazy_batched_resolution_gives_identical_tables(reevaluation):
    per_slot, s0 = _beacon_world(0, reevaluation=reevaluation)
    lazy, s1 = _beacon_world(64, reevaluation=reevaluation)
    for name, key in (("transmissions", ["slot", "tx"]), ("receptions", ["slot", "tx", "rx"]),
                      ("messages", ["msg_id", "dst"])):
        a = s0[name].frame().sort_values(key).reset_index(drop=True)
        b = s1[name].frame().sort_values(key).reset_index(drop=True)
        assert len(a) > 50
        for c in a.columns:
            assert a[c].astype(str).tolist() == b[c].astype(str).tolist(), (name, c)
    m0, m1 = per_slot.medium.counters(), lazy.medium.counters()
    assert m0["tbs_total"] == m1["tbs_total"] and m0["busy_slots"] == m1["busy_slots"]
    if not reevaluation:  # re-evaluation reads the sensing of slot m - T3: it cuts batches
        assert m1["resolve_blocks"] < m0["resolve_blocks"] // 2
        assert m1["slot_events"] < m0["slot_events"] // 2
    else:
        assert lazy.stats["reevaluation_checks"] > 0
    assert per_slot.stats == lazy.stats
    assert np.array_equal(per_slot.sensing.rsrp_dbm, lazy.sensing.rsrp_dbm)


def test_receiver_callback_makes_pending_broadcasts_urgent():
    env, sl, sinks = _real({"mac": {"resolve_batch_slots": 64}})
    sl.add_node(1, (0.0, 0.0))
    sl.add_node(2, (40.0, 0.0))
    sl.send(Packet(sl.new_msg_id(), "b", 1, BROADCAST, 100, 0, 100_000))  # lazy: no callback
    got = []
    sl.set_receiver(2, lambda p, t: got.append((int(env.now), t)))
    env.run(until=100_000)
    assert len(got) == 1 and got[0][0] == got[0][1]  # delivered at the slot's end, not later


# ------------------------------------------------------------------------- link adaptation


def _la_run(estimator: str, n_pkts: int = 1500, d_m: float = 600.0, seed: int = 2):
    """Unicast 1 -> 2 over a Rayleigh link without interference, one packet per 4 ms."""
    env, sl, sinks = _real({"channel": {"shadowing_std_db": 0.0, "pathloss": "highway-los"},
                            "phy": {"sci_decoding": False, "la_estimator": estimator},
                            "mac": {"harq_max_retx": 0}, "sim": {"report_range_m": 1000.0}})
    sl.add_node(1, (0.0, 0.0))
    sl.add_node(2, (d_m, 0.0))
    sl.set_receiver(2, lambda p, t: None)
    mcs_used = []

    def app():
        for _ in range(n_pkts):
            now = int(env.now)
            mcs_used.append(sl.link_mcs(1, 2, 20))
            sl.send(Packet(sl.new_msg_id(), "u", 1, 2, 20, now, now + 20_000))
            yield env.timeout(4_000)

    env.process(app())
    env.run(until=n_pkts * 4_000 + 30_000)
    rx = sinks["receptions"].frame()
    tx = sinks["transmissions"].frame()
    first = rx.merge(tx[["msg_id", "slot", "mcs", "subch_count"]], on=["msg_id", "slot"])
    first = first[first.mcs != sl.scenario.phy.la_default_mcs].iloc[5:]
    return sl, first, mcs_used


def test_la_margin_formula():
    sl = _real({})[1]
    p = 0.1
    assert sl.phy.la_margin_db(1) == pytest.approx(-10 * math.log10(-math.log(1 - p)))
    # the 10 % quantile of the mean of L Exp(1) fades, checked by Monte Carlo
    rng = np.random.default_rng(0)
    for L in (2, 5, 10):
        q = np.quantile(rng.standard_exponential((200_000, L)).mean(axis=1), p)
        assert sl.phy.la_margin_db(L) == pytest.approx(-10 * math.log10(q), abs=0.05)
    assert sl.phy.la_margin_db(4, rayleigh=False) == 0.0
    fixed = _real({"phy": {"la_margin_mode": "fixed", "la_margin_db": 3.0}})[1]
    assert fixed.phy.la_margin_db(1) == fixed.phy.la_margin_db(10) == 3.0


def test_la_mean_sinr_first_transmission_bler_meets_target():
    sl, first, _ = _la_run("mean")
    assert (first.subch_count == 1).all() and first.mcs.nunique() == 1
    mcs = int(first.mcs.iloc[0])
    # no interference: the mean SINR of one subchannel is P G / N exactly, and with Rayleigh
    # fading the first-transmission BLER is 1 - exp(-gamma / SINR_mean)
    med = sl.medium
    snr = 10 ** (med.tb_power_dbm(1) / 10) * med.gains.mean_gain_lin[0, 1] / 10 ** (
        med.noise_subch_dbm / 10)
    assert sl.link_sinr_db(1, 2, 1) == pytest.approx(10 * math.log10(snr), abs=1e-9)
    gamma = float(sl.phy.threshold_lin(mcs, 1))
    margin = sl.phy.la_margin_db(1)
    assert gamma <= snr * 10 ** (-margin / 10) * (1 + 1e-12)  # LA respected the margin
    if mcs < sl.scenario.phy.unicast_mcs_max:  # the next MCS would have broken it
        assert float(sl.phy.threshold_lin(mcs + 1, 1)) > snr * 10 ** (-margin / 10)
    want = 1 - math.exp(-gamma / snr)
    assert want <= sl.scenario.phy.la_bler_target + 1e-12
    bler = 1 - first.delivered.mean()
    n = len(first)
    assert abs(bler - want) <= 3.3 * math.sqrt(want * (1 - want) / n) + 1 / n


def _upload_delivery(estimator: str, n: int = 120) -> float:
    """Share of 20 kB unicast uploads (many segments, one HARQ retransmission each) that
    arrive within 50 ms over a 900 m Rayleigh link."""
    env, sl, sinks = _real({"channel": {"shadowing_std_db": 0.0, "pathloss": "highway-los"},
                            "phy": {"sci_decoding": False, "la_estimator": estimator}})
    sl.add_node(1, (0.0, 0.0))
    sl.add_node(2, (900.0, 0.0))
    sl.set_receiver(2, lambda p, t: None)

    def app():
        for _ in range(n):
            now = int(env.now)
            sl.send(Packet(sl.new_msg_id(), "upload", 1, 2, 20_000, now, now + 50_000))
            yield env.timeout(20_000)

    env.process(app())
    env.run(until=n * 20_000 + 60_000)
    m = sinks["messages"].frame().iloc[3:]  # the first ones ran before the link was measured
    return float(m.t_delivered_us.notna().mean())


def test_la_mean_estimate_delivers_large_uploads_better_than_last_sample():
    # with the last faded sample one lucky fade sets a too high MCS for every segment of the
    # upload (correlated failures); the mean estimate keeps each segment near the target
    mean_ok = _upload_delivery("mean")
    last_ok = _upload_delivery("last")
    assert mean_ok >= 0.93
    assert mean_ok > last_ok + 0.05


def test_message_rows_buffer_gives_the_rows_of_writing_each_message_at_once():
    """Buffered broadcast rows, interleaved unicast rows and reads: the same rows, order,
    dtypes and category vocabularies as writing every message directly (reference: a
    second table written one message per call, as the MAC did)."""
    from sgcp_des.radio.message_rows import DROP_CAUSES, MessageRows, drop_cause_index

    ref_t = TraceSinks("full")["messages"]
    buf_t = TraceSinks("full")["messages"]
    rows = MessageRows(buf_t)
    rng = np.random.default_rng(3)
    lut = ref_t.category_lut("drop_cause", DROP_CAUSES)
    for k in range(40):
        typ = ["cam", "cpm", "req"][int(rng.integers(3))]
        p = Packet(msg_id=k, msg_type=typ, src=k % 5, dst=BROADCAST if k % 7 else 9,
                   size_bytes=100 + k, t_created_us=1000 * k, deadline_us=1000 * k + 500,
                   cycle=k // 10)
        if p.dst != BROADCAST:
            t_done = float(1000 * k + 300) if k % 2 else math.nan
            rows.unicast(p, t_done, "", 4)
            cause = DROP_CAUSES[int(drop_cause_index("", np.array([np.isfinite(t_done)]),
                                                     np.array([4]))[0])]
            ref_t.add_values(k, typ, p.src, p.dst, p.size_bytes, p.t_created_us, t_done,
                             p.cycle, bool(np.isfinite(t_done) and t_done > p.deadline_us),
                             p.deadline_us, cause)
            continue
        n = int(rng.integers(0, 4))
        dst = np.arange(n, dtype=np.int64) + 10
        t = np.where(rng.random(n) < 0.5, 1000.0 * k + rng.integers(0, 900, n), np.nan)
        fail = rng.integers(-1, 5, n).astype(np.int16)
        drop = "deadline" if k % 11 == 0 else ""
        if n:
            rows.broadcast(p, dst, t, drop, fail)
            ref_t.extend(msg_id=k, msg_type=typ, src=p.src, dst=dst, bytes=p.size_bytes,
                         t_created_us=p.t_created_us, t_delivered_us=t, cycle=p.cycle,
                         late=np.isfinite(t) & (t > p.deadline_us), deadline_us=p.deadline_us,
                         drop_cause=lut[drop_cause_index(drop, np.isfinite(t), fail)])
        if k == 25:  # a read in the middle writes the buffer first
            assert len(buf_t.frame()) == len(ref_t.frame())
    a, b = buf_t.frame(), ref_t.frame()
    assert list(a.dtypes) == list(b.dtypes)
    for c in a.columns:
        if hasattr(a[c], "cat"):
            assert list(a[c].cat.categories) == list(b[c].cat.categories), c
    assert a.astype(str).equals(b.astype(str))


def test_drop_cause_index_by_hand():
    from sgcp_des.radio.message_rows import DROP_CAUSES, drop_cause_index

    got = drop_cause_index("", np.array([True, False, False]), np.array([0, 4, -1]))
    assert [DROP_CAUSES[i] for i in got] == ["delivered", "collision", "not_received"]
    got = drop_cause_index("node_left", np.array([True, False]), np.array([1, 2]))
    assert [DROP_CAUSES[i] for i in got] == ["delivered", "node_left"]


@pytest.mark.parametrize("many", [False, True])
def test_message_rows_filled_ahead_of_commits_survive_a_write(monkeypatch, many):
    """Rows of several messages filled at once (the one-pass slots) and committed one by
    one (or in one ``commit_many``), the buffer written in between (a small buffer): the
    same rows and order as writing each message alone, and with ``commit_many`` the same
    table chunks (the buffer written at the same message) as one commit each."""
    from sgcp_des.radio import message_rows
    from sgcp_des.radio.message_rows import DROP_CAUSES, MessageRows, drop_cause_index

    monkeypatch.setattr(message_rows, "ROW_BUFFER_ROWS", 5)
    ref_t = TraceSinks("full")["messages"]
    buf_t = TraceSinks("full")["messages"]
    rows = MessageRows(buf_t)
    each_t = TraceSinks("full")["messages"]
    each = MessageRows(each_t)  # with commit_many: one commit per message, for the chunks
    writes = count = 0
    rng = np.random.default_rng(5)
    lut = ref_t.category_lut("drop_cause", DROP_CAUSES)
    k = 0
    for _group in range(12):
        group = []
        for _ in range(int(rng.integers(2, 7))):
            k += 1
            n = int(rng.integers(0, 4))
            p = Packet(msg_id=k, msg_type=["cam", "cpm"][k % 2], src=k % 5, dst=BROADCAST,
                       size_bytes=100, t_created_us=1000 * k, deadline_us=1000 * k + 500)
            dst = np.arange(n, dtype=np.int64) + 10
            t = np.where(rng.random(n) < 0.5, 1000.0 * k + rng.integers(0, 900, n), np.nan)
            fail = rng.integers(-1, 5, n).astype(np.int16)
            group.append((p, dst, t, fail))
        pos = rows.reserve(sum(g[1].size for g in group) + 3)
        for _p, dst, t, fail in group:
            n = dst.size
            rows.dst[pos:pos + n], rows.t[pos:pos + n], rows.fail[pos:pos + n] = dst, t, fail
            pos += n
        rows.fill(sum(g[1].size for g in group))
        if many:
            done = [(p, dst.size) for p, dst, _t, _f in group if dst.size]
            rows.commit_many([p for p, _ in done], [""] * len(done), [c for _, c in done])
            each.reserve(sum(g[1].size for g in group))
            for p, dst, t, fail in group:
                n, e = dst.size, each.reserve(dst.size)
                each.dst[e:e + n], each.t[e:e + n], each.fail[e:e + n] = dst, t, fail
                each.fill(n)
                if n:
                    each.commit(p, "", n)
            assert buf_t.count == each_t.count  # written up to the same message
            writes += buf_t.count > count
            count = buf_t.count
        for p, dst, t, fail in group:
            if dst.size:
                if not many:
                    rows.commit(p, "", dst.size)
                ref_t.extend(msg_id=p.msg_id, msg_type=p.msg_type, src=p.src, dst=dst,
                             bytes=p.size_bytes, t_created_us=p.t_created_us,
                             t_delivered_us=t, cycle=p.cycle,
                             late=np.isfinite(t) & (t > p.deadline_us),
                             deadline_us=p.deadline_us,
                             drop_cause=lut[drop_cause_index("", np.isfinite(t), fail)])
    assert writes > 1 or not many
    a, b = buf_t.frame(), ref_t.frame()
    assert len(a) == len(b) > 0
    assert a.astype(str).equals(b.astype(str))


@settings(max_examples=200, deadline=None)
@given(size=st.integers(-2, 2000),
       caps=st.lists(st.sampled_from([0, 0, 5, 17, 100, 300]), max_size=8))
def test_grant_segments_match_the_resource_by_resource_fill(size, caps):
    """Segment sizes by bisection over the running capacities = filling the granted
    resources one by one in order (resources that carry nothing skipped; what does not fit
    goes in one more segment; a packet of no bytes still takes one segment of 1 byte)."""
    from itertools import accumulate

    from sgcp_des.radio.ue_mac_grants import GrantScheduler

    remaining, ref = size, []
    for c in caps:  # the reference: one resource at a time
        if remaining <= 0:
            break
        b = min(remaining, c)
        if b > 0:
            ref.append(b)
            remaining -= b
    if remaining > 0 or not ref:
        ref.append(max(remaining, 1))
    kept = [c for c in caps if c > 0]
    assert GrantScheduler._segments(size, kept, list(accumulate(kept))) == ref
