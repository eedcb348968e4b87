"""The MAC's rows of the messages table: drop causes and a buffered writer (no SimPy).

One row per (message, destination) when the message is final (:mod:`~sgcp_des.radio.mac`).
Rows are buffered and written many messages per :meth:`Table.extend` call: the sink's cost
per call, not per row, dominated a message's cost. A unicast message is a message of one row
in the same buffer (its destination, delivery time and last loss cause at the destination
are what a broadcast row holds per destination, and its drop cause follows the same rule), so
unicast and broadcast rows interleave without a write per unicast row. The buffer never hides
a row and never reorders one: the table calls :meth:`MessageRows.write` before any read or
spill (``Table.add_pending``). A batch is one extend, its message types given as their
category codes; a batch with a type new to the table is written in runs of one type, each
coded by the sink after its pending rows (the codes writing each message at once assigns).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import trace_kernels
from ..trace import Repeated
from .reassembly_kernels import message_columns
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
#: message rows (broadcast and unicast) buffered before they are written to the table
ROW_BUFFER_ROWS = 1 << 16
_DROP_INDEX = {c: i for i, c in enumerate(DROP_CAUSES)}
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
    """Writer of the messages table ``table`` (a :class:`~sgcp_des.trace.Table`).

    Message rows (a unicast message's one row among them) wait in column buffers
    (:attr:`dst`, :attr:`t`, :attr:`fail`, filled in place from :meth:`reserve` on, e.g. by
    the reassembly's compiled gather) with one entry per message in the per-message lists
    (packet, row count, drop reason)."""

    def __init__(self, table: Any) -> None:
        self.table = table
        self.enabled = bool(table.enabled)
        #: buffered rows: destination node id, t_delivered (us, NaN), last radio
        #: loss cause (index in CAUSES, -1: none); rows ``[0, pos)`` are taken
        self.dst = np.zeros(0, dtype=np.int64)
        self.t = np.zeros(0)
        self.fail = np.zeros(0, dtype=np.int16)
        self._pos = 0  # rows committed to a message
        self._end = 0  # rows filled (committed or not yet)
        self._pk: list[Packet] = []  # per buffered message: packet, rows, drop reason
        self._n: list[int] = []
        self._drop: list[str] = []
        self._lut: np.ndarray | None = None  # the table's codes of DROP_CAUSES
        table.add_pending(self.write)
        if self.enabled:  # the table expands the Repeated columns when it spills or is read
            trace_kernels.warm_up()

    def unicast(self, p: Packet, t_done: float, drop: str, fail_dst: int) -> None:
        """The row of a unicast message (``t_done``: delivery time, us, NaN if never;
        ``fail_dst``: the last radio loss cause at the destination, index in CAUSES, -1:
        none), buffered as a message of one row."""
        pos = self.reserve(1)
        self.dst[pos] = p.dst
        self.t[pos] = t_done
        self.fail[pos] = fail_dst
        self._end = pos + 1  # fill(1)
        self.commit(p, drop, 1)

    def reserve(self, n: int) -> int:
        """Room for ``n`` more buffered rows; returns the first row they go to (then
        :meth:`fill` with how many were written, and :meth:`commit` each message's)."""
        need = self._end + int(n)
        if need > self.dst.size:
            size = max(need, ROW_BUFFER_ROWS, 2 * self.dst.size)
            for name in ("dst", "t", "fail"):
                old = getattr(self, name)
                new = np.empty(size, dtype=old.dtype)
                new[:self._end] = old[:self._end]
                setattr(self, name, new)
        return self._end

    def fill(self, n: int) -> None:
        """``n`` rows were written from the reserved position on (their messages follow
        in :meth:`commit`, in row order)."""
        self._end += int(n)

    def commit(self, p: Packet, drop: str, n: int) -> None:
        """The ``n`` rows filled from the reserved position are message ``p``'s (MAC drop
        reason ``drop``, "" if none)."""
        self._pk.append(p)
        self._n.append(int(n))
        self._drop.append(drop)
        self._pos += int(n)
        if self._pos >= ROW_BUFFER_ROWS:
            self.write()

    def commit_many(self, packets: list[Packet], drops: list[str], counts: list[int]) -> None:
        """:meth:`commit` of several messages in row order (the buffer is written at the
        same message as by one :meth:`commit` each)."""
        pos = self._pos + sum(counts)
        if pos < ROW_BUFFER_ROWS:
            self._pk += packets
            self._n += counts
            self._drop += drops
            self._pos = pos
            return
        for p, d, c in zip(packets, drops, counts, strict=True):
            self.commit(p, d, c)

    def broadcast(self, p: Packet, dst_ids: np.ndarray, t: np.ndarray, drop: str,
                  fail: np.ndarray) -> None:
        """The rows of a broadcast message: destination node ids, delivery time per
        destination (us, NaN: not delivered), last radio loss cause per destination."""
        n = int(dst_ids.size)
        pos = self.reserve(n)
        self.dst[pos:pos + n] = dst_ids
        self.t[pos:pos + n] = t
        self.fail[pos:pos + n] = fail
        self.fill(n)
        self.commit(p, drop, n)

    def write(self) -> None:
        """Write the buffered rows, in order, in one extend (per run of one type
        when a type is new to the table)."""
        pk = self._pk
        if not pk:
            return
        n, drop, rows, end = self._n, self._drop, self._pos, self._end
        self._pk, self._n, self._drop = [], [], []
        # copies: the sink keeps the arrays it is given, the buffers are reused
        dst, t, fail = self.dst[:rows].copy(), self.t[:rows].copy(), self.fail[:rows].copy()
        for buf in (self.dst, self.t, self.fail):  # rows filled, not committed yet: to the front
            buf[:end - rows] = buf[rows:end]
        self._pos, self._end = 0, end - rows
        if self._lut is None:
            self._lut = self.table.category_lut("drop_cause", DROP_CAUSES)
        vocab = self.table.vocabulary("msg_type")
        type_code: dict[str, int] = {}
        for q in pk:
            if q.msg_type not in type_code:
                code = vocab.get(q.msg_type)
                if code is None:
                    break
                type_code[q.msg_type] = code
        else:  # every type has its code: one extend
            self._extend(pk, n, drop, dst, t, fail, type_code)
            return
        # a type new to the table: one extend per run of one type, each coded by the sink
        # after its pending rows (the codes writing each message at once gives)
        start = r0 = 0
        for k in range(1, len(pk) + 1):
            if k == len(pk) or pk[k].msg_type != pk[start].msg_type:
                r1 = r0 + sum(n[start:k])
                self._extend(pk[start:k], n[start:k], drop[start:k], dst[r0:r1], t[r0:r1],
                             fail[r0:r1], None)
                start, r0 = k, r1

    def _extend(self, pk: list[Packet], n: list[int], drop: list[str], dst: np.ndarray,
                t: np.ndarray, fail: np.ndarray, type_code: dict[str, int] | None) -> None:
        """One extend for buffered messages (``n[i]`` rows each; scalars broadcast by the
        sink): messages of one type (its name given, coded by the sink), or of the types
        whose codes ``type_code`` holds (given as codes per row)."""
        p = pk[0]
        lut = self._lut
        assert lut is not None
        if type_code is not None and len(type_code) == 1:
            type_code = None  # one type: its name, one constant column
        if len(pk) == 1:
            codes = lut[drop_cause_index(drop[0], np.isfinite(t), fail)]
            self.table.extend(msg_id=int(p.msg_id), msg_type=str(p.msg_type), src=int(p.src),
                              dst=dst, bytes=int(p.size_bytes),
                              t_created_us=int(p.t_created_us), t_delivered_us=t,
                              cycle=int(p.cycle), late=np.isfinite(t) & (t > p.deadline_us),
                              deadline_us=int(p.deadline_us), drop_cause=codes)
            return
        # the per-message columns, one list each (cheaper than a tuple per message); the six
        # the sink keeps go to it once per message (Repeated: expanded only when the table is
        # read or spilled, the rows' memory is not written for them), the per-row drop
        # causes, late flags and type codes in one compiled pass
        if len(drop) != len(pk):
            raise ValueError(f"{len(pk)} messages, {len(drop)} drop reasons")
        codes_of = type_code or {}
        per_col = np.array([[q.msg_id for q in pk], [q.src for q in pk],
                            [q.size_bytes for q in pk], [q.t_created_us for q in pk],
                            [q.cycle for q in pk], [q.deadline_us for q in pk],
                            [_DROP_INDEX[d] if d else -1 for d in drop],
                            [codes_of.get(q.msg_type, -1) for q in pk]], dtype=np.int64)
        counts = np.array(n, dtype=np.int64)
        rows = t.size
        if int(counts.sum()) != rows or dst.size != rows or fail.size != rows:
            # the kernel writes counts.sum() rows into arrays of t.size, unchecked
            raise ValueError(f"row counts sum to {int(counts.sum())}: t, dst, fail have "
                             f"{rows}, {dst.size}, {fail.size} rows")
        type_codes = np.empty(rows if type_code is not None else 0, dtype=np.int16)
        codes = np.empty(rows, dtype=np.int16)
        late = np.empty(rows, dtype=bool)
        # drop_cause_index of every message at once (its reason, else the radio cause), in
        # one compiled pass
        message_columns(per_col[5:], counts, t, fail, _RADIO_DROP, _DROP_INDEX["delivered"], lut,
                        type_codes, codes, late)
        counts.flags.writeable = False  # shared by the six columns the table keeps
        msg_id, src, size, created, cycle, deadline = (Repeated(v, counts)
                                                       for v in per_col[:6])
        msg_type: str | np.ndarray = str(p.msg_type) if type_code is None else type_codes
        self.table.extend(msg_id=msg_id, msg_type=msg_type, src=src, dst=dst,
                          bytes=size, t_created_us=created, t_delivered_us=t, cycle=cycle,
                          late=late, deadline_us=deadline, drop_cause=codes)
