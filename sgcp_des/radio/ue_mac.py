"""The per-node UE MAC state, the message record, and what every MAC role shares.

The sidelink MAC is split by role, as 5G-LENA splits its NR sidelink UE MAC:

* :class:`~sgcp_des.radio.mac.Sidelink` -- the facade the upper layers use;
* :class:`UeMac` -- the MAC state of one node (its planned TBs, SPS flows, messages);
* :class:`MacContext` -- clock, configuration, statistics and the message/node tables every
  role reads;
* :class:`TxPath` -- books a TB whose resource is selected and hands it to the medium;
* :class:`~sgcp_des.radio.ue_mac_selection.Selector` and
  :class:`~sgcp_des.radio.ue_mac_selection.Reevaluation` -- the Mode 2 selector glue (sensing
  based selection, re-evaluation and pre-emption at ``m - T3``);
* :class:`~sgcp_des.radio.harq.Harq` -- HARQ retransmission decisions;
* :class:`~sgcp_des.radio.reassembly.Reassembly` -- reception, delivery and message rows;
* :class:`~sgcp_des.radio.flows.SpsScheduler` and
  :class:`~sgcp_des.radio.ue_mac_grants.GrantScheduler` -- the SB-SPS and granted-resource
  send paths;
* :class:`~sgcp_des.radio.registry.RadioRegistry` -- radio index <-> node id, shared with
  the medium.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Scenario, t_proc_slots
from ..units import ms_to_slots, s_to_us
from .message_rows import DROP_OF_STAT
from .phy import Phy
from .registry import RadioRegistry
from .reservations import PlannedTB, announced
from .sensing_database import SensingDatabase, cr_window_slots
from .types import BROADCAST, TB, MediumPort, Packet

if TYPE_CHECKING:
    from .flows import SpsFlow
    from .reassembly import Reassembly


@dataclass(slots=True, eq=False)
class UeMac:
    """MAC state of one node (vehicle id ``node_id``, radio index ``idx``)."""

    node_id: int
    idx: int
    rng: np.random.Generator
    listening: bool = True
    #: own planned TBs not yet resolved: slot -> (subchannels, priority)
    planned: dict[int, tuple[int, int]] = field(default_factory=dict)
    flows: list[SpsFlow] = field(default_factory=list)
    msgs: set[Packet] = field(default_factory=set)


@dataclass(slots=True, eq=False)
class MacMessage:
    """Transmission and reception state of one packet."""

    packet: Packet
    node: UeMac
    unicast: bool
    dst_idx: int  # radio index of the unicast destination (-1: absent / broadcast)
    mcs: int
    seg_bytes: Sequence[int]  # never written (segments() shares one per size and MCS)
    harq_max: int
    traced: bool  # its rows are written (created after the warm-up, messages table on)
    serial: int  # creation order (the registry's pending watch)
    #: unicast: segments acknowledged
    acked: list[bool]
    #: unicast: HARQ retransmissions used per segment
    retx: list[int]
    #: first transmission committed, per segment
    sent: list[bool]
    nacks: list[tuple[int, int]]  # grant HARQ: (seg, tx slot)
    outstanding: int = 0  # TBs submitted, not yet resolved
    more: bool = False  # a grant process is alive and may still add TBs
    granted: bool = False  # sent on granted resources
    lost: bool = False  # a unicast segment can no longer arrive
    finalized: bool = False
    first_tx_done: bool = False  # destinations fixed
    #: broadcast: row of the reception pool (per-radio delivery times, loss causes and
    #: traced destinations, :class:`~sgcp_des.radio.reassembly.Reassembly`), -1: none yet
    row: int = -1
    #: multi-segment broadcast: (n_seg, cap) segments received per radio index
    got: np.ndarray | None = None
    t_done: float = math.nan  # unicast delivery time
    drop: str = ""  # why the MAC gave the packet up (a DROP_CAUSES name; "" while it tries)
    fail_dst: int = -1  # unicast: last radio loss cause at the destination (index in CAUSES)

    @property
    def n_seg(self) -> int:
        return len(self.seg_bytes)


#: the MAC's counters (``Sidelink.stats``), all starting at 0
STAT_KEYS = (
    "packets", "packets_sps", "tbs", "tbs_retx_harq", "tbs_retx_blind",
    "delivered_unicast", "dropped_on_leave", "dropped_deadline",
    "dropped_no_resource", "cr_drops", "cr_reduced",
    "sps_reselections", "sps_size_reselections", "sps_latency_reselections",
    "segments_unsent", "reevaluation_checks", "reevaluation_reselections",
    "preemption_checks", "preemption_reselections",
)


class MacContext:
    """Clock, configuration (in slots), counters, and the node and message tables of the MAC.

    ``msgs`` holds the messages not yet final in creation order (a message is forgotten when
    final), which the registry's pending watch relies on.
    """

    def __init__(self, env: Any, scenario: Scenario, phy: Phy, medium: MediumPort,
                 sensing: SensingDatabase, registry: RadioRegistry) -> None:
        self.env = env
        self.scenario = scenario
        self.phy = phy
        self.slot_us: int = phy.slot_us
        self.medium = medium
        self.sensing = sensing
        self.registry = registry
        m2, mac = scenario.mode2, scenario.mac
        mu = scenario.phy.numerology
        self.mu = mu
        self.t1 = int(m2.t1_slots)
        self.t2 = max(self.t1, ms_to_slots(m2.t2_ms, mu))
        #: reservation periods (slots) projecting unmonitored slots of a dynamic selection
        self.dyn_periods = ([ms_to_slots(p, mu) for p in m2.reservation_periods_ms]
                            if m2.reservation_periods_ms else
                            [ms_to_slots(scenario.traffic.beacon_period_ms, mu)])
        self.harq_gap = int(mac.harq_feedback_slots)
        self.grant_gap = max(self.harq_gap, 2)
        self.warmup_us = s_to_us(scenario.sim.warmup_s)
        self.report_range = float(scenario.sim.report_range_m)
        self.cr_a, self.cr_b = cr_window_slots(mu)
        _, t_proc1 = t_proc_slots(m2, mu)
        #: re-evaluation / pre-emption lead T3 = T_proc,1 (TS 38.214 8.1.4), slots
        self.t3 = int(t_proc1)
        self.reeval = bool(m2.reevaluation)
        self.preempt = bool(m2.preemption)
        self.prio_pre = (int(m2.preemption_priority_threshold)
                         if m2.preemption_priority_threshold > 0 else None)
        #: TBs no process awaits may be resolved lazily (in batches) by the medium
        self.lazy_ok = int(mac.resolve_batch_slots) > 0
        self.stats: dict[str, int | float] = dict.fromkeys(STAT_KEYS, 0)
        self.nodes: dict[int, UeMac] = {}
        self.node_of_idx: dict[int, UeMac] = {}
        self.msgs: dict[Packet, MacMessage] = {}
        self.removed: set[int] = set()  # node ids that left (late sends are dropped)

    def sync(self) -> None:
        """Let the medium resolve every slot that has ended (lazy resolution)."""
        self.medium.flush()

    def now_slot(self) -> int:
        """The slot containing the current simulation time."""
        return int(self.env.now) // self.slot_us

    def last_slot(self, packet: Packet) -> int:
        """Last slot whose end is at or before the packet's deadline."""
        return int(packet.deadline_us) // self.slot_us - 1

    def alive(self, p: PlannedTB) -> bool:
        """Whether the planned TB's message still tries and its node is still present."""
        msg = p.msg
        return not msg.finalized and self.nodes.get(msg.node.node_id) is msg.node

    def count_drop(self, msg: MacMessage, reason: str) -> None:
        """Count the packet as dropped for ``reason`` (a ``stats`` key of DROP_OF_STAT) and
        keep the first such reason as the drop cause of its message rows."""
        self.stats[reason] += 1
        msg.drop = msg.drop or DROP_OF_STAT[reason]


