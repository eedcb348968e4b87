"""SB-SPS flows (TS 38.321 5.22.1): :class:`SpsFlow`, what the upper layers hold, and
:class:`SpsScheduler`, the MAC's path from a submitted packet to the flow's next occasion.

Each packet goes on the flow's next reserved occasion. A packet that needs more subchannels
than reserved triggers a **size reselection** (new resource with enough subchannels, counted
in ``stats["sps_size_reselections"]``); a packet larger than one TB of ``K`` subchannels takes
its first segment on the reservation and the remaining segments as extra dynamic TBs. A
packet whose deadline comes before the next occasion also triggers a reselection (TS 38.321:
the grant does not meet the latency requirement). With ``MacConfig.blind_retx`` a broadcast
reservation holds that many further resources per period, within 32 slots (and one period)
of the occasion; every copy's SCI announces the period and the later copies. Occasions
without a packet are skipped (the counter counts transmissions).
"""

from __future__ import annotations

import numpy as np

from ..units import ms_to_slots
from .mode2 import SpsState, draw_reselection_counter
from .reservations import PlannedTB
from .types import BROADCAST, TB, Packet
from .ue_mac import MacContext, MacMessage, PacketIntake, TxPath, UeMac
from .ue_mac_selection import Reevaluation, Selector


class SpsFlow:
    """One semi-persistent flow of a node (SB-SPS reservation, TS 38.321 5.22.1).

    Created by :meth:`Sidelink.open_sps`; :meth:`submit` puts a packet on the next reserved
    occasion. ``state`` is the :class:`~sgcp_des.radio.mode2.SpsState` (resource, counter).
    """

    def __init__(self, scheduler: SpsScheduler, node: UeMac, size_bytes: int,
                 period_ms: float, priority: int) -> None:
        self._sched = scheduler
        self._node = node
        self.size_bytes = int(size_bytes)
        self.period_ms = float(period_ms)
        self.priority = int(priority)
        rri = ms_to_slots(period_ms, scheduler.ctx.mu)
        if rri <= 0:
            raise ValueError(f"SPS period {period_ms} ms is shorter than a slot")
        self.state = SpsState(rri_slots=rri, rri_ms=float(period_ms))
        self.closed = False
        #: (slot, subch_first, subch_count) of every reservation taken, in order (for tests
        #: and analysis of reselection behaviour)
        self.history: list[tuple[int, int, int]] = []
        #: the packet size last seen and its ``PacketIntake.segments`` at the broadcast MCS
        #: (a flow's packets mostly keep one size: the one-pass case skips the lookup)
        self._seg_size: int | None = None
        self._seg: tuple[int, tuple[int, ...]] = (0, ())

    @property
    def node_id(self) -> int:
        """Vehicle id of the flow's node."""
        return self._node.node_id

    @property
    def node(self) -> UeMac:
        """The MAC state of the flow's node."""
        return self._node

    def submit(self, packet: Packet) -> None:
        """Transmit ``packet`` on the flow's next reserved occasion (see the module doc): the
        common case in one pass (:meth:`SpsScheduler._on_occasion`), else the general path
        (:meth:`SpsScheduler.general`)."""
        sched = self._sched
        ctx = sched.ctx
        node = self._node
        if self.closed or ctx.nodes.get(node.node_id) is not node:
            sched.refuse(self)
            return
        stats = ctx.stats
        stats["packets"] += 1
        stats["packets_sps"] += 1
        if packet.dst == BROADCAST and sched._on_occasion(self, node, packet):
            return
        sched.general(self, node, packet)

    def close(self) -> None:
        """Stop the flow (its reservation is released; queued TBs stay on the air)."""
        self.closed = True
        self.state.active = False


