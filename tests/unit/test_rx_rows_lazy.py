"""Round 10's receive-side steps against the formulations they replace: unicast message rows
buffered with the broadcast ones against writing each at once through ``Table.add_values``."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sgcp_des.radio.message_rows import _RADIO_DROP, DROP_CAUSES, MessageRows
from sgcp_des.radio.types import BROADCAST, CAUSES, Packet
from sgcp_des.trace import TraceSinks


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