class TxPath:
    """From a selected resource to the medium: booking, the TB record, submission."""

    def __init__(self, ctx: MacContext, reassembly: Reassembly) -> None:
        self.ctx = ctx
        self.rx = reassembly

    def submit_tb(self, msg: MacMessage, slot: int, first: int, count: int, seg: int,
                  retx: int, rri_slots: int = 0, reserved_next: bool = False) -> None:
        """Put one TB on the air now (no re-evaluation or pre-emption check)."""
        slot, count, seg, retx = int(slot), int(count), int(seg), int(retx)
        self._account(msg, slot, count, seg, retx)
        self._send(msg, slot, int(first), count, seg, retx, int(rri_slots), bool(reserved_next),
                   (), ())

    def put(self, msg: MacMessage, slot: int, first: int, count: int, seg: int,
            retx: int) -> None:
        """:meth:`submit_tb` of a TB without a reservation whose arguments are already ints
        (the granted resources' path): no conversions."""
        self._account(msg, slot, count, seg, retx)
        self._send(msg, slot, first, count, seg, retx, 0, False, (), ())

    def book(self, p: PlannedTB) -> None:
        """Account a TB whose resource is selected: the node's planned slots, the message's
        outstanding TBs, the TB counter."""
        self._account(p.msg, p.slot, p.count, p.seg, p.retx)

    def _account(self, msg: MacMessage, slot: int, count: int, seg: int, retx: int) -> None:
        if not msg.first_tx_done:
            self.rx.ensure_dests(msg)
        msg.node.planned[slot] = (count, int(msg.packet.priority))
        msg.outstanding += 1
        if retx == 0:
            msg.sent[seg] = True
        self.ctx.stats["tbs"] += 1

    def emit(self, p: PlannedTB) -> None:
        """Hand a booked TB to the medium; its SCI announces the later copies of its chain."""
        p.emitted = True
        rtx_slots, rtx_first = ((), ()) if p.chain is None else announced(p)
        self._send(p.msg, p.slot, p.first, p.count, p.seg, p.retx, p.rri_slots,
                   p.reserved_next, rtx_slots, rtx_first)

    def _send(self, msg: MacMessage, slot: int, first: int, count: int, seg: int, retx: int,
              rri_slots: int, reserved_next: bool, rtx_slots: tuple[int, ...],
              rtx_first: tuple[int, ...]) -> None:
        """The TB record of a booked TB, to the medium (lazily when no process awaits it)."""
        tb = TB(msg.node.idx, slot, first, count, msg.mcs, int(msg.seg_bytes[seg]), msg.packet,
                seg, len(msg.seg_bytes), retx, rri_slots, reserved_next, rtx_slots, rtx_first)
        ctx = self.ctx
        if ctx.lazy_ok and not (msg.unicast or msg.granted or self.rx.receivers):
            ctx.medium.submit(tb, urgent=False)
        else:
            ctx.medium.submit(tb)

    def drop(self, msg: MacMessage, reason: str) -> None:
        """Give the packet up for ``reason`` (counted); final once no TB of it is in flight."""
        self.ctx.count_drop(msg, reason)
        self.rx.ensure_dests(msg)
        msg.more = False
        if msg.outstanding == 0:
            self.rx.finalize(msg)


