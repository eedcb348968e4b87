"""The shared sidelink medium: per-slot SINR, reception, half-duplex, sensing and tracing.

The MAC hands transport blocks (:class:`~sgcp_des.radio.types.TB`) to :meth:`Medium.submit`
for a slot at or after the current one. The medium keeps them per slot; idle slots cost
nothing. Every TB of a slot is resolved at once with numpy arrays of shape
(TBs x radios x subchannels):

* received power on subchannel k of TB i at radio r:
  ``P_irk = p_i G_ir F_irk E_ik`` with ``p_i`` the TB's power per subchannel (mW), ``G_ir`` the
  mean gain (path loss, shadowing, antenna gains; :class:`~sgcp_des.radio.channel.GainModel`),
  ``F_irk ~ Exp(1)`` Rayleigh power fading per (transmitter, receiver, subchannel, slot) -- a
  counter-based function of the run's key, the slot and the two node ids
  (:mod:`~sgcp_des.radio.fading`), not a stream draw -- and
  ``E_ik`` the TB's emission profile (1 on its subchannels, the TS 38.101-1 in-band emission
  leakage elsewhere when ``channel.inband_emission``); off the TB's subchannels
  ``f_i .. f_i+L_i-1`` the leakage is received with the fading of its own subchannel
  ``f_i + ((k - f_i) mod L_i)``, ``F_irk = F_ir(f_i + ((k - f_i) mod L_i))`` (an approximation
  that saves most draws, the leakage being 20-30 dB below the in-band power: each leakage term
  keeps its Exp(1) law and its independence of the other transmitters, so a victim TB no
  wider than the leaker sees the interference's exact joint law; what changes is that the
  leakage is correlated with the leaker's own in-band power at the same receiver, and a
  narrower leaker's leakage repeats across a wider victim's subchannels);
* SINR of TB i at r on each of its subchannels k:
  ``S_irk / (sum_{j != i} P_jrk + N)``, ``N`` the thermal noise of one subchannel; interferers
  whose mean in-band power at r is more than ``cull_below_noise_db`` under ``N`` are skipped;
* effective SINR over the TB's subchannels (:meth:`Phy.effective_sinr_lin`) compared with
  the MCS threshold ``2^(eta/alpha) - 1``.

Loss causes form a counterfactual chain, one cause per (TB, receiver), the first that applies
(:func:`~sgcp_des.radio.physics.loss_cause`): ``half_duplex`` (the receiver transmits in the
slot), ``out_of_range`` (mean received power of the TB below ``channel.sensitivity_dbm``),
``ok``, ``propagation`` (the PSCCH -- SINR on the TB's first subchannel below
``phy.sci_threshold_db``, when modelled -- or the PSSCH would fail even with no other
transmission in the slot), ``collision`` (the PSSCH fails under the slot's other transmissions,
co-channel or through in-band emission, and would decode without them), ``sci`` (the PSSCH
would decode even under that interference; only the PSCCH was lost to it).

A unicast TB is evaluated only at its destination's radio (listening or not); a broadcast TB at
every listening radio but its transmitter. Every TB still interferes everywhere, and every radio
senses every TB for Mode 2: PSSCH-RSRP (the TB's received power per RE, fading included;
computed only where the SCI was decoded, the only entries Mode 2 sensing reads, except for a
per-slot sensing recorder, which gets every value), whether its SCI was decoded, and the
S-RSSI per subchannel (TS 38.215: all power received on the subchannel -- every TB incl. in-band
leakage, plus thermal noise). Because sensing needs them, fading gains are computed for every
(transmitter, present radio) of a busy slot, not only for the evaluated pairs, on the subchannels
of the transmitter's TBs in the slot. (Culling
cannot shrink that set in the usual highway cases: at 23 dBm the TR 37.885 LOS loss reaches 20 dB
under the noise only beyond ~30 km.)

**When slots are resolved.** A slot holding a TB whose outcome a process awaits (``urgent``:
unicast HARQ, a receiver with a callback; the default of :meth:`submit`) is resolved by a SimPy
event at its end, as before. Other slots (periodic broadcasts nobody reacts to) are resolved
*lazily*, in batches: by :meth:`flush`, which the MAC calls before anything reads or changes the
radio state (sensing, CBR, link SINR, positions, radios, listening), and at the latest
``mac.resolve_batch_slots`` slots after the first pending one. A flush at time t resolves every
pending slot that ended at or before t, in slot order, with the gains and radios of that moment
-- exactly what per-slot resolution gives, since nothing changed them in between, and the
fading gains of a link in a slot are the same however slots are batched (they depend on the
slot and the two node ids only). A batch is vectorized over all its
TBs, which removes most of the per-slot Python and numpy-call overhead.

**Link SINR estimates** for unicast link adaptation: the last effective SINR measured on every
(transmitter, receiver) link (:meth:`link_sinr_db`), and the *mean* SINR
(:meth:`link_mean_sinr_db`): mean received power per subchannel ``p G_mean`` (from the mean-gain
cache: path loss, shadowing, antennas; no fading) over an EWMA (linear, mW) of the
interference-plus-noise measured on the link's own subchannels whenever a TB of the link was
evaluated. The mean signal is exact and follows mobility at once; only the interference, which
the receiver cannot know in advance, is estimated from measurements.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NoReturn

import numpy as np
import simpy

from .. import units
from ..config import Scenario
from ..rng import RngStreams
from ..trace import ColumnBuffer, Table, TraceSinks
from . import fading, physics, trace_kernels
from .channel import noise_dbm
from .phy import Phy
from .registry import RADIO_REUSE_HOLD_US as RADIO_REUSE_HOLD_US
from .registry import RadioRegistry
from .slot_interfaces import MeanGains, PerSlotSensing, SensingSink
from .types import BROADCAST, CAUSES, TB, BlockOutcome, SlotListener, SlotOutcome
from .wakeup import Call

_CAUSE_NAMES = np.array(CAUSES, dtype=object)
#: msg_type codes handed to the trace kernels when the block's rows hold them
_ROW_CODES = np.zeros(0, dtype=np.int16)


def _msg_types(tbs: list[TB]) -> list[str]:
    """The TBs' message types, for a trace table to code (a type it has not coded yet)."""
    return [t.packet.msg_type for t in tbs]

