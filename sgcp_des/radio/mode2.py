"""NR sidelink resource allocation Mode 2 (TS 38.214 clause 8.1.4) and congestion control.

Pure numpy and numba, no SimPy. Four parts (the first two in their own modules,
:mod:`~sgcp_des.radio.sensing_database` and :mod:`~sgcp_des.radio.selection`, re-exported
here):

* :class:`SensingDatabase` -- what every radio sensed over the sensing window: a per-TB
  log of the decoded SCIs (slot, subchannels, announced period and further resources,
  priority, RSRP per radio) read at selection time, the slots the radio did not monitor
  because it transmitted (half-duplex), its own transmitted subchannels per priority (for
  the channel occupancy ratio CR) and S-RSSI per subchannel over the last 100 ms (for the
  channel busy ratio CBR, TS 38.215 clause 5.1.30).
* :func:`select_candidates` -- the candidate set S_A of TS 38.214 8.1.4 steps 4-7 as one boolean
  grid (selection-window slot x start subchannel), and :func:`choose`, the uniform random
  choice among the remaining candidates (step 8 / MAC random selection, TS 38.321 5.22.1.2);
  :func:`reevaluation` and :func:`preemption`, the checks of already selected or reserved
  resources that follow step 7 (the MAC runs them in slot ``m - T3``); :func:`srssi_metric`
  and :func:`keep_lowest_srssi`, LTE Mode 4's S-RSSI ranking (TS 36.213 14.1.1.6 step 8) as
  an option;
* :class:`SpsState` -- the sensing-based semi-persistent reservation of one flow: resource,
  reselection counter (``SL_RESOURCE_RESELECTION_COUNTER``), keep probability.
* congestion control: :func:`cr_window_slots`, :func:`channel_occupancy_ratio` and
  :func:`cr_limit` (ETSI TS 103 574 V1.1.1 Table 1).

Symbols follow TS 38.214: ``n`` the slot in which selection is triggered, ``T1``, ``T2`` the
selection window ``[n+T1, n+T2]``, ``L_subCH`` the number of contiguous subchannels of a
candidate single-slot resource ``R_{x,y}``, ``P_rsvp_TX`` the own reservation period (RRI),
``P_rsvp_RX`` the period announced by a received SCI, ``Th`` the RSRP threshold, ``X`` the
minimum share of candidates that must remain, ``M_total`` the number of candidates,
``C_resel`` the number of periods the new reservation is expected to last.

Simplifications, stated once:

* the RSRP threshold per (prio_RX, prio_TX) pair (``sl-Thres-RSRP-List``,
  ``Mode2Config.rsrp_threshold_list``) applies when the caller gives ``prio_tx`` to
  :func:`select_candidates` (the MAC always does); with an empty list one threshold,
  ``Mode2Config.rsrp_threshold_dbm``, serves every pair;
* when several decoded SCIs cover the same (slot, subchannel) of one receiver (a collision the
  receiver still decoded), the strongest one counts with its reservation (RSRPs compared as
  the float32 dBm the database stores; an exact tie: the longer reservation);
* an SCI reserves the same resource one period later (``reserved_next``, projected per
  step 6) and the up-to-two further resources of the same TB it indicates within 32 slots
  (``TB.rtx_slots``, logged per receiver by :meth:`SensingDatabase.announced_resources`,
  not projected by the period: an SB-SPS copy's own SCI announces its period).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .selection import (
    CandidateSet,
    choose,
    keep_lowest_srssi,
    preemption,
    reevaluation,
    select_candidates,
    srssi_metric,
    srssi_step_slots,
    thresholds_for,
)
from .sensing_database import (
    CBR_WINDOW_MS,
    N_PRIORITIES,
    SensingDatabase,
    cr_window_slots,
    pool_slot_pattern,
)

__all__ = [
    "CBR_WINDOW_MS", "CR_LIMIT_CBR_BOUNDS", "CR_LIMIT_TABLE", "N_PRIORITIES", "CandidateSet",
    "SensingDatabase", "SpsState", "channel_occupancy_ratio", "choose", "cr_limit",
    "cr_window_slots", "draw_reselection_counter", "keep_lowest_srssi", "pool_slot_pattern",
    "preemption", "reevaluation", "reselection_counter_bounds", "reselection_counter_scale",
    "select_candidates", "srssi_metric", "srssi_step_slots", "thresholds_for",
]

#: ETSI TS 103 574 V1.1.1 (2018-11) Table 1: CR_limit by CBR range (rows: upper bounds of the
#: ranges 0.3, 0.65, 0.8, 1.0; ``inf`` = no limit) and priority class (columns: PPPP 1-2, 3-5,
#: 6-8). The PPPP 3-5 column (CAMs use PPPP 5) is the one WiLabV2Xsim applies
#: (``cbrUpdateCV2X.m``: 1 / 0.03 / 0.006 / 0.003) and is checked against it; the PPPP 1-2
#: and 6-8 columns are quoted from the standard's table without a public copy to check them
#: against: verify them before relying on congestion control for those priorities.
CR_LIMIT_CBR_BOUNDS = (0.3, 0.65, 0.8)
CR_LIMIT_TABLE = (
    (math.inf, math.inf, math.inf),   # CBR <= 0.3
    (math.inf, 0.03, 0.02),           # 0.3 < CBR <= 0.65
    (0.02, 0.006, 0.004),             # 0.65 < CBR <= 0.8
    (0.02, 0.003, 0.002),             # CBR > 0.8
)


# ============================================================================ SB-SPS


def reselection_counter_scale(rri_ms: float) -> int:
    """Scale factor of the SL_RESOURCE_RESELECTION_COUNTER range for a reservation period
    ``rri_ms`` (ms), TS 38.321 5.22.1.1: 1 for RRI >= 100 ms, ``ceil(100 / max(20, RRI))``
    below (e.g. 2 for 50 ms, 3 for 40 ms, 4 for 30 ms, 5 for 20 ms and below), so that a
    reservation lasts roughly as long in time whatever the period."""
    rri = float(rri_ms)
    if rri >= 100.0:
        return 1
    return int(math.ceil(100.0 / max(20.0, rri)))


def reselection_counter_bounds(rri_ms: float, lo: int, hi: int) -> tuple[int, int]:
    """Bounds of SL_RESOURCE_RESELECTION_COUNTER for a reservation period (ms).

    TS 38.321 5.22.1.1: uniform in ``[lo, hi]`` (default 5-15) for RRI >= 100 ms, in
    ``[lo f, hi f]`` with ``f =`` :func:`reselection_counter_scale` below 100 ms (10-30 for
    50 ms, 15-45 for 40 ms, 20-60 for 30 ms, 25-75 for 20 ms and shorter periods).
    """
    f = reselection_counter_scale(rri_ms)
    return lo * f, hi * f


def draw_reselection_counter(rng: np.random.Generator, rri_ms: float, lo: int,
                             hi: int) -> int:
    """A reselection counter uniform in :func:`reselection_counter_bounds` (inclusive)."""
    a, b = reselection_counter_bounds(rri_ms, lo, hi)
    return int(rng.integers(a, b + 1))


@dataclass(slots=True)
class SpsState:
    """Semi-persistent reservation of one flow (TS 38.321 5.22.1).

    The reservation is ``subch_count`` subchannels from ``subch_first`` in slots
    ``slot + k rri_slots``. ``counter`` is SL_RESOURCE_RESELECTION_COUNTER, decremented per
    transmission; when it reaches 0 the resource is kept with probability ``p_keep`` (new
    counter) or released (``active`` False: the next packet triggers a reselection). The SCI
    of each TB announces ``rri_slots`` and ``reserved_next`` = the resource is kept for the
    next period (False on the last transmission before a reselection).
    """

    rri_slots: int
    rri_ms: float
    subch_count: int = 0
    subch_first: int = -1
    slot: int = -1
    counter: int = 0
    active: bool = False
    last_used: int = -1  # last occasion slot used (one TB per occasion)
    #: the SCI of the TB on ``last_used`` reserved the next occasion (``reserved_next``)
    announced: bool = False
    #: blind retransmissions of every period: (slot offset after the occasion, first
    #: subchannel) per further copy, all within 32 slots of the occasion
    rtx: tuple[tuple[int, int], ...] = ()

    def reserve(self, slot: int, subch_first: int, subch_count: int, counter: int,
                rtx: Sequence[tuple[int, int]] = ()) -> None:
        """Take a newly selected resource (first occasion ``slot``; ``rtx`` the copies'
        offsets and first subchannels)."""
        self.rtx = tuple((int(d), int(f)) for d, f in rtx)
        self.slot = int(slot)
        self.subch_first = int(subch_first)
        self.subch_count = int(subch_count)
        self.counter = int(counter)
        self.active = True
        self.last_used = -1
        self.announced = False

    def signalled(self, occasion: int) -> bool:
        """Whether a prior SCI announced ``occasion``: the TB one period earlier reserved it
        (else the occasion is a selected, not yet signalled resource: re-evaluation, not
        pre-emption, applies to it)."""
        return (self.announced and self.last_used >= 0
                and int(occasion) == self.last_used + self.rri_slots)

    def move(self, slot: int, subch_first: int) -> None:
        """Replace the resource of the occasion just used (re-evaluation or pre-emption,
        TS 38.321 5.22.1.2: the new resource takes the removed one's place, the counter
        goes on): later occasions follow ``slot``."""
        self.slot = int(slot)
        self.subch_first = int(subch_first)
        self.last_used = int(slot)

    def set_chain(self, resources: Sequence[tuple[int, int]]) -> None:
        """Replace the resources ``(slot, first subchannel)`` of the period just used (one of
        them moved): the earliest becomes the occasion, the others its copies."""
        res = sorted((int(a), int(b)) for a, b in resources)
        self.move(*res[0])
        self.rtx = tuple((a - res[0][0], b) for a, b in res[1:])

    def reserved_between(self, first: int, last: int) -> np.ndarray:
        """Reserved slots in ``[first, last]``: the occasions and their copies."""
        if not self.rtx:
            return self.occasions_between(first, last)
        span = max(d for d, _ in self.rtx)
        occ = self.occasions_between(first - span, last)
        out = np.concatenate([occ] + [occ + d for d, _ in self.rtx])
        return np.sort(out[(out >= first) & (out <= last)])

    def reserved_list(self, first: int, last: int) -> list[int]:
        """:meth:`reserved_between` as a list of ints (the occasions alone, without copies,
        need no array)."""
        if self.rtx:
            return [int(s) for s in self.reserved_between(first, last)]
        if not self.active or last < first:
            return []
        s0 = self.next_occasion(first)
        return list(range(s0, int(last) + 1, self.rri_slots)) if s0 <= last else []

    def next_occasion(self, from_slot: int) -> int:
        """First reserved occasion at or after ``from_slot`` that is not used yet (-1 if no
        active reservation)."""
        if not self.active:
            return -1
        s = max(int(from_slot), self.last_used + 1)
        if s <= self.slot:
            return self.slot
        k = -(-(s - self.slot) // self.rri_slots)
        return self.slot + k * self.rri_slots

    def occasions_between(self, first: int, last: int) -> np.ndarray:
        """Reserved occasions in ``[first, last]`` (absolute slots)."""
        if not self.active or last < first:
            return np.zeros(0, np.int64)
        s0 = self.next_occasion(first)
        if s0 < 0 or s0 > last:
            return np.zeros(0, np.int64)
        return np.arange(s0, last + 1, self.rri_slots, dtype=np.int64)

    def on_transmission(self, occasion: int, rng: np.random.Generator, p_keep: float,
                        lo: int, hi: int) -> bool:
        """Account one transmission on ``occasion``; returns ``reserved_next`` for its SCI."""
        self.last_used = int(occasion)
        self.counter -= 1
        self.announced = True
        if self.counter > 0:
            return True
        if rng.random() < p_keep:
            self.counter = draw_reselection_counter(rng, self.rri_ms, lo, hi)
            return True
        self.active = False
        self.announced = False
        return False

# ============================================================================ congestion control


def channel_occupancy_ratio(past_subch: np.ndarray, planned_subch: np.ndarray, mu: int,
                            n_subch: int) -> np.ndarray:
    """CR per priority class as TS 38.214 8.1.6 uses it: ``CR[k-1] = sum_{i >= k} CR(i)``,
    the share of the ``(a + b + 1) K`` subchannels of the CR window used (past) or granted
    (planned) by transmissions of priority value ``i >= k`` (i.e. priority k or lower).

    ``past_subch``, ``planned_subch``: int[8] subchannel counts per priority value 1..8.
    """
    a, b = cr_window_slots(mu)
    counts = np.asarray(past_subch, np.float64) + np.asarray(planned_subch, np.float64)
    cum = np.cumsum(counts[::-1])[::-1]
    return cum / float((a + b + 1) * n_subch)


def cr_limit(cbr: float, priority: int) -> float:
    """CR_limit (ETSI TS 103 574 V1.1.1 Table 1) for a measured CBR and a priority 1..8
    (PPPP); ``inf`` = no limit."""
    r = int(np.searchsorted(CR_LIMIT_CBR_BOUNDS, float(cbr), side="left"))
    p = min(max(int(priority), 1), N_PRIORITIES)
    col = 0 if p <= 2 else (1 if p <= 5 else 2)
    return CR_LIMIT_TABLE[r][col]
