"""The transmit side's shortcuts against what they shortcut (same values, bit for bit): the
occasion list of a reservation, the selection's one-call view of the sensing database, the
granted resources' TB path, and the invariant that lets a grant of broadcasts skip the HARQ
scan. (The SB-SPS one-pass case is checked against the general path, table by table, in
``test_mac_fast_paths.py``.)"""

from __future__ import annotations

import gc
import inspect
from itertools import accumulate
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.radio import BROADCAST
from sgcp_des.radio.harq import Harq
from sgcp_des.radio.mode2 import SpsState
from sgcp_des.radio.ue_mac_grants import GrantScheduler, _GrantRun
from tests.unit.test_mac import make, pkt, scenario_from_dict


@settings(max_examples=300, deadline=None)
@given(rri=st.integers(1, 120), slot=st.integers(0, 400), used=st.integers(-1, 600),
       active=st.booleans(), rtx=st.lists(st.integers(1, 31), max_size=2, unique=True),
       first=st.integers(-50, 700), span=st.integers(-5, 400))
def test_reserved_list_is_reserved_between(rri, slot, used, active, rtx, first, span) -> None:
    st_ = SpsState(rri_slots=rri, rri_ms=float(rri))
    st_.reserve(slot, 0, 2, 5, rtx=[(d, 1) for d in sorted(rtx)])
    st_.last_used = used
    st_.active = active
    last = first + span
    got = st_.reserved_list(first, last)
    assert got == [int(s) for s in st_.reserved_between(first, last)]
    assert all(type(s) is int for s in got)


def _traffic(n_slots: int = 400):
    """A sidelink of three nodes after some SB-SPS and dynamic broadcasts."""
    env, sl, sinks = make(nodes=((1, (0.0, 0.0)), (2, (50.0, 0.0)), (3, (90.0, 0.0))))
    flows = {i: sl.open_sps(i, 300, 100.0) for i in (1, 2, 3)}

    def beacons():
        while True:
            for i, f in flows.items():
                f.submit(pkt(sl, i, BROADCAST, 300, t0=int(env.now)))
            sl.send(pkt(sl, 2, BROADCAST, 2500, t0=int(env.now)))
            yield env.timeout(50_000)

    env.process(beacons())
    env.run(until=n_slots * sl.slot_us)
    return env, sl


def test_selection_view_is_own_view_and_log_view() -> None:
    _, sl = _traffic()
    db = sl.sensing
    for node_id in (1, 2, 3):
        radio = sl.radio_of(node_id)
        got = db.selection_view(radio)
        want = db.own_view(radio) + db.log_view(radio)
        assert len(got) == len(want) == 7
        for a, b in zip(got, want, strict=True):
            if isinstance(b, np.ndarray):
                np.testing.assert_array_equal(a, b)
            else:
                assert a == b
    arr = db.periods_array((100, 0, -3, 20))
    assert arr.dtype == np.int64 and arr.tolist() == [100, 20]
    assert db.periods_array((100, 0, -3, 20)) is arr  # one array per distinct tuple
    assert db.periods_array(()).size == 0


