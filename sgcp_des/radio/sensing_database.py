"""What every radio sensed over the Mode 2 sensing window (TS 38.214 8.1.4 step 2).

:class:`SensingDatabase` keeps, per radio, the PSSCH-RSRP of the decoded SCIs with the
reservations they announce (a per-TB reservation log read at selection time, see
:mod:`~sgcp_des.radio.sensing_kernels`), the slots the radio did not monitor because it
transmitted (half-duplex), its own transmitted subchannels per priority (for the channel
occupancy ratio CR) and S-RSSI per subchannel over the last 100 ms (for the channel busy ratio
CBR, TS 38.215 clause 5.1.30). Pure numpy and numba, no SimPy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import attrgetter

import numpy as np

from ..config import Scenario, t_proc_slots
from ..units import dbm_to_mw, ms_to_slots, slots_per_ms
from . import sensing_kernels
from .channel import noise_dbm
from .sensing_kernels import (
    DEAD,
    OWN_LISTED,
    TB_FIELDS,
    busy_cells,
    busy_cells_many,
    gather_columns,
    log_tbs,
    prune_announced,
    record_block,
    record_rings,
    resolve_cells,
)
from .types import TB, read_only

N_PRIORITIES = 8  # SL priority levels 1 (highest) .. 8 (TS 38.321, ETSI PPPP)
CBR_WINDOW_MS = 100.0  # TS 38.215 5.1.30: SL CBR measured over [n-100 ms, n-1]
#: SCI format 1-A indicates at most two further resources of a TB (sl-MaxNumPerReserve 3)
MAX_ANNOUNCED = 2
_LOG_MIN = 256  # initial log length, entries
#: a growth forecasts the log's length from the slots recorded so far once they span at
#: least 1/16 of the sensing window (SensingDatabase._forecast)
_FORECAST_MIN = 16
_FORECAST_MARGIN = (3, 2)  # x 1.5, as an integer ratio
#: a forecast growth takes the log at most this many times the length doubling gives:
#: the forecast extrapolates up to 16 x 1.5 the entries kept, and a burst the rest of the
#: window does not repeat would otherwise reserve up to 32 x the doubling's length (the
#: RSRP table is rows x length float32: 134 MB at 1024 radios and 32768 entries)
_FORECAST_CAP = 8
_TB_FIELDS = attrgetter(*TB_FIELDS)


def cr_window_slots(mu: int) -> tuple[int, int]:
    """``(a, b)`` of the CR evaluation window ``[n - a, n + b]`` (TS 38.215 5.1.31):
    ``a + b + 1 = 1000 * 2^mu`` slots (1000 ms), ``b < (a + b + 1) / 2``; we take
    ``a = 500 * 2^mu`` past slots and ``b = 500 * 2^mu - 1`` future (granted) slots."""
    half = 500 * slots_per_ms(mu)
    return half, half - 1


def pool_slot_pattern(tdd_pattern: Sequence[str], sl_bitmap: Sequence[int]) -> np.ndarray | None:
    """One period of the physical sidelink pool (True = pool slot), or None when every slot is
    in it: the UL slots of the repeated ``tdd_pattern`` (every slot without one) take the
    repeated ``sl_bitmap`` bits in order (TS 38.331 sl-TimeResource; 5G-LENA
    NrSlUeRrc::GetPhysicalSlPool puts 0 in every non-UL slot and the next bitmap bit in each
    UL slot). The period is ``len(tdd) x lcm(n_UL, len(bitmap)) / n_UL`` slots."""
    tdd = list(tdd_pattern) or ["UL"]
    bits = [int(b) for b in sl_bitmap] or [1]
    ul = np.array([t == "UL" for t in tdd], dtype=bool)
    n_ul = int(ul.sum())
    if n_ul == 0:
        raise ValueError("tdd_pattern has no UL slot")
    reps = math.lcm(n_ul, len(bits)) // n_ul
    is_ul = np.tile(ul, reps)
    out = np.zeros(is_ul.size, dtype=bool)
    out[is_ul] = np.tile(np.asarray(bits, dtype=bool), n_ul * reps // len(bits))
    return None if out.all() else out


class SensingDatabase:
    """Sensing results of every radio over the sensing window (TS 38.214 8.1.4 step 2).

    Radios are mapped to rows (rows of removed radios are reused). Two kinds of storage:

    * the **reservation log**, one entry per sensed TB: int64 columns ``(slot, first
      subchannel, subchannels, P_rsvp_RX slots (0: no further reservation, i.e.
      ``reserved_next`` False or aperiodic), prio_RX 1..8, TB slot, recording call)``, the
      up-to-two further resources its SCI announces (``TB.rtx_slots``; slot and first
      subchannel, pruned once their slot passed) and ``rsrp[row, entry]`` float32, the
      PSSCH-RSRP (per RE, dBm) at which that row decoded the SCI (``-inf``: not decoded).
      Entries are kept in slot order; the selection reads one contiguous row. Per (slot,
      subchannel) the strongest decoded SCI counts, with the reservation it announced (an
      exact RSRP tie within one recording call: the longer reservation), as a scatter-max
      ring of cells would keep it; a slot is visible while the ring row ``slot mod W`` is
      tagged with it (``tags``: a slot of the next turn hides it, as a ring overwrites it).
      Entries leave the log once hidden, or older than two windows, and their announced
      resources passed;
    * rings indexed by ``slot mod length``, each ring row tagged with the absolute slot it
      holds: ``own_subch[v, r, p]`` uint8, subchannels the radio itself transmitted with
      priority ``p+1`` (own ring length ``max(window, a_CR)``; a slot with own subchannels
      is a slot the radio did not monitor, half-duplex); ``rssi_mw[u, r, k]`` float32,
      S-RSSI per subchannel over the last 100 ms, linear (mW; NaN while the radio
      transmitted, 0 = nothing measured), converted to dBm only when the CBR is read.

    Memory: 4 bytes per (radio row, TB of the last one or two windows) plus 88 bytes per TB,
    plus ``capacity x (max(W, a_CR) x 9 + 100 ms x K x 4)`` bytes for the rings and 64 bytes
    per own-ring row for the rows that marked it (64 radios, 2200 slots, 10 subchannels, one
    TB per slot: about 3.6 MB; the log's length doubles while more than half of it is in
    use, and before it spans a window a growth can take it to the length the window is
    forecast to need, at most ``_FORECAST_CAP`` times the doubled length).
    """

    def __init__(self, scenario: Scenario, phy: object, capacity: int = 64) -> None:
        m2 = scenario.mode2
        self.mu = int(scenario.phy.numerology)
        self.n_subch = int(getattr(phy, "n_subch", scenario.phy.subchannels))
        #: sensing window length, slots (Mode2Config.sensing_window_ms, TS 38.214: 1100 ms
        #: or 100 ms)
        self.window_slots = max(1, ms_to_slots(m2.sensing_window_ms, self.mu))
        #: T_proc,0 and T_proc,1, slots (TS 38.214 Tables 8.1.4-1/2 unless configured): the
        #: sensing window of a selection in slot n is [n - window_slots, n - t_proc0)
        self.t_proc0, self.t_proc1 = t_proc_slots(m2, self.mu)
        #: sl-Thres-RSRP-List (64 dBm values, or empty: one threshold for every pair)
        self.rsrp_threshold_list = tuple(float(x) for x in m2.rsrp_threshold_list)
        #: CBR window, slots (100 ms, TS 38.215)
        self.cbr_slots = max(1, ms_to_slots(CBR_WINDOW_MS, self.mu))
        #: LTE-style ranking of the candidates by S-RSSI (Mode2Config.sensing_ranking):
        #: the S-RSSI ring then spans the whole sensing window, not only the CBR window
        self.srssi_ranking = m2.sensing_ranking == "s_rssi" and bool(m2.sensing)
        #: Mode2Config.sensing: False = selection without sensing (select_candidates)
        self.sensing = bool(m2.sensing)
        #: pool slots over one period of the TDD pattern x bitmap (None: every slot)
        self.pool_period = pool_slot_pattern(m2.tdd_pattern, m2.sl_bitmap)
        self.rssi_slots = (max(self.cbr_slots, self.window_slots) if self.srssi_ranking
                           else self.cbr_slots)
        #: thermal noise per subchannel, mW: the S-RSSI of a slot nobody transmitted in
        self.noise_mw = _noise_mw(scenario, phy)
        a_cr, _ = cr_window_slots(self.mu)
        self.own_slots = max(self.window_slots, a_cr)
        #: the shortest ring: a recording call spanning more slots is split
        self._span = min(self.window_slots, self.rssi_slots, self.own_slots)
        self.cbr_rssi_threshold_dbm = float(m2.cbr_rssi_threshold_dbm)
        #: the CBR threshold as the least busy float32 S-RSSI, mW (busy_threshold_mw)
        self._busy_mw = busy_threshold_mw(self.cbr_rssi_threshold_dbm)
        self._cap = 0
        # the rings (allocated by _alloc, see the class doc)
        self.own_subch: np.ndarray
        self.rssi_mw: np.ndarray
        self._own_any: np.ndarray
        self._row_of: dict[int, int] = {}  # radio index -> row
        self._free: list[int] = []
        #: rows that have held a radio (the others are as allocated: nothing to clear).
        #: Invariant: no kernel writes a value other than the allocated one into a row no
        #: radio holds (record_rings / record_block write only the rows ``>= 0`` of the
        #: radio map; a stale ring row is cleared to 0, as allocated): while this is empty,
        #: every row is as allocated and _alloc copies none. A whole-row write (e.g. a noise
        #: fill) would break that
        self._used_rows: set[int] = set()
        # rows of the medium's radio-index column array, per (that array, mapping version):
        # the medium passes the same array until its radio set changes
        self._map_version = 0
        self._cols_cache: tuple = (None, -1, None, None)
        self._radio_of_row = np.zeros(0, dtype=np.int64)
        self._row_arr = np.full(64, -1, dtype=np.int64)  # row per radio index (-1: none)
        self.tags = np.full(self.window_slots, -1, dtype=np.int64)
        self.own_tags = np.full(self.own_slots, -1, dtype=np.int64)
        # per own-ring row the radio rows that marked it (record_rings): a clear writes
        # those, not a column over every row
        self._own_tx = np.zeros((self.own_slots, 1 + OWN_LISTED), dtype=np.int64)
        self.rssi_tags = np.full(self.rssi_slots, -1, dtype=np.int64)
        # the reservation log (see the class doc): _e_int (E, 7), _e_rtx (E, 4),
        # _e_rsrp (rows, E); _n_e entries in use, in slot order unless _unsorted. Every
        # row holds -inf in the entries from _n_e on (as allocated; _compact, add_radio and
        # remove_radio keep it so): an append writes the decoded RSRPs only
        self._e_int = np.zeros((_LOG_MIN, 7), dtype=np.int64)
        self._e_rtx = np.full((_LOG_MIN, 2 * MAX_ANNOUNCED), DEAD, dtype=np.int64)
        self._e_rsrp = np.zeros((0, _LOG_MIN), dtype=np.float32)
        self._n_e = 0
        self._unsorted = False
        self._calls = 0  # recording calls so far (the log's call column)
        self._last_slot = -(2**62)  # latest slot recorded
        self._first_slot = 2**62  # earliest slot recorded (the log's growth forecast)
        #: the longest P_rsvp_RX (slots) any logged SCI announced (0: none); the selection
        #: skips the entries sensed before ``n - rri_max`` (they cannot reach its window)
        self.rri_max = 0
        #: log entries with an announced resource not yet pruned, ascending
        self._ann = np.zeros(0, dtype=np.int64)
        self._no_rtx = _no_rtx(64)
        self._all_rows = read_only(np.ones(0, dtype=bool))
        #: per (sl-Thres-RSRP-List or None for this one, prio_TX), or None (one threshold
        #: for every pair): the step 6 thresholds per prio_RX the selection compares with
        #: (float32, read-only arrays)
        self.threshold_vectors: dict[tuple[tuple[float, ...] | None, int] | None,
                                     np.ndarray] = {}
        self._periods: dict[tuple[int, ...], np.ndarray] = {}  # periods_array
        self._alloc(max(1, int(capacity)))
        sensing_kernels.warm_up(self.n_subch)

    def all_rows(self, n_rows: int) -> np.ndarray:
        """``n_rows`` True values (every slot in the pool), shared between calls: a read-only
        view."""
        if self._all_rows.size < n_rows:
            self._all_rows = read_only(np.ones(2 * n_rows, dtype=bool))
        return self._all_rows[:n_rows]

    def pool_rows(self, first: int, last: int) -> np.ndarray:
        """Whether each slot of ``[first, last]`` (absolute) is in the resource pool
        (read-only, as :meth:`all_rows`: the selection kernels take one array type)."""
        slots = np.arange(int(first), int(last) + 1, dtype=np.int64)
        if self.pool_period is None:
            return read_only(np.ones(slots.size, dtype=bool))
        return read_only(self.pool_period[slots % self.pool_period.size])

    # ------------------------------------------------------------------ storage
    def _alloc(self, cap: int) -> None:
        V, U, K = self.own_slots, self.rssi_slots, self.n_subch
        own = np.zeros((V, cap, N_PRIORITIES), dtype=np.uint8)
        rssi = np.zeros((U, cap, K), dtype=np.float32)
        radio_of_row = np.full(cap, -1, dtype=np.int64)
        # ``own_any[r, v]`` is True exactly when ``own_subch[v, r, :]`` is non-zero: a
        # contiguous row per radio for the unmonitored-slot scan
        own_any = np.zeros((cap, V), dtype=bool)
        e_rsrp = np.full((cap, self._e_int.shape[0]), -np.inf, dtype=np.float32)
        old = self._cap
        # no copy while no row has held a radio yet (e.g. the vehicles of a scene entering
        # at t = 0): the old rows are still as allocated, as the new ones are (zeros, -1 and
        # -inf: see _used_rows; the log has no entry either, as record_batch logs nothing
        # without a sensing radio), and copying them would only fault in the fresh pages
        if old and self._used_rows:
            own[:, :old] = self.own_subch
            rssi[:, :old] = self.rssi_mw
            radio_of_row[:old] = self._radio_of_row
            own_any[:old] = self._own_any
            e_rsrp[:old] = self._e_rsrp
        self.own_subch, self.rssi_mw = own, rssi
        self._own_any = own_any
        self._e_rsrp = e_rsrp
        self._radio_of_row = radio_of_row
        # the new rows go below the free ones: those are taken first (as when the rows run
        # out before a growth, the only case without reserve), then the new ones upwards
        self._free[:0] = range(cap - 1, old - 1, -1)
        self._cap = cap

    @property
    def capacity(self) -> int:
        """Number of radio rows currently allocated."""
        return self._cap

    @property
    def rsrp_dbm(self) -> np.ndarray:
        """PSSCH-RSRP (dBm, float32; ``-inf`` = not decoded) per (row, visible log entry):
        the sensing history as stored (entries in slot order, hidden ones left out)."""
        self._sort()
        n = self._n_e
        s = self._e_int[:n, 0]
        return self._e_rsrp[:, :n][:, self.tags[s % self.tags.size] == s]

    def grow(self, capacity: int) -> None:
        """Make room for at least ``capacity`` radios (doubling)."""
        cap = self._cap
        while cap < capacity:
            cap *= 2
        if cap != self._cap:
            self._alloc(cap)

    def reserve(self, n_more: int) -> None:
        """Room for ``n_more`` radios beyond the ones sensing now, in one growth instead of
        one per filled capacity (:meth:`add_radio` would grow to the same capacity, and the
        radios get the same rows in the same order: the free rows first)."""
        need = len(self._row_of) + int(n_more)
        if need > self._cap:
            self.grow(need)

    def add_radio(self, radio: int) -> int:
        """Start sensing for radio index ``radio`` with an empty history; returns its row."""
        radio = int(radio)
        if radio in self._row_of:
            raise ValueError(f"radio {radio} already in the sensing database")
        if not self._free:
            self.grow(self._cap + 1)
        row = self._free.pop()
        if row in self._used_rows:  # a reused row: forget what its last radio sensed
            self.own_subch[:, row] = 0
            self.rssi_mw[:, row] = 0.0
            self._own_any[row] = False
            self._e_rsrp[row] = -np.inf
        self._used_rows.add(row)
        self._radio_of_row[row] = radio
        self._row_of[radio] = row
        if radio >= self._row_arr.size:
            grown = np.full(max(radio + 1, 2 * self._row_arr.size), -1, dtype=np.int64)
            grown[:self._row_arr.size] = self._row_arr
            self._row_arr = grown
        self._row_arr[radio] = row
        self._map_version += 1
        return row

    def remove_radio(self, radio: int) -> None:
        """Forget radio ``radio`` (its decoded SCIs and announced resources); its row is
        reused by a later radio."""
        row = self._row_of.pop(int(radio))
        self._e_rsrp[row] = -np.inf
        self._radio_of_row[row] = -1
        self._row_arr[int(radio)] = -1
        self._free.append(row)
        self._map_version += 1

    def row_of(self, radio: int) -> int:
        """Row of radio index ``radio`` (KeyError if unknown)."""
        return self._row_of[int(radio)]

    def has_radio(self, radio: int) -> bool:
        """Whether radio ``radio`` is sensing."""
        return int(radio) in self._row_of

    # ------------------------------------------------------------------ the log
    def _visible(self, upto: int) -> np.ndarray:
        """Which of the first ``upto`` log entries are still visible (ring tag), recent (two
        windows) or have an announced resource left."""
        s = self._e_int[:upto, 0]
        keep = (self.tags[s % self.tags.size] == s) & (s >= self._last_slot
                                                       - 2 * self.window_slots)
        keep[self._ann[self._ann < upto]] = True
        return keep

    def _compact(self, room: int) -> None:
        """Drop the entries that left the log, restore slot order, and make room for
        ``room`` more entries (doubling the length while more than half is in use; a growth
        takes at least the length :meth:`_forecast` gives, up to ``_FORECAST_CAP`` times the
        doubled length). When the
        length stays and the kept entries are in order (the usual case) they move down in
        place: no second log is allocated. The RSRP table holds ``-inf`` in every entry from
        the ones in use on (:func:`~sgcp_des.radio.sensing_kernels.log_tbs` writes only the
        decoded RSRPs of an entry it appends; the integer columns it writes in full), filled
        here in one contiguous run per row instead of a strided pass per recording call."""
        n = self._n_e
        keep = np.flatnonzero(self._visible(n))
        order = np.argsort(self._e_int[keep, 0], kind="stable")
        in_order = bool(np.all(order[1:] > order[:-1]))
        keep = keep[order]
        size = self._e_int.shape[0]
        while keep.size + room > size // 2:
            size *= 2
        if size > self._e_int.shape[0]:  # a growth: sized for the window the log is filling
            need, most = self._forecast(keep.size) + room, size * _FORECAST_CAP
            while need > size // 2 and size < most:
                size *= 2
        new_of = np.full(n, -1, dtype=np.int64)
        new_of[keep] = np.arange(keep.size)
        k = keep.size
        if size == self._e_int.shape[0] and in_order:
            # keep[i] >= i: every entry moves down (fancy indexing reads before it writes)
            self._e_int[:k] = self._e_int[keep]
            self._e_rtx[:k] = self._e_rtx[keep]
            e_rsrp = self._e_rsrp
        else:
            e_int = np.empty((size, 7), dtype=np.int64)
            e_rtx = np.empty((size, 2 * MAX_ANNOUNCED), dtype=np.int64)
            e_rsrp = np.empty((self._cap, size), dtype=np.float32)
            e_int[:k] = self._e_int[keep]
            e_rtx[:k] = self._e_rtx[keep]
            self._e_int, self._e_rtx = e_int, e_rtx
        # row by row in one compiled pass: a fancy-indexed copy of the whole kept block
        # would be a third (cap x kept) array alive at the peak; in place only while the
        # kept entries are in order (each entry is read before a write reaches it)
        assert e_rsrp.shape[0] == self._e_rsrp.shape[0]  # (gather_columns: no bounds checks)
        gather_columns(self._e_rsrp, keep, e_rsrp)
        # from the kept entries on -inf (in place: up to the old entries in use, beyond them
        # it already is)
        e_rsrp[:, k:(n if e_rsrp is self._e_rsrp else size)] = -np.inf
        self._e_rsrp = e_rsrp
        self._ann = np.sort(new_of[self._ann])
        self._n_e = int(keep.size)
        self._unsorted = False

    def _forecast(self, kept: int) -> int:
        """Entries the log will hold once it spans a whole sensing window: ``kept``
        entries of the ``span`` slots recorded so far, scaled to the window's ``W`` slots
        and by ``_FORECAST_MARGIN`` (the rate still rises while the radios start: at 1000
        vehicles 3.5 TBs per slot over the first 290 slots, 5 over the first window), while
        the recording has not yet spanned the window (and spans at least ``W /
        _FORECAST_MIN`` slots, so that the rate is not one of a few slots); 0 otherwise.
        A growth takes the log to that length at once instead of doubling through the
        lengths between: each growth copies the log into a fresh table, and on this VM
        the first touch of fresh memory costs ~4 ns/byte (at 1000 vehicles the growths to
        4096 and 16384 entries, tables of 16 and 64 MB, took 0.09 and 0.35 s, the one to
        32768 entries 0.6 s). A wrong forecast costs memory (``_compact`` caps it) or a
        later growth, never a different answer: which entries the log holds does not
        depend on its length."""
        W = self.window_slots
        span = self._last_slot - self._first_slot + 1
        if span >= W or span * _FORECAST_MIN < W:
            return 0
        return -(-kept * W * _FORECAST_MARGIN[0] // (span * _FORECAST_MARGIN[1]))

    def _sort(self) -> None:
        """Restore slot order (only after slots were recorded out of order)."""
        if self._unsorted:
            self._compact(0)

    def _prune_announced(self, first_slot: int) -> None:
        """Announced resources reserved before ``first_slot`` are gone."""
        if not self._ann.size:
            return
        self._ann = prune_announced(self._e_rtx, self._ann, int(first_slot))

    # ------------------------------------------------------------------ writing
    def record(self, slot: int, tbs: Sequence[TB], rsrp_dbm: np.ndarray, sci_ok: np.ndarray,
               rssi_dbm: np.ndarray) -> None:
        """Store what every radio sensed in ``slot`` (one slot of :meth:`record_batch`).

        ``rsrp_dbm[i, j]``: PSSCH-RSRP per RE (dBm) of TB ``tbs[i]`` at radio index ``j``;
        ``sci_ok[i, j]``: radio ``j`` decoded its SCI; ``rssi_dbm[j, k]``: S-RSSI of radio
        ``j`` on subchannel ``k`` (dBm); NaN for transmitting radios. Columns are radio indices
        (the medium's); radios unknown to the database are ignored.
        """
        ncol = rssi_dbm.shape[0]
        n = len(tbs)
        self.record_batch(np.array([int(slot)], dtype=np.int64), tbs,
                          np.zeros(n, dtype=np.int64), np.arange(ncol, dtype=np.int64),
                          np.asarray(rsrp_dbm)[:, :ncol].reshape(n, ncol),
                          np.asarray(sci_ok)[:, :ncol].reshape(n, ncol),
                          np.asarray(rssi_dbm)[None, :, :])

    def _rows_of_cols(self, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(cv, rows)``: the positions in ``cols`` of the radios the database knows and
        their rows (cached while the medium passes the same array)."""
        cached_cols, version, cv, r = self._cols_cache
        if cols is not cached_cols or version != self._map_version:
            rmap = self._row_arr
            c = np.asarray(cols, dtype=np.int64)
            inside = c < rmap.size
            rows = np.full(c.size, -1, dtype=np.int64)
            rows[inside] = rmap[c[inside]]
            cv = np.flatnonzero(rows >= 0)
            r = rows[cv]
            self._cols_cache = (cols, self._map_version, cv, r)
        return cv, r

    def record_batch(self, slots: np.ndarray, tbs: Sequence[TB], tb_slot: np.ndarray,
                     cols: np.ndarray, rsrp_dbm: np.ndarray, sci_ok: np.ndarray,
                     rssi_dbm: np.ndarray, rssi_linear: bool = False,
                     fields: np.ndarray | None = None) -> None:
        """Store what every radio sensed in the distinct, ascending ``slots`` (B,) at once
        (called by the medium when it resolves them).

        ``tbs[i]`` was sent in ``slots[tb_slot[i]]`` (``tb_slot`` non-decreasing); ``cols``
        (m,) are the radio indices of the columns; ``rsrp_dbm[i, c]`` the PSSCH-RSRP per RE
        (dBm) of TB i at radio ``cols[c]``, ``sci_ok[i, c]`` whether that radio decoded its SCI,
        ``rssi_dbm[b, c, k]`` the S-RSSI (dBm; float32 mW when ``rssi_linear``) of the radio on
        subchannel k in ``slots[b]``; NaN for transmitting radios. Radios unknown to the
        database are ignored. Every TB is logged with the RSRP of every radio that decoded
        it (see the class doc); a TB's transmitter marks its slot as transmitted (not
        monitored) with the TB's subchannels and priority. ``fields`` (optional, (n, >= 7)
        int64): the TBs' attributes of :data:`~sgcp_des.radio.sensing_kernels.TB_FIELDS` in
        its first seven columns (further ones are not read) when the caller already holds
        them (the medium's per-TB rows: read during the call, never written or kept), else
        read from ``tbs``.
        """
        slots = np.asarray(slots, dtype=np.int64)
        B = slots.size
        if B == 0:
            return
        s0, s1 = int(slots[0]), int(slots[-1])
        span = self._span
        if s1 - s0 >= span:  # more than one ring turn: split
            cut = int(np.searchsorted(slots, slots[0] + span))
            ti = np.asarray(tb_slot, dtype=np.int64)
            k = int(np.searchsorted(ti, cut))
            f0, f1 = (None, None) if fields is None else (fields[:k], fields[k:])
            self.record_batch(slots[:cut], tbs[:k], ti[:k], cols, rsrp_dbm[:k], sci_ok[:k],
                              rssi_dbm[:cut], rssi_linear, f0)
            self.record_batch(slots[cut:], tbs[k:], ti[k:] - cut, cols, rsrp_dbm[k:],
                              sci_ok[k:], rssi_dbm[cut:], rssi_linear, f1)
            return
        tb_slot = np.asarray(tb_slot, dtype=np.int64)
        cv, r = self._rows_of_cols(cols)
        if rssi_linear:
            src = np.asarray(rssi_dbm, dtype=np.float32)
        else:
            src = np.power(np.float32(10.0), np.asarray(rssi_dbm, np.float32) / np.float32(10.0))
        if s0 < self._last_slot:
            self._unsorted = True
        if s1 > self._last_slot:
            self._last_slot = s1
        if s0 < self._first_slot:
            self._first_slot = s0
        n = len(tbs)
        # one row per TB (sensing_kernels.TB_FIELDS), read attribute by attribute in C
        if fields is None:
            fields = (np.array(list(map(_TB_FIELDS, tbs)), dtype=np.int64) if n
                      else np.zeros((0, len(TB_FIELDS)), dtype=np.int64))
        if n == 0 or r.size == 0:  # nothing to log: the rings only
            self._record_rings(slots, cv, r, src, tb_slot, fields)
            return
        announcing, rtx_slot, rtx_first = self._announced(tbs)
        e0 = self._n_e
        if e0 + n <= self._e_int.shape[0]:  # the usual case: one compiled call
            rri, self._ann = record_block(
                slots, self.tags, self.own_tags, self.own_subch, self._own_any, self._own_tx,
                self.rssi_tags, self.rssi_mw, cv, r, src, tb_slot, fields, self._row_arr,
                self._ann, e0, self._calls, rtx_slot, rtx_first, np.asarray(rsrp_dbm),
                np.asarray(sci_ok), self._e_int, self._e_rtx, self._e_rsrp)
        else:  # the log is full: compact it between the rings and the append
            self._record_rings(slots, cv, r, src, tb_slot, fields)
            self._prune_announced(int(slots[0]))
            self._compact(n)
            e0 = self._n_e
            rri = log_tbs(e0, slots, tb_slot, fields, self._calls, rtx_slot, rtx_first,
                          np.asarray(rsrp_dbm), np.asarray(sci_ok), cv, r, self._e_int,
                          self._e_rtx, self._e_rsrp)
        self._logged(e0, n, int(rri), announcing)

    def _record_rings(self, slots: np.ndarray, cv: np.ndarray, rows: np.ndarray,
                      src: np.ndarray, tb_slot: np.ndarray, fields: np.ndarray) -> None:
        """The ring part of a recording call (:func:`record_rings`)."""
        record_rings(slots, self.tags, self.own_tags, self.own_subch, self._own_any,
                     self._own_tx, self.rssi_tags, self.rssi_mw, cv, rows, src, tb_slot,
                     fields, self._row_arr)

    def _announced(self, tbs: Sequence[TB]) -> tuple[list[int], np.ndarray, np.ndarray]:
        """``(TBs announcing further resources, their slots (n, 2), their first subchannels
        (n, 2))`` (``DEAD`` / 0 where none) of the TBs of one recording call."""
        n = len(tbs)
        announcing = [i for i, tb in enumerate(tbs) if tb.rtx_slots]
        if not announcing:  # read only: shared blocks of "no further resource"
            if self._no_rtx[0].shape[0] < n:
                self._no_rtx = _no_rtx(2 * n)
            return announcing, self._no_rtx[0][:n], self._no_rtx[1][:n]
        rtx_slot = np.full((n, MAX_ANNOUNCED), DEAD, dtype=np.int64)
        rtx_first = np.zeros((n, MAX_ANNOUNCED), dtype=np.int64)
        for i in announcing:
            tb = tbs[i]
            if len(tb.rtx_slots) > MAX_ANNOUNCED:
                raise ValueError(f"an SCI announces at most {MAX_ANNOUNCED} further "
                                 f"resources, got {len(tb.rtx_slots)}")
            rtx_slot[i, :len(tb.rtx_slots)] = tb.rtx_slots
            rtx_first[i, :len(tb.rtx_first)] = tb.rtx_first
        return announcing, rtx_slot, rtx_first

    def _logged(self, e0: int, n: int, rri: int, announcing: list[int]) -> None:
        """Book ``n`` TBs appended at entry ``e0`` by recording call ``_calls`` (the longest
        period ``rri`` they announce, the ones ``announcing`` further resources)."""
        if rri > self.rri_max:
            self.rri_max = rri
        self._calls += 1
        self._n_e = e0 + n
        if announcing:
            self._ann = np.concatenate([self._ann, e0 + np.asarray(announcing, np.int64)])

    # ------------------------------------------------------------------ reading
    def log_view(self, radio: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int,
                                            np.ndarray]:
        """``(entries int64 (E, 7), announced int64 (E, 4), rsrp row float32 (E,), entries in
        use, entries with announced resources)`` of ``radio``, in slot order: the arrays the
        selection kernels read (:func:`~sgcp_des.radio.sensing_kernels.reservation_block`)."""
        self._sort()
        row = self.row_of(radio)
        return self._e_int, self._e_rtx, self._e_rsrp[row], self._n_e, self._ann

    def _cells(self, radio: int, n: int, only_reserving: bool) -> tuple:
        e_int, _, rsrp_row, n_e, _ = self.log_view(radio)
        return resolve_cells(e_int, rsrp_row, n_e, self.tags, int(n) - self.window_slots,
                             int(n) - self.t_proc0, self.n_subch, only_reserving)

    def window(self, radio: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]:
        """The sensing window ``[n - W, n - T_proc,0)`` of ``radio`` in slot order.

        Returns ``(m, rsrp_dbm[W', K], rri_slots[W', K], unmonitored[W'])`` (``W' = W -
        T_proc,0``) where ``m`` are the absolute slots; per (slot, subchannel) the strongest
        decoded SCI and the reservation it announced; unresolved (idle) slots read as
        nothing sensed and monitored.
        """
        row = self.row_of(radio)
        W = self.window_slots
        keep = max(W - self.t_proc0, 0)  # the last T_proc,0 slots are still being processed
        m = np.arange(n - W, n - W + keep, dtype=np.int64)
        rsrp = np.full((keep, self.n_subch), -np.inf, dtype=np.float32)
        rri = np.zeros((keep, self.n_subch), dtype=np.int16)
        cm, ck, cv, cp, _ = self._cells(radio, n, False)
        rsrp[cm - (n - W), ck] = cv
        rri[cm - (n - W), ck] = cp
        v = m % self.own_slots
        own_valid = self.own_tags[v] == m
        unmon = own_valid & (self.own_subch[v, row].sum(axis=1) > 0)
        return m, rsrp, rri, unmon

    def selection_view(self, radio: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray, np.ndarray, int, np.ndarray]:
        """:meth:`own_view` and :meth:`log_view` of ``radio`` in one call (what
        :func:`~sgcp_des.radio.selection.select_candidates` hands to its kernel): ``(own_any
        row, own-ring tags, entries, announced, rsrp row, entries in use, entries with
        announced resources)``."""
        if self._unsorted:
            self._compact(0)
        row = self._row_of[radio]
        return (self._own_any[row], self.own_tags, self._e_int, self._e_rtx, self._e_rsrp[row],
                self._n_e, self._ann)

    def periods_array(self, periods: tuple[int, ...]) -> np.ndarray:
        """The reservation periods (slots) ``periods`` with the non-positive ones left out, as
        the int64 array the selection kernel takes (one per distinct tuple, shared: never
        written)."""
        arr = self._periods.get(periods)
        if arr is None:
            arr = self._periods[periods] = np.asarray(
                [int(p) for p in periods if int(p) > 0], dtype=np.int64)
        return arr

    def own_view(self, radio: int) -> tuple[np.ndarray, np.ndarray]:
        """``(own_any row, own-ring tags)`` of ``radio``: ring row ``v`` holds a slot it
        transmitted in (not monitored) when ``own_any[v]``; its slot is ``own_tags[v]``."""
        return self._own_any[self.row_of(radio)], self.own_tags

    def unmonitored_slots(self, radio: int, n: int) -> np.ndarray:
        """Absolute slots of the sensing window ``[n - W, n - T_proc,0)`` in which ``radio``
        transmitted (not monitored), ascending; read from the own ring without building the
        window."""
        row = self.row_of(radio)
        vv = np.flatnonzero(self._own_any[row])
        m = self.own_tags[vv]
        return np.sort(m[(m >= n - self.window_slots) & (m < n - self.t_proc0)])

    def sensed_reservations(self, radio: int, n: int) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray, np.ndarray,
                                                                 np.ndarray]:
        """Decoded SCIs of the sensing window ``[n - W, n - T_proc,0)`` of ``radio`` that
        announced a reservation: ``(m, subchannel, P_rsvp_RX slots, RSRP dBm, prio_RX)`` per
        (slot, subchannel) cell (the cells :meth:`window` gives), in the order of ring rows
        ``m mod W``, then subchannels."""
        m, k, v, p, pr = self._cells(radio, n, True)
        order = np.lexsort((k, m % self.window_slots))
        return m[order], k[order], p[order], v[order], pr[order]

    def announced_resources(self, radio: int, n: int) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray, np.ndarray,
                                                               np.ndarray, np.ndarray]:
        """Further resources of a TB announced by the SCIs ``radio`` decoded in the sensing
        window ``[n - W, n - T_proc,0)`` and reserved at or after ``n``: ``(reserved slot,
        first subchannel, subchannels, RSRP dBm, prio_RX, slot sensed)``, in the order they
        were recorded."""
        e_int, e_rtx, rsrp_row, _, ann = self.log_view(radio)
        n = int(n)
        sensed = e_int[ann, 5]
        ok = ((rsrp_row[ann] > -np.inf) & (sensed >= n - self.window_slots)
              & (sensed < n - self.t_proc0))
        e = ann[ok]
        rs, rf = e_rtx[e, 0::2].ravel(), e_rtx[e, 1::2].ravel()
        ee = np.repeat(e, MAX_ANNOUNCED)
        live = rs >= n
        ee, rs, rf = ee[live], rs[live], rf[live]
        return rs, rf, e_int[ee, 2], rsrp_row[ee], e_int[ee, 4], e_int[ee, 5]

    def srssi_mw(self, radio: int, slots: np.ndarray) -> np.ndarray:
        """S-RSSI (mW) per subchannel that ``radio`` measured in the past ``slots`` (any
        shape; result ``slots.shape + (K,)``): the noise floor in a slot nobody transmitted
        in (idle, never resolved), NaN where the radio transmitted (not monitored) or the
        slot is older than the S-RSSI ring."""
        row = self.row_of(radio)
        m = np.asarray(slots, dtype=np.int64)
        u = m % self.rssi_slots
        out = self.rssi_mw[u, row].astype(np.float64)
        tag = self.rssi_tags[u]
        # a ring row holding an older slot: m was idle; a newer one: m is out of the ring
        out[tag < m] = self.noise_mw
        out[(tag == m)[..., None] & (out == 0.0)] = self.noise_mw  # radio not there yet
        out[tag > m] = np.nan
        return out

    def own_subchannels(self, radio: int, first_slot: int, last_slot: int) -> np.ndarray:
        """Subchannels ``radio`` transmitted per priority (index p = priority - 1) in the past
        slots ``[first_slot, last_slot]`` still held by the own ring: int64[8]."""
        row = self.row_of(radio)
        first = max(int(first_slot), int(last_slot) - self.own_slots + 1)
        if last_slot < first:
            return np.zeros(N_PRIORITIES, dtype=np.int64)
        m = np.arange(first, int(last_slot) + 1, dtype=np.int64)
        v = m % self.own_slots
        valid = self.own_tags[v] == m
        return self.own_subch[v[valid], row].sum(axis=0, dtype=np.int64)

    def cbr(self, radio: int, slot: int) -> float:
        """SL CBR of ``radio`` measured in ``slot`` (TS 38.215 5.1.30): the share of the
        subchannels of the slots ``[slot - 100 ms, slot - 1]`` whose S-RSSI exceeds
        ``cbr_rssi_threshold_dbm``. Idle (unresolved) slots and slots in which the radio
        transmitted (no S-RSSI measured) count as not busy; the denominator is always
        ``100 ms x K`` subchannels."""
        row = self.row_of(radio)
        U = self.cbr_slots
        if self._busy_mw is None:
            return _cbr_numpy(self, row, int(slot))
        busy = busy_cells(self.rssi_mw, self.rssi_tags, row, int(slot) - U, int(slot),
                          self._busy_mw)
        return float(busy) / float(U * self.n_subch)

    def cbr_many(self, radios: Sequence[int], slot: int) -> list[float]:
        """:meth:`cbr` of each radio of ``radios`` in ``slot`` (the same floats), in one
        compiled pass over the window's S-RSSI ring rows when the busy threshold is exact
        in mW (:func:`~sgcp_des.radio.sensing_kernels.busy_cells_many`)."""
        rows = [self.row_of(r) for r in radios]
        s = int(slot)
        if self._busy_mw is None:
            return [_cbr_numpy(self, row, s) for row in rows]
        U = self.cbr_slots
        busy = busy_cells_many(self.rssi_mw, self.rssi_tags, np.array(rows, dtype=np.int64),
                               s - U, s, self._busy_mw)
        den = float(U * self.n_subch)
        return [float(b) / den for b in busy.tolist()]


