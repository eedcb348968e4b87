"""The MAC's rows of the messages table: drop causes and a buffered writer (no SimPy).

One row per (message, destination) when the message is final (:mod:`~sgcp_des.radio.mac`).
Broadcast rows are buffered and written many messages per :meth:`Table.extend` call: the
sink's cost per call, not per row, dominated a message's cost. The buffer never hides a row
and never reorders one: the table calls :meth:`MessageRows.write` before any read or spill
(``Table.add_pending``), and a unicast row writes the buffer before it is added. Category
codes are assigned in the order writing each message at once assigns them (a batch is
written in runs of one message type, each coded by the sink after its pending rows).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .types import CAUSES, Packet

#: ``messages.drop_cause``: why a (message, destination) row was not delivered. ``delivered``
#: (it was, possibly after its deadline: see ``late``); the MAC gave the packet up before
#: sending all of it: ``deadline`` (no slot left before the deadline), ``no_resource`` (too
#: few candidate resources after sensing), ``cr_limit`` (congestion control, CR limit),
#: ``node_left`` (the sender left the simulation), ``end_of_run`` (still in flight when the
#: run ended); or every TB reached the receiver but the last one failed for a radio cause
#: (the ``receptions.cause`` names); ``not_received``: the medium evaluated no TB of it at
#: this receiver (not listening, or beyond the medium's reach).
DROP_CAUSES: tuple[str, ...] = ("delivered", "deadline", "no_resource", "cr_limit",
                                "node_left", "end_of_run",
                                *(c for c in CAUSES if c != "ok"), "not_received")
#: the MAC's counters (``stats``) that drop a whole packet, and the drop cause each means
DROP_OF_STAT = {"dropped_deadline": "deadline", "dropped_no_resource": "no_resource",
                "cr_drops": "cr_limit"}
#: broadcast message rows buffered before they are written to the table
ROW_BUFFER_ROWS = 1 << 16
_DROP_INDEX = {c: i for i, c in enumerate(DROP_CAUSES)}
#: a broadcast message's rows not written yet: packet, destination ids, t_delivered (us,
#: NaN), last radio loss cause per destination (index in CAUSES, -1: none), drop reason
_Pending = tuple[Packet, np.ndarray, np.ndarray, np.ndarray, str]
#: radio cause code (index into CAUSES; -1, the last entry: none) -> index into DROP_CAUSES
_RADIO_DROP = np.array([_DROP_INDEX.get(c, _DROP_INDEX["not_received"]) for c in CAUSES]
                       + [_DROP_INDEX["not_received"]], dtype=np.int64)


def drop_cause_index(drop: str, delivered: np.ndarray, fail: np.ndarray) -> np.ndarray:
    """``drop_cause`` of message rows as indices into DROP_CAUSES: ``delivered``, else the
    MAC's reason ``drop`` (a DROP_CAUSES name, "" if none), else the last radio loss cause at
    the receiver (``fail``: index in CAUSES, -1: none)."""
    lost = _DROP_INDEX[drop] if drop else _RADIO_DROP[fail]
    return np.where(delivered, _DROP_INDEX["delivered"], lost)


class MessageRows:
    """Writer of the messages table ``table`` (a :class:`~sgcp_des.trace.Table`)."""

    def __init__(self, table: Any) -> None:
        self.table = table
        self.enabled = bool(table.enabled)
        #: broadcast rows not written yet: (packet, destination ids, t_delivered, last radio
        #: loss cause, drop reason); their drop causes are coded per run at write time
        self._buf: list[_Pending] = []
        self._rows = 0
        self._lut: np.ndarray | None = None  # the table's codes of DROP_CAUSES
        table.add_pending(self.write)

    def unicast(self, p: Packet, t_done: float, drop: str, fail_dst: int) -> None:
        """The row of a unicast message (``t_done``: delivery time, us, NaN if never)."""
        self.write()  # rows stay in finalisation order
        late = bool(np.isfinite(t_done) and t_done > p.deadline_us)
        cause = DROP_CAUSES[int(drop_cause_index(drop, np.array([np.isfinite(t_done)]),
                                                 np.array([fail_dst]))[0])]
        self.table.add_values(int(p.msg_id), str(p.msg_type), int(p.src), int(p.dst),
                              int(p.size_bytes), int(p.t_created_us), float(t_done),
                              int(p.cycle), late, int(p.deadline_us), cause)

    def broadcast(self, p: Packet, dst_ids: np.ndarray, t: np.ndarray, drop: str,
                  fail: np.ndarray) -> None:
        """The rows of a broadcast message: destination node ids, delivery time per
        destination (us, NaN: not delivered), last radio loss cause per destination."""
        self._buf.append((p, dst_ids, t, fail, drop))
        self._rows += dst_ids.size
        if self._rows >= ROW_BUFFER_ROWS:
            self.write()

    def write(self) -> None:
        """Write the buffered broadcast rows, in order, one extend per run of one type."""
        buf = self._buf
        if not buf:
            return
        self._buf = []
        self._rows = 0
        if self._lut is None:
            self._lut = self.table.category_lut("drop_cause", DROP_CAUSES)
        start = 0
        for k in range(1, len(buf) + 1):
            if k == len(buf) or buf[k][0].msg_type != buf[start][0].msg_type:
                self._extend(buf[start:k])
                start = k

    def _extend(self, run: list[_Pending]) -> None:
        """One extend for broadcast messages of one type (scalars broadcast by the sink: the
        message type becomes one category code, given after the sink's pending rows)."""
        p = run[0][0]
        lut = self._lut
        assert lut is not None
        if len(run) == 1:
            _, dst_ids, t, fail, drop = run[0]
            codes = lut[drop_cause_index(drop, np.isfinite(t), fail)]
            self.table.extend(msg_id=int(p.msg_id), msg_type=str(p.msg_type), src=int(p.src),
                              dst=dst_ids, bytes=int(p.size_bytes),
                              t_created_us=int(p.t_created_us), t_delivered_us=t,
                              cycle=int(p.cycle), late=np.isfinite(t) & (t > p.deadline_us),
                              deadline_us=int(p.deadline_us), drop_cause=codes)
            return
        pk = [r[0] for r in run]
        sizes = np.array([r[1].size for r in run], dtype=np.int64)

        def rep(values: list[int]) -> np.ndarray:
            return np.repeat(np.asarray(values, dtype=np.int64), sizes)

        t_all = np.concatenate([r[2] for r in run])
        delivered = np.isfinite(t_all)
        # drop_cause_index of every message at once: its reason, else the radio cause
        reason = rep([_DROP_INDEX[r[4]] if r[4] else -1 for r in run])
        lost = np.where(reason >= 0, reason, _RADIO_DROP[np.concatenate([r[3] for r in run])])
        codes = lut[np.where(delivered, _DROP_INDEX["delivered"], lost)]
        deadline = rep([int(q.deadline_us) for q in pk])
        self.table.extend(msg_id=rep([int(q.msg_id) for q in pk]), msg_type=str(p.msg_type),
                          src=rep([int(q.src) for q in pk]),
                          dst=np.concatenate([r[1] for r in run]),
                          bytes=rep([int(q.size_bytes) for q in pk]),
                          t_created_us=rep([int(q.t_created_us) for q in pk]),
                          t_delivered_us=t_all, cycle=rep([int(q.cycle) for q in pk]),
                          late=delivered & (t_all > deadline), deadline_us=deadline,
                          drop_cause=codes)