class SpsScheduler:
    """Packets of SB-SPS flows onto their reservations (module doc)."""

    def __init__(self, ctx: MacContext, intake: PacketIntake, selector: Selector,
                 reeval: Reevaluation, tx: TxPath) -> None:
        self.ctx = ctx
        self.intake = intake
        self.sel = selector
        self.reeval = reeval
        self.tx = tx
        self._bmcs = int(ctx.scenario.phy.broadcast_mcs)  # mcs_for of a broadcast
        self._cc = bool(ctx.scenario.mode2.congestion_control)

    def open(self, node: UeMac, size_bytes: int, period_ms: float, priority: int) -> SpsFlow:
        """A new flow of ``node`` (expected packet size, period = RRI)."""
        flow = SpsFlow(self, node, size_bytes, period_ms, priority)
        node.flows.append(flow)
        return flow

    def refuse(self, flow: SpsFlow) -> None:
        """A packet of ``flow`` whose node left (dropped, counted) or that is closed
        (ValueError): :meth:`SpsFlow.submit`'s checks, in this order."""
        ctx = self.ctx
        node = flow._node
        if ctx.nodes.get(node.node_id) is not node:  # the node left: drop, count
            ctx.stats["dropped_on_leave"] += 1
            return
        raise ValueError(f"SPS flow of node {flow.node_id} is closed")

    def general(self, flow: SpsFlow, node: UeMac, packet: Packet) -> None:
        """A packet of ``flow`` past :meth:`SpsFlow.submit`'s checks, counters and one-pass
        case: size or latency reselection, congestion control, blind copies, re-evaluation,
        segments (module doc)."""
        ctx = self.ctx
        m2 = ctx.scenario.mode2
        mcs, unicast, dst_idx = self.intake.mcs_for(node, packet)
        L_need, seg_bytes = self.intake.segments(mcs, packet.size_bytes)
        msg = self.intake.new_msg(node, packet, mcs, unicast, dst_idx, seg_bytes)
        msg.harq_max = 0
        st = flow.state
        n = ctx.now_slot()
        last = ctx.last_slot(packet)
        occ = self._occasion(flow, msg, L_need, n, last)
        if occ < 0:
            return
        if m2.congestion_control:
            est = ([(occ, st.subch_count)] + [(occ + d, st.subch_count) for d, _ in st.rtx]
                   + [(n + ctx.t1, L_need)] * (len(seg_bytes) - 1))
            if not self.sel.cr_allows(node, packet.priority, est):
                self.tx.drop(msg, "cr_drops")
                return
        if occ in node.planned:  # another TB of this node already sits there: skip it
            occ = st.next_occasion(occ + 1)
            if occ > last:
                self.tx.drop(msg, "dropped_deadline")
                return
        signalled = st.signalled(occ)
        reserved_next = st.on_transmission(occ, node.rng, m2.p_keep, m2.reselection_min,
                                           m2.reselection_max)
        if st.rtx:
            self._chain(msg, flow, occ, reserved_next, signalled)
        elif (ctx.preempt if signalled else ctx.reeval) and occ - ctx.t3 > n:
            self.reeval.commit([PlannedTB(msg=msg, seg=0, retx=0, slot=occ,
                                          first=st.subch_first, count=st.subch_count,
                                          rri_slots=st.rri_slots, reserved_next=reserved_next,
                                          flow=flow, signalled=signalled)])
        else:
            self.tx.submit_tb(msg, occ, st.subch_first, st.subch_count, 0, 0,
                              rri_slots=st.rri_slots, reserved_next=reserved_next)
        if len(seg_bytes) > 1:
            self._extra_segments(msg, n, last, occ)

    def _on_occasion(self, flow: SpsFlow, node: UeMac, packet: Packet) -> bool:
        """The common case of :meth:`SpsFlow.submit` in one pass: a single-TB broadcast on
        the next occasion of an active reservation without copies, that occasion free of the
        node's other TBs, in time and put on the air at once (no check at ``m - T3`` pending,
        no congestion control). Returns False in any other case, having changed nothing but
        the flow's cached segments of the packet's size (the general path then decides).
        The steps and their order are the general path's, with
        :meth:`SpsState.next_occasion`, :meth:`SpsState.signalled`,
        :meth:`PacketIntake.new_msg`, the counter step of :meth:`SpsState.on_transmission`
        and ``TxPath._account`` + ``TxPath._send`` written out (one call per TB instead of
        ten). Those methods stay the reference: ``tests/unit/test_mac_fast_paths.py`` checks
        this pass against the general path, every table of a run (messages included)."""
        st = flow.state
        if not st.active or st.rtx or self._cc:
            return False
        size = packet.size_bytes
        if size == flow._seg_size:
            L_need, seg_bytes = flow._seg
        else:
            L_need, seg_bytes = flow._seg = self.intake.segments(self._bmcs, size)
            flow._seg_size = size
        count = st.subch_count
        if L_need > count or len(seg_bytes) != 1:
            return False
        ctx = self.ctx
        slot_us = ctx.slot_us
        n = int(ctx.env.now) // slot_us
        # SpsState.next_occasion(n)
        last_used = st.last_used
        s = n if n > last_used else last_used + 1
        occ = st.slot
        rri = st.rri_slots
        if s > occ:
            occ += -(-(s - occ) // rri) * rri
        planned = node.planned
        if occ > int(packet.deadline_us) // slot_us - 1 or occ in planned:
            return False
        # SpsState.signalled(occ)
        signalled = st.announced and last_used >= 0 and occ == last_used + rri
        if (ctx.preempt if signalled else ctx.reeval) and occ - ctx.t3 > n:
            return False
        # PacketIntake.new_msg (harq_max 0: no HARQ on SB-SPS)
        intake = self.intake
        intake._serial += 1
        msg = MacMessage(packet, node, False, -1, self._bmcs, seg_bytes, 0,
                         int(packet.t_created_us) >= ctx.warmup_us and intake.traced,
                         intake._serial, [], [], [False], [])
        ctx.msgs[packet] = msg
        node.msgs.add(packet)
        # SpsState.on_transmission
        if st.counter > 1:
            st.last_used = occ
            st.counter -= 1
            st.announced = True
            reserved_next = True
        else:
            m2 = ctx.scenario.mode2
            reserved_next = st.on_transmission(occ, node.rng, m2.p_keep, m2.reselection_min,
                                               m2.reselection_max)
        # TxPath._account, then TxPath._send
        tx = self.tx
        rx = tx.rx
        rx.ensure_dests(msg)
        planned[occ] = (count, int(packet.priority))
        msg.outstanding = 1
        msg.sent[0] = True
        ctx.stats["tbs"] += 1
        tb = TB(node.idx, occ, st.subch_first, count, self._bmcs, seg_bytes[0], packet, 0, 1,
                0, rri, reserved_next, (), ())
        ctx.medium.submit(tb, not ctx.lazy_ok or bool(rx.receivers))
        return True

    def _occasion(self, flow: SpsFlow, msg: MacMessage, L_need: int, n: int,
                  last: int) -> int:
        """The occasion of the flow's packet (message ``msg`` needing ``L_need`` subchannels,
        last slot ``last``): the next reserved one, or the first of a new reservation when the
        current one is released, too narrow or too late (module doc); -1 when the packet was
        dropped."""
        ctx = self.ctx
        st = flow.state
        occ = st.next_occasion(n) if st.active else -1
        if st.active and L_need > st.subch_count:
            ctx.stats["sps_size_reselections"] += 1
            st.active = False
        elif st.active and occ > last:
            ctx.stats["sps_latency_reselections"] += 1
            st.active = False
        if st.active:
            return occ
        t2 = min(ctx.t2, st.rri_slots, last - n)
        if t2 < ctx.t1:
            self.tx.drop(msg, "dropped_deadline")
            return -1
        return self._reselect(flow, msg, L_need, n, t2)

    def _reselect(self, flow: SpsFlow, msg: MacMessage, L_need: int, n: int, t2: int) -> int:
        """A new reservation for the flow (window ``[n + T1, n + t2]``): its first occasion,
        -1 when no resource was found (the packet is dropped)."""
        ctx = self.ctx
        st = flow.state
        node = msg.node
        m2 = ctx.scenario.mode2
        counter = draw_reselection_counter(node.rng, st.rri_ms, m2.reselection_min,
                                           m2.reselection_max)
        periods = self.sel.sps_periods(flow)
        copies = 1 if msg.unicast else 1 + int(ctx.scenario.mac.blind_retx)
        if copies > 1:
            slots, starts = self.sel.pick_chains(node, n, L_need, t2, 1, copies,
                                                 int(msg.packet.priority), flow, counter)[0]
        else:
            slots, starts = self.sel.pick(node, n, L_need, ctx.t1, t2, 1, rri=st.rri_slots,
                                          c_resel=counter, periods=periods, skip_flow=flow,
                                          prio=msg.packet.priority)
        if slots.size == 0:
            self.tx.drop(msg, "dropped_no_resource")
            return -1
        st.reserve(int(slots[0]), int(starts[0]), L_need, counter,
                   rtx=[(int(a - slots[0]), int(b)) for a, b in zip(slots[1:], starts[1:],
                                                                    strict=True)])
        flow.history.append((st.slot, st.subch_first, st.subch_count))
        ctx.stats["sps_reselections"] += 1
        return st.slot

    def _chain(self, msg: MacMessage, flow: SpsFlow, occ: int, reserved_next: bool,
               signalled: bool) -> None:
        """The first segment of an SPS packet on the occasion and its blind copies on the
        reservation's further resources of the period (those free of the node's other TBs)."""
        ctx = self.ctx
        st = flow.state
        chain: list[PlannedTB] = []
        res = [(occ, st.subch_first)] + [(occ + d, f) for d, f in st.rtx]
        for c, (slot, first) in enumerate(r for r in res if r[0] == occ
                                          or r[0] not in msg.node.planned):
            chain.append(PlannedTB(msg=msg, seg=0, retx=c, slot=slot, first=first,
                                   count=st.subch_count, rri_slots=st.rri_slots,
                                   reserved_next=reserved_next, flow=flow,
                                   signalled=signalled, chain=chain))
        ctx.stats["tbs_retx_blind"] += len(chain) - 1
        if ctx.reeval or ctx.preempt:
            self.reeval.commit(chain)
            return
        for p in chain:
            self.tx.book(p)
        for p in chain:
            self.tx.emit(p)

    def _extra_segments(self, msg: MacMessage, n: int, last: int, occ: int) -> None:
        """The segments of an oversized SPS packet after the first: extra dynamic TBs."""
        ctx = self.ctx
        t2 = min(ctx.t2, last - n)
        extra = msg.n_seg - 1
        K = ctx.phy.n_subch
        slots = starts = np.zeros(0, dtype=np.int64)
        if t2 >= ctx.t1:
            slots, starts = self.sel.pick(msg.node, n, K, ctx.t1, t2, extra,
                                          exclude=np.array([occ], dtype=np.int64),
                                          prio=msg.packet.priority)
        for j in range(min(extra, slots.size)):
            self.reeval.place(msg, int(slots[j]), int(starts[j]), K, j + 1)
        if slots.size < extra:
            ctx.stats["segments_unsent"] += extra - int(slots.size)
            ctx.count_drop(msg, "dropped_no_resource")
