"""The medium's one-call block path: :func:`physics.resolve_rows` (per-TB indices made in the
kernel from the gathered rows) against :func:`physics.resolve_block` with the indices made by
plain Python, and the gathered rows against the TB attributes the sensing log and the trace
read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import load_scenario
from sgcp_des.radio import physics
from sgcp_des.radio import sensing_database as sdb
from sgcp_des.sim import Simulation

ROOT = Path(__file__).resolve().parents[2]
K = 6
MCS = 4


def _block(seed: int):
    """A random block: rows (with repeated transmitters within a slot), a profile table of
    every (first, count, MCS) with some ids missing, and the rest of resolve_block's inputs."""
    rng = np.random.default_rng(seed)
    cap = int(rng.integers(3, 9))
    alive = np.sort(rng.choice(cap, int(rng.integers(2, cap + 1)), replace=False))
    col = np.full(cap, -1, dtype=np.int64)
    col[alive] = np.arange(alive.size)
    per = rng.integers(1, 5, int(rng.integers(1, 4)))
    tb0 = np.concatenate([[0], np.cumsum(per)]).astype(np.int64)
    n = int(tb0[-1])
    rows = np.zeros((n, physics.N_ROW), dtype=np.int64)
    rows[:, physics.ROW_TX] = rng.choice(alive, n)  # repeats: shared fading rows
    first = rng.integers(0, K, n)
    rows[:, physics.ROW_FIRST] = first
    rows[:, physics.ROW_COUNT] = [int(rng.integers(1, K - f + 1)) for f in first]
    rows[:, physics.ROW_MCS] = rng.integers(0, MCS, n)
    rows[:, physics.ROW_DST] = np.where(rng.random(n) < 0.7, physics.DST_BROADCAST,
                                        rng.choice(alive, n))
    rows[:, physics.ROW_TX_TYPE] = rng.integers(-1, 3, n)
    rows[:, physics.ROW_RX_TYPE] = rng.integers(-1, 3, n)
    lut = np.full((K, K + 1, MCS), -1, dtype=np.int64)
    n_prof = K * (K + 1) * MCS
    lut.reshape(-1)[:] = rng.permutation(n_prof)
    emis = rng.uniform(0, 1e-3, (n_prof, K))
    p_first = np.zeros(n_prof, dtype=np.int64)
    p_count = np.ones(n_prof, dtype=np.int64)
    for f in range(K):
        for c in range(1, K + 1 - f):
            for m in range(MCS):
                p = lut[f, c, m]
                emis[p, f:f + c] = 1.0
                p_first[p], p_count[p] = f, c
    slots = np.sort(rng.choice(10**6, per.size, replace=False)).astype(np.int64)
    node = rng.choice(10**5, cap, replace=False).astype(np.int64)
    rest = (True, rng.integers(0, 2**32, 2).astype(np.uint64), slots, node,
            10 ** rng.uniform(-12, -7, (cap, cap)), rng.uniform(1, 500, (cap, cap)), alive, col,
            rng.random(alive.size) < 0.8)
    prof = (rng.uniform(1, 50, n_prof), emis, p_first, p_count, rng.uniform(1, 3, n_prof),
            10 ** rng.uniform(-0.5, 1.0, n_prof))
    scalars = (False, 1e-10, 1e-9, 1e-11, True, 0.8, 120, False)
    return tb0, rows, lut, rest, prof, scalars


def _indices(tb0, rows, lut):
    """Per TB its fading row (TB order when a slot's transmitters differ, else the rank of
    its transmitter among the slot's), slot position and profile id, by plain Python."""
    n = rows.shape[0]
    fad, si, pid = (np.zeros(n, dtype=np.int64) for _ in range(3))
    for b in range(tb0.size - 1):
        txs = rows[tb0[b]:tb0[b + 1], physics.ROW_TX].tolist()
        for j, t in enumerate(txs):
            i = int(tb0[b]) + j
            si[i] = b
            fad[i] = j if len(set(txs)) == len(txs) else sorted(set(txs)).index(t)
            r = rows[i]
            pid[i] = lut[r[physics.ROW_FIRST], r[physics.ROW_COUNT], r[physics.ROW_MCS]]
    return fad, si, pid


def _outputs(tb0, n, m, cap):
    return (physics.block_outputs(tb0.size - 1, n, m, K, False),
            (np.full(cap * cap, np.nan), np.full(cap * cap, np.nan)))