#: Largest number of TBs resolved in one vectorized block (bounds the (TB x radio x
#: subchannel) arrays: 256 x 400 x 10 doubles = 8 MB).
MAX_BLOCK_TBS = 256

#: Trace rows the medium holds back before it writes them to a table (one
#: ``Table.extend_chunks``, a chunk per block; earlier when the table would spill)
TRACE_BUFFER_ROWS = 1 << 16

#: Blocks of at least this many (TB, radio) pairs run the slot kernel's columns on all of
#: numba's threads (``NUMBA_NUM_THREADS``); smaller ones stay on one thread, where the
#: threads' start-up would cost more than it saves. Results do not depend on it. Measured on
#: 2 cores (round 12, README "One core against both"): from 2048 pairs highway 1000 / 400
#: take 15 % / 9 % less wall time than from 65 536 (about 1.3 x the CPU: the waiting thread
#: spins); a sweep running one run per core gives each run one thread, which never takes it.
PARALLEL_MIN_PAIRS = 2048


@dataclass(slots=True)
class _Block:
    """The TBs of a block of slots as arrays (slot b holds TBs ``tb0[b] .. tb0[b+1]-1``)."""

    slots: np.ndarray  # (B,) slot indices, ascending
    tbs: list[TB]
    tb0: np.ndarray  # (B+1,)
    rows: np.ndarray  # (n, physics.N_ROW) int64 per TB: tx radio, first subchannel, count,
    # priority, slot, rri_slots, reserved_next (the sensing log's fields), MCS, destination
    # radio (physics.DST_BROADCAST, -1: absent), msg_id, bytes, retx, msg_type codes of the
    # transmissions and receptions tables (-1: none yet) (physics.ROW_TX ...)
    tbx: np.ndarray  # (3, n) written by the kernel: fading row of the TB's transmitter among
    # its slot's transmitters, slot position b, profile id (Medium._profile_id)


@dataclass(slots=True)
class _Resolved:
    """What :func:`~sgcp_des.radio.physics.resolve_rows` computed (its doc has the units)."""

    out: BlockOutcome  # the pair arrays (read-only)
    total: np.ndarray  # (B, m, K) slot totals, mW; empty unless a PerSlotSensing asks
    rssi_mw: np.ndarray  # (B, m, K) float32 S-RSSI
    rsrp_dbm: np.ndarray  # (n, m)
    sci_ok: np.ndarray  # (n, m)
    max_dist_m: float  # largest pair distance (-inf: no pair)
    flags: int  # bit 0 / 1: a TB's transmissions / receptions msg_type code is not known


