"""Mode 2 selector glue of the MAC: sensing-based resource choice for a node, congestion
control, and re-evaluation / pre-emption at ``m - T3``.

:class:`Selector` turns a node's request (window, width, count, reservation period) into
resources through :func:`~sgcp_des.radio.mode2.select_candidates` (TS 38.214 8.1.4) and
:func:`~sgcp_des.radio.mode2.choose`, keeping the node's own TBs and SPS occasions out.
:class:`Reevaluation` holds a dynamic or SB-SPS TB as a
:class:`~sgcp_des.radio.reservations.PlannedTB` until slot ``m - T3`` (T3 = T_proc,1) of its
resource ``m``; then a resource no SCI announced yet is re-evaluated, an announced one checked
for pre-emption, and a reported resource is replaced (an SB-SPS reservation follows it) before
the TB goes to the medium (TS 38.321 5.22.1.2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from ..units import ms_to_slots
from .mode2 import channel_occupancy_ratio, cr_limit
from .reservations import RESERVATION_SPAN_SLOTS, PlannedTB, pick_chain, span_rows
from .selection import (
    CandidateSet,
    choose,
    keep_lowest_srssi,
    preemption,
    reevaluation,
    select_candidates,
    srssi_metric,
    srssi_step_slots,
)
from .sensing_database import N_PRIORITIES
from .ue_mac import MacContext, MacMessage, TxPath, UeMac
from .wakeup import Call

if TYPE_CHECKING:
    from .flows import SpsFlow


class Selector:
    """Resource selection for one node at a time (module doc)."""

    def __init__(self, ctx: MacContext) -> None:
        self.ctx = ctx
        m2 = ctx.scenario.mode2
        # the selection's constants (Mode2Config), read once
        self._th_dbm = m2.rsrp_threshold_dbm
        self._step_db = m2.rsrp_step_db
        self._ratio = m2.min_candidate_ratio
        #: the pool's reservation periods (slots), None: each flow's own RRI (sps_periods)
        self._pool_periods = (tuple(ms_to_slots(p, ctx.mu) for p in m2.reservation_periods_ms)
                              if m2.reservation_periods_ms else None)

    def busy_slots(self, node: UeMac, first: int, last: int,
                   skip_flow: SpsFlow | None = None) -> np.ndarray:
        """Slots in ``[first, last]`` where ``node`` already transmits or has an SPS
        occasion reserved."""
        return np.asarray(self.busy_list(node, first, last, skip_flow), dtype=np.int64)

    @staticmethod
    def busy_list(node: UeMac, first: int, last: int,
                   skip_flow: SpsFlow | None) -> list[int]:
        """:meth:`busy_slots` as a list."""
        out = [s for s in node.planned if first <= s <= last]
        for f in node.flows:
            if f is not skip_flow and not f.closed:
                out.extend(f.state.reserved_list(first, last))
        return out

    def cr_allows(self, node: UeMac, priority: int,
                  slots_subch: list[tuple[int, int]]) -> bool:
        """Whether the TBs ``[(slot, subchannels), ...]`` keep the CR of ``priority``'s class
        within the ETSI TS 103 574 limit for the CBR measured now (TS 38.214 8.1.6)."""
        ctx = self.ctx
        ctx.sync()
        n = ctx.now_slot()
        limit = cr_limit(ctx.sensing.cbr(node.idx, n), priority)
        if math.isinf(limit):
            return True
        past = ctx.sensing.own_subchannels(node.idx, n - ctx.cr_a, n - 1)
        planned = np.zeros(N_PRIORITIES, dtype=np.int64)
        for s, (ns, pr) in node.planned.items():
            if n <= s <= n + ctx.cr_b:
                planned[min(max(pr, 1), N_PRIORITIES) - 1] += ns
        p = min(max(int(priority), 1), N_PRIORITIES) - 1
        planned[p] += sum(ns for s, ns in slots_subch if n <= s <= n + ctx.cr_b)
        cr = channel_occupancy_ratio(past, planned, ctx.mu, ctx.phy.n_subch)
        return bool(cr[p] <= limit)

    def pick(self, node: UeMac, n: int, L: int, t1: int, t2: int, count: int,
             rri: int = 0, c_resel: int = 1, periods: Sequence[int] | None = None,
             skip_flow: SpsFlow | None = None,
             exclude: np.ndarray | None = None,
             *, prio: int) -> tuple[np.ndarray, np.ndarray]:
        """Choose ``count`` resources (absolute slots, start subchannels) in distinct slots
        of ``[n + t1, n + t2]`` by sensing-based selection; slots the sensed set cannot
        provide are taken uniformly among the remaining non-busy slots (the UE transmits
        rather than drop, as TS 38.321 leaves the choice to the UE)."""
        self.ctx.sync()
        busy = self.busy_slots(node, n + t1, n + t2, skip_flow)
        if exclude is not None and exclude.size:
            busy = np.concatenate([busy, exclude])
        cs = self.ranked(node, self.candidates(node, n, L, t1, t2, rri, c_resel, periods,
                                               busy, prio), rri)
        rows, starts = choose(cs.mask, node.rng, count, distinct_slots=True)
        if rows.size < count:
            rest = cs.pool_grid()
            if busy.size:
                b = busy - cs.slot0
                rest[b[(b >= 0) & (b < rest.shape[0])]] = False
            rest[rows] = False
            r2, s2 = choose(rest, node.rng, count - rows.size, distinct_slots=True)
            rows = np.concatenate([rows, r2])
            starts = np.concatenate([starts, s2])
            order = np.argsort(rows, kind="stable")
            rows, starts = rows[order], starts[order]
        return rows + cs.slot0, starts

    def ranked(self, node: UeMac, cs: CandidateSet, rri: int) -> CandidateSet:
        """With ``mode2.sensing_ranking = "s_rssi"`` (LTE Mode 4): S_B, the X % of S_A with the
        lowest S-RSSI (TS 36.213 14.1.1.6 step 8), in place of S_A."""
        sensing = self.ctx.sensing
        if sensing.srssi_ranking:
            cs.mask = keep_lowest_srssi(
                cs.mask, srssi_metric(sensing, node.idx, cs,
                                      srssi_step_slots(rri, self.ctx.mu)),
                self.ctx.scenario.mode2.min_candidate_ratio, cs.n_total)
        return cs

    def candidates(self, node: UeMac, n: int, L: int, t1: int, t2: int, rri: int,
                   c_resel: int, periods: Sequence[int] | None, busy: np.ndarray,
                   prio: int) -> CandidateSet:
        """S_A of ``node`` in slot ``n`` (TS 38.214 8.1.4 steps 4-7, TX priority ``prio``)."""
        return select_candidates(self.ctx.sensing, node.idx, n, L, t1, t2, rri, self._th_dbm,
                                 rsrp_step_db=self._step_db, min_candidate_ratio=self._ratio,
                                 c_resel=c_resel,
                                 periods_slots=periods if periods is not None else (
                                     (rri,) if rri > 0 else self.ctx.dyn_periods),
                                 busy_slots=busy, prio_tx=prio)

    def pick_chains(self, node: UeMac, n: int, L: int, t2: int, n_seg: int, copies: int,
                    prio: int, flow: SpsFlow | None = None,
                    c_resel: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per segment, ``copies`` resources (absolute slots, starts) within 32 slots of each
        other (:func:`~sgcp_des.radio.reservations.pick_chain`), all in distinct slots of
        ``[n + T1, n + t2]``; an empty chain when a segment found no slot. With ``flow``: the
        resources of a new SB-SPS reservation, sensed with its period and ``c_resel``, and
        also less than one period apart."""
        ctx = self.ctx
        ctx.sync()
        rri, periods = (0, None) if flow is None else (flow.state.rri_slots,
                                                       self.sps_periods(flow))
        busy = self.busy_slots(node, n + ctx.t1, n + t2, flow)
        cs = self.ranked(node, self.candidates(node, n, L, ctx.t1, t2, rri, c_resel,
                                               periods, busy, prio), rri)
        free = np.ones(cs.mask.shape[0], dtype=bool)
        b = busy - cs.slot0
        free[b[(b >= 0) & (b < free.size)]] = False
        out = []
        for _ in range(n_seg):
            rows, starts = pick_chain(cs.mask & free[:, None],
                                      cs.pool_grid() & free[:, None],
                                      node.rng, copies, span=self.chain_span(flow))
            free[rows] = False
            out.append((rows + cs.slot0, starts))
        return out

    @staticmethod
    def chain_span(flow: SpsFlow | None) -> int:
        """Largest slot distance between copies of a TB: 31 (SCI 1-A), below one period."""
        if flow is None:
            return RESERVATION_SPAN_SLOTS
        return min(RESERVATION_SPAN_SLOTS, flow.state.rri_slots - 1)

    def sps_periods(self, flow: SpsFlow) -> Sequence[int]:
        """Reservation periods (slots) projecting the unmonitored slots of an SPS selection:
        the pool's list, or the flow's own RRI."""
        pool = self._pool_periods
        return pool if pool is not None else (flow.state.rri_slots,)


