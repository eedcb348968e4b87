"""Sidelink MAC: per-radio queues, segmentation, HARQ, Mode 2 resource choice, and the
:class:`Sidelink` facade -- the only radio API the upper layers use.

The facade owns the radio stack of a run: :class:`~sgcp_des.radio.phy.Phy`,
:class:`~sgcp_des.radio.channel.GainModel`, :class:`~sgcp_des.radio.mode2.SensingDatabase`
and :class:`~sgcp_des.radio.medium.Medium` (which calls back :meth:`Sidelink.on_slot` at the
end of every busy slot). Upper layers add/move/remove nodes (vehicle ids), register receive
callbacks, and hand over :class:`~sgcp_des.radio.types.Packet` objects:

* :meth:`Sidelink.send` without a grant: **dynamic selection** (TS 38.214 8.1.4 with no
  reservation, window ``[n + T1, n + min(T2, PDB)]``); a packet larger than one TB of ``K``
  subchannels is segmented into TBs of ``L = K`` subchannels in distinct slots; broadcast uses
  ``PhyConfig.broadcast_mcs`` and ``MacConfig.blind_retx`` blind retransmissions per segment
  (a chain of copies in further distinct slots of the same window, all within 32 slots, whose
  SCIs announce the later copies, :mod:`~sgcp_des.radio.reservations`); unicast uses link
  adaptation (below) and
  HARQ: after a NACK (the medium's outcome at the
  destination) a retransmission is selected dynamically no earlier than
  ``harq_feedback_slots`` after the failed TB, up to ``harq_max_retx`` times per segment.
* :meth:`Sidelink.send_on_grant` (and :meth:`Sidelink.send` with a grant): a list of
  packets on the granted resources ``(slot, subch_first, subch_count)``, at the grant's MCS
  when given (the planner's link adaptation, :mod:`sgcp_des.protocol.dataplane`), one TB
  spanning all of a resource's subchannels per slot, a TB never carrying two packets. The
  resources are used in slot order; each is decided lazily, in the middle of the slot
  before it (one SimPy wake-up per resource for the whole list), when the outcomes of every
  slot up to two slots before it are known: a pending HARQ retransmission whose feedback has
  arrived (``max(harq_feedback_slots, 2)`` slots after its TB; TS 38.331
  sl-MinTimeGapPSFCH is 2 or 3 slots) goes first, else the next new segment (packets in
  order). Segments are sized for the resources in order; a segment only goes on a resource
  that can carry it. :meth:`Sidelink.grant_capacity_bytes` is what the new TBs of a grant
  carry.
* :meth:`Sidelink.open_sps` gives an :class:`SpsFlow` (SB-SPS, TS 38.321 5.22.1): each
  packet goes on the flow's next reserved occasion. A packet that needs more subchannels than
  reserved triggers a **size reselection** (new resource with enough subchannels, counted in
  ``stats["sps_size_reselections"]``); a packet larger than one TB of ``K`` subchannels takes
  its first segment on the reservation and the remaining segments as extra dynamic TBs. A
  packet whose deadline comes before the next occasion also triggers a reselection
  (TS 38.321: the grant does not meet the latency requirement). With
  ``MacConfig.blind_retx`` a broadcast reservation holds that many further resources per
  period, within 32 slots (and one period) of the occasion; every copy's SCI announces the
  period and the later copies. Occasions without a packet are skipped (the counter counts
  transmissions).

Re-evaluation and pre-emption (``Mode2Config.reevaluation`` / ``preemption``, TS 38.214
8.1.4, TS 38.321 5.22.1.2): a dynamic or SB-SPS TB waits as a
:class:`~sgcp_des.radio.reservations.PlannedTB` until slot ``m - T3`` (T3 = T_proc,1) of its
resource ``m``; then a resource no SCI announced yet is re-evaluated, an announced one checked
for pre-emption, and a reported resource is replaced (an SB-SPS reservation follows it) before
the TB goes to the medium. Counted in ``stats`` (``reevaluation_checks``,
``reevaluation_reselections``, ``preemption_checks``, ``preemption_reselections``). HARQ
retransmissions and granted resources are not checked.

Link adaptation (``PhyConfig.la_estimator``): ``mean`` (default) takes the link's mean SINR
for a TB of ``L`` subchannels (:meth:`Medium.link_mean_sinr_db`: mean received power from the
mean-gain cache over the EWMA of the interference plus noise measured on the link) and picks the
highest MCS whose threshold is at most ``SINR_mean - margin(L)``. The margin
(:meth:`Phy.la_margin_db`) targets a first-transmission BLER of ``la_bler_target`` (10 %)
under the medium's Rayleigh fading: 9.8 dB on one subchannel (``1 - exp(-gamma / SINR_mean)
= 0.1``), less on wide TBs whose mean ESM averages independent fades (2.2 dB at L = 10);
``la_margin_mode = fixed`` uses ``la_margin_db`` for every width. ``last`` uses the last
measured (faded) SINR instead of the mean. ``L`` is the number
of subchannels the TB will use (the grant's largest resource for granted sends), because the
power per subchannel, hence the SINR, depends on it in ``power_mode = total``.

Lazy resolution: TBs whose outcome no process awaits (broadcasts while no node has a receive
callback) are handed to the medium as not urgent, and the medium resolves them in batches
(:mod:`~sgcp_des.radio.medium`); every method here that reads sensing, CBR or link SINR, or
changes radios, positions or listening, first lets the medium resolve what has ended.

Delivery: a packet is complete at a receiver when all its segments arrived (each once);
``t_delivered`` = end of the slot of the last segment. The messages table gets one row per
(message, destination) when the message is final (no TB in flight, none planned):
unicast: its destination; broadcast: every listening node within ``sim.report_range_m`` of the
source when the first TB was scheduled. Only packets created at or after the warm-up are
traced (the rows are written by :class:`~sgcp_des.radio.message_rows.MessageRows`, many
broadcasts per sink call). HARQ feedback (PSFCH) is ideal and costs no resources.

Congestion control (``Mode2Config.congestion_control``): before a packet's TBs are committed,
the CR of its priority class including them (TS 38.214 8.1.6, window ``[n - a, n + b]``) is
compared with the ETSI TS 103 574 limit for the measured CBR; ``cr_action = "drop"`` drops the
packet, ``"reduce_retx"`` first removes its blind retransmissions and HARQ budget and drops it
only if the first transmissions alone exceed the limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from ..config import Scenario, t_proc_slots
from ..rng import RngStreams
from ..trace import TraceSinks
from ..units import ms_to_slots, s_to_us
from .channel import GainModel
from .message_rows import DROP_CAUSES as DROP_CAUSES
from .message_rows import DROP_OF_STAT, MessageRows
from .mode2 import (
    N_PRIORITIES,
    CandidateSet,
    SensingDatabase,
    SpsState,
    channel_occupancy_ratio,
    choose,
    cr_limit,
    cr_window_slots,
    draw_reselection_counter,
    keep_lowest_srssi,
    preemption,
    reevaluation,
    select_candidates,
    srssi_metric,
    srssi_step_slots,
)
from .phy import Phy
from .registry import RadioRegistry
from .reservations import (
    RESERVATION_SPAN_SLOTS,
    PlannedTB,
    announced,
    pick_chain,
    span_rows,
)
from .types import BROADCAST, TB, Packet, SlotOutcome

Receiver = Callable[[Packet, int], None]


# ============================================================================ state records


@dataclass(slots=True, eq=False)
class _Node:
    """MAC state of one node (vehicle id ``node_id``, radio index ``idx``)."""

    node_id: int
    idx: int
    rng: np.random.Generator
    listening: bool = True
    #: own planned TBs not yet resolved: slot -> (subchannels, priority)
    planned: dict[int, tuple[int, int]] = field(default_factory=dict)
    flows: list[SpsFlow] = field(default_factory=list)
    msgs: set[Packet] = field(default_factory=set)


def _frozen_empty(dtype: Any) -> np.ndarray:
    a = np.zeros(0, dtype=dtype)
    a.flags.writeable = False
    return a


_EMPTY_INT = _frozen_empty(np.int64)
_EMPTY_FLOAT = _frozen_empty(np.float64)
_EMPTY_BOOL = _frozen_empty(bool)


@dataclass(slots=True, eq=False)
class _Msg:
    """Transmission and reception state of one packet."""

    packet: Packet
    node: _Node
    unicast: bool
    dst_idx: int  # radio index of the unicast destination (-1: absent / broadcast)
    mcs: int
    seg_bytes: list[int]
    harq_max: int
    traced: bool  # its rows are written (created after the warm-up, messages table on)
    serial: int  # creation order (the registry's pending watch)
    outstanding: int = 0  # TBs submitted, not yet resolved
    more: bool = False  # a grant process is alive and may still add TBs
    granted: bool = False  # sent on granted resources
    lost: bool = False  # a unicast segment can no longer arrive
    finalized: bool = False
    first_tx_done: bool = False  # destinations fixed
    # The array fields start as shared read-only empty arrays (no allocation per message);
    # each is replaced, never written in place, before it holds anything.
    #: broadcast: traced destination radio indices
    dests: np.ndarray = field(default_factory=_EMPTY_INT.view)
    #: broadcast: delivery time per radio index (NaN)
    t_del: np.ndarray = field(default_factory=_EMPTY_FLOAT.view)
    #: (n_seg,) unicast / (n_seg, cap) multi-segment broadcast
    got: np.ndarray = field(default_factory=_EMPTY_BOOL.view)
    #: (n_seg,) HARQ retransmissions used (unicast)
    retx: np.ndarray = field(default_factory=_EMPTY_INT.view)
    #: (n_seg,) first transmission committed
    sent: np.ndarray = field(default_factory=_EMPTY_BOOL.view)
    t_done: float = math.nan  # unicast delivery time
    nacks: list[tuple[int, int]] = field(default_factory=list)  # grant HARQ: (seg, tx slot)
    drop: str = ""  # why the MAC gave the packet up (a DROP_CAUSES name; "" while it tries)
    fail: np.ndarray | None = None  # broadcast: last radio loss cause per radio index (-1)
    fail_dst: int = -1  # unicast: last radio loss cause at the destination (index in CAUSES)

    @property
    def n_seg(self) -> int:
        return len(self.seg_bytes)


class SpsFlow:
    """One semi-persistent flow of a node (SB-SPS reservation, TS 38.321 5.22.1).

    Created by :meth:`Sidelink.open_sps`; :meth:`submit` puts a packet on the next reserved
    occasion. ``state`` is the :class:`~sgcp_des.radio.mode2.SpsState` (resource, counter).
    """

    def __init__(self, sidelink: Sidelink, node: _Node, size_bytes: int, period_ms: float,
                 priority: int) -> None:
        self._sl = sidelink
        self._node = node
        self.size_bytes = int(size_bytes)
        self.period_ms = float(period_ms)
        self.priority = int(priority)
        rri = ms_to_slots(period_ms, sidelink.scenario.phy.numerology)
        if rri <= 0:
            raise ValueError(f"SPS period {period_ms} ms is shorter than a slot")
        self.state = SpsState(rri_slots=rri, rri_ms=float(period_ms))
        self.closed = False
        #: (slot, subch_first, subch_count) of every reservation taken, in order (for tests
        #: and analysis of reselection behaviour)
        self.history: list[tuple[int, int, int]] = []

    @property
    def node_id(self) -> int:
        """Vehicle id of the flow's node."""
        return self._node.node_id

    def submit(self, packet: Packet) -> None:
        """Transmit ``packet`` on the flow's next reserved occasion (see the module doc)."""
        self._sl._sps_submit(self, packet)

    def close(self) -> None:
        """Stop the flow (its reservation is released; queued TBs stay on the air)."""
        self.closed = True
        self.state.active = False