def _one_tb(use_put: bool, unicast: bool, seg: int, retx: int, granted: bool = False,
            lazy: bool = True, receiver: bool = False):
    """One TB of a two-segment message put on the air by ``TxPath.put`` or
    ``TxPath.submit_tb``: the medium's TB fields, whether it was submitted urgent, and the
    message and node bookkeeping."""
    env, sl, _ = make()
    node = sl._ctx.nodes[1]
    packet = pkt(sl, 1, 2 if unicast else BROADCAST, 900)
    msg = sl._intake.new_msg(node, packet, 5, unicast, sl.radio_of(2) if unicast else -1,
                             (600, 300))
    msg.granted = granted
    sl._ctx.lazy_ok = lazy
    if receiver:
        sl.set_receiver(2, lambda p, t: None)
    urgent: list[bool] = []
    submit = sl.medium.submit

    def recording(tb, *args, **kw):
        urgent.append(bool(inspect.signature(submit).bind(tb, *args, **kw).arguments.get(
            "urgent", True)))
        return submit(tb, *args, **kw)

    sl.medium.submit = recording
    if use_put:
        sl._tx.put(msg, 7, 1, 3, seg, retx)
    else:
        sl._tx.submit_tb(msg, np.int64(7), np.int64(1), np.int64(3), seg, retx)
    env.run(until=9 * sl.slot_us)
    (tb,) = sl.medium.sent
    fields = {k: getattr(tb, k) for k in tb.__slots__ if k not in ("packet", "tb_id")}
    return (fields, urgent, msg.outstanding, list(msg.sent), msg.first_tx_done,
            sl.stats["tbs"], {k: type(v) for k, v in fields.items()})


@settings(max_examples=40, deadline=None)
@given(unicast=st.booleans(), seg=st.integers(0, 1), retx=st.integers(0, 2),
       granted=st.booleans(), lazy=st.booleans(), receiver=st.booleans())
def test_put_is_submit_tb(unicast, seg, retx, granted, lazy, receiver) -> None:
    """``put`` (written out) gives the TB, the urgency and the bookkeeping of
    ``submit_tb`` (``_account`` + ``_send``), in every case of the lazy test."""
    args = (unicast, seg, retx, granted, lazy, receiver)
    assert _one_tb(True, *args) == _one_tb(False, *args)
    # the lazy case is reached: a broadcast nobody awaits goes non-urgent
    if lazy and not (unicast or granted or receiver):
        assert _one_tb(True, *args)[1] == [False]


def test_only_unicast_messages_get_nacks(monkeypatch) -> None:
    """What lets a grant of broadcasts skip the HARQ scan: every TB lost, NACKs (and so
    pending grant retransmissions) only ever come for unicast messages."""
    seen = []
    on_nack = Harq.on_nack

    def recorded(self, msg, tb):
        seen.append(msg.unicast)
        on_nack(self, msg, tb)

    monkeypatch.setattr(Harq, "on_nack", recorded)
    env, sl, _ = make()
    sl.medium.lose = lambda tb, rx: True
    grant = [(s, 0, sl.phy.n_subch) for s in range(4, 40, 3)]
    sl.send_on_grant([pkt(sl, 1, BROADCAST, 800), pkt(sl, 1, 2, 800),
                      pkt(sl, 1, BROADCAST, 300)], grant)
    env.run(until=60 * sl.slot_us)
    assert seen and all(seen)
    assert sl.stats["tbs_retx_harq"] > 0  # the unicast packet did use its NACKs


def _reference_grant_process(self, msgs, res):
    """The grant's resources as one SimPy process (the round-7 ``GrantScheduler._process``,
    kept here as the reference of :class:`~sgcp_des.radio.ue_mac_grants._GrantRun`)."""
    ctx = self.ctx
    env = ctx.env
    half = ctx.slot_us // 2
    last = min(ctx.last_slot(m.packet) for m in msgs)
    node = msgs[0].node
    queue = [(m, j) for m in msgs for j in range(m.n_seg)]
    qi = 0
    live = 0
    n_msgs = len(msgs)
    slot_us = ctx.slot_us
    planned = node.planned
    tbb = ctx.phy.tb_bytes
    mcs0 = int(msgs[0].mcs)
    harq = any(m.unicast for m in msgs)
    for slot, first, count in res:
        if slot > last:
            break
        t_dec = slot * slot_us - half
        if t_dec > env.now:
            yield env.timeout(t_dec - int(env.now))
        while live < n_msgs and (msgs[live].finalized or msgs[live].lost):
            live += 1
        if live == n_msgs:
            break
        if slot < int(env.now) // slot_us or slot in planned:
            continue
        cap = int(tbb(mcs0, count))
        pick, seg, retx = (self.harq.grant_pick(msgs[live:] if live else msgs, slot, cap)
                           if harq else (None, -1, 0))
        if pick is None:
            pick, seg, qi = self._next_new(queue, qi, cap)
        if pick is None:
            if qi >= len(queue) and not any(m.nacks for m in msgs) and all(
                    m.outstanding == 0 for m in msgs):
                break
            continue
        if retx:
            ctx.stats["tbs_retx_harq"] += 1
        self.tx.put(pick, slot, first, count, seg, retx)
    self._close(msgs)


