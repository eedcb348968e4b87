"""Sending on granted resources (the planner's grants, :mod:`sgcp_des.protocol.dataplane`).

A list of packets goes on the granted resources ``(slot, subch_first, subch_count)``, at the
grant's MCS when given, one TB spanning all of a resource's subchannels per slot, a TB never
carrying two packets. The resources are used in slot order; each is decided lazily, in the
middle of the slot before it (one SimPy wake-up per resource for the whole list), when the
outcomes of every slot up to two slots before it are known: a pending HARQ retransmission
whose feedback has arrived (:meth:`~sgcp_des.radio.harq.Harq.grant_pick`) goes first, else
the next new segment (packets in order). Segments are sized for the resources in order; a
segment only goes on a resource that can carry it. Granted resources are not re-evaluated.
"""

from __future__ import annotations

from bisect import bisect_left
from itertools import accumulate

from simpy.events import URGENT

from .harq import Harq
from .reassembly import Reassembly
from .types import Packet
from .ue_mac import MacContext, MacMessage, PacketIntake, TxPath, UeMac
from .wakeup import Rearmed, fail_as_process

Resource = tuple[int, int, int]


class GrantScheduler:
    """Packets onto granted resources (module doc)."""

    def __init__(self, ctx: MacContext, intake: PacketIntake, harq: Harq, tx: TxPath,
                 reassembly: Reassembly) -> None:
        self.ctx = ctx
        self.intake = intake
        self.harq = harq
        self.tx = tx
        self.rx = reassembly

    def capacity_bytes(self, grant: list[Resource], mcs: int, reserve_slots: int = 0) -> int:
        """Bytes the resources ``grant`` carry in new TBs at ``mcs``, the last
        ``reserve_slots`` resources kept for HARQ retransmissions."""
        res = sorted(grant, key=lambda r: r[0])
        res = res[:max(0, len(res) - int(reserve_slots))]
        return int(sum(int(self.ctx.phy.tb_bytes(int(mcs), int(c))) for _, _, c in res))

    def send(self, node: UeMac, packets: list[Packet], grant: list[Resource],
             mcs: int | None) -> None:
        """``packets`` of ``node`` on ``grant`` (module doc); ``mcs`` None: link adaptation
        for the grant's widest resource."""
        ctx = self.ctx
        src = node.node_id
        res = sorted(((int(s), int(f), int(c)) for s, f, c in grant), key=lambda r: r[0])
        width = max((c for _, _, c in res), default=ctx.phy.n_subch)
        msgs = []
        # per destination: link adaptation at the grant's width (the medium's state does not
        # change within this call); per MCS: the capacities of the resources
        la: dict[int, tuple[int, bool, int]] = {}
        caps: dict[int, tuple[list[int], list[int]]] = {}
        for packet in packets:
            if int(packet.src) != src:
                raise ValueError("send_on_grant: packets of several nodes")
            ctx.stats["packets"] += 1
            dst = int(packet.dst)
            hit = la.get(dst)
            if hit is None:
                hit = la[dst] = self.intake.mcs_for(node, packet, width)
            m, unicast, dst_idx = hit
            if mcs is not None:
                m = int(mcs)
            cap = caps.get(m)
            if cap is None:
                cap = caps[m] = self._capacities(m, res)
            msg = self.intake.new_msg(node, packet, m, unicast, dst_idx,
                                      self._segments(int(packet.size_bytes), *cap))
            if not unicast:
                msg.harq_max = 0
            msg.more = True
            msg.granted = True
            msgs.append(msg)
        self._start(msgs, res)

    def _capacities(self, mcs: int, res: list[Resource]) -> tuple[list[int], list[int]]:
        """Bytes per resource at ``mcs``, in order, resources carrying nothing left out, and
        their running sums."""
        tbb = self.ctx.phy.tb_bytes
        caps = [b for _, _, cnt in res if (b := int(tbb(mcs, cnt))) > 0]
        return caps, list(accumulate(caps))

    @staticmethod
    def _segments(size: int, caps: list[int], cum: list[int]) -> list[int]:
        """Segment sizes of a ``size``-byte packet on the resources in order (one TB each,
        ``caps`` bytes each, running sums ``cum``): whole resources, the last one partly
        filled; what the grant cannot carry goes in one more segment."""
        if size <= 0:
            return [1]
        k = bisect_left(cum, size)  # the first resource where the packet is complete
        if k < len(caps):
            return caps[:k] + [size - (cum[k - 1] if k else 0)]
        return caps + [size - cum[-1]] if caps else [size]

    def _start(self, msgs: list[MacMessage], res: list[Resource]) -> None:
        """Decide the resources of the grant from an event at the current instant, as a
        process started now would (:class:`_GrantRun`)."""
        _GrantRun(self, msgs, res)

    @staticmethod
    def _next_new(queue: list[tuple[MacMessage, int]], qi: int,
                  cap: int) -> tuple[MacMessage | None, int, int]:
        """``(message, segment, next queue position)`` of the next new segment if it fits
        ``cap`` bytes (messages given up are skipped), else ``(None, -1, position)``."""
        while qi < len(queue):
            m, j = queue[qi]
            if m.finalized or m.lost:
                qi += 1
                continue
            if m.seg_bytes[j] <= cap:
                return m, j, qi + 1
            break
        return None, -1, qi

    def _close(self, msgs: list[MacMessage]) -> None:
        """The grant is over: count what stayed unsent, finalize what is complete."""
        for m in msgs:
            unsent = m.sent.count(False)
            if unsent and not m.finalized:
                self.ctx.stats["segments_unsent"] += unsent
                self.ctx.count_drop(m, "dropped_deadline")
            m.more = False
            m.nacks.clear()
            if m.outstanding == 0 and not m.finalized:
                self.rx.finalize(m)


