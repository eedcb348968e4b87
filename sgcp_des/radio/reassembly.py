"""Reception side of the MAC: reassembly, delivery callbacks, and the message rows.

A packet is complete at a receiver when all its segments arrived (each once);
``t_delivered`` = end of the slot of the last segment. The messages table gets one row per
(message, destination) when the message is final (no TB in flight, none planned): unicast:
its destination; broadcast: every listening node within ``sim.report_range_m`` of the source
when the first TB was scheduled (:meth:`Reassembly.ensure_dests`). Only packets created at or
after the warm-up are traced (the rows are written by
:class:`~sgcp_des.radio.message_rows.MessageRows`, many messages per sink call).
A unicast TB that fails at its destination is handed to the HARQ entity (``on_nack``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from itertools import accumulate

import numpy as np

from . import reassembly_kernels
from .channel import GainModel
from .message_rows import MessageRows
from .reassembly_kernels import (
    FINAL,
    TRACED,
    block_broadcasts,
    broadcast_tb,
    copy_dests,
    take_rows,
)
from .types import TB, BlockOutcome, Packet, SlotOutcome
from .ue_mac import MacContext, MacMessage

Receiver = Callable[[Packet, int], None]

_NO_GOT = np.zeros((0, 0), dtype=bool)  # single-segment broadcasts keep no segment mask
_NO_DESTS = np.zeros((0, 0), dtype=bool)  # no destination matrix (no pool row waits for one)


#: a block of at most this many pairs has its TB bounds counted and its pair arrays read as
#: lists in Python; a larger one (a dense scene's broadcasts) is left to numpy
FEW_PAIRS = 256


def tb_bounds(pair_tb: list[int], n_tb: int) -> list[int]:
    """``[k]``: the first pair of TB ``k`` (``n_tb + 1`` entries, the last the pair count) of
    the TB-major pair list ``pair_tb`` (each pair's TB, ascending): ``np.searchsorted(pair_tb,
    np.arange(n_tb + 1))`` without numpy on a block's few pairs."""
    if n_tb == 1 and (not pair_tb or pair_tb[-1] == 0):  # every pair is TB 0's
        return [0, len(pair_tb)]
    ends = [0] * (n_tb + 1)  # pairs per TB, then their running sums (a pass, no bisection)
    for k in pair_tb:
        ends[k + 1] += 1
    return list(accumulate(ends))


def _pair_values(rx: np.ndarray, ok: np.ndarray, cause: np.ndarray, a: int, b: int,
                 shared: list[list]) -> tuple[list, list, list, int, int]:
    """The pairs ``a .. b - 1`` of a unicast TB as Python values (no numpy scalars) and their
    range in them: ``(rx, ok, cause, a', b')``. The pair arrays of a short block are listed
    once into ``shared`` (empty until then; the block's slots share it), a larger block's
    TB reads its own slice."""
    if rx.size > FEW_PAIRS:
        return rx[a:b].tolist(), ok[a:b].tolist(), cause[a:b].tolist(), 0, b - a
    if not shared:
        shared += (rx.tolist(), ok.tolist(), cause.tolist())
    return shared[0], shared[1], shared[2], a, b


def _one_slot_block(out: SlotOutcome) -> BlockOutcome:
    """``out`` as a block of one slot (its pairs in their order, TB ``tb_index[j]``)."""
    ti = np.asarray(out.tb_index, dtype=np.int64)
    return BlockOutcome(slots=np.array([int(out.slot)], dtype=np.int64), tbs=out.tbs,
                        tb0=np.array([0, len(out.tbs)], dtype=np.int64),
                        bounds=np.array([0, ti.size], dtype=np.int64), pair_tb=ti,
                        tb_index=ti, rx=np.asarray(out.rx, dtype=np.int64),
                        sinr_db=out.sinr_db, delivered=np.asarray(out.delivered, dtype=bool),
                        cause=out.cause, distance_m=out.distance_m)