# ============================================================================ facade


class Sidelink:
    """The sidelink radio of a run (see the module docstring).

    ``medium_factory`` (tests) builds the medium instead of
    :class:`~sgcp_des.radio.medium.Medium`; it is called with the same arguments.
    """

    def __init__(self, env: Any, scenario: Scenario, rng: RngStreams, sinks: TraceSinks,
                 wrap_length_m: float | None = None,
                 medium_factory: Callable[..., Any] | None = None,
                 buildings: list[np.ndarray] | None = None) -> None:
        self.env = env
        self.scenario = scenario
        self.sinks = sinks
        self._rngs = rng
        self.phy = Phy(scenario.phy)
        self.slot_us: int = self.phy.slot_us
        self.gains = GainModel(scenario.channel, rng, capacity=64, wrap_length_m=wrap_length_m,
                               buildings=buildings)
        self.sensing = SensingDatabase(scenario, self.phy, capacity=64)
        #: radio index <-> node id, shared with the medium; a freed index waits for every
        #: message issued before its release to be final (:meth:`oldest_pending_serial`)
        self.registry = RadioRegistry()
        self.registry.set_watch(self)
        if medium_factory is None:
            from .medium import Medium  # the medium imports types only; keep import local
            medium_factory = Medium
        self.medium = medium_factory(env, scenario, self.phy, self.gains, rng, sinks,
                                     sensing=self.sensing, listener=self,
                                     registry=self.registry)
        # optional medium features (test doubles may lack them)
        self._flush = getattr(self.medium, "flush", None)
        self._expedite = getattr(self.medium, "expedite", None)
        self._mean_sinr = getattr(self.medium, "link_mean_sinr_db", None)
        #: a medium with ``flush`` accepts ``submit(tb, urgent=False)`` (lazy resolution)
        self._lazy_ok = int(scenario.mac.resolve_batch_slots) > 0 and self._flush is not None
        m2, mac = scenario.mode2, scenario.mac
        mu = scenario.phy.numerology
        self._mu = mu
        self._t1 = int(m2.t1_slots)
        self._t2 = max(self._t1, ms_to_slots(m2.t2_ms, mu))
        self._dyn_periods = ([ms_to_slots(p, mu) for p in m2.reservation_periods_ms]
                             if m2.reservation_periods_ms else
                             [ms_to_slots(scenario.traffic.beacon_period_ms, mu)])
        self._harq_gap = int(mac.harq_feedback_slots)
        self._grant_gap = max(self._harq_gap, 2)
        self._warmup_us = s_to_us(scenario.sim.warmup_s)
        self._report_range = float(scenario.sim.report_range_m)
        self._cr_a, self._cr_b = cr_window_slots(mu)
        self._nodes: dict[int, _Node] = {}
        self._node_of_idx: dict[int, _Node] = {}
        self._receivers: dict[int, Receiver] = {}  # radio index -> callback
        self._has_cb = np.zeros(64, dtype=bool)
        self._listen_idx: np.ndarray | None = None  # cached listening radio indices
        self._listen_mask = _EMPTY_BOOL  # the same as a mask over the gain capacity
        self._rows = MessageRows(sinks["messages"])  # the messages table's rows
        self._nan_cap = np.zeros(0)  # NaN per radio index (template of _Msg.t_del)
        self._none_cap = np.zeros(0, dtype=np.int16)  # -1 per radio index (of _Msg.fail)
        self._msgs: dict[Packet, _Msg] = {}
        self._removed: set[int] = set()  # node ids that left (late sends are dropped)
        self._seg_cache: dict[tuple[int, int], tuple[int, list[int]]] = {}
        self._msg_counter = 0
        self._msg_serial = 0  # messages created (serials of _Msg)
        self.stats: dict[str, int | float] = {
            "packets": 0, "packets_sps": 0, "tbs": 0, "tbs_retx_harq": 0, "tbs_retx_blind": 0,
            "delivered_unicast": 0, "dropped_on_leave": 0, "dropped_deadline": 0,
            "dropped_no_resource": 0, "cr_drops": 0, "cr_reduced": 0,
            "sps_reselections": 0, "sps_size_reselections": 0, "sps_latency_reselections": 0,
            "segments_unsent": 0, "reevaluation_checks": 0, "reevaluation_reselections": 0,
            "preemption_checks": 0, "preemption_reselections": 0,
        }
        _, t_proc1 = t_proc_slots(m2, mu)
        #: re-evaluation / pre-emption lead T3 = T_proc,1 (TS 38.214 8.1.4), slots
        self._t3 = int(t_proc1)
        self._reeval = bool(m2.reevaluation)
        self._preempt = bool(m2.preemption)
        self._prio_pre = (int(m2.preemption_priority_threshold)
                          if m2.preemption_priority_threshold > 0 else None)

    # ------------------------------------------------------------------ clock
    def _sync(self) -> None:
        """Let the medium resolve every slot that has ended (lazy resolution)."""
        if self._flush is not None:
            self._flush()

    def now_slot(self) -> int:
        """The slot containing the current simulation time."""
        return int(self.env.now) // self.slot_us

    def _last_slot(self, packet: Packet) -> int:
        """Last slot whose end is at or before the packet's deadline."""
        return int(packet.deadline_us) // self.slot_us - 1

    def issued_serial(self) -> int:
        """Serial of the newest message (:class:`~sgcp_des.radio.registry.PendingWatch`)."""
        return self._msg_serial

    def oldest_pending_serial(self) -> int | None:
        """Serial of the oldest message not yet final (messages are kept in creation order
        and forgotten when final), None when none is pending."""
        for msg in self._msgs.values():
            return msg.serial
        return None

    def new_msg_id(self) -> int:
        """A fresh message id (per Sidelink counter)."""
        self._msg_counter += 1
        return self._msg_counter

    # ------------------------------------------------------------------ nodes
    def add_node(self, node_id: int, xy: Any, height_m: float | None = None,
                 listening: bool = True) -> None:
        """Add node ``node_id`` at ``xy`` (m); antenna height defaults to
        ``ChannelConfig.antenna_height_m``."""
        node_id = int(node_id)
        if node_id in self._nodes:
            raise ValueError(f"node {node_id} already on the sidelink")
        self._removed.discard(node_id)
        h = self.scenario.channel.antenna_height_m if height_m is None else float(height_m)
        idx = int(self.medium.add_radio(node_id, np.asarray(xy, dtype=float), h,
                                        listening=listening))
        self.sensing.add_radio(idx)
        node = _Node(node_id=node_id, idx=idx, rng=self._rngs.get(f"mode2/{node_id}"),
                     listening=bool(listening))
        self._nodes[node_id] = node
        self._node_of_idx[idx] = node
        if idx >= self._has_cb.size:
            size = max(idx + 1, 2 * self._has_cb.size)
            grown = np.zeros(size, dtype=bool)
            grown[:self._has_cb.size] = self._has_cb
            self._has_cb = grown
        self._listen_idx = None
        self._listen_mask = _EMPTY_BOOL

    def has_node(self, node_id: int) -> bool:
        """Whether ``node_id`` is on the sidelink."""
        return int(node_id) in self._nodes

    def node_ids(self) -> list[int]:
        """Ids of the nodes currently on the sidelink (insertion order)."""
        return list(self._nodes)

    def set_buildings(self, buildings: list[np.ndarray] | None) -> None:
        """Building footprints of the map (they can block links, ``channel.building_blockage``)."""
        self.medium.flush()  # slots already on the air keep the gains they were sent with
        self.gains.set_buildings(buildings)

    def link_mcs(self, src: int, dst: int, size_bytes: int = 1,
                 n_subch: int | None = None) -> int:
        """MCS link adaptation would use now for a unicast ``src -> dst`` of ``size_bytes``
        (``la_margin_db`` below the link's SINR estimate, see the module doc); ``n_subch``
        fixes the TB width (default: the fewest subchannels that carry the packet)."""
        pkt = Packet(msg_id=-1, msg_type="probe", src=int(src), dst=int(dst),
                     size_bytes=int(size_bytes), t_created_us=0, deadline_us=0)
        return self._mcs_for(self._nodes[int(src)], pkt, n_subch)[0]

    def link_sinr_db(self, src: int, dst: int, n_subch: int | None = None) -> float:
        """The SINR estimate link adaptation uses for ``src -> dst`` (dB; NaN if the link was
        never measured): the mean SINR of a TB of ``n_subch`` subchannels (default K) with
        ``la_estimator = mean``, the last measured SINR with ``last``."""
        a, b = self._nodes.get(int(src)), self._nodes.get(int(dst))
        if a is None or b is None:
            return float("nan")
        L = self.phy.n_subch if n_subch is None else int(n_subch)
        if self.scenario.phy.la_estimator == "mean" and self._mean_sinr is not None:
            return float(self._mean_sinr(a.idx, b.idx, L))
        return float(self.medium.link_sinr_db(a.idx, b.idx))

    def grant_capacity_bytes(self, grant: list[tuple[int, int, int]], mcs: int,
                             reserve_slots: int = 0) -> int:
        """Bytes the resources ``grant`` carry in new TBs at ``mcs`` (one TB per resource,
        :meth:`Phy.tb_bytes` of its width), the last ``reserve_slots`` resources kept for
        HARQ retransmissions: what :meth:`send_on_grant` fills."""
        res = sorted(grant, key=lambda r: r[0])
        res = res[:max(0, len(res) - int(reserve_slots))]
        return int(sum(int(self.phy.tb_bytes(int(mcs), int(c))) for _, _, c in res))

    def flush_messages(self) -> int:
        """Write the message rows of every packet still in flight (end of a run: what was
        not delivered by now counts as lost) and forget them; returns how many."""
        self._sync()
        pending = list(self._msgs.values())
        for msg in pending:
            self._ensure_dests(msg)
            msg.drop = msg.drop or "end_of_run"
            self._finalize(msg)
        return len(pending)

    def planned_slots(self, node_id: int) -> list[int]:
        """Slots of the TBs ``node_id`` has selected resources for and that are not resolved
        yet (on the air or awaiting their re-evaluation / pre-emption check), ascending."""
        return sorted(self._nodes[int(node_id)].planned)

    def radio_of(self, node_id: int) -> int:
        """Radio index of ``node_id`` (as in the medium's arrays)."""
        return self._nodes[int(node_id)].idx

    def set_listening(self, node_id: int, listening: bool) -> None:
        """Switch reception of ``node_id`` on or off."""
        self._sync()
        node = self._nodes[int(node_id)]
        node.listening = bool(listening)
        self.medium.set_listening(node.idx, bool(listening))
        self._listen_idx = None
        self._listen_mask = _EMPTY_BOOL

    def remove_node(self, node_id: int) -> int:
        """Remove ``node_id``: its packets still pending (not final) are dropped, counted in
        ``stats["dropped_on_leave"]`` and returned; their message rows keep what was already
        delivered. Later :meth:`send` / :meth:`SpsFlow.submit` calls of the node are dropped
        and counted there too."""
        node = self._nodes.pop(int(node_id))
        self._removed.add(node.node_id)
        pending = [m for m in (self._msgs.get(p) for p in list(node.msgs)) if m is not None]
        for msg in pending:
            self._ensure_dests(msg)
        for flow in node.flows:
            flow.close()
        self.medium.remove_radio(node.idx)
        self.sensing.remove_radio(node.idx)
        self._receivers.pop(node.idx, None)
        if node.idx < self._has_cb.size:
            self._has_cb[node.idx] = False
        del self._node_of_idx[node.idx]
        self._listen_idx = None
        self._listen_mask = _EMPTY_BOOL
        for msg in pending:
            msg.drop = msg.drop or "node_left"
            self._finalize(msg)
        self.stats["dropped_on_leave"] += len(pending)
        return len(pending)

    def update_positions(self, node_ids: np.ndarray, xy: np.ndarray) -> None:
        """Move nodes ``node_ids`` to ``xy`` (n, 2), m."""
        ids = np.asarray(node_ids).reshape(-1)
        idx = np.array([self._nodes[int(i)].idx for i in ids], dtype=np.int64)
        self.medium.update_positions(idx, np.asarray(xy, dtype=float).reshape(-1, 2))

    def set_receiver(self, node_id: int, callback: Receiver | None) -> None:
        """Call ``callback(packet, t_us)`` when a packet addressed (or broadcast) to
        ``node_id`` is completely received; ``None`` removes it."""
        node = self._nodes[int(node_id)]
        if callback is None:
            self._receivers.pop(node.idx, None)
            self._has_cb[node.idx] = False
        else:
            if not self._receivers and self._expedite is not None:
                self._sync()
                self._expedite()  # pending lazy broadcasts now have a listener awaiting them
            self._receivers[node.idx] = callback
            self._has_cb[node.idx] = True

    def cbr(self, node_id: int) -> float:
        """CBR measured by ``node_id`` in the current slot (TS 38.215 5.1.30)."""
        self._sync()
        return self.sensing.cbr(self._nodes[int(node_id)].idx, self.now_slot())

    # ------------------------------------------------------------------ helpers
    def _mcs_for(self, node: _Node, packet: Packet,
                 n_subch: int | None = None) -> tuple[int, bool, int]:
        """(MCS, unicast?, destination radio index) of a packet: the fixed broadcast MCS, or
        unicast link adaptation (module doc) for a TB of ``n_subch`` subchannels (default:
        estimated at K, then refined at the width the packet needs); ``la_default_mcs`` while
        the link was never measured."""
        pc = self.scenario.phy
        if packet.dst == BROADCAST:
            return int(pc.broadcast_mcs), False, -1
        dst = self._nodes.get(int(packet.dst))
        if dst is None:
            return int(pc.la_default_mcs), True, -1
        K = self.phy.n_subch
        L = K if n_subch is None else min(max(int(n_subch), 1), K)
        sinr = self.link_sinr_db(node.node_id, dst.node_id, L)
        if not np.isfinite(sinr):
            return int(pc.la_default_mcs), True, dst.idx
        ray = bool(self.scenario.channel.fast_fading)
        mcs = self.phy.la_mcs(sinr, self.phy.la_margin_db(L, ray), pc.unicast_mcs_max, L)
        if n_subch is None:
            L2 = self.phy.min_subchannels(mcs, packet.size_bytes)
            if L2 != L:  # SINR, margin and threshold depend on L: settle on the L used
                sinr = self.link_sinr_db(node.node_id, dst.node_id, L2)
                if np.isfinite(sinr):
                    mcs = self.phy.la_mcs(sinr, self.phy.la_margin_db(L2, ray),
                                          pc.unicast_mcs_max, L2)
        return int(mcs), True, dst.idx

    def _segments(self, mcs: int, size: int) -> tuple[int, list[int]]:
        """``(L, segment sizes)``: one TB on the fewest subchannels that carry ``size`` bytes,
        else TBs of ``K`` subchannels (the last one shorter)."""
        key = (int(mcs), int(size))
        hit = self._seg_cache.get(key)
        if hit is not None:
            return hit[0], list(hit[1])
        K = self.phy.n_subch
        L = self.phy.min_subchannels(mcs, size)
        cap = int(self.phy.tb_bytes(mcs, L))
        if cap >= size:
            out = (L, [int(size)])
        else:
            cap = int(self.phy.tb_bytes(mcs, K))
            if cap <= 0:
                raise ValueError(f"MCS {mcs} carries no payload on {K} subchannels")
            n = -(-int(size) // cap)
            out = (K, [cap] * (n - 1) + [int(size) - cap * (n - 1)])
        self._seg_cache[key] = out
        return out[0], list(out[1])

    def _new_msg(self, node: _Node, packet: Packet, mcs: int, unicast: bool, dst_idx: int,
                 seg_bytes: list[int]) -> _Msg:
        n_seg = len(seg_bytes)
        self._msg_serial += 1
        msg = _Msg(packet=packet, node=node, unicast=unicast, dst_idx=dst_idx, mcs=mcs,
                   seg_bytes=seg_bytes, harq_max=int(self.scenario.mac.harq_max_retx),
                   traced=(int(packet.t_created_us) >= self._warmup_us
                           and self._rows.enabled), serial=self._msg_serial)
        msg.sent = np.zeros(n_seg, dtype=bool)
        if unicast:
            msg.got = np.zeros(n_seg, dtype=bool)
            msg.retx = np.zeros(n_seg, dtype=np.int64)
        self._msgs[packet] = msg
        node.msgs.add(packet)
        return msg

    def _ensure_dests(self, msg: _Msg) -> None:
        """Fix the traced destinations (broadcast: listening nodes within the reporting
        range of the source now) and allocate the per-receiver delivery arrays."""
        if msg.first_tx_done:
            return
        msg.first_tx_done = True
        if msg.unicast:
            return
        cap = self.gains.capacity
        if self._nan_cap.size != cap:  # templates copied per message (cheaper than full)
            self._nan_cap = np.full(cap, np.nan)
            self._none_cap = np.full(cap, -1, dtype=np.int16)
        msg.t_del = self._nan_cap.copy()
        if msg.n_seg > 1:
            msg.got = np.zeros((msg.n_seg, cap), dtype=bool)
        if not msg.traced:  # no message rows: neither destinations nor loss causes needed
            return
        msg.fail = self._none_cap.copy()
        if self._listen_idx is None:
            self._listen_idx = np.array(sorted(n.idx for n in self._nodes.values()
                                               if n.listening), dtype=np.int64)
        listen = self._listen_idx
        src = msg.node.idx
        if src < cap:
            # listening, within the reporting range (NaN: not), not the source: ascending
            # radio indices, as the listening list is
            if self._listen_mask.size != cap:
                self._listen_mask = np.zeros(cap, dtype=bool)
                self._listen_mask[listen] = True
            sel = (self.gains.distance_m[src] <= self._report_range) & self._listen_mask
            sel[src] = False
            msg.dests = sel.nonzero()[0]
        else:
            msg.dests = listen[listen != src]

    def _grow_msg(self, msg: _Msg, need: int) -> None:
        """Make the broadcast per-receiver arrays cover radio index ``need - 1``."""
        size = msg.t_del.size
        if need <= size:
            return
        cap = max(need, 2 * size)
        t = np.full(cap, np.nan)
        t[:size] = msg.t_del
        msg.t_del = t
        if msg.fail is not None:
            f = np.full(cap, -1, dtype=np.int16)
            f[:size] = msg.fail
            msg.fail = f
        if msg.got.ndim == 2:
            g = np.zeros((msg.n_seg, cap), dtype=bool)
            g[:, :size] = msg.got
            msg.got = g

    def _busy_slots(self, node: _Node, first: int, last: int,
                    skip_flow: SpsFlow | None = None) -> np.ndarray:
        """Slots in ``[first, last]`` where ``node`` already transmits or has an SPS
        occasion reserved."""
        out = [s for s in node.planned if first <= s <= last]
        for f in node.flows:
            if f is not skip_flow and not f.closed:
                out.extend(int(s) for s in f.state.reserved_between(first, last))
        return np.asarray(out, dtype=np.int64)

    def _cr_allows(self, node: _Node, priority: int, slots_subch: list[tuple[int, int]]) -> bool:
        """Whether the TBs ``[(slot, subchannels), ...]`` keep the CR of ``priority``'s class
        within the ETSI TS 103 574 limit for the CBR measured now."""
        self._sync()
        n = self.now_slot()
        limit = cr_limit(self.sensing.cbr(node.idx, n), priority)
        if math.isinf(limit):
            return True
        past = self.sensing.own_subchannels(node.idx, n - self._cr_a, n - 1)
        planned = np.zeros(N_PRIORITIES, dtype=np.int64)
        for s, (ns, pr) in node.planned.items():
            if n <= s <= n + self._cr_b:
                planned[min(max(pr, 1), N_PRIORITIES) - 1] += ns
        p = min(max(int(priority), 1), N_PRIORITIES) - 1
        planned[p] += sum(ns for s, ns in slots_subch if n <= s <= n + self._cr_b)
        cr = channel_occupancy_ratio(past, planned, self._mu, self.phy.n_subch)
        return bool(cr[p] <= limit)

    def _submit_tb(self, msg: _Msg, slot: int, first: int, count: int, seg: int, retx: int,
                   rri_slots: int = 0, reserved_next: bool = False) -> None:
        """Put one TB on the air now (no re-evaluation or pre-emption check)."""
        p = PlannedTB(msg=msg, seg=int(seg), retx=int(retx), slot=int(slot), first=int(first),
                      count=int(count), rri_slots=int(rri_slots),
                      reserved_next=bool(reserved_next))
        self._book(p)
        self._emit(p)

    def _book(self, p: PlannedTB) -> None:
        """Account a TB whose resource is selected: the node's planned slots, the message's
        outstanding TBs, the TB counter."""
        msg = p.msg
        if not msg.first_tx_done:
            self._ensure_dests(msg)
        msg.node.planned[p.slot] = (p.count, int(msg.packet.priority))
        msg.outstanding += 1
        if p.retx == 0:
            msg.sent[p.seg] = True
        self.stats["tbs"] += 1

    def _emit(self, p: PlannedTB) -> None:
        """Hand a booked TB to the medium; its SCI announces the later copies of its chain."""
        msg = p.msg
        p.emitted = True
        rtx_slots, rtx_first = ((), ()) if p.chain is None else announced(p)
        tb = TB(tx=msg.node.idx, slot=p.slot, subch_first=p.first, subch_count=p.count,
                mcs=msg.mcs, tb_bytes=int(msg.seg_bytes[p.seg]), packet=msg.packet, seg=p.seg,
                n_seg=msg.n_seg, retx=p.retx, rri_slots=p.rri_slots,
                reserved_next=p.reserved_next, rtx_slots=rtx_slots, rtx_first=rtx_first)
        if self._lazy_ok and not (msg.unicast or msg.granted or self._receivers):
            self.medium.submit(tb, urgent=False)
        else:
            self.medium.submit(tb)

    # ------------------------------------------------------------------ re-evaluation
    def _commit(self, items: list[PlannedTB]) -> None:
        """Book a TB (or the chain of copies of one TB, sorted by slot) and put it on the
        air, after a re-evaluation (not yet signalled) or pre-emption (signalled) check in
        slot ``m - T3`` when that check is switched on and ``m - T3`` is still to come."""
        for p in items:
            self._book(p)
        head = items[0]
        on = self._preempt if head.signalled else self._reeval
        if on and head.slot - self._t3 > self.now_slot():
            self._at_slot(head.slot - self._t3, partial(self._check_head, items))
        else:
            self._release(items)

    def _at_slot(self, slot: int, fn: Callable[[], None]) -> None:
        """Call ``fn()`` at the start of ``slot``."""
        ev = self.env.timeout(int(slot) * self.slot_us - int(self.env.now))
        ev.callbacks.append(lambda _ev: fn())

    def _release(self, items: list[PlannedTB]) -> None:
        """Put the first TB of ``items`` on the air; the later copies its SCI announces follow
        now, or after their own check in slot ``m - T3``: pre-emption once the first copy's
        SCI is sent, re-evaluation again when ``m - T3`` comes before that."""
        items.sort(key=lambda q: q.slot)
        if items[0].chain is not None:  # a move may have reordered the copies
            for c, q in enumerate(items):
                q.retx = c
        head = items[0]
        self._emit(head)
        n = self.now_slot()
        for q in items[1:]:
            # announced by an earlier period's SCI, or by the first copy's once it is sent
            q.signalled = q.signalled or q.slot - self._t3 > head.slot
            on = self._preempt if q.signalled else self._reeval
            if on and q.slot - self._t3 > n:
                self._at_slot(q.slot - self._t3, partial(self._check_one, q))
            else:
                self._emit(q)

    def _alive(self, p: PlannedTB) -> bool:
        msg = p.msg
        return not msg.finalized and self._nodes.get(msg.node.node_id) is msg.node

    def _check_head(self, items: list[PlannedTB]) -> None:
        if not self._alive(items[0]):
            return
        head = items[0]
        self._check(items if not head.signalled else [head],
                    "preemption" if head.signalled else "reevaluation")
        self._release(items)

    def _check_one(self, p: PlannedTB) -> None:
        if self._alive(p):
            self._check([p], "preemption" if p.signalled else "reevaluation")
            self._emit(p)

    def _check(self, ps: list[PlannedTB], kind: str) -> None:
        """Re-evaluate (or check for pre-emption) the resources of ``ps`` (one TB, or the
        copies of one TB) in the current slot ``n = m - T3`` (TS 38.214 8.1.4) and move every
        resource reported to a new one (TS 38.321 5.22.1.2)."""
        self._sync()
        p0 = ps[0]
        msg, n = p0.msg, self.now_slot()
        prio = int(msg.packet.priority)
        L, t2, rri, c_resel, periods = self._check_params(p0, n)
        self.stats[f"{kind}_checks"] += len(ps)
        if t2 < self._t1:
            return
        own = {q.slot for q in ps}
        busy = np.asarray([b for b in self._busy_slots(msg.node, n + self._t1, n + t2, p0.flow)
                           if int(b) not in own], dtype=np.int64)
        cs = self._candidates(msg.node, n, L, self._t1, t2, rri, c_resel, periods, busy, prio)
        res = [(q.slot, q.first) for q in ps]
        if kind == "reevaluation":
            flags = reevaluation(cs, res)
        else:
            m2 = self.scenario.mode2
            flags = preemption(self.sensing, msg.node.idx, n, cs, res, prio,
                               m2.rsrp_threshold_dbm, rri_slots=rri, c_resel=c_resel,
                               prio_pre=self._prio_pre, per_pair=True)
        for q, flag in zip(ps, flags, strict=True):
            if flag and self._move(q, cs, busy):
                self.stats[f"{kind}_reselections"] += 1

    def _check_params(self, p: PlannedTB, n: int) -> tuple[int, int, int, int, list[int]]:
        """``(L, T2, P_rsvp_TX, C_resel, periods)`` of the selection a check repeats in slot
        ``n``: the SPS flow's reservation, or a dynamic TB's window up to its deadline."""
        last = self._last_slot(p.msg.packet) - n
        flow = p.flow
        if flow is None:
            return p.count, min(self._t2, last), 0, 1, self._dyn_periods
        st = flow.state
        return (st.subch_count, min(self._t2, st.rri_slots, last), st.rri_slots,
                max(st.counter + 1, 1), self._sps_periods(flow))

    def _move(self, p: PlannedTB, cs: CandidateSet, busy: np.ndarray) -> bool:
        """Replace the resource of ``p`` by one uniform among the candidates of ``cs`` in slots
        free of the node's TBs, keeping ``p``'s chain within 32 slots; False when S_A has
        none (the TB keeps its resource)."""
        rows_n = cs.mask.shape[0]
        others = [q.slot - cs.slot0 for q in (p.chain or []) if q is not p]
        ok = span_rows(others, rows_n, self._chain_span(p.flow))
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

    def _pick(self, node: _Node, n: int, L: int, t1: int, t2: int, count: int,
              rri: int = 0, c_resel: int = 1, periods: list[int] | None = None,
              skip_flow: SpsFlow | None = None,
              exclude: np.ndarray | None = None,
              *, prio: int) -> tuple[np.ndarray, np.ndarray]:
        """Choose ``count`` resources (absolute slots, start subchannels) in distinct slots
        of ``[n + t1, n + t2]`` by sensing-based selection; slots the sensed set cannot
        provide are taken uniformly among the remaining non-busy slots (the UE transmits
        rather than drop, as TS 38.321 leaves the choice to the UE)."""
        self._sync()
        busy = self._busy_slots(node, n + t1, n + t2, skip_flow)
        if exclude is not None and exclude.size:
            busy = np.concatenate([busy, exclude])
        cs = self._ranked(node, self._candidates(node, n, L, t1, t2, rri, c_resel, periods,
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

    def _ranked(self, node: _Node, cs: CandidateSet, rri: int) -> CandidateSet:
        """With ``mode2.sensing_ranking = "s_rssi"`` (LTE Mode 4): S_B, the X % of S_A with the
        lowest S-RSSI (TS 36.213 14.1.1.6 step 8), in place of S_A."""
        if self.sensing.srssi_ranking:
            cs.mask = keep_lowest_srssi(
                cs.mask, srssi_metric(self.sensing, node.idx, cs,
                                      srssi_step_slots(rri, self._mu)),
                self.scenario.mode2.min_candidate_ratio, cs.n_total)
        return cs

    def _candidates(self, node: _Node, n: int, L: int, t1: int, t2: int, rri: int,
                    c_resel: int, periods: list[int] | None, busy: np.ndarray,
                    prio: int) -> CandidateSet:
        """S_A of ``node`` in slot ``n`` (TS 38.214 8.1.4 steps 4-7, TX priority ``prio``)."""
        m2 = self.scenario.mode2
        return select_candidates(self.sensing, node.idx, n, L, t1, t2, rri,
                                 m2.rsrp_threshold_dbm, rsrp_step_db=m2.rsrp_step_db,
                                 min_candidate_ratio=m2.min_candidate_ratio, c_resel=c_resel,
                                 periods_slots=periods if periods is not None else (
                                     [rri] if rri > 0 else self._dyn_periods),
                                 busy_slots=busy, prio_tx=prio)

    def _pick_chains(self, node: _Node, n: int, L: int, t2: int, n_seg: int, copies: int,
                     prio: int, flow: SpsFlow | None = None,
                     c_resel: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per segment, ``copies`` resources (absolute slots, starts) within 32 slots of each
        other (:func:`~sgcp_des.radio.reservations.pick_chain`), all in distinct slots of
        ``[n + T1, n + t2]``; an empty chain when a segment found no slot. With ``flow``: the
        resources of a new SB-SPS reservation, sensed with its period and ``c_resel``, and
        also less than one period apart."""
        self._sync()
        rri, periods = (0, None) if flow is None else (flow.state.rri_slots,
                                                       self._sps_periods(flow))
        busy = self._busy_slots(node, n + self._t1, n + t2, flow)
        cs = self._ranked(node, self._candidates(node, n, L, self._t1, t2, rri, c_resel,
                                                 periods, busy, prio), rri)
        free = np.ones(cs.mask.shape[0], dtype=bool)
        b = busy - cs.slot0
        free[b[(b >= 0) & (b < free.size)]] = False
        out = []
        for _ in range(n_seg):
            rows, starts = pick_chain(cs.mask & free[:, None],
                                      cs.pool_grid() & free[:, None],
                                      node.rng, copies, span=self._chain_span(flow))
            free[rows] = False
            out.append((rows + cs.slot0, starts))
        return out

    def _chain_span(self, flow: SpsFlow | None) -> int:
        """Largest slot distance between copies of a TB: 31 (SCI 1-A), below one period."""
        if flow is None:
            return RESERVATION_SPAN_SLOTS
        return min(RESERVATION_SPAN_SLOTS, flow.state.rri_slots - 1)

    def _sps_periods(self, flow: SpsFlow) -> list[int]:
        """Reservation periods (slots) projecting the unmonitored slots of an SPS selection:
        the pool's list, or the flow's own RRI."""
        m2 = self.scenario.mode2
        return ([ms_to_slots(p, self._mu) for p in m2.reservation_periods_ms]
                if m2.reservation_periods_ms else [flow.state.rri_slots])

    # ------------------------------------------------------------------ sending
    def send(self, packet: Packet, grant: list[tuple[int, int, int]] | None = None) -> None:
        """Send ``packet`` from node ``packet.src`` (dynamic selection, or on the granted
        resources ``[(slot, subch_first, subch_count), ...]``)."""
        node = self._nodes.get(int(packet.src))
        if node is None:
            if int(packet.src) in self._removed:  # a late send of a node that left
                self.stats["dropped_on_leave"] += 1
                return
            raise ValueError(f"send: node {packet.src} is not on the sidelink")
        if grant is not None:
            self.send_on_grant([packet], grant)
            return
        self.stats["packets"] += 1
        mcs, unicast, dst_idx = self._mcs_for(node, packet)
        L, seg_bytes = self._segments(mcs, packet.size_bytes)
        msg = self._new_msg(node, packet, mcs, unicast, dst_idx, seg_bytes)
        n = self.now_slot()
        t2 = min(self._t2, self._last_slot(packet) - n)
        if t2 < self._t1:
            self._drop(msg, "dropped_deadline")
            return
        copies = 1 if unicast else 1 + int(self.scenario.mac.blind_retx)
        if self.scenario.mode2.congestion_control:
            copies = self._apply_cr(msg, node, n, L, len(seg_bytes), copies)
            if copies == 0:
                return
        if copies > 1:
            self._send_chains(msg, n, L, t2, copies)
            return
        need = len(seg_bytes)
        slots, starts = self._pick(node, n, L, self._t1, t2, need, prio=packet.priority)
        if slots.size < need:
            self._drop(msg, "dropped_no_resource")
            return
        for j in range(need):
            self._place(msg, int(slots[j]), int(starts[j]), L, j)

    def _place(self, msg: _Msg, slot: int, first: int, L: int, seg: int) -> None:
        """A dynamic first transmission: straight on the air unless re-evaluation applies."""
        if self._reeval:
            self._commit([PlannedTB(msg=msg, seg=seg, retx=0, slot=slot, first=first,
                                    count=L)])
        else:
            self._submit_tb(msg, slot, first, L, seg, 0)

    def _send_chains(self, msg: _Msg, n: int, L: int, t2: int, copies: int) -> None:
        """Broadcast with blind retransmissions: per segment a chain of ``copies`` resources
        whose SCIs announce the later ones (module doc)."""
        chains = self._pick_chains(msg.node, n, L, t2, msg.n_seg, copies,
                                   int(msg.packet.priority))
        if any(rows.size == 0 for rows, _ in chains):
            self._drop(msg, "dropped_no_resource")
            return
        for j, (slots, starts) in enumerate(chains):
            chain: list[PlannedTB] = []
            for c in range(slots.size):
                chain.append(PlannedTB(msg=msg, seg=j, retx=c, slot=int(slots[c]),
                                       first=int(starts[c]), count=L, chain=chain))
            self.stats["tbs_retx_blind"] += len(chain) - 1
            self._commit(chain)

    def _apply_cr(self, msg: _Msg, node: _Node, n: int, L: int, n_seg: int,
                  copies: int) -> int:
        """Congestion control before committing a packet; returns the copies per segment
        allowed (0: the packet was dropped). TB slots are approximated by ``n + T1``, all
        inside the CR window."""
        pr = int(msg.packet.priority)
        est = [(n + self._t1, L)] * (n_seg * copies)
        if self._cr_allows(node, pr, est):
            return copies
        if self.scenario.mode2.cr_action == "reduce_retx":
            est = [(n + self._t1, L)] * n_seg
            if self._cr_allows(node, pr, est):
                self.stats["cr_reduced"] += 1
                msg.harq_max = 0
                return 1
        self._drop(msg, "cr_drops")
        return 0

    def _count_drop(self, msg: _Msg, reason: str) -> None:
        """Count the packet as dropped for ``reason`` (a ``stats`` key of DROP_OF_STAT) and
        keep the first such reason as the drop cause of its message rows."""
        self.stats[reason] += 1
        msg.drop = msg.drop or DROP_OF_STAT[reason]

    def _drop(self, msg: _Msg, reason: str) -> None:
        self._count_drop(msg, reason)
        self._ensure_dests(msg)
        msg.more = False
        if msg.outstanding == 0:
            self._finalize(msg)

    # ------------------------------------------------------------------ granted resources
    def send_on_grant(self, packets: list[Packet], grant: list[tuple[int, int, int]],
                      mcs: int | None = None) -> None:
        """Send ``packets`` (all from one node, in order) on the granted resources ``[(slot,
        subch_first, subch_count), ...]`` at ``mcs`` (default: link adaptation for the
        grant's widest resource). Each resource carries one TB spanning all its
        subchannels; a packet larger than a TB is segmented over several resources, a TB
        never carries two packets. Resources are decided in slot order half a slot before
        each (module doc): a HARQ retransmission whose feedback has arrived first, else the
        next new segment (packets in the given order)."""
        if not packets:
            return
        src = int(packets[0].src)
        node = self._nodes.get(src)
        if node is None:
            if src in self._removed:
                self.stats["dropped_on_leave"] += len(packets)
                return
            raise ValueError(f"send: node {src} is not on the sidelink")
        res = sorted(((int(s), int(f), int(c)) for s, f, c in grant), key=lambda r: r[0])
        width = max((c for _, _, c in res), default=self.phy.n_subch)
        msgs = []
        for packet in packets:
            if int(packet.src) != src:
                raise ValueError("send_on_grant: packets of several nodes")
            self.stats["packets"] += 1
            m, unicast, dst_idx = self._mcs_for(node, packet, width)
            if mcs is not None:
                m = int(mcs)
            msg = self._new_msg(node, packet, m, unicast, dst_idx,
                                self._grant_segments(m, packet.size_bytes, res))
            if not unicast:
                msg.harq_max = 0
            msg.more = True
            msg.granted = True
            msgs.append(msg)
        self.env.process(self._grant_process(msgs, res))

    def _grant_segments(self, mcs: int, size: int, res: list[tuple[int, int, int]]
                        ) -> list[int]:
        """Segment sizes of a ``size``-byte packet on the resources in order (one TB each)."""
        remaining = int(size)
        seg_bytes: list[int] = []
        for _, _, cnt in res:
            if remaining <= 0:
                break
            b = min(remaining, int(self.phy.tb_bytes(mcs, cnt)))
            if b > 0:
                seg_bytes.append(b)
                remaining -= b
        if remaining > 0 or not seg_bytes:  # the grant cannot carry the packet: send what fits
            seg_bytes.append(max(remaining, 1))
        return seg_bytes

    def _grant_process(self, msgs: list[_Msg], res: list[tuple[int, int, int]]) -> Any:
        """Decide each granted resource half a slot before it (see the module doc)."""
        half = self.slot_us // 2
        last = min(self._last_slot(m.packet) for m in msgs)
        node = msgs[0].node
        queue = [(m, j) for m in msgs for j in range(m.n_seg)]
        qi = 0
        for slot, first, count in res:
            if slot > last:
                break
            t_dec = slot * self.slot_us - half
            if t_dec > self.env.now:
                yield self.env.timeout(t_dec - int(self.env.now))
            if all(m.finalized or m.lost for m in msgs):
                break
            if slot < self.now_slot() or slot in node.planned:
                continue
            cap = int(self.phy.tb_bytes(msgs[0].mcs, count))
            pick, seg, retx = self._grant_harq_pick(msgs, slot, cap)
            while pick is None and qi < len(queue):
                m, j = queue[qi]
                if m.finalized or m.lost:
                    qi += 1
                    continue
                if m.seg_bytes[j] <= cap:
                    pick, seg = m, j
                    qi += 1
                break
            if pick is None:
                if qi >= len(queue) and not any(m.nacks for m in msgs) and all(
                        m.outstanding == 0 for m in msgs):
                    break  # all sent and resolved, nothing to retransmit
                continue
            if retx:
                self.stats["tbs_retx_harq"] += 1
            self._submit_tb(pick, slot, first, count, seg, retx)
        self._grant_close(msgs)

    def _grant_harq_pick(self, msgs: list[_Msg], slot: int,
                         cap: int) -> tuple[_Msg | None, int, int]:
        """``(message, segment, retransmission index)`` of the first pending HARQ
        retransmission whose feedback has arrived by ``slot`` and that fits ``cap`` bytes
        (taken off the NACK list, its count raised); ``(None, -1, 0)`` if none."""
        for m in msgs:
            if m.finalized or m.lost:
                continue
            for k, (s_nack, t_nack) in enumerate(m.nacks):
                if t_nack + self._grant_gap <= slot and m.seg_bytes[s_nack] <= cap:
                    del m.nacks[k]
                    m.retx[s_nack] += 1
                    return m, s_nack, int(m.retx[s_nack])
        return None, -1, 0

    def _grant_close(self, msgs: list[_Msg]) -> None:
        """The grant is over: count what stayed unsent, finalize what is complete."""
        for m in msgs:
            unsent = int(np.count_nonzero(~m.sent))
            if unsent and not m.finalized:
                self.stats["segments_unsent"] += unsent
                self._count_drop(m, "dropped_deadline")
            m.more = False
            m.nacks.clear()
            if m.outstanding == 0 and not m.finalized:
                self._finalize(m)

    # ------------------------------------------------------------------ SB-SPS
    def open_sps(self, node_id: int, size_bytes: int, period_ms: float,
                 priority: int = 2) -> SpsFlow:
        """Open a semi-persistent flow of ``node_id`` (expected packet size, period = RRI)."""
        node = self._nodes[int(node_id)]
        flow = SpsFlow(self, node, size_bytes, period_ms, priority)
        node.flows.append(flow)
        return flow

    def _sps_submit(self, flow: SpsFlow, packet: Packet) -> None:
        node = self._nodes.get(flow.node_id)
        if node is None or node is not flow._node:  # the node left: drop, count
            self.stats["dropped_on_leave"] += 1
            return
        if flow.closed:
            raise ValueError(f"SPS flow of node {flow.node_id} is closed")
        self.stats["packets"] += 1
        self.stats["packets_sps"] += 1
        m2 = self.scenario.mode2
        mcs, unicast, dst_idx = self._mcs_for(node, packet)
        L_need, seg_bytes = self._segments(mcs, packet.size_bytes)
        msg = self._new_msg(node, packet, mcs, unicast, dst_idx, seg_bytes)
        msg.harq_max = 0
        st = flow.state
        n = self.now_slot()
        last = self._last_slot(packet)
        occ = self._sps_occasion(flow, msg, L_need, n, last)
        if occ < 0:
            return
        if m2.congestion_control:
            est = ([(occ, st.subch_count)] + [(occ + d, st.subch_count) for d, _ in st.rtx]
                   + [(n + self._t1, L_need)] * (len(seg_bytes) - 1))
            if not self._cr_allows(node, packet.priority, est):
                self._drop(msg, "cr_drops")
                return
        if occ in node.planned:  # another TB of this node already sits there: skip it
            occ = st.next_occasion(occ + 1)
            if occ > last:
                self._drop(msg, "dropped_deadline")
                return
        signalled = st.signalled(occ)
        reserved_next = st.on_transmission(occ, node.rng, m2.p_keep, m2.reselection_min,
                                           m2.reselection_max)
        if st.rtx:
            self._sps_chain(msg, flow, occ, reserved_next, signalled)
        elif (self._preempt if signalled else self._reeval) and occ - self._t3 > n:
            self._commit([PlannedTB(msg=msg, seg=0, retx=0, slot=occ, first=st.subch_first,
                                    count=st.subch_count, rri_slots=st.rri_slots,
                                    reserved_next=reserved_next, flow=flow,
                                    signalled=signalled)])
        else:
            self._submit_tb(msg, occ, st.subch_first, st.subch_count, 0, 0,
                            rri_slots=st.rri_slots, reserved_next=reserved_next)
        if len(seg_bytes) > 1:
            self._sps_extra_segments(msg, n, last, occ)

    def _sps_occasion(self, flow: SpsFlow, msg: _Msg, L_need: int, n: int, last: int) -> int:
        """The occasion of the flow's packet (message ``msg`` needing ``L_need`` subchannels,
        last slot ``last``): the next reserved one, or the first of a new reservation when the
        current one is released, too narrow or too late (module doc); -1 when the packet was
        dropped."""
        st = flow.state
        node = msg.node
        occ = st.next_occasion(n) if st.active else -1
        if st.active and L_need > st.subch_count:
            self.stats["sps_size_reselections"] += 1
            st.active = False
        elif st.active and occ > last:
            self.stats["sps_latency_reselections"] += 1
            st.active = False
        if st.active:
            return occ
        t2 = min(self._t2, st.rri_slots, last - n)
        if t2 < self._t1:
            self._drop(msg, "dropped_deadline")
            return -1
        m2 = self.scenario.mode2
        counter = draw_reselection_counter(node.rng, st.rri_ms, m2.reselection_min,
                                           m2.reselection_max)
        periods = self._sps_periods(flow)
        copies = 1 if msg.unicast else 1 + int(self.scenario.mac.blind_retx)
        if copies > 1:
            slots, starts = self._pick_chains(node, n, L_need, t2, 1, copies,
                                              int(msg.packet.priority), flow, counter)[0]
        else:
            slots, starts = self._pick(node, n, L_need, self._t1, t2, 1, rri=st.rri_slots,
                                       c_resel=counter, periods=periods, skip_flow=flow,
                                       prio=msg.packet.priority)
        if slots.size == 0:
            self._drop(msg, "dropped_no_resource")
            return -1
        st.reserve(int(slots[0]), int(starts[0]), L_need, counter,
                   rtx=[(int(a - slots[0]), int(b)) for a, b in zip(slots[1:], starts[1:],
                                                                    strict=True)])
        flow.history.append((st.slot, st.subch_first, st.subch_count))
        self.stats["sps_reselections"] += 1
        return st.slot

    def _sps_chain(self, msg: _Msg, flow: SpsFlow, occ: int, reserved_next: bool,
                   signalled: bool) -> None:
        """The first segment of an SPS packet on the occasion and its blind copies on the
        reservation's further resources of the period (those free of the node's other TBs)."""
        st = flow.state
        chain: list[PlannedTB] = []
        res = [(occ, st.subch_first)] + [(occ + d, f) for d, f in st.rtx]
        for c, (slot, first) in enumerate(r for r in res if r[0] == occ
                                          or r[0] not in msg.node.planned):
            chain.append(PlannedTB(msg=msg, seg=0, retx=c, slot=slot, first=first,
                                   count=st.subch_count, rri_slots=st.rri_slots,
                                   reserved_next=reserved_next, flow=flow,
                                   signalled=signalled, chain=chain))
        self.stats["tbs_retx_blind"] += len(chain) - 1
        if self._reeval or self._preempt:
            self._commit(chain)
            return
        for p in chain:
            self._book(p)
        for p in chain:
            self._emit(p)

    def _sps_extra_segments(self, msg: _Msg, n: int, last: int, occ: int) -> None:
        """The segments of an oversized SPS packet after the first: extra dynamic TBs."""
        t2 = min(self._t2, last - n)
        extra = msg.n_seg - 1
        K = self.phy.n_subch
        slots = starts = np.zeros(0, dtype=np.int64)
        if t2 >= self._t1:
            slots, starts = self._pick(msg.node, n, K, self._t1, t2, extra,
                                       exclude=np.array([occ], dtype=np.int64),
                                       prio=msg.packet.priority)
        for j in range(min(extra, slots.size)):
            self._place(msg, int(slots[j]), int(starts[j]), K, j + 1)
        if slots.size < extra:
            self.stats["segments_unsent"] += extra - int(slots.size)
            self._count_drop(msg, "dropped_no_resource")

    # ------------------------------------------------------------------ reception
    def on_slot(self, outcome: SlotOutcome) -> None:
        """The medium resolved ``outcome.slot``: reassembly, delivery callbacks, HARQ."""
        slot = int(outcome.slot)
        t_end = (slot + 1) * self.slot_us
        tbs = outcome.tbs
        if len(tbs) == 1:  # the common case: every pair belongs to the one TB
            rx_all = np.asarray(outcome.rx, dtype=np.int64)
            ok_all = np.asarray(outcome.delivered, dtype=bool)
            cause_all = np.asarray(outcome.cause)
            bounds = [0, rx_all.size]
        else:
            ti = np.asarray(outcome.tb_index, dtype=np.int64)
            order = np.argsort(ti, kind="stable")
            bounds = np.searchsorted(ti[order], np.arange(len(tbs) + 1)).tolist()
            rx_all = np.asarray(outcome.rx, dtype=np.int64)[order]
            ok_all = np.asarray(outcome.delivered, dtype=bool)[order]
            cause_all = np.asarray(outcome.cause)[order]
        finals: list[_Msg] = []
        node_of, msgs = self._node_of_idx, self._msgs
        for i, tb in enumerate(tbs):
            node = node_of.get(tb.tx)
            if node is not None:
                node.planned.pop(tb.slot, None)
            msg = msgs.get(tb.packet)
            if msg is None or msg.finalized:
                continue
            msg.outstanding -= 1
            a, b = bounds[i], bounds[i + 1]
            rx = rx_all[a:b]
            ok = ok_all[a:b]
            if msg.traced:
                self._note_losses(msg, rx, ok, cause_all[a:b])
            if msg.unicast:
                self._rx_unicast(msg, tb, rx, ok, t_end)
            else:
                self._rx_broadcast(msg, tb, rx[ok], t_end)
            if msg.outstanding == 0 and not msg.more:
                finals.append(msg)
        for msg in finals:
            if not msg.finalized and msg.outstanding == 0 and not msg.more:
                self._finalize(msg)

    def _note_losses(self, msg: _Msg, rx: np.ndarray, ok: np.ndarray,
                     cause: np.ndarray) -> None:
        """Remember the radio cause of each failed (TB, receiver) pair of a traced message,
        for the ``drop_cause`` of its message rows (the last failure of a receiver wins)."""
        bad = ~ok
        if not bad.any():
            return
        if msg.unicast:
            at_dst = bad & (rx == msg.dst_idx)
            if at_dst.any():
                msg.fail_dst = int(cause[at_dst][-1])
            return
        fail = msg.fail
        if fail is None:  # destinations not fixed yet (they are at the first TB)
            return
        if fail.size < self.gains.capacity:  # every radio index is below the capacity
            self._grow_msg(msg, self.gains.capacity)
            fail = msg.fail
            assert fail is not None
        fail[rx[bad]] = cause[bad]

    def _deliver(self, idx: int, packet: Packet, t_us: int) -> None:
        cb = self._receivers.get(int(idx))
        if cb is not None:
            cb(packet, t_us)

    def _rx_unicast(self, msg: _Msg, tb: TB, rx: np.ndarray, ok: np.ndarray,
                    t_end: int) -> None:
        seg = int(tb.seg)
        if msg.got[seg] or msg.lost:
            return
        if msg.dst_idx >= 0 and bool(ok[rx == msg.dst_idx].any()):  # ACK
            msg.got[seg] = True
            if msg.got.all():
                msg.t_done = float(t_end)
                msg.more = False
                self.stats["delivered_unicast"] += 1
                self._deliver(msg.dst_idx, msg.packet, t_end)
            return
        # NACK (or no feedback): HARQ retransmission if the budget and the deadline allow
        if msg.retx[seg] >= msg.harq_max:
            msg.lost = True
            return
        if msg.granted:
            if msg.more:
                msg.nacks.append((seg, int(tb.slot)))
            else:
                msg.lost = True
            return
        n = self.now_slot()
        last = self._last_slot(msg.packet)
        t1 = max(self._t1, int(tb.slot) + self._harq_gap - n)
        t2 = min(self._t2, last - n)
        if t2 < t1:
            msg.lost = True
            return
        slots, starts = self._pick(msg.node, n, int(tb.subch_count), t1, t2, 1,
                                   prio=msg.packet.priority)
        if slots.size == 0:
            msg.lost = True
            return
        msg.retx[seg] += 1
        self.stats["tbs_retx_harq"] += 1
        self._submit_tb(msg, slots[0], starts[0], int(tb.subch_count), seg, int(msg.retx[seg]))

    def _rx_broadcast(self, msg: _Msg, tb: TB, r_ok: np.ndarray, t_end: int) -> None:
        if r_ok.size == 0:
            return
        if msg.t_del.size < self.gains.capacity:  # every radio index is below the capacity
            self._grow_msg(msg, self.gains.capacity)
        if msg.n_seg == 1:
            new = r_ok[np.isnan(msg.t_del[r_ok])]
        else:
            msg.got[int(tb.seg), r_ok] = True
            new = r_ok[np.isnan(msg.t_del[r_ok]) & msg.got[:, r_ok].all(axis=0)]
        if new.size == 0:
            return
        msg.t_del[new] = float(t_end)
        if not self._receivers:
            return
        hc = self._has_cb
        with_cb = new[(new < hc.size) & hc[np.minimum(new, hc.size - 1)]]
        for r in with_cb:
            self._deliver(int(r), msg.packet, t_end)

    # ------------------------------------------------------------------ tracing
    def _finalize(self, msg: _Msg) -> None:
        """Write the message rows (:class:`~sgcp_des.radio.message_rows.MessageRows`) and
        forget the message."""
        if msg.finalized:
            return
        msg.finalized = True
        msg.more = False
        self._msgs.pop(msg.packet, None)
        msg.node.msgs.discard(msg.packet)
        if not msg.traced:
            return
        if msg.unicast:
            self._rows.unicast(msg.packet, msg.t_done, msg.drop, msg.fail_dst)
            return
        self._ensure_dests(msg)
        dests = msg.dests
        if dests.size == 0:
            return
        self._grow_msg(msg, int(dests.max()) + 1)
        fail = msg.fail[dests] if msg.fail is not None else np.full(dests.size, -1)
        self._rows.broadcast(msg.packet, self.registry.node_arr[dests], msg.t_del[dests], msg.drop,
                             fail)