class Medium:
    """Shared NR sidelink channel of one run (one carrier, ``phy.n_subch`` subchannels).

    ``sensing`` (optional, a :class:`~sgcp_des.radio.slot_interfaces.SensingSink` such as
    :class:`~sgcp_des.radio.mode2.SensingDatabase`) receives the sensed values of every
    resolved block through ``record_batch`` (S-RSSI as float32 mW); a
    :class:`~sgcp_des.radio.slot_interfaces.PerSlotSensing` instead hands them to its recorder
    slot by slot, S-RSSI in float64 dBm. ``listener`` (optional, a
    :class:`~sgcp_des.radio.types.SlotListener`) receives one :class:`SlotOutcome` per
    resolved slot via ``on_slot``, in slot order, or, when it has ``on_block`` (a
    :class:`~sgcp_des.radio.types.BlockListener`), one
    :class:`~sgcp_des.radio.types.BlockOutcome` per resolved block instead. The trace rows
    of resolved blocks wait in column buffers (:class:`~sgcp_des.trace.ColumnBuffer`) until
    a table is read or a buffer is full.

    Counters: ``tbs_total``, ``busy_slots``, ``pairs_evaluated``, ``tbs_dropped`` (TBs of
    removed radios that never went on the air), ``resolve_blocks`` (vectorized blocks) and
    ``slot_events`` (SimPy events the medium scheduled).
    """

    def __init__(self, env: simpy.Environment, scenario: Scenario, phy: Phy, gains: MeanGains,
                 rng: RngStreams, sinks: TraceSinks,
                 sensing: SensingSink | PerSlotSensing | None = None,
                 listener: SlotListener | None = None,
                 registry: RadioRegistry | None = None) -> None:
        self.env = env
        self.scenario = scenario
        self.ch = scenario.channel
        self.phy = phy
        self.gains = gains
        self.sinks = sinks
        #: the trace rows of resolved blocks, written to the tables in large batches
        self._tx_rows = ColumnBuffer(sinks["transmissions"], TRACE_BUFFER_ROWS)
        self._rx_rows = ColumnBuffer(sinks["receptions"], TRACE_BUFFER_ROWS)
        #: the transmissions table's msg_type codes, looked up by the block gather (-1: a type
        #: not coded yet, which the trace codes as before: :meth:`_trace`)
        self._tx_types: Mapping[str, int] = (sinks["transmissions"].vocabulary("msg_type")
                                          if self._tx_rows.enabled else {})
        self._rx_types: Mapping[str, int] = (sinks["receptions"].vocabulary("msg_type")
                                          if self._rx_rows.enabled else {})
        #: the listener and its on_block (None: it takes slots), looked up once per listener
        self._on_block: tuple[SlotListener | None, Callable[[BlockOutcome], None] | None] = (
            None, None)
        self._cause_codes: np.ndarray | None = None
        trace_kernels.warm_up()
        self.sensing = sensing
        self.listener = listener
        #: the run's fading key (:mod:`~sgcp_des.radio.fading`): two 32-bit words as uint64
        self.fading_key = np.array(fading.run_key(rng.seed_sequence("fading")), dtype=np.uint64)
        self._fast_fading = bool(self.ch.fast_fading)
        self.slot_us: int = phy.slot_us
        K = phy.n_subch
        #: thermal noise per subchannel, dBm and mW
        self.noise_subch_dbm: float = float(noise_dbm(phy.subch_bw_hz, self.ch.noise_figure_db,
                                                      self.ch.noise_psd_dbm_hz))
        self._noise_mw = float(units.dbm_to_mw(self.noise_subch_dbm))
        cull = self.ch.cull_below_noise_db
        self._cull_mw = self._noise_mw * 10.0 ** (-cull / 10.0) if cull > 0 else 0.0
        self._sens_mw = float(units.dbm_to_mw(self.ch.sensitivity_dbm))
        self._sci_thr_lin = float(10.0 ** (phy.sci_threshold_db / 10.0))
        self._eesm = phy.cfg.esm == "eesm"
        self._sci_on = bool(phy.sci_decoding)
        self._re_per_subch = int(phy.subch_prbs * 12)  # resource elements of a subchannel
        self._warmup_us = units.s_to_us(scenario.sim.warmup_s)
        self._report_range_m = scenario.sim.report_range_m
        self._ewma_w = float(scenario.phy.la_ewma_weight)
        self._batch_slots = int(scenario.mac.resolve_batch_slots)
        self._K = int(K)  # subchannels (submit's bound)
        self._max_mcs = int(phy.max_mcs)
        self._slots: dict[int, list[TB]] = {}
        self._heap: list[int] = []  # pending slots (each once)
        self._evented: set[int] = set()  # pending slots with an end-of-slot event
        self._timer_at = -1  # time of the pending lazy-flush event (-1: none)
        self._flushing = False
        self._next_tb_id = 0
        #: radio index <-> node id and the free list (shared with the MAC when it passes one)
        self.registry = registry if registry is not None else RadioRegistry()
        self._cap = 0
        self._listening = np.zeros(0, dtype=bool)
        self._alive = np.zeros(0, dtype=bool)
        self._last_sinr = np.full((0, 0), np.nan)
        self._link_in_mw = np.full((0, 0), np.nan)
        self._links_flat = (self._last_sinr.reshape(-1), self._link_in_mw.reshape(-1))
        self._alive_idx = np.zeros(0, dtype=np.int64)
        self._col_of = np.zeros(0, dtype=np.int64)
        self._listen_cols = np.zeros(0, dtype=bool)  # listening of the kernel's columns
        # TB profiles by id (:meth:`_profile_id`): emission, power per subchannel, own subchannels
        self._n_prof = 0  # TB profiles made
        self._p_emis = np.zeros((16, K))
        self._p_sub = np.zeros(16)
        self._p_count = np.zeros(16, dtype=np.int64)  # own subchannels of the profile
        self._p_first = np.zeros(16, dtype=np.int64)  # its first own subchannel
        self._p_beta = np.ones(16)  # EESM beta of the profile's MCS
        self._p_thr = np.zeros(16)  # decoding threshold (linear) of the profile
        self._power_of_l = [self._tb_power_uncached(L) for L in range(K + 1)]
        self._factors: dict[int, tuple[float, ...]] = {}  # _width_factors by width count
        # profile id by (first, count, MCS); -1 until first seen
        self._pid_lut = np.full((K, K + 1, phy.max_mcs + 1), -1, dtype=np.int64)
        self._sync_capacity()
        physics.warm_up(K)
        self._threads = physics.thread_count()
        self.tbs_total = 0
        self.busy_slots = 0
        self.pairs_evaluated = 0
        self.tbs_dropped = 0
        self.resolve_blocks = 0
        self.slot_events = 0

    # ------------------------------------------------------------------ radios
    def _sync_capacity(self) -> None:
        cap = self.gains.capacity
        if cap == self._cap:
            return
        old = self._cap
        listening = np.zeros(cap, dtype=bool)
        alive = np.zeros(cap, dtype=bool)
        last = np.full((cap, cap), np.nan)
        lin = np.full((cap, cap), np.nan)
        listening[:old] = self._listening
        alive[:old] = self._alive
        last[:old, :old] = self._last_sinr
        lin[:old, :old] = self._link_in_mw
        self._listening, self._alive, self._last_sinr = listening, alive, last
        self._link_in_mw = lin
        #: their flat views, which the slot kernel updates
        self._links_flat = (last.reshape(-1), lin.reshape(-1))
        self._cap = cap

    def add_radio(self, node_id: int, xy, height_m: float, listening: bool = True) -> int:
        """Add a radio for vehicle/RSU ``node_id`` at ``xy`` (m), antenna ``height_m`` (m).

        Returns its radio index: the longest-free index of a removed radio once it has been
        free for :data:`RADIO_REUSE_HOLD_US` and nothing pending refers to it, else a new one
        (:class:`~sgcp_des.radio.registry.RadioRegistry`)."""
        self.flush()
        idx = self.registry.acquire(int(node_id), int(self.env.now))
        self.gains.add(idx, np.asarray(xy, dtype=float), float(height_m))
        self._sync_capacity()
        self._alive[idx] = True
        self._listening[idx] = bool(listening)
        self._set_alive_idx()
        return idx

    def remove_radio(self, idx: int) -> None:
        """Remove radio ``idx``; its TBs not yet on the air are dropped (``tbs_dropped``)."""
        self.flush()
        idx = int(idx)
        if not (0 <= idx < self.registry.issued) or not self._alive[idx]:
            raise ValueError(f"radio {idx} not present")
        for slot, lst in self._slots.items():
            keep = [t for t in lst if t.tx != idx]
            if len(keep) != len(lst):
                self.tbs_dropped += len(lst) - len(keep)
                self._slots[slot] = keep
        self.gains.remove(idx)
        self._alive[idx] = False
        self._listening[idx] = False
        self._last_sinr[idx, :] = np.nan
        self._last_sinr[:, idx] = np.nan
        self._link_in_mw[idx, :] = np.nan
        self._link_in_mw[:, idx] = np.nan
        self.registry.release(idx, int(self.env.now))
        self._set_alive_idx()

    def _set_alive_idx(self) -> None:
        """Present radio indices (the kernel's columns) and the column of every index."""
        self._alive_idx = np.flatnonzero(self._alive)
        self._col_of = np.full(self._cap, -1, dtype=np.int64)
        self._col_of[self._alive_idx] = np.arange(self._alive_idx.size)
        self._listen_cols = self._listening[self._alive_idx]

    def update_positions(self, idx_array: np.ndarray, xy_array: np.ndarray) -> None:
        """Move radios (forwarded to :meth:`GainModel.update`), positions in m. Slots that
        ended before now are resolved first, with the gains they were sent under."""
        self.flush()
        self.gains.update(idx_array, xy_array)

    def set_listening(self, idx: int, listening: bool) -> None:
        """Whether radio ``idx`` decodes broadcasts (it always senses and can be a unicast
        destination)."""
        self.flush()
        if not self._alive[int(idx)]:
            raise ValueError(f"radio {idx} not present")
        self._listening[int(idx)] = bool(listening)
        self._listen_cols = self._listening[self._alive_idx]

    def node_of(self, idx: int) -> int:
        """Node (vehicle) id of radio ``idx``."""
        return self.registry.node_of(idx)

    def radio_of(self, node_id: int) -> int | None:
        """Radio index of node ``node_id`` if present, else None."""
        return self.registry.radio_of(node_id)

    def is_alive(self, idx: int) -> bool:
        """True while radio ``idx`` is present."""
        return 0 <= int(idx) < self.registry.issued and bool(self._alive[int(idx)])

    @property
    def n_radios(self) -> int:
        """Number of radios present."""
        return int(self._alive_idx.size)

    def current_slot(self) -> int:
        """Index of the slot containing ``env.now``."""
        return int(self.env.now) // self.slot_us

    def link_sinr_db(self, tx_idx: int, rx_idx: int) -> float:
        """Last effective SINR (dB) measured from ``tx_idx`` at ``rx_idx``; NaN if unknown."""
        self.flush()
        tx_idx, rx_idx = int(tx_idx), int(rx_idx)
        if not (0 <= tx_idx < self._cap and 0 <= rx_idx < self._cap):
            return float("nan")
        return float(self._last_sinr[tx_idx, rx_idx])

    def link_interference_mw(self, tx_idx: int, rx_idx: int) -> float:
        """EWMA (weight ``phy.la_ewma_weight`` on the newest sample) of the interference plus
        noise per subchannel (mW) measured on the link's own subchannels; NaN if never
        measured."""
        self.flush()
        tx_idx, rx_idx = int(tx_idx), int(rx_idx)
        if not (0 <= tx_idx < self._cap and 0 <= rx_idx < self._cap):
            return float("nan")
        return float(self._link_in_mw[tx_idx, rx_idx])

    def link_mean_sinr_db(self, tx_idx: int, rx_idx: int, n_subch: int) -> float:
        """Mean SINR (dB) of a TB of ``n_subch`` subchannels on the link: ``p_sub G_mean /
        (I + N)_EWMA`` with ``p_sub`` the TB's power per subchannel (:meth:`tb_power_dbm`),
        ``G_mean`` the mean gain (no fading) and the measured interference-plus-noise EWMA
        (:meth:`link_interference_mw`); NaN if the link was never measured or a radio is
        absent."""
        return self.link_mean_sinr_db_widths(tx_idx, rx_idx, int(n_subch), int(n_subch))[0]

    def link_mean_sinr_db_widths(self, tx_idx: int, rx_idx: int, max_width: int,
                                 min_width: int = 1) -> list[float]:
        """:meth:`link_mean_sinr_db` (dB) of TBs of ``min_width .. max_width`` subchannels,
        the link's interference EWMA and mean gain read once (all NaN if the link was never
        measured or a radio is absent)."""
        widths = range(int(min_width), int(max_width) + 1)
        inn = self.link_interference_mw(tx_idx, rx_idx)
        if not np.isfinite(inn) or not (self.is_alive(tx_idx) and self.is_alive(rx_idx)):
            return [float("nan")] * len(widths)
        gain = float(self.gains.mean_gain_lin[int(tx_idx), int(rx_idx)])
        out = []
        for L in widths:
            s = 10.0 ** (self.tb_power_dbm(L) / 10.0) / L * gain
            out.append(float(10.0 * np.log10(s / inn)) if s > 0 else float("-inf"))
        return out

    def link_mean_sinr_db_many(self, tx_idx: Sequence[int], rx_idx: int, max_width: int,
                               out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`link_mean_sinr_db_widths` (dB, widths ``1 .. max_width``) of every link
        ``tx_idx[k] -> rx_idx`` as rows of one (len(tx_idx), max_width) array (written into
        ``out`` when given, else a new one; rows left as they are hold no estimate: NaN in a
        new one): the same floats. The links and widths are one Python pass of the same
        float operations (``s = f_L * G`` with the per-width factor ``f_L = 10 ** (P_L / 10)
        / L`` of the same expression, ``s > 0``, ``s / (I + N)``) and numpy's ``log10`` and
        ``* 10`` run once on all of them (the same elementwise results as one call per
        element). A row is NaN where the link was never measured or a radio is absent (also
        for a negative index: the caller's mark of a node without a radio)."""
        W = max(0, int(max_width))
        if out is None:
            out = np.full((len(tx_idx), W), np.nan)
        self.flush()  # (what link_interference_mw does first)
        rx = int(rx_idx)
        # an index is valid below the capacity (link_interference_mw) and the issued count
        # (is_alive); _alive has the capacity's size
        lim = min(self._cap, int(self.registry.issued), int(self._alive.size))
        if W == 0 or not (0 <= rx < lim and self._alive[rx]):
            return out
        fac = self._width_factors(W)
        alive, lin, gain = self._alive, self._link_in_mw, self.gains.mean_gain_lin
        rows: list[int] = []
        flat: list[float] = []  # s / (I + N) of the rows' widths, row by row
        neg: list[int] = []  # the entries of flat whose s is not > 0: -inf
        for k, a in enumerate(tx_idx):
            a = int(a)
            if not (0 <= a < lim and alive[a]):
                continue
            inn = float(lin[a, rx])
            if not math.isfinite(inn):
                continue
            if not inn > 0.0:  # (not met by a measured link: the per-link code as it is)
                out[k] = self.link_mean_sinr_db_widths(a, rx, W)
                continue
            g = float(gain[a, rx])
            rows.append(k)
            for f in fac:
                s = f * g
                if s > 0:
                    flat.append(s / inn)
                else:
                    neg.append(len(flat))
                    flat.append(1.0)  # (a placeholder log10 takes without a warning)
        if rows:
            db = 10.0 * np.log10(flat)
            if neg:
                db[neg] = float("-inf")
            db = db.reshape(len(rows), W)
            r0 = rows[0]
            if rows[-1] - r0 + 1 == len(rows):  # consecutive rows: a slice
                out[r0:r0 + len(rows)] = db
            else:
                out[rows] = db
        return out

    def _width_factors(self, max_width: int) -> tuple[float, ...]:
        """``10 ** (tb_power_dbm(L) / 10) / L`` (mW per subchannel) of widths ``1 ..
        max_width``, the Python floats :meth:`link_mean_sinr_db_widths` computes (made once
        per width count: the powers are fixed for the run)."""
        hit = self._factors.get(max_width)
        if hit is None:
            hit = self._factors[max_width] = tuple(
                10.0 ** (self.tb_power_dbm(L) / 10.0) / L for L in range(1, max_width + 1))
        return hit

    # ------------------------------------------------------------------ transmission
    def _tb_power_uncached(self, n_subch: int) -> float:
        if self.ch.power_mode == "total" or n_subch <= 0:
            return float(self.ch.tx_power_dbm)
        mhz = n_subch * self.phy.subch_bw_hz / 1e6
        return float(self.ch.tx_psd_dbm_per_mhz + 10.0 * np.log10(mhz))

    def tb_power_dbm(self, n_subch: int) -> float:
        """Total transmit power of a TB on ``n_subch`` subchannels, dBm: ``tx_power_dbm``
        (power_mode = total) or ``tx_psd_dbm_per_mhz + 10 log10(occupied MHz)`` (psd)."""
        L = int(n_subch)
        if 0 <= L < len(self._power_of_l):
            return self._power_of_l[L]
        return self._tb_power_uncached(L)

    def submit(self, tb: TB, urgent: bool = True) -> int:
        """Put ``tb`` on the air in slot ``tb.slot`` (>= the current slot). Sets ``tb.tb_id``
        and ``tb.power_dbm`` and returns the id.

        ``urgent``: a process awaits the outcome, so the slot is resolved by an event at its
        end; otherwise it may be resolved lazily (module doc; never when
        ``mac.resolve_batch_slots`` is 0)."""
        slot, first, count, tx = tb.slot, tb.subch_first, tb.subch_count, tb.tx
        # one test for the valid case (only issued indices are ever alive, all below the
        # capacity); _reject names the first failed check
        if (slot < int(self.env.now) // self.slot_us or count < 1 or first < 0
                or first + count > self._K or not 0 <= tx < self._cap
                or not self._alive[tx] or not 0 <= tb.mcs <= self._max_mcs):
            self._reject(tb)
        tb.tb_id = tb_id = self._next_tb_id
        self._next_tb_id = tb_id + 1
        tb.power_dbm = self._power_of_l[count]  # tb_power_dbm (1 <= count <= K)
        lst = self._slots.get(slot)
        if lst is None:
            lst = self._slots[slot] = []
            heapq.heappush(self._heap, slot)
        lst.append(tb)
        if urgent or self._batch_slots <= 0:
            if slot not in self._evented:
                self._evented.add(slot)
                self.slot_events += 1
                Call(self.env, (slot + 1) * self.slot_us - int(self.env.now), self._on_event)
        else:
            at = (slot + self._batch_slots) * self.slot_us
            if self._timer_at < 0 or at < self._timer_at:
                self._arm_timer(slot)
        return tb_id

    def _reject(self, tb: TB) -> NoReturn:
        """Raise the ValueError of the first check :meth:`submit` failed (its checks, on its
        bounds, in its order); an AssertionError if none did (the two disagree)."""
        cur = int(self.env.now) // self.slot_us
        if tb.slot < cur:
            raise ValueError(f"TB for slot {tb.slot} submitted in slot {cur} (the past)")
        K = self._K
        if tb.subch_count < 1 or tb.subch_first < 0 or tb.subch_first + tb.subch_count > K:
            raise ValueError(f"TB subchannels {tb.subch_first}+{tb.subch_count} outside 0..{K}")
        if not (0 <= tb.tx < self._cap and self._alive[tb.tx]):
            raise ValueError(f"TB from radio {tb.tx}, which is not present")
        if not 0 <= tb.mcs <= self._max_mcs:
            raise ValueError(f"TB MCS {tb.mcs} outside 0..{self._max_mcs}")
        raise AssertionError("Medium.submit: its one test and _reject disagree")

    def _arm_timer(self, first_slot: int) -> None:
        """Schedule the lazy flush ``resolve_batch_slots`` slots after ``first_slot`` starts."""
        at = (int(first_slot) + self._batch_slots) * self.slot_us
        self._timer_at = at
        self.slot_events += 1
        Call(self.env, max(0, at - int(self.env.now)), self._on_timer)

    def expedite(self) -> None:
        """Give every pending lazily resolved slot its end-of-slot event (called when a
        process starts awaiting broadcasts, e.g. a receive callback was registered)."""
        for slot, lst in self._slots.items():
            if lst and slot not in self._evented:
                self._evented.add(slot)
                self.slot_events += 1
                Call(self.env, max(0, (slot + 1) * self.slot_us - int(self.env.now)),
                     self._on_event)

    def pending_slots(self) -> list[int]:
        """Slots holding TBs not yet resolved (sorted)."""
        return sorted(s for s, lst in self._slots.items() if lst)

    def _on_event(self, event: simpy.Event) -> None:
        self.flush()

    def _on_timer(self, event: simpy.Event) -> None:
        self.flush()
        if int(self.env.now) != self._timer_at:
            return  # superseded by an earlier timer, which re-armed itself
        self._timer_at = -1
        lazy = [s for s, lst in self._slots.items() if lst and s not in self._evented]
        if lazy:  # re-arm for the lazy TBs still pending (future slots)
            self._arm_timer(max(min(lazy), int(self.env.now) // self.slot_us))

    # ------------------------------------------------------------------ resolution
    def flush(self) -> int:
        """Resolve every pending slot that ended at or before ``env.now`` (slot order);
        returns how many. Re-entrant calls (from listeners) do nothing."""
        if self._flushing or not self._heap:
            return 0
        last = int(self.env.now) // self.slot_us - 1
        if self._heap[0] > last:
            return 0
        self._flushing = True
        done = 0
        try:
            block: list[tuple[int, list[TB]]] = []
            n_block = 0
            while self._heap and self._heap[0] <= last:
                slot = heapq.heappop(self._heap)
                self._evented.discard(slot)
                tbs = self._slots.pop(slot, None)
                if not tbs:
                    continue
                if block and n_block + len(tbs) > MAX_BLOCK_TBS:
                    self._resolve_block(block)
                    block, n_block = [], 0
                block.append((slot, tbs))
                n_block += len(tbs)
                done += 1
            if block:
                self._resolve_block(block)
        finally:
            self._flushing = False
        return done

    def resolve_slot(self, slot: int) -> SlotOutcome | None:
        """Resolve the TBs of ``slot`` now, alone (normally done by :meth:`flush`)."""
        tbs = self._slots.pop(int(slot), None)
        self._evented.discard(int(slot))
        if not tbs:
            return None
        self._heap = [s for s in self._heap if s != int(slot)]
        heapq.heapify(self._heap)
        return self._resolve_block([(int(slot), tbs)]).outcome(0)

    def _profile_id(self, first: int, count: int, mcs: int) -> int:
        """Id of the TB profile (own subchannels, emission mask, power per subchannel in mW,
        EESM beta, decoding threshold) of a TB on subchannels ``first .. first+count-1`` at
        ``mcs`` with the power :meth:`submit` gives it; made once and remembered in the
        (first, count, MCS) table the block gather reads."""
        pid = int(self._pid_lut[first, count, mcs])
        if pid >= 0:
            return pid
        pid = self._n_prof
        self._n_prof += 1
        if pid >= self._p_sub.size:
            def grown(a: np.ndarray, fill: float) -> np.ndarray:
                b = np.full((2 * a.shape[0],) + a.shape[1:], fill, dtype=a.dtype)
                b[:pid] = a
                return b
            self._p_emis, self._p_sub = grown(self._p_emis, 0.0), grown(self._p_sub, 0.0)
            self._p_count, self._p_first = grown(self._p_count, 0), grown(self._p_first, 0)
            self._p_beta, self._p_thr = grown(self._p_beta, 1.0), grown(self._p_thr, 0.0)
        power_dbm = self.tb_power_dbm(count)
        o, e = self.phy.tb_profile(first, count, int(self.phy.qm_table[mcs]), power_dbm,
                                   bool(self.ch.inband_emission))
        self._p_emis[pid] = e
        self._p_sub[pid] = 10.0 ** (power_dbm / 10.0) / count
        self._p_count[pid] = int(np.count_nonzero(o))
        self._p_first[pid] = int(np.argmax(o))
        self._p_beta[pid] = float(self.phy.esm_beta(mcs)) if self._eesm else 1.0
        self._p_thr[pid] = self.phy.threshold_table_lin[mcs, self._p_count[pid]]
        self._pid_lut[first, count, mcs] = pid
        return pid

    def _resolve_block(self, block: list[tuple[int, list[TB]]]) -> BlockOutcome:
        """Resolve the slots of ``block`` (ascending, each with its TBs) in one compiled pass;
        update link estimates, counters, trace and sensing; call the listener (its
        ``on_block`` when it has one, else its ``on_slot`` per slot)."""
        blk = self._gather(block)
        res = self._physics(blk)
        bo = res.out
        self.tbs_total += len(blk.tbs)
        self.busy_slots += len(block)
        self.pairs_evaluated += bo.pair_tb.size
        self.resolve_blocks += 1
        self._trace(blk, res)
        self._sense(blk, res)
        listener = self.listener
        if listener is not None:
            known, on_block = self._on_block
            # per listener object: a listener that gains or loses on_block later is not seen
            if known is not listener:
                on_block = getattr(listener, "on_block", None)
                self._on_block = (listener, on_block)
            if on_block is not None:
                on_block(bo)
            else:
                for b in range(bo.slots.size):
                    listener.on_slot(bo.outcome(b))
        return bo

    def _gather(self, block: list[tuple[int, list[TB]]]) -> _Block:
        """One Python pass over the TBs of ``block`` into per-TB rows (one comprehension, one
        conversion; the fields the sensing log and the trace read, with the msg_type codes
        of the trace tables' live vocabularies: a type not coded yet is coded by the trace as
        before, :meth:`_trace`)."""
        if len(block) == 1:  # the usual case (a slot's own event): its list as it is
            slot, tbs_all = block[0]
            tb0 = np.array((0, len(tbs_all)), dtype=np.int64)
            slots = np.array((slot,), dtype=np.int64)
        else:
            tbs_all = []
            bounds = [0]
            for _, tbs in block:
                tbs_all += tbs
                bounds.append(len(tbs_all))
            tb0 = np.array(bounds, dtype=np.int64)
            slots = np.array([s for s, _ in block], dtype=np.int64)
        rof = self.registry.radio_of_node
        tcode, rcode = self._tx_types.get, self._rx_types.get
        rows = np.array([(t.tx, t.subch_first, t.subch_count, (p := t.packet).priority, t.slot,
                          t.rri_slots, t.reserved_next, t.mcs,
                          physics.DST_BROADCAST if (d := p.dst) == BROADCAST
                          else rof.get(d, -1), p.msg_id, t.tb_bytes, t.retx,
                          tcode(y := p.msg_type, -1), rcode(y, -1))
                         for t in tbs_all], dtype=np.int64)
        return _Block(slots=slots, tbs=tbs_all, tb0=tb0, rows=rows,
                      tbx=np.empty((3, rows.shape[0]), dtype=np.int64))

    def _physics(self, blk: _Block) -> _Resolved:
        """The compiled slot physics of the block (:func:`~sgcp_des.radio.physics.
        resolve_rows`, which also makes the per-TB indices, computes the fading gains it
        needs and updates the link estimates); a TB profile not made yet is made first."""
        alive = self._alive_idx
        m = alive.size
        rows = blk.rows
        n = rows.shape[0]
        keep_total = isinstance(self.sensing, PerSlotSensing)
        out = physics.block_outputs(blk.slots.size, n, m, self.phy.n_subch, keep_total)
        total, rssi, rsrp, sci_loc, pint, pflt, pcode, bounds = out
        gains = self.gains
        last, inn = self._links_flat
        while True:
            q, dmax, flags = physics.resolve_rows(
                blk.tb0, rows, self._pid_lut, blk.tbx, self._fast_fading, self.fading_key,
                blk.slots, self.registry.node_arr, gains.mean_gain_lin, gains.distance_m,
                alive, self._col_of, self._listen_cols, self._p_sub, self._p_emis,
                self._p_first, self._p_count, self._p_beta, self._p_thr, self._eesm,
                self._sens_mw, self._cull_mw, self._noise_mw, self._sci_on, self._sci_thr_lin,
                self._re_per_subch, keep_total, *out, last, inn, self._cap, self._ewma_w,
                self._threads > 1 and n * m >= PARALLEL_MIN_PAIRS, self._threads)
            if q >= 0:
                break
            # profiles not made yet (the kernel did nothing else): made in TB order into the
            # table the next call reads, then the block again
            for i in np.flatnonzero(blk.tbx[2] < 0).tolist():
                r = rows[i]
                self._profile_id(int(r[physics.ROW_FIRST]), int(r[physics.ROW_COUNT]),
                                 int(r[physics.ROW_MCS]))
        # the pair arrays go to the trace uncopied and to the listener as slices: read-only
        # (the slices of a read-only array are)
        pint.setflags(write=False)
        pflt.setflags(write=False)
        pcode.setflags(write=False)
        bo = BlockOutcome(slots=blk.slots, tbs=blk.tbs, tb0=blk.tb0, bounds=bounds,
                          pair_tb=pint[0, :q], tb_index=pint[1, :q], rx=pint[3, :q],
                          sinr_db=pflt[0, :q], delivered=pcode[1, :q].view(np.bool_),
                          cause=pcode[0, :q], distance_m=pflt[2, :q])
        return _Resolved(out=bo, total=total, rssi_mw=rssi, rsrp_dbm=rsrp, sci_ok=sci_loc,
                         max_dist_m=dmax, flags=flags)

    def _sense(self, blk: _Block, res: _Resolved) -> None:
        """Hand the sensed values of the block to the sensing sink, if any."""
        sensing = self.sensing
        if sensing is None:
            return
        if isinstance(sensing, PerSlotSensing):
            sensing.record_totals(blk.slots, blk.tbs, blk.tb0, self._alive_idx, self._cap,
                                  res.rsrp_dbm, res.sci_ok, res.total, res.rssi_mw,
                                  self._noise_mw)
        else:  # the rows' first columns are the log's fields (physics.ROW_TX ...)
            sensing.record_batch(blk.slots, blk.tbs, blk.tbx[1], self._alive_idx, res.rsrp_dbm,
                                 res.sci_ok, res.rssi_mw, rssi_linear=True, fields=blk.rows)

    def _trace(self, blk: _Block, res: _Resolved) -> None:
        """One transmissions row per TB (t_us = slot start) and one receptions row per
        evaluated pair within the reporting range (t_us = slot end), for the slots that end
        at or after the warm-up; written by one compiled pass each into the tables' column
        buffers (:mod:`~sgcp_des.radio.trace_kernels`)."""
        txb, rxb = self._tx_rows, self._rx_rows
        if not (txb.enabled or rxb.enabled):
            return
        slots, tbs = blk.slots, blk.tbs
        slot_us, warm = self.slot_us, self._warmup_us
        # slots ascend: the last decides whether any is warm, the first whether all are
        if (int(slots[-1]) + 1) * slot_us < warm:
            return
        all_warm = (int(slots[0]) + 1) * slot_us >= warm
        nodes = self.registry.node_arr
        si = blk.tbx[1]
        bo = res.out
        # category codes in each sink's vocabulary: looked up by the gather, one per TB, none
        # per pair; a type not coded yet (flags) is coded here as before
        if txb.enabled:
            tcodes = _ROW_CODES
            if res.flags & 1:
                tcodes = txb.table.category_lut("msg_type", _msg_types(tbs))
            pos = txb.reserve(len(tbs))
            c = txb.cols  # (after reserve, which may grow them)
            txb.commit(trace_kernels.tx_rows(
                slots, si, blk.rows, nodes, tcodes, slot_us, warm,
                all_warm, c["t_us"], c["slot"], c["tx"], c["msg_id"], c["msg_type"],
                c["subch_first"], c["subch_count"], c["tb_bytes"], c["mcs"], c["retx"], pos))
        pairs = bo.pair_tb.size
        if rxb.enabled and pairs:
            rtab = rxb.table
            every = all_warm and res.max_dist_m <= self._report_range_m
            codes = _ROW_CODES
            if res.flags & 2:  # a new type: coded only if the block has rows for it, as before
                if not (every or self._any_rows(blk, bo, all_warm)):
                    return
                codes = rtab.category_lut("msg_type", _msg_types(tbs))
            pos = rxb.reserve(pairs)
            c = rxb.cols
            rxb.commit(trace_kernels.rx_rows(
                bo.pair_tb, si, slots, blk.rows, nodes, codes, self._cause_lut(rtab), bo.rx,
                bo.distance_m, bo.sinr_db, bo.delivered, bo.cause, slot_us, warm,
                self._report_range_m, every, c["t_us"], c["slot"], c["tx"], c["rx"],
                c["msg_id"], c["msg_type"], c["distance_m"], c["sinr_db"], c["delivered"],
                c["cause"], pos))

    def _any_rows(self, blk: _Block, bo: BlockOutcome, all_warm: bool) -> bool:
        """Whether some pair of the block is within the reporting range and warm."""
        mask = bo.distance_m <= self._report_range_m
        if not all_warm:
            mask &= ((blk.slots + 1) * self.slot_us >= self._warmup_us)[blk.tbx[1]][bo.pair_tb]
        return bool(mask.any())

    def _cause_lut(self, rtab: Table) -> np.ndarray:
        """The receptions table's codes of CAUSES (known from the start: made once)."""
        lut = self._cause_codes
        if lut is None:
            lut = self._cause_codes = rtab.category_lut("cause", _CAUSE_NAMES)
        return lut

    def counters(self) -> dict[str, int]:
        """The medium's counters as a dict."""
        return {"tbs_total": self.tbs_total, "busy_slots": self.busy_slots,
                "pairs_evaluated": self.pairs_evaluated, "tbs_dropped": self.tbs_dropped,
                "resolve_blocks": self.resolve_blocks, "slot_events": self.slot_events}