class Reassembly:
    """Per-message reception state, the receive callbacks, and writing the rows."""

    def __init__(self, ctx: MacContext, gains: GainModel, rows: MessageRows,
                 on_nack: Callable[[MacMessage, TB], None]) -> None:
        self.ctx = ctx
        self.gains = gains
        self.rows = rows
        self.on_nack = on_nack
        self.receivers: dict[int, Receiver] = {}  # radio index -> callback
        #: traced destinations per source radio (:meth:`_dest_matrix`), None: to compute
        self._dests: np.ndarray | None = None
        #: the reception pool: one row per broadcast message in flight, one column per radio
        #: index: delivery time (us, NaN: not yet), last loss cause (-1: none), and whether
        #: the radio is a traced destination
        self._pool_t = np.zeros((0, 0))
        self._pool_f = np.zeros((0, 0), dtype=np.int16)
        self._pool_d = np.zeros((0, 0), dtype=bool)  # traced destination (radio index)
        self._scratch_per_tb(16)
        self._free: list[int] = []  # free rows of the pool
        #: pool rows whose traced destinations are still to be copied from ``_dests`` (the
        #: matrix of their first transmission) and their source radios: copied all at once
        #: (:meth:`_copy_dests`) before the pool's destinations are read or the matrix is
        #: replaced
        self._todo = np.zeros((2, 64), dtype=np.int64)  # (pool row, source radio) of each
        self._n_todo = 0
        self._scratch = np.zeros(64, dtype=np.int64)  # radios completing a packet, per TB
        reassembly_kernels.warm_up()

    def _scratch_per_tb(self, n: int) -> None:
        """Per-TB scratch of the one-pass slots (:meth:`_block_broadcast`) for ``n`` TBs: pool
        row, flags and rows written, one array (one kernel argument) and a view of each."""
        self._per_tb = np.zeros((3, n), dtype=np.int64)
        self._rows_s, self._flags_s, self._counts_s = self._per_tb

    # ------------------------------------------------------------------ radios
    def add_radio(self, idx: int) -> None:
        """Radio ``idx`` joined (listening or not)."""
        self.listening_changed()

    def remove_radio(self, idx: int) -> None:
        """Radio ``idx`` left: no more callbacks for it."""
        self.receivers.pop(idx, None)
        self.listening_changed()

    def listening_changed(self) -> None:
        """Forget the traced destinations (listening radios, radios or positions changed:
        call it after every change of the gain model's distances)."""
        self._copy_dests()
        self._dests = None

    def _copy_dests(self) -> None:
        """Copy the traced destinations of the pool rows waiting for them from the matrix
        they were fixed with (one compiled copy; :meth:`_block_broadcast` does the same copy
        inside its pass)."""
        if not self._n_todo:
            return
        mat = self._dests
        assert mat is not None  # rows wait only while their matrix is the current one
        # the compiled copy has no bounds checks: keep the numpy version's failure loud
        assert mat.shape[1] <= self._pool_d.shape[1]
        copy_dests(self._pool_d, mat, self._todo, self._n_todo)
        self._n_todo = 0

    def set_receiver(self, idx: int, callback: Receiver | None) -> None:
        """The receive callback of radio ``idx`` (None: none)."""
        if callback is None:
            self.receivers.pop(idx, None)
        else:
            self.receivers[idx] = callback

    # ------------------------------------------------------------------ reception
    def on_block(self, block: BlockOutcome) -> None:
        """The medium resolved the slots of ``block``: :meth:`on_slot` of each in slot order,
        or all in one compiled pass (:meth:`_block_broadcast`) when that gives the same.
        While a radio has a callback, each slot takes the general path on the block's
        arrays (its pairs are TB-major, so each TB's pairs are one range of them)."""
        if not self.receivers and self._block_broadcast(block):
            return
        tb_pairs: list[int] | None = None
        pair_lists: list[list] = []  # the pair arrays as lists, made once per block
        tb0, slots, tbs = block.tb0.tolist(), block.slots.tolist(), block.tbs
        for b, slot in enumerate(slots):
            if not self.receivers:  # (callbacks may have changed that)
                self.on_slot(block.outcome(b))
                continue
            if tb_pairs is None:
                pt = block.pair_tb
                tb_pairs = (tb_bounds(pt.tolist(), len(tbs)) if pt.size <= FEW_PAIRS else
                            np.searchsorted(pt, np.arange(len(tbs) + 1)).tolist())
            a, z = tb0[b], tb0[b + 1]
            self._slot_pairs(slot, tbs[a:z], block.rx, block.delivered, block.cause,
                             tb_pairs[a:z + 1], pair_lists)

    def _block_broadcast(self, block: BlockOutcome) -> bool:
        """The per-TB path of every slot of the block in one pass
        (:func:`block_broadcasts`) when every TB of the block is a single-segment broadcast
        (or of a message already final) and no radio has a callback (the caller checks
        that): nothing outside the MAC runs between the slots then, and the messages made
        final in a slot are forgotten before the next slot's TBs are looked up, as slot by
        slot. Returns False, having changed nothing, otherwise."""
        tbs = block.tbs
        msgs = self.ctx.msgs
        found: list[MacMessage | None] = []
        for tb in tbs:  # (nothing is changed before every TB is looked up)
            msg = msgs.get(tb.packet)
            if msg is not None and not msg.finalized and (msg.unicast or msg.got is not None):
                return False
            found.append(msg)
        n = len(tbs)
        if self._per_tb.shape[1] < n:
            self._scratch_per_tb(2 * n)
        per_tb, rows_s, flags_s = self._per_tb, self._rows_s, self._flags_s
        node_of = self.ctx.node_of_idx
        finals: list[tuple[int, MacMessage]] = []
        for i, tb in enumerate(tbs):
            node = node_of.get(tb.tx)
            if node is not None:
                node.planned.pop(tb.slot, None)
            msg = found[i]
            if msg is None or msg.finalized:
                rows_s[i] = -1
                flags_s[i] = 0
                continue
            msg.outstanding -= 1
            rows_s[i] = msg.row
            flag = TRACED if msg.traced else 0
            if msg.outstanding == 0 and not msg.more:
                flag |= FINAL
                finals.append((i, msg))
                self._forget(msg)  # a later TB of it in the block: as after its slot
            flags_s[i] = flag
        return self._apply_block(block, per_tb, finals)

    def _apply_block(self, block: BlockOutcome, per_tb: np.ndarray,
                     finals: list[tuple[int, MacMessage]]) -> bool:
        """The compiled pass of :meth:`_block_broadcast` and the rows of its final messages
        (already forgotten), in TB order."""
        pool_t = self._pool_t
        cap = self.gains.capacity
        if pool_t.shape[1] < cap:
            self._grow_pool(cap, 0)
            pool_t = self._pool_t
        rows = self.rows
        pos = rows.reserve(len(finals) * pool_t.shape[1])
        n_todo = self._n_todo  # the pool rows' destinations are copied by the pass first
        dests = self._dests if n_todo else _NO_DESTS
        assert dests is not None  # rows wait only while their matrix is the current one
        assert not n_todo or dests.shape[1] <= self._pool_d.shape[1]  # no bounds checks there
        k = block_broadcasts(block.slots, self.ctx.slot_us, block.tb0, block.bounds,
                             block.pair_tb, block.rx, block.delivered, block.cause, per_tb,
                             pool_t, self._pool_f, self._pool_d, self.ctx.registry.node_arr,
                             rows.dst, rows.t, rows.fail, pos, dests, self._todo, n_todo)
        self._n_todo = 0
        if not finals:
            return True
        rows.fill(k)
        counts = self._counts_s[:len(block.tbs)].tolist()
        free = self._free
        packets: list[Packet] = []  # the final messages with rows, their drops and counts
        drops: list[str] = []
        done: list[int] = []
        for i, msg in finals:
            free.append(msg.row)
            if c := counts[i]:
                packets.append(msg.packet)
                drops.append(msg.drop)
                done.append(c)
        if k:
            rows.commit_many(packets, drops, done)
        return True

    def on_slot(self, outcome: SlotOutcome) -> None:
        """The medium resolved ``outcome.slot``: reassembly, delivery callbacks, HARQ."""
        slot = int(outcome.slot)
        tbs = outcome.tbs
        if (not self.receivers and outcome.tb_index.size == outcome.rx.size
                and self._block_broadcast(_one_slot_block(outcome))):
            return
        if len(tbs) == 1:  # the common case: every pair belongs to the one TB
            rx_all = np.asarray(outcome.rx, dtype=np.int64)
            ok_all = np.asarray(outcome.delivered, dtype=bool)
            cause_all = np.asarray(outcome.cause)
            bounds = [0, rx_all.size]
        else:  # the pairs of each TB together, in pair order (the medium's order is so)
            ti = np.asarray(outcome.tb_index, dtype=np.int64)
            rx_all = np.asarray(outcome.rx, dtype=np.int64)
            ok_all = np.asarray(outcome.delivered, dtype=bool)
            cause_all = np.asarray(outcome.cause)
            if ti.size > 1 and not (ti[1:] >= ti[:-1]).all():
                order = np.argsort(ti, kind="stable")
                ti, rx_all, ok_all, cause_all = (ti[order], rx_all[order], ok_all[order],
                                                 cause_all[order])
            bounds = np.searchsorted(ti, np.arange(len(tbs) + 1)).tolist()
        self._slot_pairs(slot, tbs, rx_all, ok_all, cause_all, bounds)

    def _slot_pairs(self, slot: int, tbs: list[TB], rx_all: np.ndarray, ok_all: np.ndarray,
                    cause_all: np.ndarray, bounds: list[int],
                    pair_lists: list[list] | None = None) -> None:
        """The general path of :meth:`on_slot`: the pairs of the slot's TB ``i`` are
        ``bounds[i] .. bounds[i+1]-1`` of the pair arrays (receiver radio, delivered, loss
        cause). ``pair_lists``: empty, or the three arrays as lists (filled here when a
        unicast TB needs them: the slots of one block share them)."""
        t_end = (slot + 1) * self.ctx.slot_us
        finals: list[MacMessage] = []
        node_of, msgs = self.ctx.node_of_idx, self.ctx.msgs
        shared: list[list] = [] if pair_lists is None else pair_lists
        for i, tb in enumerate(tbs):
            node = node_of.get(tb.tx)
            if node is not None:
                node.planned.pop(tb.slot, None)
            msg = msgs.get(tb.packet)
            if msg is None or msg.finalized:
                continue
            msg.outstanding -= 1
            a, b = bounds[i], bounds[i + 1]
            if not msg.unicast:
                self.rx_broadcast(msg, tb, rx_all[a:b], ok_all[a:b], cause_all[a:b], t_end)
            elif self.rx_unicast(msg, tb, self._at_dst(
                    msg, *_pair_values(rx_all, ok_all, cause_all, a, b, shared)), t_end):
                self.on_nack(msg, tb)
            if msg.outstanding == 0 and not msg.more:
                finals.append(msg)
        for msg in finals:
            if not msg.finalized and msg.outstanding == 0 and not msg.more:
                self.finalize(msg)

    @staticmethod
    def _at_dst(msg: MacMessage, rx: Sequence[int], ok: Sequence[bool], cause: Sequence[int],
                a: int, b: int) -> bool:
        """Whether the pairs ``a .. b - 1`` of a unicast TB of ``msg`` delivered it at its
        destination; for a traced message, the radio cause of the last failed pair there is
        kept (``fail_dst``) for the ``drop_cause`` of its row. A unicast TB is evaluated at
        its destination only, so there are at most a few pairs: plain Python on them (the
        pair arrays, or the same as lists)."""
        dst = msg.dst_idx
        if b == a + 1:  # the usual case: the one pair at the destination's radio
            if rx[a] != dst:
                return False
            if ok[a]:
                return True
            if msg.traced:
                msg.fail_dst = int(cause[a])
            return False
        got = False
        last_bad = -1
        for j in range(a, b):
            if rx[j] == dst:
                if ok[j]:
                    got = True
                else:
                    last_bad = j
        if last_bad >= 0 and msg.traced:
            msg.fail_dst = int(cause[last_bad])
        return got

    def rx_unicast(self, msg: MacMessage, tb: TB, at_dst: bool, t_end: int) -> bool:
        """A unicast TB was resolved (``at_dst``: received at the destination): ACK (segment
        received; the packet delivered once all are) or NACK; returns True on a NACK the
        HARQ entity has to answer."""
        acked = msg.acked
        seg = int(tb.seg)
        if acked[seg] or msg.lost:
            return False
        if at_dst and msg.dst_idx >= 0:  # ACK
            acked[seg] = True
            if all(acked):
                msg.t_done = float(t_end)
                msg.more = False
                self.ctx.stats["delivered_unicast"] += 1
                cb = self.receivers.get(msg.dst_idx)  # the destination's callback, if any
                if cb is not None:
                    cb(msg.packet, t_end)
            return False
        return True  # NACK (or no feedback)

    def rx_broadcast(self, msg: MacMessage, tb: TB, rx: np.ndarray, ok: np.ndarray,
                     cause: np.ndarray, t_end: int) -> None:
        """A broadcast TB was resolved at the radios ``rx`` (``ok``: received, else lost for
        ``cause``): record deliveries (a radio completes the packet once it holds every
        segment) and, for a traced message, the loss cause of each failed receiver (the last
        failure of a receiver wins); call the callbacks of the radios that completed it."""
        if rx.size == 0:
            return
        cap = self.gains.capacity  # every radio index is below it
        if self._pool_t.shape[1] < cap:
            self._grow_pool(cap, 0)
        got = msg.got
        if got is None:
            got = _NO_GOT
        elif got.shape[1] < cap:
            g = np.zeros((msg.n_seg, cap), dtype=bool)
            g[:, :got.shape[1]] = got
            msg.got = got = g
        if self._scratch.size < rx.size:
            self._scratch = np.empty(max(rx.size, 2 * self._scratch.size), dtype=np.int64)
        row = msg.row
        k = broadcast_tb(self._pool_t[row], got, int(tb.seg), self._pool_f[row], msg.traced,
                         rx, ok, cause, float(t_end), self._scratch)
        receivers = self.receivers
        if k == 0 or not receivers:
            return
        # the radios with a callback, fixed before any is called (a callback may change them)
        with_cb = [r for r in self._scratch[:k].tolist() if r in receivers]
        packet = msg.packet
        for r in with_cb:  # as deliver(r, ...): a callback may have removed a later one
            cb = receivers.get(r)
            if cb is not None:
                cb(packet, t_end)

    # ------------------------------------------------------------------ tracing
    def finalize(self, msg: MacMessage) -> None:
        """Write the message rows (:class:`~sgcp_des.radio.message_rows.MessageRows`) and
        forget the message (its pool row serves the next one)."""
        if msg.finalized:
            return
        self._forget(msg)
        if not msg.traced:
            if msg.row >= 0:
                self._pool_t[msg.row] = np.nan  # untraced: no loss causes were kept
                self._free.append(msg.row)
            return
        if msg.unicast:
            self.rows.unicast(msg.packet, msg.t_done, msg.drop, msg.fail_dst)
            return
        self.ensure_dests(msg)
        self._copy_dests()
        row = msg.row
        rows = self.rows
        pos = rows.reserve(self._pool_d.shape[1])
        k = take_rows(self._pool_t[row], self._pool_f[row], self._pool_d[row],
                      self.ctx.registry.node_arr, rows.dst, rows.t, rows.fail, pos)
        self._free.append(row)
        if k:
            rows.fill(k)
            rows.commit(msg.packet, msg.drop, k)

    def _forget(self, msg: MacMessage) -> None:
        """The message is final: no longer pending at the MAC or its node."""
        msg.finalized = True
        msg.more = False
        self.ctx.msgs.pop(msg.packet, None)
        msg.node.msgs.discard(msg.packet)

    def finalize_all(self, drop: str) -> int:
        """Finalize every message still pending, ``drop`` as the cause of those without one
        (end of run); returns how many."""
        pending = list(self.ctx.msgs.values())
        for msg in pending:
            self.ensure_dests(msg)
            msg.drop = msg.drop or drop
            self.finalize(msg)
        return len(pending)

    def ensure_dests(self, msg: MacMessage) -> None:
        """Fix the traced destinations (broadcast: listening nodes within the reporting
        range of the source now) and give the message its row of the reception pool."""
        if msg.first_tx_done:
            return
        msg.first_tx_done = True
        if msg.unicast:
            return
        cap = self.gains.capacity
        if self._pool_t.shape[1] < cap or not self._free:
            self._grow_pool(cap, 1)
        msg.row = self._free.pop()
        if msg.n_seg > 1:
            msg.got = np.zeros((msg.n_seg, cap), dtype=bool)
        if msg.traced:  # no message rows: no destinations needed
            if self._dests is None:
                self._dest_matrix()
            k = self._n_todo  # copied from the matrix before it is read
            if k == self._todo.shape[1]:
                self._todo = np.concatenate([self._todo, np.zeros_like(self._todo)], axis=1)
            self._todo[0, k] = msg.row
            self._todo[1, k] = msg.node.idx
            self._n_todo = k + 1

    def _dest_matrix(self) -> np.ndarray:
        """``(cap, cap)`` bool: ``[s, r]`` radio ``r`` listens, is within the reporting range
        of ``s`` (NaN distance: not) and is not ``s``; computed once per set of positions and
        listening radios, never changed afterwards (messages keep rows of it)."""
        mat = self._dests
        if mat is None:
            cap = self.gains.capacity
            listen = np.zeros(cap, dtype=bool)
            listen[[n.idx for n in self.ctx.nodes.values() if n.listening]] = True
            mat = self.gains.distance_m[:cap, :cap] <= self.ctx.report_range
            mat &= listen[None, :]
            np.fill_diagonal(mat, False)
            self._dests = mat
        return mat

    def _grow_pool(self, cols: int, rows: int) -> None:
        """Make the reception pool at least ``cols`` radios wide with ``rows`` free rows."""
        n, c = self._pool_t.shape
        cols = max(cols, c)
        add = max(rows - len(self._free), 0)
        if add:
            add = max(add, n, 16)
        if cols == c and add == 0:
            return
        self._copy_dests()
        t = np.full((n + add, cols), np.nan)
        f = np.full((n + add, cols), -1, dtype=np.int16)
        d = np.zeros((n + add, cols), dtype=bool)
        t[:n, :c] = self._pool_t
        f[:n, :c] = self._pool_f
        d[:n, :c] = self._pool_d
        self._pool_t, self._pool_f, self._pool_d = t, f, d
        self._free.extend(range(n + add - 1, n - 1, -1))