def _short_highway(level: str) -> Simulation:
    """A 0.3 s highway run (600 m, 60 vehicles per km) at trace level ``level``."""
    return Simulation(load_scenario(ROOT / "scenarios" / "highway.toml", {
        "mobility.road_length_m": 600.0, "mobility.density_per_km": 60.0,
        "sim.duration_s": 0.3, "sim.warmup_s": 0.1, "sim.trace_level": level,
        "sim.progress": False}))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_resolve_rows_is_resolve_block_of_the_rows(seed):
    tb0, rows, lut, rest, prof, scalars = _block(seed)
    n, alive, cap = rows.shape[0], rest[6], rest[4].shape[0]
    fad, si, pid = _indices(tb0, rows, lut)
    out_a, links_a = _outputs(tb0, n, alive.size, cap)
    q_a, d_a = physics.resolve_block(tb0, rows[:, physics.ROW_TX].copy(), pid, fad, *rest,
                                     rows[:, physics.ROW_DST].copy(), *prof, *scalars, *out_a,
                                     *links_a, cap, 0.5, False, 1)
    out_b, links_b = _outputs(tb0, n, alive.size, cap)
    tbx = np.full((3, n), -9, dtype=np.int64)
    q_b, d_b, flags = physics.resolve_rows(tb0, rows, lut, tbx, *rest, *prof, *scalars, *out_b,
                                           *links_b, cap, 0.5, False, 1)
    assert (q_b, d_b) == (q_a, d_a)
    np.testing.assert_array_equal(tbx, np.stack([fad, si, pid]))
    for j, (a, b) in enumerate(zip(out_a, out_b, strict=True)):
        if 4 <= j < 7:  # pair arrays: only the pairs are written (7: the slot bounds, whole)
            a, b = a[..., :q_a], b[..., :q_a]
        np.testing.assert_array_equal(a, b)
    for a, b in zip(links_a, links_b, strict=True):
        np.testing.assert_array_equal(a, b)
    want = (int((rows[:, physics.ROW_TX_TYPE] < 0).any())
            | 2 * int((rows[:, physics.ROW_RX_TYPE] < 0).any()))
    assert flags == want


def test_resolve_rows_stops_at_an_unknown_profile():
    tb0, rows, lut, rest, prof, scalars = _block(7)
    n, alive, cap = rows.shape[0], rest[6], rest[4].shape[0]
    r = rows[-1]
    lut[r[physics.ROW_FIRST], r[physics.ROW_COUNT], r[physics.ROW_MCS]] = -1
    out, links = _outputs(tb0, n, alive.size, cap)
    out[4][:] = -5
    tbx = np.zeros((3, n), dtype=np.int64)
    q, _, _ = physics.resolve_rows(tb0, rows, lut, tbx, *rest, *prof, *scalars, *out, *links,
                                   cap, 0.5, False, 1)
    assert q == -1
    assert tbx[2, -1] == -1
    assert (out[4] == -5).all() and np.isnan(links[0]).all()  # nothing else was done


def test_gathered_rows_are_the_fields_the_log_and_trace_read(monkeypatch):
    """Every recording call of a run gets rows whose first seven columns are the TBs'
    :data:`TB_FIELDS` (what the log reads from the TBs without them) and whose msg_type
    codes are the trace tables' codes of the TBs' types (or -1)."""
    seen = []
    orig = sdb.SensingDatabase.record_batch

    def record_batch(self, slots, tbs, tb_slot, cols, rsrp, sci_ok, rssi, rssi_linear=False,
                     fields=None):
        assert fields is not None and fields.shape == (len(tbs), physics.N_ROW)
        ref = np.array([sdb._TB_FIELDS(t) for t in tbs], dtype=np.int64)
        np.testing.assert_array_equal(fields[:, :7], ref)
        seen.append([(t.packet.msg_type, int(f[physics.ROW_TX_TYPE]),
                      int(f[physics.ROW_RX_TYPE]), int(f[physics.ROW_MCS]), t.mcs)
                     for t, f in zip(tbs, fields, strict=True)])
        return orig(self, slots, tbs, tb_slot, cols, rsrp, sci_ok, rssi, rssi_linear, fields)

    monkeypatch.setattr(sdb.SensingDatabase, "record_batch", record_batch)
    sim = _short_highway("full")
    try:
        sim.run()
        voc = [sim.sinks[t].vocabulary("msg_type") for t in ("transmissions", "receptions")]
    finally:
        sim.close()
    assert seen
    for call in seen:
        for msg_type, tcode, rcode, mcs, want_mcs in call:
            assert mcs == want_mcs
            assert tcode in (-1, voc[0].get(msg_type)) and rcode in (-1, voc[1].get(msg_type))
    assert any(t >= 0 for call in seen for _, t, _, _, _ in call)


def test_gathered_slots_and_bounds_are_the_blocks(monkeypatch):
    """Every gather of a run (one-slot blocks and blocks of several slots): ``slots`` the
    block's slots, ``tb0`` the cumulative TB counts, ``tbs`` the slots' TBs in order, one row
    per TB (its slot in the slot column), C-contiguous int64 arrays of those shapes."""
    from sgcp_des.radio import medium

    seen = []
    orig = medium.Medium._gather

    def gather(self, block):
        blk = orig(self, block)
        seen.append(len(block))
        want_tbs = [t for _, tbs in block for t in tbs]
        assert blk.tbs == want_tbs
        np.testing.assert_array_equal(blk.slots, [s for s, _ in block])
        np.testing.assert_array_equal(blk.tb0, np.cumsum([0] + [len(t) for _, t in block]))
        for a in (blk.slots, blk.tb0, blk.rows):
            assert a.dtype == np.int64 and a.flags.c_contiguous
        assert blk.slots.shape == (len(block),) and blk.tb0.shape == (len(block) + 1,)
        assert blk.rows.shape == (len(want_tbs), physics.N_ROW)
        np.testing.assert_array_equal(blk.rows[:, physics.ROW_SLOT], [t.slot for t in want_tbs])
        return blk

    monkeypatch.setattr(medium.Medium, "_gather", gather)
    sim = _short_highway("messages")
    try:
        sim.run()
    finally:
        sim.close()
    assert 1 in seen and max(seen) > 1  # both branches ran


