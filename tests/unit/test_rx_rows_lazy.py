"""Round 10's receive-side steps against the formulations they replace: message rows whose
per-message columns the table keeps once per message (``trace.Repeated``) against the same
rows given row by row; unicast message rows buffered with the broadcast ones against writing
each at once through ``Table.add_values``; the message-row kernel without its int repeats."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sgcp_des.radio.message_rows import (
    _RADIO_DROP,
    DROP_CAUSES,
    MessageRows,
)
from sgcp_des.radio.types import BROADCAST, CAUSES, Packet
from sgcp_des.trace import Repeated, TraceSinks


def _fill(t, rng, repeated: bool, n_parts: int = 9) -> None:
    """Transmissions rows in parts of random groups (``slot`` narrow, ``msg_type`` a
    category, ``msg_id`` plain int64): each per-group column given as Repeated or expanded."""
    for k in range(n_parts):
        g = int(rng.integers(1, 5))
        counts = rng.integers(0, 4, g).astype(np.int64)
        counts[0] += 1  # at least one row
        n = int(counts.sum())

        def col(values, counts=counts):
            values = np.asarray(values)
            return Repeated(values, counts) if repeated else np.repeat(values, counts)

        t.extend(t_us=np.arange(n) + 100 * k, slot=col(rng.integers(0, 1000, g)),
                 tx=rng.integers(0, 9, n), msg_id=col(rng.integers(0, 10**12, g)),
                 msg_type=col(np.array(["beacon", "cpm", "grant"])[rng.integers(0, 3, g)]),
                 subch_first=rng.integers(0, 5, n), subch_count=col(np.ones(g, dtype=int)),
                 tb_bytes=col(rng.integers(1, 900, g)), mcs=rng.integers(0, 28, n),
                 retx=np.zeros(n, dtype=int))
        if k == 4:
            t.add_values(1, 2, 3, 4, "late_type", 0, 1, 50, 3, 0)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("chunk_rows", [None, 7])
def test_repeated_columns_read_as_the_expanded_rows(tmp_path, seed, chunk_rows):
    """Frames, column chunks (``iter_columns``), spills and parquet files of a table given
    Repeated columns are those of the same rows given expanded: values, dtypes and
    categories, in memory and spilled."""
    tabs = []
    for repeated in (False, True):
        t = TraceSinks("full", chunk_rows=chunk_rows)["transmissions"]
        _fill(t, np.random.default_rng(seed), repeated)
        tabs.append(t)
    a, b = (t.frame() for t in tabs)
    pd.testing.assert_frame_equal(a, b)
    assert (tabs[1].spilled if chunk_rows else not tabs[1].spilled)
    cols = ["msg_id", "slot", "tb_bytes", "msg_type"]
    for ca, cb in zip(tabs[0].iter_columns(cols), tabs[1].iter_columns(cols), strict=True):
        for c in cols:
            assert ca[c].dtype == cb[c].dtype, c
            np.testing.assert_array_equal(ca[c], cb[c])
    for i, t in enumerate(tabs):
        t.write_parquet(tmp_path / f"{i}.parquet")
    pa_, pb = (pd.read_parquet(tmp_path / f"{i}.parquet") for i in range(2))
    pd.testing.assert_frame_equal(pa_, pb)


def test_repeated_checks_its_shape_and_the_row_count():
    with pytest.raises(ValueError):
        Repeated(np.arange(3), np.ones(2, dtype=np.int64))
    with pytest.raises(ValueError):
        Repeated(np.arange(2), np.ones(2))  # float counts
    t = TraceSinks("full")["transmissions"]
    with pytest.raises(ValueError):
        t.extend(t_us=np.arange(3), slot=np.arange(3), tx=np.arange(3),
                 msg_id=Repeated(np.arange(2), np.array([1, 1])), msg_type="beacon",
                 subch_first=0, subch_count=1, tb_bytes=1, mcs=0, retx=0)


def _old_unicast(rows: MessageRows, p: Packet, t_done: float, drop: str,
                 fail_dst: int) -> None:
    """The unicast row as it was written before it went through the buffer: the buffer
    first, then the row by ``Table.add_values``."""
    rows.write()
    done = t_done == t_done and abs(t_done) != math.inf
    late = bool(done and t_done > p.deadline_us)
    if done:
        cause = "delivered"
    else:
        cause = drop if drop else DROP_CAUSES[int(_RADIO_DROP[fail_dst])]
    rows.table.add_values(int(p.msg_id), str(p.msg_type), int(p.src), int(p.dst),
                          int(p.size_bytes), int(p.t_created_us), float(t_done), int(p.cycle),
                          late, int(p.deadline_us), cause)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("small", [False, True])
def test_buffered_unicast_rows_are_the_rows_written_at_once(monkeypatch, seed, small):
    """Unicast rows (delivered, late, lost with a MAC reason or a radio cause incl. none)
    between broadcast rows and reads of the table, through the buffer: the rows, order,
    dtypes and values of writing each unicast row at once."""
    from sgcp_des.radio import message_rows

    if small:
        monkeypatch.setattr(message_rows, "ROW_BUFFER_ROWS", 5)
    frames = []
    for old in (True, False):
        table = TraceSinks("full")["messages"]
        rows = MessageRows(table)
        rng = np.random.default_rng(seed)
        for k in range(120):
            unicast = rng.random() < 0.5
            p = Packet(msg_id=k, msg_type=["grant", "point_cloud", "beacon"][k % 3],
                       src=int(rng.integers(5)), dst=int(rng.integers(5, 9)) if unicast
                       else BROADCAST, size_bytes=100 + k, t_created_us=1000 * k,
                       deadline_us=1000 * k + 500, cycle=k // 10 - 1)
            drop = ["", "", "deadline", "node_left", "end_of_run"][int(rng.integers(5))]
            if unicast:
                t_done = [math.nan, float(1000 * k + 300), float(1000 * k + 500),
                          float(1000 * k + 800)][int(rng.integers(4))]
                fail = int(rng.integers(-1, len(CAUSES)))
                (_old_unicast if old else MessageRows.unicast)(rows, p, t_done, drop, fail)
            else:
                n = int(rng.integers(0, 4))
                t = np.where(rng.random(n) < 0.5, 1000.0 * k + rng.integers(0, 900, n), np.nan)
                rows.broadcast(p, np.arange(n, dtype=np.int64) + 10, t, drop,
                               rng.integers(-1, 5, n).astype(np.int16))
            if rng.random() < 0.05:
                table.frame()
        frames.append(table.frame())
    a, b = frames
    assert len(a) > 100
    assert list(a.dtypes) == list(b.dtypes)
    pd.testing.assert_frame_equal(a, b)
