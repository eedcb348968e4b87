"""Round 13's trace steps against the formulations they replace: ``Repeated`` columns
expanded by the compiled pass (``trace_kernels.repeat_into``) against ``np.repeat``, and
spills whose constant and repeated chunks are expanded into buffers kept from spill to spill
against the same rows given expanded (fresh arrays in every spill)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sgcp_des.trace import MessageRecord, Repeated, Table
from sgcp_des.trace_kernels import repeat_into


@pytest.mark.parametrize("dtype", [np.int64, np.int32, np.float64, np.bool_, np.int16])
@pytest.mark.parametrize("seed", range(3))
def test_expand_is_np_repeat(dtype, seed):
    """Values, type and length of ``expand()`` / ``expand(dtype)`` / ``expand_into`` are
    ``np.repeat``'s (zero counts, NaN, a group of many rows, read-only counts)."""
    rng = np.random.default_rng(seed)
    g = int(rng.integers(1, 40))
    counts = rng.integers(0, 6, g).astype(np.int64)
    counts[rng.integers(0, g)] = 300
    values = (rng.normal(size=g) * 1000).astype(dtype)
    if dtype == np.float64:
        values[0] = np.nan
    counts.flags.writeable = seed != 1
    ref = np.repeat(values, counts)
    rep = Repeated(values, counts)
    got = rep.expand()
    assert got.dtype == ref.dtype and got.shape == ref.shape
    np.testing.assert_array_equal(got, ref)
    for dt in (np.float32,) if dtype == np.float64 else (np.int64, np.float32, np.int16):
        want = ref.astype(dt)
        got = rep.expand(dt)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
        out = np.full(rep.n, 7, dtype=dt)
        assert rep.expand_into(out) is out
        np.testing.assert_array_equal(out, want)


def test_repeat_into_refuses_what_np_repeat_refuses():
    """Negative counts raise (np.repeat's ValueError); a kernel call whose counts do not sum
    to the output's length, or whose values and counts differ in length, writes nothing."""
    rep = Repeated(np.arange(3), np.array([2, -1, 1], dtype=np.int64))
    with pytest.raises(ValueError):
        np.repeat(rep.values, rep.counts)
    with pytest.raises(ValueError):
        rep.expand()
    with pytest.raises(ValueError):
        rep.expand_into(np.zeros(2, dtype=np.int64))
    out = np.full(4, -5, dtype=np.int64)
    assert repeat_into(np.arange(2), np.array([2, 1], dtype=np.int64), out) == -1
    assert repeat_into(np.arange(3), np.array([2, 2], dtype=np.int64), out) == -1
    assert (out == -5).all()
    assert repeat_into(np.arange(2), np.array([3, 1], dtype=np.int64), out) == 4
    np.testing.assert_array_equal(out, [0, 0, 0, 1])
    with pytest.raises(ValueError):  # a row count that is not the output's
        Repeated(np.arange(2), np.array([1, 1], dtype=np.int64)).expand_into(np.zeros(3))


_PER_MSG = ("msg_id", "src", "bytes", "t_created_us", "cycle", "deadline_us")


def _messages(rng, repeated: bool, parts: int, spill_dir, chunk_rows: int,
              read_at: int | None = None) -> Table:
    """A messages table of ``parts`` extends of random messages: per-message columns as
    Repeated (or np.repeat'ed), the type a constant string or int16 codes per row, the
    other columns arrays; chunks of 1 to ~150 rows (the spill buffers grow); a read
    (``frame``) after part ``read_at``."""
    t = Table("messages", MessageRecord, True, chunk_rows, lambda: spill_dir)
    for k in range(parts):
        g = int(rng.integers(1, 12))
        counts = rng.integers(0, 25 if k % 3 else 3, g).astype(np.int64)
        counts[0] += 1
        counts.flags.writeable = False
        n = int(counts.sum())
        per = rng.integers(-10**12, 10**12, (6, g))
        cols = {c: (Repeated(per[i], counts) if repeated else np.repeat(per[i], counts))
                for i, c in enumerate(_PER_MSG)}
        msg_type = ("beacon" if k % 2 else
                    rng.integers(0, 12, n).astype(np.int16))
        if repeated and k % 4 == 1:  # a per-message type given as codes per group
            msg_type = Repeated(np.array(["grant", "beacon"])[rng.integers(0, 2, g)], counts)
        elif not repeated and k % 4 == 1:
            msg_type = np.repeat(np.array(["grant", "beacon"])[rng.integers(0, 2, g)], counts)
        t_del = rng.random(n) * 1e6
        t_del[rng.random(n) < 0.2] = np.nan
        t.extend(msg_type=msg_type, dst=rng.integers(0, 200, n), t_delivered_us=t_del,
                 late=rng.random(n) < 0.5, drop_cause=rng.integers(0, 12, n).astype(np.int16),
                 **cols)
        if k == read_at:
            t.frame()
    return t


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("chunk_rows,read_at", [(40, None), (97, 7), (600, 3)])
def test_spills_through_kept_buffers_equal_fresh_expansions(tmp_path, seed, chunk_rows,
                                                             read_at):
    """A messages table whose Repeated and constant chunks spill through the table's kept
    buffers reads back (every row group, its columns and types, the frame and the parquet
    file) as the same rows given expanded, where each spill writes fresh arrays: a buffer
    reused or grown by a later spill never changes an earlier spill's rows."""
    tabs = []
    for repeated in (False, True):
        d = tmp_path / str(repeated)
        d.mkdir()
        tabs.append(_messages(np.random.default_rng(seed), repeated, 30, d, chunk_rows,
                              read_at))
    ref, new = tabs
    assert new.spilled and new._spill_bufs  # the buffers were used
    assert not ref._spill_bufs or set(ref._spill_bufs) <= {"msg_type"}
    cols = list(new.columns)
    pairs = list(zip(ref.iter_columns(cols), new.iter_columns(cols), strict=True))
    assert len(pairs) > 2
    for ca, cb in pairs:
        for c in cols:
            assert ca[c].dtype == cb[c].dtype, c
            np.testing.assert_array_equal(ca[c], cb[c])
    pd.testing.assert_frame_equal(ref.frame(), new.frame())
    for i, t in enumerate(tabs):
        t.write_parquet(tmp_path / f"{i}.parquet")
    a, b = (pd.read_parquet(tmp_path / f"{i}.parquet") for i in range(2))
    pd.testing.assert_frame_equal(a, b)


