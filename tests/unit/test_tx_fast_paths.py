"""The transmit side's shortcuts against what they shortcut (same values, bit for bit): the
occasion list of a reservation, the selection's one-call view of the sensing database, the
granted resources' TB path, and the invariant that lets a grant of broadcasts skip the HARQ
scan. (The SB-SPS one-pass case is checked against the general path, table by table, in
``test_mac_fast_paths.py``.)"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.radio import BROADCAST
from sgcp_des.radio.harq import Harq
from sgcp_des.radio.mode2 import SpsState
from tests.unit.test_mac import make, pkt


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


def _one_tb(use_put: bool, unicast: bool, seg: int, retx: int):
    """One TB of a two-segment message put on the air by ``TxPath.put`` or
    ``TxPath.submit_tb``: the medium's TB fields and the message and node bookkeeping."""
    env, sl, _ = make()
    node = sl._ctx.nodes[1]
    packet = pkt(sl, 1, 2 if unicast else BROADCAST, 900)
    msg = sl._intake.new_msg(node, packet, 5, unicast, sl.radio_of(2) if unicast else -1,
                             (600, 300))
    if use_put:
        sl._tx.put(msg, 7, 1, 3, seg, retx)
    else:
        sl._tx.submit_tb(msg, np.int64(7), np.int64(1), np.int64(3), seg, retx)
    env.run(until=9 * sl.slot_us)
    (tb,) = sl.medium.sent
    fields = {k: getattr(tb, k) for k in tb.__slots__ if k not in ("packet", "tb_id")}
    return (fields, msg.outstanding, list(msg.sent), msg.first_tx_done, sl.stats["tbs"],
            {k: type(v) for k, v in fields.items()})


@settings(max_examples=20, deadline=None)
@given(unicast=st.booleans(), seg=st.integers(0, 1), retx=st.integers(0, 2))
def test_put_is_submit_tb(unicast, seg, retx) -> None:
    assert _one_tb(True, unicast, seg, retx) == _one_tb(False, unicast, seg, retx)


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
