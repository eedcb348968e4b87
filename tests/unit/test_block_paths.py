"""The block-at-once paths of the radio stack against their slot-by-slot / numpy references:
the compiled block reassembly (:func:`block_broadcasts` vs the one-TB kernels slot by slot),
the trace row kernels (vs numpy masks and gathers), the trace column buffer (vs one extend
per block, spills included), and a whole run with ``on_block`` vs ``on_slot`` per slot."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import load_scenario
from sgcp_des.radio import mac as mac_module
from sgcp_des.radio import medium as medium_module
from sgcp_des.radio import physics, reassembly, trace_kernels
from sgcp_des.radio.reassembly_kernels import (
    FINAL,
    TRACED,
    block_broadcasts,
    broadcast_tb,
    take_rows,
)
from sgcp_des.sim import Simulation
from sgcp_des.trace import ColumnBuffer, Table, TransmissionRecord

ROOT = Path(__file__).resolve().parents[2]


def _random_block(rng: np.random.Generator, n_slots: int, width: int, p_traced: float = 0.7):
    """A block of single-segment broadcast TBs: per slot 1-4 TBs, each with the pairs of a
    random subset of receivers (TB-major), distinct pool rows, random flags (``p_traced``:
    the share of traced messages)."""
    tb0 = [0]
    pair_tb, rx = [], []
    for _ in range(n_slots):
        k = int(rng.integers(1, 5))
        for i in range(tb0[-1], tb0[-1] + k):
            r = np.flatnonzero(rng.random(width) < 0.6)
            pair_tb += [i] * r.size
            rx += r.tolist()
        tb0.append(tb0[-1] + k)
    n = tb0[-1]
    per_tb = np.zeros((3, n), dtype=np.int64)
    per_tb[0] = rng.permutation(n)
    per_tb[1] = np.where(rng.random(n) < p_traced, TRACED, 0) | np.where(rng.random(n) < 0.6,
                                                                    FINAL, 0)
    # one message's TBs in two slots of the block (a blind copy): the later TB takes the
    # earlier one's row and flags, and only the later one can be final
    si = np.searchsorted(np.array(tb0), np.arange(n), side="right") - 1
    for i in range(n):
        later = np.flatnonzero(si > si[i])
        if later.size and rng.random() < 0.15:
            j = int(rng.choice(later))
            per_tb[0, j] = per_tb[0, i]
            per_tb[1, j] = per_tb[1, i] | (per_tb[1, j] & FINAL)
            per_tb[1, i] &= ~FINAL
    gone = rng.random(n) < 0.1  # TBs of messages already final: ignored, never final
    per_tb[0][gone] = -1
    per_tb[1][gone] &= ~FINAL
    p = len(rx)
    return (np.array(tb0), per_tb, np.array(pair_tb, dtype=np.int64),
            np.array(rx, dtype=np.int64), rng.random(p) < 0.5,
            rng.integers(1, 6, p).astype(np.int8))


def _pools(rng: np.random.Generator, n: int, width: int, traced: np.ndarray):
    """Pool rows as earlier TBs left them: some delivery times; loss causes and traced
    destinations in the rows ``traced`` only (as the MAC keeps them: an untraced message's
    row has neither)."""
    t = np.where(rng.random((n, width)) < 0.3, rng.uniform(0, 1e5, (n, width)), np.nan)
    f = np.full((n, width), -1, dtype=np.int16)
    d = np.zeros((n, width), dtype=bool)
    f[traced] = np.where(rng.random((traced.size, width)) < 0.3,
                         rng.integers(0, 6, (traced.size, width)), -1)
    d[traced] = rng.random((traced.size, width)) < 0.5
    return t, f, d


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_slots=st.integers(1, 6), width=st.integers(1, 9),
       p_traced=st.sampled_from([0.0, 0.7, 1.0]), shuffled=st.booleans())
def test_block_broadcasts_is_the_per_tb_path_slot_by_slot(seed, n_slots, width, p_traced,
                                                          shuffled):
    """``shuffled``: each slot's pairs out of TB order (a slot's own outcome may list them
    so); ``p_traced`` 0: a summary run's (or a warm-up's) blocks, no message traced."""
    rng = np.random.default_rng(seed)
    tb0, per_tb, pair_tb, rx, ok, cause = _random_block(rng, n_slots, width, p_traced)
    slots = np.sort(rng.choice(1000, n_slots, replace=False)).astype(np.int64)
    slot_us = 500
    n = int(tb0[-1])
    node_of = rng.permutation(50)[:width].astype(np.int64)
    bounds = np.searchsorted(pair_tb, tb0).astype(np.int64)
    if shuffled:
        order = np.concatenate([bounds[b] + rng.permutation(bounds[b + 1] - bounds[b])
                                for b in range(n_slots)]).astype(np.int64)
        pair_tb, rx, ok, cause = pair_tb[order], rx[order], ok[order], cause[order]
    traced_rows = np.unique(per_tb[0][(per_tb[0] >= 0) & ((per_tb[1] & TRACED) > 0)])
    pools_a = _pools(np.random.default_rng(seed + 1), n, width, traced_rows)
    pools_b = tuple(a.copy() for a in pools_a)
    out_a = (np.zeros(n * width, dtype=np.int64), np.zeros(n * width),
             np.zeros(n * width, dtype=np.int16))
    out_b = tuple(a.copy() for a in out_a)
    per_a, per_b = per_tb.copy(), per_tb.copy()
    # pool rows waiting for their traced destinations: rows of a (source x radio) matrix
    # narrower than the pool, copied first (a row may wait twice: the later copy wins)
    # (only traced messages wait for destinations)
    dests = rng.random((4, max(width - 1, 1))) < 0.5
    k_todo = int(rng.integers(0, 2 * n + 1)) if traced_rows.size else 0
    todo = np.zeros((2, k_todo + 3), dtype=np.int64)
    todo[0, :k_todo] = rng.choice(traced_rows, k_todo) if k_todo else 0
    todo[1, :k_todo] = rng.integers(0, 4, k_todo)
    todo[:, k_todo:] = -7  # beyond the count: never read
    k_a = block_broadcasts(slots, slot_us, tb0, bounds, pair_tb, rx, ok, cause, per_a,
                           *pools_a, node_of, *out_a, 0, dests, todo, k_todo)
    # reference: the destinations copied row by row; then slot by slot, each TB's pairs by
    # the one-TB kernel, then the finals' rows
    t_b, f_b, d_b = pools_b
    for q in range(k_todo):
        d_b[todo[0, q], :dests.shape[1]] = dests[todo[1, q]]
    no_got = np.zeros((0, 0), dtype=bool)
    k_b = 0
    for b in range(n_slots):
        a, z = tb0[b], tb0[b + 1]
        for i in range(a, z):
            sel = pair_tb == i
            row = per_b[0, i]
            if row >= 0:
                broadcast_tb(t_b[row], no_got, 0, f_b[row], bool(per_b[1, i] & TRACED),
                             rx[sel], ok[sel], cause[sel], float((slots[b] + 1) * slot_us),
                             np.zeros(max(int(sel.sum()), 1), dtype=np.int64))
        for i in range(a, z):
            per_b[2, i] = 0
            if per_b[1, i] & FINAL:
                row = per_b[0, i]
                c = take_rows(t_b[row], f_b[row], d_b[row], node_of, *out_b, k_b)
                per_b[2, i] = c
                k_b += c
    assert k_a == k_b
    np.testing.assert_array_equal(per_a, per_b)
    for x, y in zip(pools_a + out_a, pools_b + out_b, strict=True):
        np.testing.assert_array_equal(x, y)


def _tx_reference(slots, si, f, node_of, codes, slot_us, warm_us):
    keep = (slots[si] + 1) * slot_us >= warm_us
    return {"t_us": (slots[si] * slot_us)[keep], "slot": slots[si][keep],
            "tx": node_of[f[0]][keep], "msg_id": f[5][keep], "msg_type": codes[keep],
            "subch_first": f[1][keep], "subch_count": f[2][keep], "tb_bytes": f[6][keep],
            "mcs": f[3][keep], "retx": f[7][keep]}


def _medium_rows(f, codes, rng):
    """The medium's per-TB rows (physics.ROW_TX ...) of the fields ``f`` (rows: tx, first,
    count, MCS, destination, msg_id, bytes, retx) with ``codes`` in both msg_type columns;
    the columns the trace does not read random."""
    n = f.shape[1]
    rows = rng.integers(-5, 50, (n, physics.N_ROW)).astype(np.int64)
    for j, col in enumerate((physics.ROW_TX, physics.ROW_FIRST, physics.ROW_COUNT,
                             physics.ROW_MCS, physics.ROW_DST, physics.ROW_MSG,
                             physics.ROW_BYTES, physics.ROW_RETX)):
        rows[:, col] = f[j]
    rows[:, physics.ROW_TX_TYPE] = codes
    rows[:, physics.ROW_RX_TYPE] = codes
    return rows


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30), every=st.booleans())
def test_trace_row_kernels_match_numpy(seed, n, every):
    rng = np.random.default_rng(seed)
    n_slots = int(rng.integers(1, 5))
    slots = np.sort(rng.choice(100, n_slots, replace=False)).astype(np.int64)
    si = np.sort(rng.integers(0, n_slots, n)).astype(np.int64)
    f = rng.integers(0, 20, (8, n)).astype(np.int64)
    node_of = rng.integers(100, 200, 20).astype(np.int64)
    codes = rng.integers(0, 5, n).astype(np.int16)
    slot_us, warm_us = 500, 0 if every else int(rng.integers(0, 50_000))
    buf = {c: np.zeros(n, dtype=d) for c, d in (
        ("t_us", np.int64), ("slot", np.int32), ("tx", np.int32), ("msg_id", np.int64),
        ("msg_type", np.int16), ("subch_first", np.int16), ("subch_count", np.int16),
        ("tb_bytes", np.int64), ("mcs", np.int16), ("retx", np.int16))}
    rows = _medium_rows(f, codes, rng)
    ref = _tx_reference(slots, si, f, node_of, codes, slot_us, warm_us)
    other = rows.copy()  # codes given: the rows' own columns are not read
    other[:, physics.ROW_TX_TYPE] = other[:, physics.ROW_RX_TYPE] = -7
    # the codes given, or (an empty array) read from the rows' own column
    variants = ((codes, other), (np.zeros(0, dtype=np.int16), rows))
    for codes_in, rows in variants:
        buf = {c: np.zeros(n, dtype=a.dtype) for c, a in buf.items()}
        k = trace_kernels.tx_rows(slots, si, rows, node_of, codes_in, slot_us, warm_us, every,
                                  *buf.values(), 0)
        assert k == ref["t_us"].size
        for c, v in ref.items():
            np.testing.assert_array_equal(buf[c][:k], v.astype(buf[c].dtype))
    # receptions: random pairs, a reporting range and the warm-up
    p = int(rng.integers(0, 60))
    pi = np.sort(rng.integers(0, n, p)).astype(np.int64)
    prx = rng.integers(0, 20, p).astype(np.int64)
    dist = rng.uniform(0, 1000, p)
    sinr = rng.normal(0, 10, p)
    ok = rng.random(p) < 0.5
    cause = rng.integers(0, 6, p).astype(np.int8)
    lut = rng.permutation(6).astype(np.int16)
    range_m = 1e9 if every else 500.0
    out = {c: np.zeros(p, dtype=d) for c, d in (
        ("t_us", np.int64), ("slot", np.int32), ("tx", np.int32), ("rx", np.int32),
        ("msg_id", np.int64), ("msg_type", np.int16), ("distance_m", np.float32),
        ("sinr_db", np.float32), ("delivered", np.bool_), ("cause", np.int16))}
    s = slots[si[pi]]
    keep = (dist <= range_m) & ((s + 1) * slot_us >= warm_us)
    ref = {"t_us": (s + 1) * slot_us, "slot": s, "tx": node_of[f[0][pi]],
           "rx": node_of[prx], "msg_id": f[5][pi], "msg_type": codes[pi],
           "distance_m": dist, "sinr_db": sinr, "delivered": ok, "cause": lut[cause]}
    for codes_in, rows in variants:
        out = {c: np.zeros(p, dtype=a.dtype) for c, a in out.items()}
        k = trace_kernels.rx_rows(pi, si, slots, rows, node_of, codes_in, lut, prx, dist, sinr,
                                  ok, cause, slot_us, warm_us, range_m, every, *out.values(), 0)
        assert k == int(keep.sum())
        for c, v in ref.items():
            np.testing.assert_array_equal(out[c][:k], v[keep].astype(out[c].dtype))


def _blocks(seed: int, count: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(0, 40))
        yield {"t_us": rng.integers(0, 10**6, n), "slot": rng.integers(0, 1000, n),
               "tx": rng.integers(0, 99, n), "msg_id": rng.integers(0, 10**5, n),
               "msg_type": rng.integers(0, 3, n).astype(np.int16),
               "subch_first": rng.integers(0, 9, n), "subch_count": rng.integers(1, 9, n),
               "tb_bytes": rng.integers(1, 999, n), "mcs": rng.integers(0, 28, n),
               "retx": rng.integers(0, 3, n)}


@pytest.mark.parametrize("rows", [7, 1 << 16])
def test_column_buffer_writes_what_extends_write(tmp_path, rows):
    """Same rows, same order, same spills (row groups) as one extend per block; a read in
    between sees every row committed."""
    direct = Table("transmissions", TransmissionRecord, True, 100, lambda: tmp_path / "a")
    held = Table("transmissions", TransmissionRecord, True, 100, lambda: tmp_path / "b")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    buf = ColumnBuffer(held, rows=rows)
    for i, cols in enumerate(_blocks(3, 60)):
        direct.extend(**cols)
        n = cols["t_us"].size
        pos = buf.reserve(n)
        for c, v in cols.items():
            buf.cols[c][pos:pos + n] = v
        buf.commit(n)
        if i == 30:  # a read mid-run
            assert held.frame().equals(direct.frame())
    assert direct.spilled and held.spilled
    sizes = [[len(next(iter(ch.values()))) for ch in t.iter_columns(["t_us"])]
             for t in (direct, held)]
    assert sizes[0] == sizes[1]
    assert held.frame().equals(direct.frame())
    assert held.count == direct.count


def _run_frames(sets: dict) -> dict:
    sim = Simulation(load_scenario(ROOT / "scenarios" / "highway.toml",
                                   dict(sets, **{"sim.progress": False, "sim.seed": 3})))
    try:
        sim.run()
        return sim.sinks.frames()
    finally:
        sim.close()


def test_run_with_block_listener_equals_slot_listener(monkeypatch):
    """A run where the MAC takes every resolved block at once gives the tables of one where
    it takes the slots one by one (``on_slot`` per slot: the medium's fallback), whose trace
    buffers are so small that they grow inside blocks and are written every few rows."""
    sets = {"mobility.road_length_m": 600.0, "mobility.density_per_km": 100.0,
            "sim.duration_s": 0.6, "sim.warmup_s": 0.2, "sim.trace_level": "full",
            "mac.blind_retx": 1}
    block = _run_frames(sets)
    monkeypatch.delattr(mac_module.Sidelink, "on_block")
    monkeypatch.setattr(medium_module, "TRACE_BUFFER_ROWS", 5)
    slot = _run_frames(sets)
    assert block.keys() == slot.keys()
    for name in block:
        assert block[name].equals(slot[name]), name
    assert len(block["messages"]) > 0 and len(block["receptions"]) > 0


def test_callback_run_with_block_listener_equals_slot_listener(monkeypatch):
    """With receive callbacks (the SGCP stack: unicast HARQ, urgent slots, so blocks of one
    slot taken by :meth:`Reassembly.on_block`'s general path on the block's arrays) a run
    gives the tables and metrics of one where the MAC takes the slots one by one
    (``on_slot`` per slot, its own bounds and arrays)."""
    from tests.perf.test_reference_hashes import CASES, run_hashes

    seen = []
    orig = reassembly.Reassembly.on_block

    def on_block(self, block):
        seen.append((int(block.slots.size), bool(self.receivers)))
        return orig(self, block)

    monkeypatch.setattr(reassembly.Reassembly, "on_block", on_block)
    block = run_hashes(*CASES["sgcp-intersection"])
    assert (1, True) in seen  # one-slot blocks with callbacks ran
    monkeypatch.delattr(mac_module.Sidelink, "on_block")
    n_block = len(seen)
    slot = run_hashes(*CASES["sgcp-intersection"])
    assert len(seen) == n_block  # (on_block not called)
    assert slot == block


def test_untraced_pool_rows_hold_no_causes_or_destinations(monkeypatch):
    """What :func:`block_broadcasts` relies on to skip an untraced message's final TB: in a
    run with a warm-up (untraced messages, then traced ones), whenever the pass runs, the
    pool row of every untraced TB holds no loss cause and no traced destination and does not
    wait for destinations."""
    real = reassembly.block_broadcasts
    seen = {"untraced": 0, "untraced_finals": 0, "traced_finals": 0}

    def checked(*args):
        tb0, per_tb, f_pool, d_pool, todo, n_todo = (args[2], args[8], args[10], args[11],
                                                     args[18], args[19])
        n = int(tb0[-1])
        rows, flags = per_tb[0, :n], per_tb[1, :n]
        live = rows >= 0
        untraced = rows[live & ((flags & TRACED) == 0)]
        assert (f_pool[untraced] == -1).all()
        assert not d_pool[untraced].any()
        assert not np.isin(todo[0, :n_todo], untraced).any()
        final = flags[live] & (TRACED | FINAL)
        seen["untraced"] += int((final == 0).sum())
        seen["untraced_finals"] += int((final == FINAL).sum())
        seen["traced_finals"] += int((final == (TRACED | FINAL)).sum())
        return real(*args)

    monkeypatch.setattr(reassembly, "block_broadcasts", checked)
    frames = _run_frames({"mobility.road_length_m": 600.0, "mobility.density_per_km": 100.0,
                          "sim.duration_s": 0.6, "sim.warmup_s": 0.2,
                          "sim.trace_level": "full", "mac.blind_retx": 1})
    assert min(seen.values()) > 0  # (blind copies: untraced TBs that are not final)
    assert len(frames["messages"]) > 0


def test_block_kernels_compile_at_setup():
    """The block kernels are loaded for the run's argument types while the world is built."""
    from sgcp_des.radio import reassembly_kernels

    kernels = (reassembly_kernels.block_broadcasts, trace_kernels.tx_rows,
               trace_kernels.rx_rows)
    sim = Simulation(load_scenario(ROOT / "scenarios" / "highway.toml", {
        "mobility.road_length_m": 600.0, "mobility.density_per_km": 100.0,
        "sim.duration_s": 0.4, "sim.warmup_s": 0.1, "sim.trace_level": "full",
        "sim.progress": False}))
    if not hasattr(trace_kernels.tx_rows, "signatures"):
        sim.close()
        pytest.skip("NUMBA_DISABLE_JIT=1: nothing is compiled")
    before = [len(k.signatures) for k in kernels]
    sim.run()
    sim.close()
    assert min(before) >= 1
    assert [len(k.signatures) for k in kernels] == before


def _mac_world(seed: int, width: int):
    """A reassembly over stand-ins for the MAC's context and gains (``width`` radios, some
    not listening, random distances with unknown ones) and random blocks of single-segment
    broadcast TBs, with each TB's message booked (:meth:`Reassembly.ensure_dests`): traced
    and untraced messages, blind copies (two TBs of one message, in one slot or two, or one
    in a later block), messages that stay open (``more``) and TBs of messages already gone.
    Built the same for the same arguments."""
    from types import SimpleNamespace

    from sgcp_des.radio.message_rows import MessageRows
    from sgcp_des.radio.types import TB, BlockOutcome, Packet
    from sgcp_des.radio.ue_mac import MacMessage, UeMac

    rng = np.random.default_rng(seed)
    nodes = {i: UeMac(node_id=100 + i, idx=i, rng=np.random.default_rng(0),
                      listening=bool(rng.random() < 0.8)) for i in range(width)}
    dist = rng.uniform(0.0, 400.0, (width, width))
    dist[rng.random((width, width)) < 0.1] = np.nan
    ctx = SimpleNamespace(msgs={}, node_of_idx={n.idx: n for n in nodes.values()},
                          slot_us=500, nodes={n.node_id: n for n in nodes.values()},
                          registry=SimpleNamespace(node_arr=np.arange(width) + 100),
                          report_range=250.0, stats={})

    class _Table:
        enabled = False

        def add_pending(self, write):
            pass

    gains: Any = SimpleNamespace(capacity=width, distance_m=dist)
    rx = reassembly.Reassembly(cast(Any, ctx), gains, MessageRows(_Table()),
                               lambda msg, tb: None)
    blocks: list[BlockOutcome] = []
    held: list[MacMessage] = []  # blind copies of a message for a later TB
    slot, mid = 10, 0
    for _ in range(int(rng.integers(2, 6))):
        tbs, tb0, bounds, pair_tb, tb_index, rxs = [], [0], [0], [], [], []
        slots = []
        for _ in range(int(rng.integers(1, 5))):
            slot += int(rng.integers(1, 4))
            slots.append(slot)
            for _ in range(int(rng.integers(1, 4))):
                if held and rng.random() < 0.3:
                    msg = held.pop()  # (its TB counted when it was held)
                else:
                    node = nodes[int(rng.integers(width))]
                    p = Packet(msg_id=mid, msg_type="m", src=node.node_id, dst=-1,
                               size_bytes=100, t_created_us=0, deadline_us=slot * 500 + 900)
                    mid += 1
                    msg = MacMessage(packet=p, node=node, unicast=False, dst_idx=-1, mcs=5,
                                     seg_bytes=(100,), harq_max=0,
                                     traced=bool(rng.random() < 0.7), serial=mid, acked=[],
                                     retx=[], sent=[], nacks=[],
                                     more=bool(rng.random() < 0.1),
                                     drop="deadline" if rng.random() < 0.1 else "")
                    if rng.random() > 0.05:  # else: a message already gone
                        ctx.msgs[p] = msg
                        node.msgs.add(p)
                        rx.ensure_dests(msg)
                        if rng.random() < 0.3:
                            held.append(msg)  # a blind copy, later in this block or the next
                            msg.outstanding += 1
                    msg.outstanding += 1
                msg.node.planned[slot] = (1, 2)
                tbs.append(TB(tx=msg.node.idx, slot=slot, subch_first=0, subch_count=1,
                              mcs=5, tb_bytes=100, packet=msg.packet))
                r = np.flatnonzero(rng.random(width) < 0.7)
                r = r[r != msg.node.idx]
                pair_tb += [len(tbs) - 1] * r.size
                tb_index += [len(tbs) - 1 - tb0[-1]] * r.size  # its index in its slot
                rxs += r.tolist()
            tb0.append(len(tbs))
            bounds.append(len(rxs))
        n = len(rxs)
        ok = rng.random(n) < 0.7
        pt = np.array(pair_tb, dtype=np.int64)
        blocks.append(BlockOutcome(
            slots=np.array(slots, dtype=np.int64), tbs=tbs, tb0=np.array(tb0),
            bounds=np.array(bounds), pair_tb=pt,
            tb_index=np.array(tb_index, dtype=np.int64),
            rx=np.array(rxs, dtype=np.int64), sinr_db=np.zeros(n), delivered=ok,
            cause=np.where(ok, 0, rng.integers(1, 6, n)).astype(np.int8),
            distance_m=np.zeros(n)))
    return rx, ctx, blocks


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), width=st.integers(2, 12))
def test_block_broadcast_is_the_general_path_slot_by_slot(seed, width):
    """:meth:`Reassembly.on_block`'s one pass over a block (the MAC objects' bookkeeping in
    Python, then the compiled pass and the rows) leaves the state the general path leaves
    taking the block's slots one by one (``on_slot``, per-TB kernels, ``finalize`` per final
    message): the buffered rows and their messages, the reception pool, the free pool rows,
    the pending messages and each node's planned TBs and messages."""
    fast, ctx_f, blocks_f = _mac_world(seed, width)
    slow, ctx_s, blocks_s = _mac_world(seed, width)
    slow._block_broadcast = lambda block: False
    ran = 0
    for bf, bs in zip(blocks_f, blocks_s, strict=True):
        ran += reassembly.Reassembly._block_broadcast(fast, bf)
        slow.on_block(bs)
    assert ran == len(blocks_f)  # (every block took the one pass)
    for rx in (fast, slow):
        rx._copy_dests()  # the general path copies destinations when a message is final
    rf, rs = fast.rows, slow.rows
    assert (rf._pos, rf._end, rf._n, rf._drop) == (rs._pos, rs._end, rs._n, rs._drop)
    assert [p.msg_id for p in rf._pk] == [p.msg_id for p in rs._pk]
    end = rf._end
    np.testing.assert_array_equal(rf.dst[:end], rs.dst[:end])
    np.testing.assert_array_equal(rf.t[:end], rs.t[:end])
    np.testing.assert_array_equal(rf.fail[:end], rs.fail[:end])
    np.testing.assert_array_equal(fast._pool_t, slow._pool_t)
    np.testing.assert_array_equal(fast._pool_f, slow._pool_f)
    np.testing.assert_array_equal(fast._pool_d, slow._pool_d)
    assert fast._free == slow._free
    assert sorted(p.msg_id for p in ctx_f.msgs) == sorted(p.msg_id for p in ctx_s.msgs)
    for p, m in ctx_f.msgs.items():
        assert m.outstanding == next(q for k, q in ctx_s.msgs.items()
                                     if k.msg_id == p.msg_id).outstanding
    for i, node in ctx_f.node_of_idx.items():
        other = ctx_s.node_of_idx[i]
        assert node.planned == other.planned
        assert sorted(p.msg_id for p in node.msgs) == sorted(p.msg_id for p in other.msgs)


def test_mac_world_has_what_the_comparison_needs():
    """The worlds of the comparison above hold, over a few seeds, rows written, final
    untraced messages, blind copies (two TBs of a message) and messages left open."""
    seen = {"rows": 0, "untraced_finals": 0, "copies": 0, "open": 0}
    for seed in range(5):
        rx, ctx, blocks = _mac_world(seed, 8)
        booked = list(ctx.msgs.values())
        seen["copies"] += sum(m.outstanding > 1 for m in booked)
        for block in blocks:
            assert rx._block_broadcast(block)
        seen["rows"] += rx.rows._end
        seen["untraced_finals"] += sum(m.finalized and not m.traced for m in booked)
        seen["open"] += sum(not m.finalized for m in booked)
    assert min(seen.values()) > 0, seen
