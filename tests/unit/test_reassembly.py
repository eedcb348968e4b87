"""The compiled reception pass against the numpy formulation it replaces."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.radio.reassembly_kernels import broadcast_tb, take_rows


def _reference(t_del, got, seg, fail, rx, ok, cause, t_end):
    """The per-TB numpy steps (loss causes, then deliveries) of the MAC before the kernel."""
    bad = ~ok
    if fail is not None and bad.any():
        fail[rx[bad]] = cause[bad]
    r_ok = rx[ok]
    if r_ok.size == 0:
        return r_ok
    if got is None:
        new = r_ok[np.isnan(t_del[r_ok])]
    else:
        got[seg, r_ok] = True
        new = r_ok[np.isnan(t_del[r_ok]) & got[:, r_ok].all(axis=0)]
    t_del[new] = t_end
    return new


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cap=st.integers(1, 12), n_seg=st.integers(1, 3),
       n_tb=st.integers(1, 6), traced=st.booleans())
def test_broadcast_tb_matches_the_numpy_steps(seed, cap, n_seg, n_tb, traced):
    rng = np.random.default_rng(seed)
    t_a, t_b = np.full(cap, np.nan), np.full(cap, np.nan)
    f_a, f_b = np.full(cap, -1, np.int16), np.full(cap, -1, np.int16)
    g_a = np.zeros((n_seg, cap), bool) if n_seg > 1 else None
    g_b = np.zeros((n_seg, cap), bool) if n_seg > 1 else np.zeros((0, 0), bool)
    scratch = np.zeros(cap, np.int64)
    for k in range(n_tb):  # TBs of the packet (segments, blind copies) in slot order
        seg = int(rng.integers(0, n_seg))
        rx = rng.permutation(cap)[:int(rng.integers(0, cap + 1))].astype(np.int64)
        ok = rng.random(rx.size) < 0.6
        cause = rng.integers(1, 6, rx.size).astype(np.int8)
        t_end = 1000.0 * (k + 1)
        new = _reference(t_a, g_a, seg, f_a if traced else None, rx, ok, cause, t_end)
        n = broadcast_tb(t_b, g_b, seg, f_b if traced else np.zeros(0, np.int16), traced,
                         rx, ok, cause, t_end, scratch)
        assert list(scratch[:n]) == list(new)
        np.testing.assert_array_equal(t_a, t_b)
        np.testing.assert_array_equal(f_a, f_b)
        if g_a is not None:
            np.testing.assert_array_equal(g_a, g_b)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cap=st.integers(1, 20), pos=st.integers(0, 5))
def test_take_rows_gathers_the_destinations_in_radio_order_and_resets(seed, cap, pos):
    rng = np.random.default_rng(seed)
    t = np.where(rng.random(cap) < 0.5, rng.uniform(0, 1e6, cap), np.nan)
    fail = rng.integers(-1, 5, cap).astype(np.int16)
    dests = rng.random(cap) < 0.6
    node_of = rng.permutation(100)[:cap].astype(np.int64)
    out_d, out_t = np.full(pos + cap, -7, np.int64), np.full(pos + cap, -7.0)
    out_f = np.full(pos + cap, -7, np.int16)
    ref = np.flatnonzero(dests)  # the numpy formulation: fancy indexing by the radios
    ref_d, ref_t, ref_f = node_of[ref], t[ref], fail[ref]
    k = take_rows(t, fail, dests, node_of, out_d, out_t, out_f, pos)
    assert k == ref.size
    assert list(out_d[pos:pos + k]) == list(ref_d) and list(out_f[pos:pos + k]) == list(ref_f)
    np.testing.assert_array_equal(out_t[pos:pos + k], ref_t)
    assert (out_d[:pos] == -7).all() and (out_d[pos + k:] == -7).all()
    assert np.isnan(t).all() and (fail == -1).all()


def _sidelink(**cfg):
    import simpy

    from sgcp_des.config import scenario_from_dict
    from sgcp_des.radio import Sidelink
    from sgcp_des.rng import RngStreams
    from sgcp_des.trace import TraceSinks

    return Sidelink(simpy.Environment(), scenario_from_dict(cfg), RngStreams(2), TraceSinks())


def test_traced_destinations_follow_positions_and_listening():
    """A broadcast's rows are the listening nodes within the reporting range of the source
    when its first TB was booked (brute force over the nodes), across moves and listening
    changes between messages."""
    from sgcp_des.radio import BROADCAST, Packet

    sl = _sidelink(sim={"report_range_m": 100.0})
    xs = [0.0, 50.0, 90.0, 150.0, 260.0]
    for k, x in enumerate(xs):
        sl.add_node(k, (x, 0.0))
    expect = []

    def send_and_expect(t_us):
        if t_us:
            sl.env.run(until=t_us)
        pkt = Packet(sl.new_msg_id(), "m", 0, BROADCAST, 100, t_us, t_us + 100_000)
        sl.send(pkt)
        listening = [k for k in sl.node_ids() if sl._ctx.nodes[k].listening]
        pos = {k: sl.gains.positions[sl.radio_of(k)] for k in sl.node_ids()}
        expect.extend((pkt.msg_id, k) for k in listening if k != 0
                      and np.hypot(*(pos[k] - pos[0])) <= 100.0)

    send_and_expect(0)
    sl.update_positions(np.array([0, 3]), np.array([[120.0, 0.0], [200.0, 0.0]]))
    send_and_expect(200_000)
    sl.set_listening(3, False)
    send_and_expect(400_000)
    sl.env.run(until=600_000)
    sl.flush_messages()
    frame = sl.sinks["messages"].frame()
    assert sorted(zip(frame.msg_id, frame.dst, strict=True)) == sorted(expect)


def test_reception_kernels_are_loaded_at_setup_for_the_run_types():
    """The kernels are compiled (or loaded) when the sidelink is built, for the argument
    types of a run: a run with traced broadcasts adds no signature."""
    import simpy

    from sgcp_des.config import scenario_from_dict
    from sgcp_des.radio import BROADCAST, Packet, Sidelink
    from sgcp_des.rng import RngStreams
    from sgcp_des.trace import TraceSinks

    sl = Sidelink(simpy.Environment(), scenario_from_dict({}), RngStreams(2), TraceSinks())
    if not hasattr(broadcast_tb, "signatures"):
        return  # NUMBA_DISABLE_JIT=1: nothing is compiled
    before = (len(broadcast_tb.signatures), len(take_rows.signatures))
    for k in range(4):
        sl.add_node(k, (20.0 * k, 0.0))
    size = int(sl.phy.tb_bytes(int(sl.scenario.phy.broadcast_mcs), sl.phy.n_subch)) + 5
    for k, nbytes in enumerate((100, size)):  # one and two segments
        sl.send(Packet(sl.new_msg_id(), "m", k, BROADCAST, nbytes, 0, 100_000))
    sl.env.run(until=200_000)
    sl.flush_messages()
    frame = sl.sinks["messages"].frame()
    assert len(frame) == 6 and frame.t_delivered_us.notna().any()
    assert (len(broadcast_tb.signatures), len(take_rows.signatures)) == before