class PacketIntake:
    """What a packet becomes in the MAC: its MCS (fixed broadcast MCS or link adaptation),
    its segments, and its :class:`MacMessage` record.

    Link adaptation (``PhyConfig.la_estimator``): ``mean`` (default) takes the link's mean SINR
    for a TB of ``L`` subchannels (the medium's ``link_mean_sinr_db``) and picks the highest
    MCS whose threshold is at most ``SINR_mean - margin(L)`` (:meth:`Phy.la_margin_db`);
    ``last`` uses the last measured (faded) SINR instead of the mean.
    """

    def __init__(self, ctx: MacContext, traced: bool) -> None:
        self.ctx = ctx
        self.traced = traced  # the messages table is written
        self._seg_cache: dict[tuple[int, int], tuple[int, tuple[int, ...]]] = {}
        self._serial = 0  # messages created (serials of MacMessage)
        self._harq_max = int(ctx.scenario.mac.harq_max_retx)

    @property
    def issued_serial(self) -> int:
        """Serial of the newest message."""
        return self._serial

    def link_sinr_db(self, a: UeMac, b: UeMac, L: int) -> float:
        """The SINR estimate link adaptation uses for ``a -> b`` at ``L`` subchannels, dB."""
        ctx = self.ctx
        if ctx.scenario.phy.la_estimator == "mean":
            return float(ctx.medium.link_mean_sinr_db(a.idx, b.idx, L))
        return float(ctx.medium.link_sinr_db(a.idx, b.idx))

    def mcs_for(self, node: UeMac, packet: Packet,
                n_subch: int | None = None) -> tuple[int, bool, int]:
        """(MCS, unicast?, destination radio index) of a packet: the fixed broadcast MCS, or
        unicast link adaptation for a TB of ``n_subch`` subchannels (default: estimated at K,
        then refined at the width the packet needs); ``la_default_mcs`` while the link was
        never measured."""
        ctx = self.ctx
        pc = ctx.scenario.phy
        if packet.dst == BROADCAST:
            return int(pc.broadcast_mcs), False, -1
        dst = ctx.nodes.get(int(packet.dst))
        if dst is None:
            return int(pc.la_default_mcs), True, -1
        phy = ctx.phy
        K = phy.n_subch
        L = K if n_subch is None else min(max(int(n_subch), 1), K)
        sinr = self.link_sinr_db(node, dst, L)
        if not np.isfinite(sinr):
            return int(pc.la_default_mcs), True, dst.idx
        ray = bool(ctx.scenario.channel.fast_fading)
        mcs = phy.la_mcs(sinr, phy.la_margin_db(L, ray), pc.unicast_mcs_max, L)
        if n_subch is None:
            L2 = phy.min_subchannels(mcs, packet.size_bytes)
            if L2 != L:  # SINR, margin and threshold depend on L: settle on the L used
                sinr = self.link_sinr_db(node, dst, L2)
                if np.isfinite(sinr):
                    mcs = phy.la_mcs(sinr, phy.la_margin_db(L2, ray), pc.unicast_mcs_max, L2)
        return int(mcs), True, dst.idx

    def segments(self, mcs: int, size: int) -> tuple[int, tuple[int, ...]]:
        """``(L, segment sizes)``: one TB on the fewest subchannels that carry ``size`` bytes,
        else TBs of ``K`` subchannels (the last one shorter)."""
        key = (int(mcs), int(size))
        hit = self._seg_cache.get(key)
        if hit is not None:
            return hit
        phy = self.ctx.phy
        K = phy.n_subch
        L = phy.min_subchannels(mcs, size)
        cap = int(phy.tb_bytes(mcs, L))
        if cap >= size:
            out: tuple[int, tuple[int, ...]] = (L, (int(size),))
        else:
            cap = int(phy.tb_bytes(mcs, K))
            if cap <= 0:
                raise ValueError(f"MCS {mcs} carries no payload on {K} subchannels")
            n = -(-int(size) // cap)
            out = (K, (cap,) * (n - 1) + (int(size) - cap * (n - 1),))
        self._seg_cache[key] = out
        return out

    def new_msg(self, node: UeMac, packet: Packet, mcs: int, unicast: bool, dst_idx: int,
                seg_bytes: Sequence[int]) -> MacMessage:
        """The message record of ``packet`` (registered as pending)."""
        ctx = self.ctx
        n_seg = len(seg_bytes)
        self._serial += 1
        # all positional (acked, retx, sent, nacks last): the cheapest construction
        msg = MacMessage(packet, node, unicast, dst_idx, mcs, seg_bytes, self._harq_max,
                         int(packet.t_created_us) >= ctx.warmup_us and self.traced,
                         self._serial, [False] * n_seg if unicast else [],
                         [0] * n_seg if unicast else [], [False] * n_seg, [])
        ctx.msgs[packet] = msg
        node.msgs.add(packet)
        return msg