class Reevaluation:
    """Re-evaluation and pre-emption checks of planned TBs (module doc)."""

    def __init__(self, ctx: MacContext, selector: Selector, tx: TxPath) -> None:
        self.ctx = ctx
        self.sel = selector
        self.tx = tx

    def commit(self, items: list[PlannedTB]) -> None:
        """Book a TB (or the chain of copies of one TB, sorted by slot) and put it on the
        air, after a re-evaluation (not yet signalled) or pre-emption (signalled) check in
        slot ``m - T3`` when that check is switched on and ``m - T3`` is still to come."""
        ctx = self.ctx
        for p in items:
            self.tx.book(p)
        head = items[0]
        on = ctx.preempt if head.signalled else ctx.reeval
        if on and head.slot - ctx.t3 > ctx.now_slot():
            self._at_slot(head.slot - ctx.t3, partial(self._check_head, items))
        else:
            self._release(items)

    def place(self, msg: MacMessage, slot: int, first: int, L: int, seg: int) -> None:
        """A dynamic first transmission: straight on the air unless re-evaluation applies."""
        if self.ctx.reeval:
            self.commit([PlannedTB(msg=msg, seg=seg, retx=0, slot=slot, first=first,
                                   count=L)])
        else:
            self.tx.submit_tb(msg, slot, first, L, seg, 0)

    def _at_slot(self, slot: int, fn: Callable[[], None]) -> None:
        """Call ``fn()`` at the start of ``slot``."""
        env = self.ctx.env
        # a Call is scheduled as that timeout with the callback appended would be
        Call(env, int(slot) * self.ctx.slot_us - int(env.now), lambda _ev: fn())

    def _release(self, items: list[PlannedTB]) -> None:
        """Put the first TB of ``items`` on the air; the later copies its SCI announces follow
        now, or after their own check in slot ``m - T3``: pre-emption once the first copy's
        SCI is sent, re-evaluation again when ``m - T3`` comes before that."""
        ctx = self.ctx
        items.sort(key=lambda q: q.slot)
        if items[0].chain is not None:  # a move may have reordered the copies
            for c, q in enumerate(items):
                q.retx = c
        head = items[0]
        self.tx.emit(head)
        n = ctx.now_slot()
        for q in items[1:]:
            # announced by an earlier period's SCI, or by the first copy's once it is sent
            q.signalled = q.signalled or q.slot - ctx.t3 > head.slot
            on = ctx.preempt if q.signalled else ctx.reeval
            if on and q.slot - ctx.t3 > n:
                self._at_slot(q.slot - ctx.t3, partial(self._check_one, q))
            else:
                self.tx.emit(q)

    def _check_head(self, items: list[PlannedTB]) -> None:
        if not self.ctx.alive(items[0]):
            return
        head = items[0]
        self._check(items if not head.signalled else [head],
                    "preemption" if head.signalled else "reevaluation")
        self._release(items)

    def _check_one(self, p: PlannedTB) -> None:
        if self.ctx.alive(p):
            self._check([p], "preemption" if p.signalled else "reevaluation")
            self.tx.emit(p)

    def _check(self, ps: list[PlannedTB], kind: str) -> None:
        """Re-evaluate (or check for pre-emption) the resources of ``ps`` (one TB, or the
        copies of one TB) in the current slot ``n = m - T3`` (TS 38.214 8.1.4) and move every
        resource reported to a new one (TS 38.321 5.22.1.2)."""
        ctx = self.ctx
        ctx.sync()
        p0 = ps[0]
        msg, n = p0.msg, ctx.now_slot()
        prio = int(msg.packet.priority)
        L, t2, rri, c_resel, periods = self._check_params(p0, n)
        ctx.stats[f"{kind}_checks"] += len(ps)
        if t2 < ctx.t1:
            return
        own = {q.slot for q in ps}
        busy = np.asarray([b for b in self.sel.busy_list(msg.node, n + ctx.t1, n + t2,
                                                          p0.flow)
                           if b not in own], dtype=np.int64)
        cs = self.sel.candidates(msg.node, n, L, ctx.t1, t2, rri, c_resel, periods, busy,
                                 prio)
        res = [(q.slot, q.first) for q in ps]
        if kind == "reevaluation":
            flags = reevaluation(cs, res)
        else:
            m2 = ctx.scenario.mode2
            flags = preemption(ctx.sensing, msg.node.idx, n, cs, res, prio,
                               m2.rsrp_threshold_dbm, rri_slots=rri, c_resel=c_resel,
                               prio_pre=ctx.prio_pre, per_pair=True)
        for q, flag in zip(ps, flags, strict=True):
            if flag and self._move(q, cs, busy):
                ctx.stats[f"{kind}_reselections"] += 1

    def _check_params(self, p: PlannedTB, n: int) -> tuple[int, int, int, int,
                                                          Sequence[int]]:
        """``(L, T2, P_rsvp_TX, C_resel, periods)`` of the selection a check repeats in slot
        ``n``: the SPS flow's reservation, or a dynamic TB's window up to its deadline."""
        ctx = self.ctx
        last = ctx.last_slot(p.msg.packet) - n
        flow = p.flow
        if flow is None:
            return p.count, min(ctx.t2, last), 0, 1, ctx.dyn_periods
        st = flow.state
        return (st.subch_count, min(ctx.t2, st.rri_slots, last), st.rri_slots,
                max(st.counter + 1, 1), self.sel.sps_periods(flow))

    def _move(self, p: PlannedTB, cs: CandidateSet, busy: np.ndarray) -> bool:
        """Replace the resource of ``p`` by one uniform among the candidates of ``cs`` in slots
        free of the node's TBs, keeping ``p``'s chain within 32 slots; False when S_A has
        none (the TB keeps its resource)."""
        rows_n = cs.mask.shape[0]
        others = [q.slot - cs.slot0 for q in (p.chain or []) if q is not p]
        ok = span_rows(others, rows_n, self.sel.chain_span(p.flow))
        free = np.ones(rows_n, dtype=bool)
        taken = np.concatenate([busy, np.asarray(others, dtype=np.int64) + cs.slot0])
        b = taken - cs.slot0
        free[b[(b >= 0) & (b < rows_n)]] = False
        free &= ok
        r, s = choose(cs.mask & free[:, None], p.msg.node.rng, 1)
        if r.size == 0:
            return False
        node = p.msg.node
        node.planned.pop(p.slot, None)
        p.slot, p.first = int(r[0]) + cs.slot0, int(s[0])
        node.planned[p.slot] = (p.count, int(p.msg.packet.priority))
        if p.flow is not None:
            if p.chain is None:
                p.flow.state.move(p.slot, p.first)
            else:
                p.flow.state.set_chain([(q.slot, q.first) for q in p.chain])
            p.flow.history.append((p.flow.state.slot, p.flow.state.subch_first, p.count))
        return True