def _rssi_dbm32(rssi_mw: np.ndarray) -> np.ndarray:
    """S-RSSI in dBm as float32 (the medium's S-RSSI precision): ``10 log10`` of float32
    mW."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rssi_dbm = np.log10(rssi_mw)
    rssi_dbm *= np.float32(10.0)
    return rssi_dbm


def _cbr_numpy(db: SensingDatabase, row: int, slot: int) -> float:
    """:meth:`SensingDatabase.cbr` through the dBm values (where no exact linear threshold
    was found)."""
    U = db.cbr_slots
    m = np.arange(slot - U, slot, dtype=np.int64)
    u = m % db.rssi_slots
    valid = db.rssi_tags[u] == m
    busy = _rssi_dbm32(db.rssi_mw[u[valid], row]) > db.cbr_rssi_threshold_dbm
    return float(np.count_nonzero(busy)) / float(U * db.n_subch)


def busy_threshold_mw(threshold_dbm: float) -> np.float32 | None:
    """The smallest float32 S-RSSI (mW) whose float32 dBm value (:func:`_rssi_dbm32`)
    exceeds ``threshold_dbm``, so that the CBR compares in mW with the same outcome as in
    dBm (``NaN``: no S-RSSI does). Found by bisection over the float32 bit patterns; None
    if the dBm conversion is not monotone around it (then the CBR goes through dBm)."""
    def busy(bits: np.ndarray) -> np.ndarray:
        return _rssi_dbm32(np.asarray(bits, dtype=np.uint32).view(np.float32)) > threshold_dbm

    lo, hi = 0, 0x7F800000  # 0 mW (-inf dBm) and +inf mW
    if not busy(np.array([hi]))[0]:
        return np.float32(np.nan)
    while hi - lo > 1:  # busy(lo) False, busy(hi) True
        mid = (lo + hi) // 2
        if busy(np.array([mid]))[0]:
            hi = mid
        else:
            lo = mid
    near = np.arange(max(hi - 4096, 0), min(hi + 4096, 0x7F800001), dtype=np.int64)
    if not np.array_equal(busy(near), near >= hi):
        return None
    return np.array([hi], dtype=np.uint32).view(np.float32)[0]


def _no_rtx(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Announced (slot, first subchannel) of ``n`` TBs without further resources."""
    return (np.full((n, MAX_ANNOUNCED), DEAD, dtype=np.int64),
            np.zeros((n, MAX_ANNOUNCED), dtype=np.int64))


def _noise_mw(scenario: Scenario, phy: object) -> float:
    """Thermal noise of one subchannel (mW), as the medium adds it to every S-RSSI."""
    bw = getattr(phy, "subch_bw_hz", None)
    if bw is None:
        return 0.0
    ch = scenario.channel
    return float(dbm_to_mw(noise_dbm(float(bw), ch.noise_figure_db, ch.noise_psd_dbm_hz)))