def _tx_block(rng, n):
    return {"t_us": rng.integers(0, 10**9, n), "slot": rng.integers(0, 10**6, n).astype(np.int32),
            "tx": rng.integers(0, 300, n).astype(np.int32), "msg_id": rng.integers(0, 10**12, n),
            "msg_type": rng.integers(0, 12, n).astype(np.int16),
            "subch_first": rng.integers(0, 20, n).astype(np.int16),
            "subch_count": rng.integers(1, 5, n).astype(np.int16),
            "tb_bytes": rng.integers(1, 9000, n), "mcs": rng.integers(0, 28, n).astype(np.int16),
            "retx": rng.integers(0, 2, n).astype(np.int16)}


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("chunk_rows", [None, 150])
def test_column_buffer_chunks_read_as_one_extend_per_commit(tmp_path, seed, chunk_rows):
    """A ColumnBuffer's commits, kept as slices of its written arrays (``_Slice``, columns
    merged per run of one write when read), read back as one ``extend`` per commit: every
    column chunk (values, types, row-group sizes), the frame and the count; with direct
    extends between the writes (a run ends), reads in between and, with ``chunk_rows``,
    spills."""
    from sgcp_des.trace import ColumnBuffer, TransmissionRecord

    rng = np.random.default_rng(seed)
    dirs = [tmp_path / "direct", tmp_path / "held"]
    for d in dirs:
        d.mkdir()
    direct, held = (Table("transmissions", TransmissionRecord, True, chunk_rows,
                          lambda d=d: d) for d in dirs)
    buf = ColumnBuffer(held, rows=64)
    cols = list(direct.columns)
    for i in range(120):
        blk = _tx_block(rng, int(rng.integers(0, 9)))
        n = blk["t_us"].size
        direct.extend(**blk)
        if n:
            pos = buf.reserve(n)
            for c, v in blk.items():
                buf.cols[c][pos:pos + n] = v
            buf.commit(n)
        if i % 37 == 5:  # a direct extend on both (it writes the buffer first)
            extra = _tx_block(rng, 3)
            direct.extend(**extra)
            held.extend(**extra)
        if i in (50, 90):
            a, b = direct.frame(), held.frame()
            pd.testing.assert_frame_equal(a, b)
    got = list(held.iter_columns(cols))
    want = list(direct.iter_columns(cols))
    assert [len(g["t_us"]) for g in got] == [len(w["t_us"]) for w in want]
    for g, w in zip(got, want, strict=True):
        for c in cols:
            assert g[c].dtype == w[c].dtype, c
            np.testing.assert_array_equal(g[c], w[c])
    assert held.spilled == (chunk_rows is not None)
    pd.testing.assert_frame_equal(direct.frame(), held.frame())
    assert held.count == direct.count


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("chunk_rows", [None, 45, 400])
def test_iter_columns_reusing_buffers_gives_the_same_chunks(tmp_path, seed, chunk_rows):
    """``iter_columns(reuse=True)``, each chunk copied before the next is asked for, gives
    the chunks of ``iter_columns()``: values, types (writable, C-contiguous, as the tally
    kernels' compiled signatures take them) and sizes; spilled row groups and the rows in
    memory (Repeated, constant and array chunks; a ColumnBuffer's slices)."""
    from sgcp_des.trace import ColumnBuffer, TransmissionRecord

    rng = np.random.default_rng(seed)
    msgs = _messages(rng, True, 25, tmp_path, chunk_rows or 10**9)
    tx = Table("transmissions", TransmissionRecord, True, chunk_rows, lambda: tmp_path)
    buf = ColumnBuffer(tx, rows=64)
    for _ in range(150):
        blk = _tx_block(rng, int(rng.integers(1, 9)))
        n = blk["t_us"].size
        pos = buf.reserve(n)
        for c, v in blk.items():
            buf.cols[c][pos:pos + n] = v
        buf.commit(n)
    for t in (msgs, tx):
        cols = list(t.columns)
        got = [{c: v.copy() for c, v in ch.items()} | {"_flags": {
            c: (v.flags.writeable, v.flags.c_contiguous) for c, v in ch.items()}}
               for ch in t.iter_columns(cols, reuse=True)]
        want = list(t.iter_columns(cols))
        assert len(got) == len(want) >= 1
        for g, w in zip(got, want, strict=True):
            for c in cols:
                assert g[c].dtype == w[c].dtype, c
                np.testing.assert_array_equal(g[c], w[c])
                assert g["_flags"][c] == (True, True), c