class _GrantRun:
    """One grant's resources decided in slot order, each half a slot before it (module doc).

    Driven by one :class:`~sgcp_des.radio.wakeup.Rearmed` event: its first firing is
    scheduled as a SimPy process's start is (URGENT, now), every later one as that process's
    timeout to the next decision time would be (NORMAL), so every event that touches the
    model runs in the same order as with a process, without a generator resumed, a timeout
    made per resource or a process-end event. An exception of a wake-up surfaces as the
    process's failure did (:func:`~sgcp_des.radio.wakeup.fail_as_process`)."""

    __slots__ = ("sched", "msgs", "res", "i", "waited", "last", "queue", "qi", "live",
                 "harq", "mcs0")

    def __init__(self, sched: GrantScheduler, msgs: list[MacMessage],
                 res: list[Resource]) -> None:
        self.sched = sched
        self.msgs = msgs
        self.res = res
        self.i = 0  # next resource
        self.waited = False  # the wake-up for res[i] has fired
        self.qi = 0
        self.live = 0  # msgs[:live] are final or lost (for good: neither state is undone)
        # the event holds the run (its callback), not the other way round: no reference cycle,
        # so a finished run and its messages are freed at once, not by the cyclic collector
        Rearmed(sched.ctx.env, self._begin).arm(0, URGENT)

    def _begin(self, event: Rearmed) -> None:
        """The first wake-up (the process's start): the grant's fixed fields, computed here
        as the process did (an error in them fails like the process did, not the caller of
        :meth:`GrantScheduler.send`), then :meth:`_step`, which handles every later one."""
        msgs = self.msgs
        try:
            self.last = min(self.sched.ctx.last_slot(m.packet) for m in msgs)
            self.queue = [(m, j) for m in msgs for j in range(m.n_seg)]
            self.mcs0 = int(msgs[0].mcs)
            # only a unicast TB gets a NACK (Harq.on_nack): a grant of broadcasts has no HARQ
            self.harq = any(m.unicast for m in msgs)
        except Exception as e:
            fail_as_process(event.env, e)
            return
        event.fn = self._step
        self._step(event)

    def _step(self, event: Rearmed) -> None:
        """Decide the resources due now; re-arm ``event`` for the next one or close the
        grant."""
        sched = self.sched
        ctx = sched.ctx
        env = ctx.env
        # the body's exceptions (tx.put -> Medium.submit, HARQ, finalize) fail as the
        # generator's failed its process (free on 3.11 when nothing raises)
        try:
            slot_us = ctx.slot_us
            half = slot_us // 2
            msgs, res, last = self.msgs, self.res, self.last
            n_msgs = len(msgs)
            planned = msgs[0].node.planned
            # (the time cannot move within a callback: read once)
            now = env.now
            now_slot = int(now) // slot_us
            i, waited = self.i, self.waited
            while i < len(res):
                slot, first, count = res[i]
                if slot > last:
                    break
                if not waited:
                    t_dec = slot * slot_us - half
                    if t_dec > now:
                        self.i, self.waited = i, True
                        event.arm(t_dec - int(now))
                        return
                waited = False
                i += 1
                live = self.live
                while live < n_msgs and (msgs[live].finalized or msgs[live].lost):
                    live += 1
                self.live = live
                if live == n_msgs:
                    break
                if slot < now_slot or slot in planned:
                    continue
                cap = int(ctx.phy.tb_bytes(self.mcs0, count))
                # msgs[:live] are final or lost: grant_pick skips them, so they are not scanned
                pick, seg, retx = (sched.harq.grant_pick(msgs[live:] if live else msgs, slot,
                                                         cap)
                                   if self.harq else (None, -1, 0))
                if pick is None:
                    pick, seg, self.qi = sched._next_new(self.queue, self.qi, cap)
                if pick is None:
                    if self.qi >= len(self.queue) and not any(m.nacks for m in msgs) and all(
                            m.outstanding == 0 for m in msgs):
                        break  # all sent and resolved, nothing to retransmit
                    continue
                if retx:
                    ctx.stats["tbs_retx_harq"] += 1
                sched.tx.put(pick, slot, first, count, seg, retx)
            self.i = len(res)
            sched._close(msgs)
        except Exception as e:
            fail_as_process(env, e)