def _reference_row(tb, radio_of_node: dict, tx_types: dict, rx_types: dict) -> list[int]:
    """The gather's row of one TB, column by column by name (physics.ROW_*)."""
    from sgcp_des.radio.types import BROADCAST

    row = [0] * physics.N_ROW
    p = tb.packet
    row[physics.ROW_TX] = tb.tx
    row[physics.ROW_FIRST] = tb.subch_first
    row[physics.ROW_COUNT] = tb.subch_count
    row[physics.ROW_PRIO] = p.priority
    row[physics.ROW_SLOT] = tb.slot
    row[physics.ROW_RRI] = tb.rri_slots
    row[physics.ROW_RESERVED] = int(tb.reserved_next)
    row[physics.ROW_MCS] = tb.mcs
    row[physics.ROW_DST] = (physics.DST_BROADCAST if p.dst == BROADCAST
                            else radio_of_node.get(p.dst, -1))
    row[physics.ROW_MSG] = p.msg_id
    row[physics.ROW_BYTES] = tb.tb_bytes
    row[physics.ROW_RETX] = tb.retx
    row[physics.ROW_TX_TYPE] = tx_types.get(p.msg_type, -1)
    row[physics.ROW_RX_TYPE] = rx_types.get(p.msg_type, -1)
    return row


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), sizes=st.lists(st.integers(1, 6), min_size=1,
                                                         max_size=4))
def test_gather_rows_are_the_tbs_fields_by_name(seed, sizes):
    """The gather's rows of random TBs (broadcast, unicast to a node with a radio and to
    one without, types coded in one table, both or neither; one slot and several) are each
    TB's fields put column by column, ``tb0`` / ``slots`` the block's."""
    from types import SimpleNamespace

    from sgcp_des.radio.medium import Medium
    from sgcp_des.radio.types import BROADCAST, TB, Packet

    rng = np.random.default_rng(seed)
    types = ["beacon", "point_cloud", "grant", "cpm"]
    radio_of_node = {10: 3, 11: 0, 12: 7}
    tx_types, rx_types = {"beacon": 0, "grant": 2, "cpm": 1}, {"beacon": 1, "point_cloud": 0}
    fake = SimpleNamespace(registry=SimpleNamespace(radio_of_node=radio_of_node),
                           _tx_types=tx_types, _rx_types=rx_types)
    block, k = [], 0
    for b, n in enumerate(sizes):
        tbs = []
        for _ in range(n):
            dst = [BROADCAST, 10, 12, 99][int(rng.integers(4))]
            p = Packet(msg_id=k, msg_type=types[int(rng.integers(4))], src=1, dst=dst,
                       size_bytes=100, t_created_us=0, deadline_us=10,
                       priority=int(rng.integers(1, 9)))
            tbs.append(TB(tx=int(rng.integers(8)), slot=100 + 3 * b,
                          subch_first=int(rng.integers(10)), subch_count=int(rng.integers(1, 4)),
                          mcs=int(rng.integers(28)), tb_bytes=int(rng.integers(1, 9000)),
                          packet=p, retx=int(rng.integers(3)),
                          rri_slots=int(rng.choice([0, 100, 200])),
                          reserved_next=bool(rng.random() < 0.5)))
            k += 1
        block.append((100 + 3 * b, tbs))
    blk = Medium._gather(fake, block)
    want = [_reference_row(t, radio_of_node, tx_types, rx_types) for _, tbs in block
            for t in tbs]
    assert blk.rows.dtype == np.int64 and blk.rows.flags.c_contiguous
    np.testing.assert_array_equal(blk.rows, np.array(want, dtype=np.int64))
    np.testing.assert_array_equal(blk.slots, [s for s, _ in block])
    np.testing.assert_array_equal(blk.tb0, np.cumsum([0] + sizes))
    assert blk.tbs == [t for _, tbs in block for t in tbs]
    assert blk.tbx.shape == (3, k)
    # each slot alone (the one-slot path), out of order: its own tb0 and rows
    for slot, tbs in reversed(block):
        one = Medium._gather(fake, [(slot, tbs)])
        np.testing.assert_array_equal(one.tb0, [0, len(tbs)])
        assert one.tb0.dtype == np.int64 and one.tb0.flags.writeable
        np.testing.assert_array_equal(one.slots, [slot])
        np.testing.assert_array_equal(
            one.rows, np.array([_reference_row(t, radio_of_node, tx_types, rx_types)
                                for t in tbs], dtype=np.int64))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(pytest.main([__file__, "-q"]))
