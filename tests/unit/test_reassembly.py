"""The compiled reception pass against the numpy formulation it replaces."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.radio.reassembly_kernels import broadcast_tb, traced_dests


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
@given(seed=st.integers(0, 2**31 - 1), cap=st.integers(1, 20))
def test_traced_dests_matches_the_mask(seed, cap):
    rng = np.random.default_rng(seed)
    dist = np.where(rng.random(cap) < 0.2, np.nan, rng.uniform(0, 600, cap))
    listening = rng.random(cap) < 0.7
    src = int(rng.integers(0, cap))
    sel = (dist <= 300.0) & listening
    sel[src] = False
    assert list(traced_dests(dist, 300.0, listening, src)) == list(sel.nonzero()[0])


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
    before = (len(broadcast_tb.signatures), len(traced_dests.signatures))
    for k in range(4):
        sl.add_node(k, (20.0 * k, 0.0))
    size = int(sl.phy.tb_bytes(int(sl.scenario.phy.broadcast_mcs), sl.phy.n_subch)) + 5
    for k, nbytes in enumerate((100, size)):  # one and two segments
        sl.send(Packet(sl.new_msg_id(), "m", k, BROADCAST, nbytes, 0, 100_000))
    sl.env.run(until=200_000)
    sl.flush_messages()
    frame = sl.sinks["messages"].frame()
    assert len(frame) == 6 and frame.t_delivered_us.notna().any()
    assert (len(broadcast_tb.signatures), len(traced_dests.signatures)) == before
