"""HARQ of unicast packets (PSFCH feedback ideal and free of resources).

After a NACK (the medium's outcome at the destination), a dynamic unicast segment gets a
retransmission selected dynamically no earlier than ``harq_feedback_slots`` after the failed
TB, up to ``harq_max_retx`` times per segment and within the packet's deadline; a packet on
granted resources keeps the NACK until a later resource of its grant carries the
retransmission (:meth:`Harq.grant_pick`, once ``max(harq_feedback_slots, 2)`` slots have
passed: TS 38.331 sl-MinTimeGapPSFCH is 2 or 3 slots). A segment out of budget, deadline or
resources makes the packet lost.
"""

from __future__ import annotations

from .types import TB
from .ue_mac import MacContext, MacMessage, TxPath
from .ue_mac_selection import Selector


class Harq:
    """Retransmission decisions after a NACK (module doc)."""

    def __init__(self, ctx: MacContext, selector: Selector, tx: TxPath) -> None:
        self.ctx = ctx
        self.sel = selector
        self.tx = tx

    def on_nack(self, msg: MacMessage, tb: TB) -> None:
        """Unicast TB ``tb`` of ``msg`` failed at its destination (or got no feedback)."""
        seg = int(tb.seg)
        if msg.retx[seg] >= msg.harq_max:
            msg.lost = True
            return
        if msg.granted:
            if msg.more:
                msg.nacks.append((seg, int(tb.slot)))
            else:
                msg.lost = True
            return
        ctx = self.ctx
        n = ctx.now_slot()
        last = ctx.last_slot(msg.packet)
        t1 = max(ctx.t1, int(tb.slot) + ctx.harq_gap - n)
        t2 = min(ctx.t2, last - n)
        if t2 < t1:
            msg.lost = True
            return
        slots, starts = self.sel.pick(msg.node, n, int(tb.subch_count), t1, t2, 1,
                                      prio=msg.packet.priority)
        if slots.size == 0:
            msg.lost = True
            return
        msg.retx[seg] += 1
        ctx.stats["tbs_retx_harq"] += 1
        self.tx.submit_tb(msg, slots[0], starts[0], int(tb.subch_count), seg,
                          int(msg.retx[seg]))

    def grant_pick(self, msgs: list[MacMessage], slot: int,
                   cap: int) -> tuple[MacMessage | None, int, int]:
        """``(message, segment, retransmission index)`` of the first pending HARQ
        retransmission whose feedback has arrived by ``slot`` and that fits ``cap`` bytes
        (taken off the NACK list, its count raised); ``(None, -1, 0)`` if none."""
        gap = self.ctx.grant_gap
        for m in msgs:
            if not m.nacks or m.finalized or m.lost:
                continue
            for k, (s_nack, t_nack) in enumerate(m.nacks):
                if t_nack + gap <= slot and m.seg_bytes[s_nack] <= cap:
                    del m.nacks[k]
                    m.retx[s_nack] += 1
                    return m, s_nack, int(m.retx[s_nack])
        return None, -1, 0
