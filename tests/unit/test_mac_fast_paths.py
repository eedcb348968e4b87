"""The MAC's one-pass paths against the general paths they shortcut (same outputs, bit for
bit): the SB-SPS common case, the beacon timer, the unicast reception test, the category
lookups."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import simpy
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import load_scenario
from sgcp_des.radio.flows import SpsScheduler
from sgcp_des.radio.reassembly import Reassembly
from sgcp_des.radio.wakeup import Call, Rearmed
from sgcp_des.sim import Simulation
from sgcp_des.trace import TraceSinks

ROOT = Path(__file__).resolve().parents[2]


def _tables(sets: dict) -> tuple[dict[str, pd.DataFrame], dict]:
    sc = load_scenario(ROOT / "scenarios" / "highway.toml",
                       {"mobility.road_length_m": 500.0, "mobility.density_per_km": 80.0,
                        "sim.duration_s": 0.5, "sim.warmup_s": 0.3, "sim.trace_level": "full",
                        "sim.progress": False, "sim.seed": 11, **sets})
    sim = Simulation(sc)
    try:
        res = sim.run()
        frames = sim.sinks.frames()
    finally:
        sim.close()
    return frames, res.metrics


@pytest.mark.parametrize("sets", [{}, {"mode2.preemption": True, "mac.blind_retx": 1},
                                  {"mode2.congestion_control": True}])
def test_sps_one_pass_gives_the_general_paths_tables(monkeypatch, sets):
    """Every table and metric of a beacon run is the same with the SB-SPS one-pass case
    switched off (every packet then takes the general path), and the one pass did serve
    packets (in the default configuration)."""
    served = []
    one_pass = SpsScheduler._on_occasion

    def counted(self, flow, node, packet):
        out = one_pass(self, flow, node, packet)
        served.append(out)
        return out

    monkeypatch.setattr(SpsScheduler, "_on_occasion", counted)
    fast, fast_metrics = _tables(sets)
    monkeypatch.setattr(SpsScheduler, "_on_occasion", lambda *a: False)
    slow, slow_metrics = _tables(sets)
    assert fast.keys() == slow.keys()
    for name in fast:
        pd.testing.assert_frame_equal(fast[name], slow[name], check_exact=True)
    assert fast_metrics == slow_metrics
    if not sets:
        assert sum(served) > len(served) // 2 > 0


def test_rearmed_event_keeps_the_order_of_one_timeout_per_period():
    """Callbacks re-armed on one event run in the same order, at the same times, as with a
    new timeout per period, among other events at the same instants (ties are broken by
    creation order in SimPy, which arming reproduces)."""

    def run(rearm: bool) -> list[tuple[int, str]]:
        env = simpy.Environment()
        log: list[tuple[int, str]] = []

        def other(tag: str, period: int):
            while True:
                log.append((int(env.now), tag))
                yield env.timeout(period)

        def periodic(tag: str, start: int, period: int):
            yield env.timeout(start)
            if rearm:
                def fire(ev):
                    log.append((int(env.now), tag))
                    ev.arm(period)
                timer = Rearmed(env, fire)
                log.append((int(env.now), tag))
                timer.arm(period)
            else:
                def fire_t(_ev):
                    log.append((int(env.now), tag))
                    env.timeout(period).callbacks.append(fire_t)
                log.append((int(env.now), tag))
                env.timeout(period).callbacks.append(fire_t)

        env.process(other("x", 50))
        for k, (start, period) in enumerate([(0, 100), (50, 100), (50, 150), (7, 43)]):
            env.process(periodic(f"p{k}", start, period))
        env.process(other("y", 25))
        env.run(until=2000)
        return log

    a, b = run(True), run(False)
    assert a == b and len(a) > 100


def test_call_and_rearmed_schedule_as_timeouts_and_reject_a_negative_delay():
    """:class:`Call` and :meth:`Rearmed.arm` against ``env.timeout``: the same order among
    timeouts at tied instants, and a negative delay refused with Timeout's ValueError,
    nothing scheduled."""

    def run(mine: bool) -> list[tuple[int, str]]:
        env = simpy.Environment()
        log: list[tuple[int, str]] = []

        def cb(tag: str):
            return lambda ev: log.append((int(env.now), tag))

        for k, d in enumerate([5, 0, 5, 3, 0, 5]):
            if mine and k % 2:
                if k % 4 == 1:
                    Call(env, d, cb(f"e{k}"))
                else:
                    Rearmed(env, cb(f"e{k}")).arm(d)
            else:
                env.timeout(d).callbacks.append(cb(f"e{k}"))
        env.run()
        return log

    assert run(True) == run(False) and len(run(True)) == 6
    env = simpy.Environment()
    with pytest.raises(ValueError) as want:
        env.timeout(-1)
    for make_event in (lambda: Call(env, -1, print), lambda: Rearmed(env, print).arm(-1)):
        with pytest.raises(ValueError) as got:
            make_event()
        assert str(got.value) == str(want.value) == "Negative delay -1"
    assert env.peek() == float("inf")  # nothing scheduled


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 6), dst=st.integers(-1, 4),
       traced=st.booleans())
def test_unicast_destination_test_matches_the_numpy_steps(seed, n, dst, traced):
    """:meth:`Reassembly._at_dst` (plain Python over a unicast TB's pairs) against the numpy
    formulation it replaces: ACK iff a pair at the destination was received; the loss cause
    of a traced message is that of the last failed pair at the destination."""
    rng = np.random.default_rng(seed)
    pad = int(rng.integers(0, 3))
    rx = rng.integers(0, 5, n + 2 * pad).astype(np.int64)
    ok = rng.random(n + 2 * pad) < 0.5
    cause = rng.integers(1, 6, n + 2 * pad).astype(np.int8)
    a, b = pad, pad + n

    class Msg:
        dst_idx = dst
        fail_dst = -1

    Msg.traced = traced
    r, o, c = rx[a:b], ok[a:b], cause[a:b]
    at_dst = ~o & (r == dst)
    expect = int(c[at_dst][-1]) if traced and at_dst.any() else -1
    # on the pair arrays and on them as lists (as a block reads them), the same answers
    for pairs in ((rx, ok, cause), (rx.tolist(), ok.tolist(), cause.tolist())):
        msg = Msg()
        got = Reassembly._at_dst(msg, *pairs, a, b)
        assert got == (dst >= 0 and bool(o[r == dst].any()))
        assert msg.fail_dst == expect
        assert type(msg.fail_dst) is int


def test_category_lut_assigns_codes_as_one_lookup_per_name():
    """Known names are looked up without changing the vocabulary; new ones (and values that
    are not strings) get codes in order of first appearance, as :meth:`Table.code_of` one by
    one does (reference: a second table coded name by name)."""
    names = ["beacon", "grant", "zeta", "beacon", 7, "alpha", "zeta", "7"]
    t = TraceSinks("full")["transmissions"]
    ref = TraceSinks("full")["transmissions"]
    assert t.category_lut("msg_type", names[:2]).tolist() == [
        ref.code_of("msg_type", v) for v in names[:2]]
    before = dict(t._vocab["msg_type"])
    t.category_lut("msg_type", ["grant", "beacon"])
    assert t._vocab["msg_type"] == before
    got = t.category_lut("msg_type", names)
    assert got.dtype == np.int16
    assert got.tolist() == [ref.code_of("msg_type", v) for v in names]
    assert t._vocab["msg_type"] == ref._vocab["msg_type"]
