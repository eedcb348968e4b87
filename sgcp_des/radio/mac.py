"""Sidelink MAC: the :class:`Sidelink` facade -- the only radio API the upper layers use.

The MAC is split by role as 5G-LENA splits its NR sidelink UE MAC (the facade wires the
roles and forwards the upper layers' calls): per-node state and the TB path
(:mod:`~sgcp_des.radio.ue_mac`), the Mode 2 selector glue with re-evaluation and pre-emption
(:mod:`~sgcp_des.radio.ue_mac_selection`), HARQ (:mod:`~sgcp_des.radio.harq`), reception and
message rows (:mod:`~sgcp_des.radio.reassembly`), SB-SPS flows (:mod:`~sgcp_des.radio.flows`),
granted resources (:mod:`~sgcp_des.radio.ue_mac_grants`) and the radio registry shared with
the medium (:mod:`~sgcp_des.radio.registry`). The medium is used through the
:class:`~sgcp_des.radio.types.MediumPort` protocol.

The facade owns the radio stack of a run: :class:`~sgcp_des.radio.phy.Phy`,
:class:`~sgcp_des.radio.channel.GainModel`, :class:`~sgcp_des.radio.mode2.SensingDatabase`
and :class:`~sgcp_des.radio.medium.Medium` (which hands every resolved block of busy slots
to :meth:`Sidelink.on_block`). Upper layers add/move/remove nodes (vehicle ids), register receive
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
messages per sink call). HARQ feedback (PSFCH) is ideal and costs no resources.

Congestion control (``Mode2Config.congestion_control``): before a packet's TBs are committed,
the CR of its priority class including them (TS 38.214 8.1.6, window ``[n - a, n + b]``) is
compared with the ETSI TS 103 574 limit for the measured CBR; ``cr_action = "drop"`` drops the
packet, ``"reduce_retx"`` first removes its blind retransmissions and HARQ budget and drops it
only if the first transmissions alone exceed the limit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..config import Scenario
from ..rng import RngStreams
from ..trace import TraceSinks
from .channel import GainModel
from .flows import SpsFlow, SpsScheduler
from .harq import Harq
from .message_rows import DROP_CAUSES as DROP_CAUSES
from .message_rows import MessageRows
from .phy import Phy
from .reassembly import Reassembly, Receiver
from .registry import RadioRegistry
from .reservations import PlannedTB
from .sensing_database import SensingDatabase
from .types import TB, BlockOutcome, MediumPort, Packet, SlotOutcome
from .ue_mac import MacContext, MacMessage, PacketIntake, TxPath, UeMac
from .ue_mac_grants import GrantScheduler
from .ue_mac_selection import Reevaluation, Selector

__all__ = ["DROP_CAUSES", "Receiver", "Sidelink", "SpsFlow"]


class Sidelink:
    """The sidelink radio of a run (see the module docstring).

    ``medium_factory`` (tests) builds the medium instead of
    :class:`~sgcp_des.radio.medium.Medium`; it is called with the same arguments and must
    provide :class:`~sgcp_des.radio.types.MediumPort`.
    """

    def __init__(self, env: Any, scenario: Scenario, rng: RngStreams, sinks: TraceSinks,
                 wrap_length_m: float | None = None,
                 medium_factory: Callable[..., MediumPort] | None = None,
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
        self.medium: MediumPort = medium_factory(env, scenario, self.phy, self.gains, rng,
                                                 sinks, sensing=self.sensing, listener=self,
                                                 registry=self.registry)
        ctx = MacContext(env, scenario, self.phy, self.medium, self.sensing, self.registry)
        self._ctx = ctx
        #: the MAC's counters (see the module doc)
        self.stats = ctx.stats
        rows = MessageRows(sinks["messages"])  # the messages table's rows
        self._intake = PacketIntake(ctx, rows.enabled)
        self._rx = Reassembly(ctx, self.gains, rows, self._on_nack)
        self._tx = TxPath(ctx, self._rx)
        self._sel = Selector(ctx)
        self._reeval = Reevaluation(ctx, self._sel, self._tx)
        self._harq = Harq(ctx, self._sel, self._tx)
        self._sps = SpsScheduler(ctx, self._intake, self._sel, self._reeval, self._tx)
        self._grants = GrantScheduler(ctx, self._intake, self._harq, self._tx, self._rx)
        self._msg_counter = 0

    def _on_nack(self, msg: MacMessage, tb: TB) -> None:
        self._harq.on_nack(msg, tb)

    # ------------------------------------------------------------------ clock, watch
    def now_slot(self) -> int:
        """The slot containing the current simulation time."""
        return self._ctx.now_slot()

    def issued_serial(self) -> int:
        """Serial of the newest message (:class:`~sgcp_des.radio.registry.PendingWatch`)."""
        return self._intake.issued_serial

    def oldest_pending_serial(self) -> int | None:
        """Serial of the oldest message not yet final (messages are kept in creation order
        and forgotten when final), None when none is pending."""
        for msg in self._ctx.msgs.values():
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
        ctx = self._ctx
        node_id = int(node_id)
        if node_id in ctx.nodes:
            raise ValueError(f"node {node_id} already on the sidelink")
        ctx.removed.discard(node_id)
        h = self.scenario.channel.antenna_height_m if height_m is None else float(height_m)
        idx = int(self.medium.add_radio(node_id, np.asarray(xy, dtype=float), h,
                                        listening=listening))
        self.sensing.add_radio(idx)
        node = UeMac(node_id=node_id, idx=idx, rng=self._rngs.get(f"mode2/{node_id}"),
                     listening=bool(listening))
        ctx.nodes[node_id] = node
        ctx.node_of_idx[idx] = node
        self._rx.add_radio(idx)

    def reserve_nodes(self, n_more: int) -> None:
        """Make room for ``n_more`` nodes about to be added (many vehicles entering at once):
        the sensing database grows once to the capacity adding them one by one reaches.
        Only the sensing database: the medium, the gains and the reassembly still grow per
        node in :meth:`add_node`."""
        self.sensing.reserve(n_more)

    def has_node(self, node_id: int) -> bool:
        """Whether ``node_id`` is on the sidelink."""
        return int(node_id) in self._ctx.nodes

    def node_ids(self) -> list[int]:
        """Ids of the nodes currently on the sidelink (insertion order)."""
        return list(self._ctx.nodes)

    def set_buildings(self, buildings: list[np.ndarray] | None) -> None:
        """Building footprints of the map (they can block links, ``channel.building_blockage``)."""
        self.medium.flush()  # slots already on the air keep the gains they were sent with
        self.gains.set_buildings(buildings)
        self._rx.listening_changed()

    def link_mcs(self, src: int, dst: int, size_bytes: int = 1,
                 n_subch: int | None = None) -> int:
        """MCS link adaptation would use now for a unicast ``src -> dst`` of ``size_bytes``
        (``la_margin_db`` below the link's SINR estimate, see the module doc); ``n_subch``
        fixes the TB width (default: the fewest subchannels that carry the packet)."""
        pkt = Packet(msg_id=-1, msg_type="probe", src=int(src), dst=int(dst),
                     size_bytes=int(size_bytes), t_created_us=0, deadline_us=0)
        return self._intake.mcs_for(self._ctx.nodes[int(src)], pkt, n_subch)[0]

    def link_sinr_db(self, src: int, dst: int, n_subch: int | None = None) -> float:
        """The SINR estimate link adaptation uses for ``src -> dst`` (dB; NaN if the link was
        never measured): the mean SINR of a TB of ``n_subch`` subchannels (default K) with
        ``la_estimator = mean``, the last measured SINR with ``last``."""
        nodes = self._ctx.nodes
        a, b = nodes.get(int(src)), nodes.get(int(dst))
        if a is None or b is None:
            return float("nan")
        L = self.phy.n_subch if n_subch is None else int(n_subch)
        return self._intake.link_sinr_db(a, b, L)

    def link_interference_mw(self, src: int, dst: int) -> float:
        """Interference plus noise per subchannel (mW) measured on ``src -> dst``'s own
        subchannels (the medium's EWMA); NaN if the link was never measured or a node is
        absent."""
        nodes = self._ctx.nodes
        a, b = nodes.get(int(src)), nodes.get(int(dst))
        if a is None or b is None:
            return float("nan")
        return float(self.medium.link_interference_mw(a.idx, b.idx))

    def tb_power_dbm(self, n_subch: int) -> float:
        """Total transmit power (dBm) of a TB on ``n_subch`` subchannels."""
        return float(self.medium.tb_power_dbm(int(n_subch)))

    def grant_capacity_bytes(self, grant: list[tuple[int, int, int]], mcs: int,
                             reserve_slots: int = 0) -> int:
        """Bytes the resources ``grant`` carry in new TBs at ``mcs`` (one TB per resource,
        :meth:`Phy.tb_bytes` of its width), the last ``reserve_slots`` resources kept for
        HARQ retransmissions: what :meth:`send_on_grant` fills."""
        return self._grants.capacity_bytes(grant, mcs, reserve_slots)

    def flush_messages(self) -> int:
        """Write the message rows of every packet still in flight (end of a run: what was
        not delivered by now counts as lost) and forget them; returns how many."""
        self._ctx.sync()
        return self._rx.finalize_all("end_of_run")

    def planned_slots(self, node_id: int) -> list[int]:
        """Slots of the TBs ``node_id`` has selected resources for and that are not resolved
        yet (on the air or awaiting their re-evaluation / pre-emption check), ascending."""
        return sorted(self._ctx.nodes[int(node_id)].planned)

    def radio_of(self, node_id: int) -> int:
        """Radio index of ``node_id`` (as in the medium's arrays)."""
        return self._ctx.nodes[int(node_id)].idx

    def set_listening(self, node_id: int, listening: bool) -> None:
        """Switch reception of ``node_id`` on or off."""
        self._ctx.sync()
        node = self._ctx.nodes[int(node_id)]
        node.listening = bool(listening)
        self.medium.set_listening(node.idx, bool(listening))
        self._rx.listening_changed()

    def remove_node(self, node_id: int) -> int:
        """Remove ``node_id``: its packets still pending (not final) are dropped, counted in
        ``stats["dropped_on_leave"]`` and returned; their message rows keep what was already
        delivered. Later :meth:`send` / :meth:`SpsFlow.submit` calls of the node are dropped
        and counted there too. Its radio index is reused only once no message issued before
        now is pending (:class:`~sgcp_des.radio.registry.RadioRegistry`)."""
        ctx = self._ctx
        node = ctx.nodes.pop(int(node_id))
        ctx.removed.add(node.node_id)
        pending = [m for m in (ctx.msgs.get(p) for p in list(node.msgs)) if m is not None]
        for msg in pending:
            self._rx.ensure_dests(msg)
        for flow in node.flows:
            flow.close()
        self.medium.remove_radio(node.idx)
        self.sensing.remove_radio(node.idx)
        self._rx.remove_radio(node.idx)
        del ctx.node_of_idx[node.idx]
        for msg in pending:
            msg.drop = msg.drop or "node_left"
            self._rx.finalize(msg)
        self.stats["dropped_on_leave"] += len(pending)
        return len(pending)

    def update_positions(self, node_ids: np.ndarray, xy: np.ndarray) -> None:
        """Move nodes ``node_ids`` to ``xy`` (n, 2), m."""
        nodes = self._ctx.nodes
        ids = np.asarray(node_ids).reshape(-1)
        idx = np.array([nodes[int(i)].idx for i in ids], dtype=np.int64)
        self.medium.update_positions(idx, np.asarray(xy, dtype=float).reshape(-1, 2))
        self._rx.listening_changed()  # the traced destinations follow the distances

    def set_receiver(self, node_id: int, callback: Receiver | None) -> None:
        """Call ``callback(packet, t_us)`` when a packet addressed (or broadcast) to
        ``node_id`` is completely received; ``None`` removes it."""
        node = self._ctx.nodes[int(node_id)]
        if callback is not None and not self._rx.receivers:
            self._ctx.sync()
            self.medium.expedite()  # pending lazy broadcasts now have a listener awaiting them
        self._rx.set_receiver(node.idx, callback)

    def cbr(self, node_id: int) -> float:
        """CBR measured by ``node_id`` in the current slot (TS 38.215 5.1.30)."""
        self._ctx.sync()
        return self.sensing.cbr(self._ctx.nodes[int(node_id)].idx, self.now_slot())

    def cbr_many(self, node_ids: Sequence[int] | np.ndarray) -> list[float]:
        """:meth:`cbr` of each node of ``node_ids`` (the same values, in their order), in
        one pass over the sensing rings; nothing is resolved when the list is empty (as no
        :meth:`cbr` call would)."""
        if len(node_ids) == 0:  # (not ``not node_ids``: ids may come as an ndarray)
            return []
        self._ctx.sync()
        nodes = self._ctx.nodes
        return self.sensing.cbr_many([nodes[int(i)].idx for i in node_ids], self.now_slot())

    # ------------------------------------------------------------------ sending
    def _sender(self, src: int, n_packets: int) -> UeMac | None:
        """The node sending; None when it left (its late packets are counted as dropped)."""
        node = self._ctx.nodes.get(src)
        if node is None:
            if src in self._ctx.removed:  # a late send of a node that left
                self.stats["dropped_on_leave"] += n_packets
                return None
            raise ValueError(f"send: node {src} is not on the sidelink")
        return node

    def send(self, packet: Packet, grant: list[tuple[int, int, int]] | None = None) -> None:
        """Send ``packet`` from node ``packet.src`` (dynamic selection, or on the granted
        resources ``[(slot, subch_first, subch_count), ...]``)."""
        node = self._sender(int(packet.src), 1)
        if node is None:
            return
        if grant is not None:
            self.send_on_grant([packet], grant)
            return
        ctx = self._ctx
        self.stats["packets"] += 1
        mcs, unicast, dst_idx = self._intake.mcs_for(node, packet)
        L, seg_bytes = self._intake.segments(mcs, packet.size_bytes)
        msg = self._intake.new_msg(node, packet, mcs, unicast, dst_idx, seg_bytes)
        n = ctx.now_slot()
        t2 = min(ctx.t2, ctx.last_slot(packet) - n)
        if t2 < ctx.t1:
            self._tx.drop(msg, "dropped_deadline")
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
        slots, starts = self._sel.pick(node, n, L, ctx.t1, t2, need, prio=packet.priority)
        if slots.size < need:
            self._tx.drop(msg, "dropped_no_resource")
            return
        for j in range(need):
            self._reeval.place(msg, int(slots[j]), int(starts[j]), L, j)

    def _send_chains(self, msg: MacMessage, n: int, L: int, t2: int, copies: int) -> None:
        """Broadcast with blind retransmissions: per segment a chain of ``copies`` resources
        whose SCIs announce the later ones (module doc)."""
        chains = self._sel.pick_chains(msg.node, n, L, t2, msg.n_seg, copies,
                                       int(msg.packet.priority))
        if any(rows.size == 0 for rows, _ in chains):
            self._tx.drop(msg, "dropped_no_resource")
            return
        for j, (slots, starts) in enumerate(chains):
            chain: list[PlannedTB] = []
            for c in range(slots.size):
                chain.append(PlannedTB(msg=msg, seg=j, retx=c, slot=int(slots[c]),
                                       first=int(starts[c]), count=L, chain=chain))
            self.stats["tbs_retx_blind"] += len(chain) - 1
            self._reeval.commit(chain)

    def _apply_cr(self, msg: MacMessage, node: UeMac, n: int, L: int, n_seg: int,
                  copies: int) -> int:
        """Congestion control before committing a packet; returns the copies per segment
        allowed (0: the packet was dropped). TB slots are approximated by ``n + T1``, all
        inside the CR window."""
        pr = int(msg.packet.priority)
        t1 = self._ctx.t1
        est = [(n + t1, L)] * (n_seg * copies)
        if self._sel.cr_allows(node, pr, est):
            return copies
        if self.scenario.mode2.cr_action == "reduce_retx":
            est = [(n + t1, L)] * n_seg
            if self._sel.cr_allows(node, pr, est):
                self.stats["cr_reduced"] += 1
                msg.harq_max = 0
                return 1
        self._tx.drop(msg, "cr_drops")
        return 0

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
        node = self._sender(int(packets[0].src), len(packets))
        if node is not None:
            self._grants.send(node, packets, grant, mcs)

    def open_sps(self, node_id: int, size_bytes: int, period_ms: float,
                 priority: int = 2) -> SpsFlow:
        """Open a semi-persistent flow of ``node_id`` (expected packet size, period = RRI)."""
        return self._sps.open(self._ctx.nodes[int(node_id)], size_bytes, period_ms, priority)

    # ------------------------------------------------------------------ reception
    def on_slot(self, outcome: SlotOutcome) -> None:
        """The medium resolved ``outcome.slot``: reassembly, delivery callbacks, HARQ."""
        self._rx.on_slot(outcome)

    def on_block(self, block: BlockOutcome) -> None:
        """The medium resolved the slots of ``block`` (:meth:`on_slot` of each, in order)."""
        self._rx.on_block(block)

    # ------------------------------------------------------------------ link estimates, batched
    def link_sinr_db_many(self, srcs: list[int], dst: int, max_width: int) -> np.ndarray:
        """:meth:`link_sinr_db` (dB) of every link ``srcs[k] -> dst`` at every TB width
        ``1..max_width`` (row k, column w; column 0 and the rows of absent nodes NaN): the
        same floats as one call per link and width, the link's estimate read once per link
        (:meth:`Medium.link_mean_sinr_db_many` with ``la_estimator = mean``: all links in
        one pass)."""
        W = int(max_width)
        out = np.full((len(srcs), W + 1), np.nan)
        nodes, med = self._ctx.nodes, self.medium
        b = nodes.get(int(dst))
        if b is None or W < 1:
            return out
        if self._ctx.scenario.phy.la_estimator == "mean":
            # every link and width in one pass (the same floats as per link), written into
            # out's columns 1..W; -1: a source not on the sidelink (its row stays NaN)
            idx = [-1] * len(srcs)
            for k, src in enumerate(srcs):
                a = nodes.get(int(src))
                if a is not None:
                    idx[k] = a.idx
            if max(idx, default=-1) >= 0:  # (as before: no medium query without a link)
                med.link_mean_sinr_db_many(idx, b.idx, W, out[:, 1:])
            return out
        for k, src in enumerate(srcs):
            a = nodes.get(int(src))
            if a is None:
                continue
            out[k, 1:] = float(med.link_sinr_db(a.idx, b.idx))
        return out