def _use_reference_grant_process(mp: pytest.MonkeyPatch) -> None:
    """Grants decided by :func:`_reference_grant_process` (through ``mp``)."""
    mp.setattr(GrantScheduler, "_start", lambda self, msgs, res: self.ctx.env.process(
        _reference_grant_process(self, msgs, res)))


def _grant_traffic(seed: int, reference: pytest.MonkeyPatch | None = None):
    """Grants of three nodes (unicast with HARQ and broadcasts, overlapping and past
    resources, resources shared by two nodes' grants) among a process that logs the MAC's
    state at every decision instant, ties included: the TBs, their order, the log, the
    counters and the message rows. ``reference``: the reference process patched in by it."""
    if reference is not None:
        _use_reference_grant_process(reference)
    sc = scenario_from_dict({"mac": {"harq_feedback_slots": 2, "harq_max_retx": 2}})
    env, sl, sinks = make(sc, nodes=((1, (0.0, 0.0)), (2, (50.0, 0.0)), (3, (90.0, 0.0))))
    rng = np.random.default_rng(seed)
    sl.medium.lose = lambda tb, rx: (tb.slot * 7919 + tb.tx * 31 + rx * 7 + seed) % 5 < 2
    K = sl.phy.n_subch
    slot_us = sl.slot_us
    log = []

    def watcher():
        while True:  # every decision instant, scheduled before and after the grants' events
            log.append((int(env.now), sl.stats["tbs"], sl.stats["tbs_retx_harq"],
                        len(sl.medium.sent)))
            yield env.timeout(slot_us // 2)

    def sender(src):
        for _ in range(5):
            n = int(env.now) // slot_us
            slots = sorted(set(rng.integers(n - 2, n + 40, int(rng.integers(1, 12))).tolist()))
            grant = [(s, int(f), int(c)) for s in slots
                     for f in [rng.integers(0, K)] for c in [rng.integers(1, K - f + 1)]]
            dsts = [int(d) for d in rng.choice([BROADCAST, 1, 2, 3], int(rng.integers(1, 4)))]
            pkts = [pkt(sl, src, BROADCAST if d == src else d, int(rng.integers(20, 3000)),
                        t0=int(env.now), budget_us=int(rng.integers(5, 60)) * slot_us)
                    for d in dsts]
            sl.send_on_grant(pkts, grant, mcs=None if rng.random() < 0.5 else 9)
            yield env.timeout(int(rng.integers(0, 25)) * slot_us // 2)

    env.process(watcher())
    for src in (1, 2, 3):
        env.process(sender(src))
    env.run(until=120 * slot_us)
    tbs = [tuple(getattr(t, k) for k in t.__slots__ if k != "packet") + (t.packet.msg_id,)
           for t in sl.medium.sent]
    return tbs, log, dict(sl.stats), sinks["messages"].frame()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_grant_run_is_the_grant_process(seed) -> None:
    """:class:`_GrantRun` (one re-armed event per grant) against the process it replaced:
    the same TBs in the same order, the same MAC state at every tied instant, the same
    counters and message rows."""
    with pytest.MonkeyPatch.context() as mp:
        ref = _grant_traffic(seed, reference=mp)
    new = _grant_traffic(seed)
    assert new[0] == ref[0] and new[0]
    assert new[1] == ref[1]
    assert new[2] == ref[2]
    pd.testing.assert_frame_equal(new[3], ref[3], check_exact=True)


def test_finished_grant_runs_are_freed_without_the_cyclic_collector() -> None:
    """A grant run holds no reference cycle: once its last resource is decided, it (and so
    its messages) is freed by reference counting, not left for the cyclic collector (which
    made the SGCP scene's young-generation collections ~20x dearer). Only this test's runs
    are counted (an earlier test's unfinished grant stays in cyclic garbage until collected)."""
    env, sl, _ = make()

    def runs() -> int:
        # type(), not isinstance(): the heap may hold a dead weakref.proxy of another test,
        # which raises ReferenceError when isinstance dereferences it
        return sum(1 for o in gc.get_objects()
                   if type(o) is _GrantRun and o.sched is sl._grants)

    gc.collect()
    gc.disable()
    try:
        grant = [(s, 0, sl.phy.n_subch) for s in range(4, 30, 3)]
        sl.send_on_grant([pkt(sl, 1, BROADCAST, 800), pkt(sl, 1, 2, 800)], grant)
        env.run(until=2 * sl.slot_us)
        assert runs() == 1  # alive while it runs
        env.run(until=60 * sl.slot_us)
        assert sl.stats["tbs"] > 0
        assert runs() == 0
    finally:
        gc.enable()


def _failing_grant(reference: bool, where: str):
    """A grant whose decision raises (``where``: the first ``tx.put``, the third, or the
    grant's deadline at its first wake-up) among NORMAL events queued for that instant
    before its wake-up, between its wake-up and the failure, and one just after: the events
    that ran, the exception leaving ``env.run``, its ``__cause__`` and the injected one, and
    the time."""
    with pytest.MonkeyPatch.context() as mp:
        if reference:
            _use_reference_grant_process(mp)
        env, sl, _ = make()
        injected = []

        def fail(*args, **kwargs):
            injected.append(ValueError(f"injected at {int(env.now)}"))
            raise injected[-1]

        if where == "last_slot":
            mp.setattr(sl._ctx, "last_slot", fail)
        else:
            calls = []
            put = sl._tx.put

            def put_or_fail(*args):
                calls.append(args)
                if len(calls) == (1 if where == "put1" else 3):
                    fail()
                put(*args)

            mp.setattr(sl._tx, "put", put_or_fail)
        half = sl.slot_us // 2
        slots = [4, 5, 7, 8, 9]
        t_fail = 0 if where == "last_slot" else (slots[0 if where == "put1" else 2]
                                                  * sl.slot_us - half)
        log = []
        for tag, t in (("a", t_fail), ("b", t_fail), ("later", t_fail + 1)):
            env.timeout(t).callbacks.append(lambda ev, tag=tag: log.append((int(env.now), tag)))
        sl.send_on_grant([pkt(sl, 1, BROADCAST, 800), pkt(sl, 1, 2, 800),
                          pkt(sl, 1, BROADCAST, 800)], [(s, 0, sl.phy.n_subch) for s in slots])
        env.timeout(t_fail).callbacks.append(lambda ev: log.append((int(env.now), "c")))
        if t_fail:  # "d" queued after the grant's wake-up for t_fail, before the failure
            env.timeout(t_fail - 1).callbacks.append(lambda ev: env.timeout(1).callbacks.append(
                lambda ev: log.append((int(env.now), "d"))))
        with pytest.raises(Exception) as info:
            env.run(until=60 * sl.slot_us)
        exc = info.value
        return (log, type(exc), exc.args, type(exc.__cause__), exc.__cause__ is injected[-1],
                len(injected), int(env.now), sl.stats["tbs"])


@pytest.mark.parametrize("where", ["put1", "put3", "last_slot"])
def test_a_failing_grant_fails_as_the_grant_process_did(where) -> None:
    """An exception in a grant's decision (e.g. ``Medium.submit``'s ValueError via
    ``tx.put``) surfaces as it did from the process :class:`_GrantRun` replaced: after the
    NORMAL events already queued for that instant, as SimPy's copy with the original as
    ``__cause__``, at the same time."""
    ref = _failing_grant(True, where)
    new = _failing_grant(False, where)
    assert new == ref
    log, typ, _, cause, is_injected, n_injected, now, _ = new
    # the events queued before the failure at its instant ran, the one after it did not
    want = ["a", "b", "c"] if where == "last_slot" else ["a", "b", "c", "d"]
    assert [tag for _, tag in log] == want and {t for t, _ in log} == {now}
    assert typ is ValueError and cause is ValueError and is_injected and n_injected == 1


def _reference_capacities(self, mcs, res):
    """:meth:`GrantScheduler._capacities` as it was before round 12 (every resource's TB
    size looked up), the reference of the sizes looked up once per width."""
    tbb = self.ctx.phy.tb_bytes
    caps = [b for b in (int(tbb(mcs, cnt)) for _, _, cnt in res) if b > 0]
    return caps, list(accumulate(caps))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_capacities_are_the_per_resource_lookups(seed) -> None:
    """:meth:`GrantScheduler._capacities` against every resource looked up, for every MCS
    on grants of mixed and repeated widths, empty grants included: with the PHY's TB sizes,
    and with a table of numpy sizes some of which are 0 (those resources left out)."""
    _, sl, _ = make()
    phy = sl.phy
    rng = np.random.default_rng(seed)
    K = phy.n_subch
    widths = rng.integers(1, K + 1, int(rng.integers(0, 30))).tolist()
    res = [(s, 0, c) for s, c in enumerate(widths)]
    table = rng.integers(0, 3, (phy.max_mcs + 1, K + 1)) * rng.integers(1, 900, K + 1)
    stub = SimpleNamespace(ctx=SimpleNamespace(phy=SimpleNamespace(
        tb_bytes=lambda m, c: table[m, c])))
    for grants in (sl._grants, stub):
        for m in range(phy.max_mcs + 1):
            got = GrantScheduler._capacities(grants, m, res)
            assert got == _reference_capacities(grants, m, res)
            assert all(type(b) is int for b in got[0] + got[1])


def _records_at_start(mp: pytest.MonkeyPatch, out: list) -> None:
    """Every grant's message records as :meth:`GrantScheduler._start` receives them."""
    start = GrantScheduler._start

    def logged(self, msgs, res):
        out.append([(m.packet.msg_id, m.serial, m.mcs, m.unicast, m.dst_idx,
                     list(m.seg_bytes), m.harq_max, m.traced, list(m.acked), list(m.retx),
                     list(m.sent), list(m.nacks), m.outstanding, m.more, m.granted,
                     m.node.node_id, self.ctx.msgs[m.packet] is m,
                     m.packet in m.node.msgs) for m in msgs] + [tuple(res)])
        start(self, msgs, res)

    mp.setattr(GrantScheduler, "_start", logged)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_grant_records_equal_the_per_resource_lookups(seed) -> None:
    """:meth:`GrantScheduler.send` with :meth:`GrantScheduler._capacities` (a width's TB
    size looked up once) against it with every resource looked up, on grants of several
    destinations (unicast and broadcast, fixed and adapted MCS, mixed widths): the same
    records (serials, HARQ budget, flags, segments, registered), TBs, MAC state, counters
    and message rows."""
    ref_rec: list = []
    new_rec: list = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(GrantScheduler, "_capacities", _reference_capacities)
        _records_at_start(mp, ref_rec)
        ref = _grant_traffic(seed)
    with pytest.MonkeyPatch.context() as mp:
        _records_at_start(mp, new_rec)
        new = _grant_traffic(seed)
    assert new_rec == ref_rec and any(len(r) > 2 for r in ref_rec)
    assert new[0] == ref[0] and new[0]
    assert new[1] == ref[1]
    assert new[2] == ref[2]
    pd.testing.assert_frame_equal(new[3], ref[3], check_exact=True)
