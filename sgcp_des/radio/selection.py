"""Candidate resource selection of NR sidelink Mode 2 (TS 38.214 clause 8.1.4).

* :func:`select_candidates` -- the candidate set S_A of steps 4-7 as one boolean grid
  (selection-window slot x start subchannel), computed by the compiled kernels of
  :mod:`~sgcp_des.radio.sensing_kernels` from one pass over the radio's sensing log;
* :func:`reevaluation` and :func:`preemption`, the checks of already selected or reserved
  resources that follow step 7 (the MAC runs them in slot ``m - T3``);
* :func:`choose`, the uniform random choice among the remaining candidates (step 8 / MAC
  random selection, TS 38.321 5.22.1.2);
* :func:`srssi_metric` and :func:`keep_lowest_srssi`, LTE Mode 4's S-RSSI ranking (TS 36.213
  14.1.1.6 step 8) as an option.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..units import ms_to_slots
from .sensing_database import N_PRIORITIES, SensingDatabase
from .sensing_kernels import (
    N_TH,
    busy_rows,
    nth_candidate,
    pick_row,
    reservation_block,
    row_counts,
    select_mask,
)


@dataclass(slots=True)
class CandidateSet:
    """Outcome of :func:`select_candidates`.

    ``mask[y, s]``: candidate single-slot resource in slot ``slot0 + y`` on subchannels
    ``[s, s + n_subch)`` remains in S_A. ``threshold_dbm`` is the final RSRP threshold after
    ``steps`` increments; ``n_total`` = M_total; ``reset_unmonitored`` tells whether step 5a
    re-initialised S_A because the unmonitored-slot exclusion alone left fewer than X M_total.
    """

    mask: np.ndarray
    slot0: int
    n_subch: int
    threshold_dbm: float
    steps: int
    n_total: int
    reset_unmonitored: bool = False
    n_slot: int = -1  # the slot n of the selection
    #: ``pool[y]``: slot ``slot0 + y`` is in the resource pool (None: every slot)
    pool: np.ndarray | None = None

    def pool_grid(self) -> np.ndarray:
        """``mask``-shaped grid of every resource in a pool slot (busy slots included): the
        fallback where S_A runs out."""
        if self.pool is None:
            return np.ones_like(self.mask, dtype=bool)
        return np.repeat(self.pool[:, None], self.mask.shape[1], axis=1)


    @property
    def n_remaining(self) -> int:
        """Number of candidates left in S_A."""
        return int(np.count_nonzero(self.mask))


def _unsensed_candidates(free_row: np.ndarray, n_starts: int, slot0: int, L: int,
                         rsrp_threshold_dbm: float, per_pair: bool, total: int, n: int,
                         pool: np.ndarray | None) -> CandidateSet:
    """S_A without sensing (``Mode2Config.sensing = false``): every candidate single-slot
    resource of the selection window (step 4) stays, with no unmonitored-slot (step 5) or RSRP
    (step 6) exclusion, as 5G-LENA's ``NrSlUeMac`` does with ``EnableSensing = false``
    (model/nr-sl-ue-mac.cc: the candidate list is ``GetNrSlCommOpportunities(T1, T2)``
    unfiltered). Only ``free_row`` slots stay: pool slots the radio does not already transmit
    in (a radio sends one PSSCH per slot); the threshold is reported unchanged (no step 7;
    0 dB of increment with ``per_pair`` thresholds)."""
    mask = np.repeat(free_row[:, None], n_starts, axis=1)
    return CandidateSet(mask=mask, slot0=slot0, n_subch=L,
                        threshold_dbm=0.0 if per_pair else float(rsrp_threshold_dbm),
                        steps=0, n_total=total, reset_unmonitored=False, n_slot=n,
                        pool=pool)


def _threshold_vector(db: SensingDatabase, rsrp_threshold_dbm: float, prio_tx: int | None,
                      rsrp_threshold_list: Sequence[float] | None) -> tuple[np.ndarray, bool,
                                                                            float]:
    """``(th_rx, use_margin, th0)``: with per-pair thresholds (``prio_tx`` and a 64-entry
    list) step 6 compares each SCI's margin ``RSRP - Th(prio_RX, prio_TX)`` (``th_rx[prio_RX]``,
    float32 dBm) with the common increment ``th0 = 0`` (every Th moves by the same 3 dB
    steps); otherwise its RSRP with ``th0 = rsrp_threshold_dbm``."""
    if rsrp_threshold_list is None and not db.rsrp_threshold_list:  # one threshold
        hit = db.threshold_vectors.get(None)
        if hit is not None:
            return hit, False, float(rsrp_threshold_dbm)
    th_list = db.rsrp_threshold_list if rsrp_threshold_list is None else rsrp_threshold_list
    per_pair = prio_tx is not None and len(th_list) > 0
    key = ((None if rsrp_threshold_list is None else tuple(th_list), int(prio_tx))
           if per_pair and prio_tx is not None else None)
    th_rx = db.threshold_vectors.get(key)
    if th_rx is None:  # the first selection with this list and priority
        th_rx = np.zeros(N_TH, dtype=np.float32)
        if key is not None:
            th_rx[1:] = thresholds_for(th_list, np.arange(1, N_TH), key[1])
        th_rx.flags.writeable = False  # shared by every later selection
        db.threshold_vectors[key] = th_rx
    return th_rx, per_pair, 0.0 if per_pair else float(rsrp_threshold_dbm)


def _block(db: SensingDatabase, radio: int, n: int, t1: int, t2: int, p_tx: int, n_j: int,
           L: int, th_rx: np.ndarray, use_margin: bool, prio_below: int) -> np.ndarray:
    """Step 6 of TS 38.214 8.1.4 for every candidate ``(slot n + t1 + y, start s)``: the
    strongest projected reservation value over the resource and its ``n_j`` periodic
    repetitions (:func:`~sgcp_des.radio.sensing_kernels.reservation_block`)."""
    e_int, e_rtx, rsrp_row, n_e, ann = db.log_view(radio)
    return reservation_block(e_int, e_rtx, rsrp_row, n_e, ann, db.tags, n,
                             n - db.window_slots, n - db.t_proc0, db.n_subch, t1, t2, t2,
                             p_tx, n_j, L, th_rx, use_margin, prio_below, db.rri_max)


def select_candidates(db: SensingDatabase, radio: int, n_slot_now: int, n_subch_L: int,
                      t1_slots: int, t2_slots: int, rri_slots: int, rsrp_threshold_dbm: float,
                      *, rsrp_step_db: float = 3.0, min_candidate_ratio: float = 0.2,
                      c_resel: int = 1, periods_slots: Sequence[int] | None = None,
                      busy_slots: Sequence[int] | np.ndarray | None = None,
                      prio_tx: int | None = None,
                      rsrp_threshold_list: Sequence[float] | None = None,
                      sensing: bool | None = None) -> CandidateSet:
    """Candidate set S_A of TS 38.214 8.1.4 (steps 4-7) over the (selection-window slot x
    start subchannel) grid.

    * step 4: every ``L_subCH = n_subch_L`` contiguous subchannels of every slot in
      ``[n + T1, n + T2]`` is a candidate; ``M_total = (T2 - T1 + 1) (K - L + 1)``;
    * step 5 (a): exclude slot ``y`` if ``y + j P_rsvp_TX`` (``j = 0 .. C_resel - 1``;
      ``P_rsvp_TX = rri_slots``, j = 0 only when 0) coincides with ``m + q P`` for an
      unmonitored (own transmission) slot ``m`` of the sensing window and any period ``P`` of
      the pool's reservation list ``periods_slots`` (default ``{rri_slots}``), q = 1 .. Q;
      step 5a: if fewer than ``X M_total`` remain, S_A is re-initialised (TS 38.214 v16.5+);
    * step 6 (b): exclude ``R_{x,y}`` if it (or ``R_{x, y + j P_rsvp_TX}``) overlaps the
      resource reserved at ``m + q P_rsvp_RX`` by an SCI decoded in slot ``m`` with
      PSSCH-RSRP above ``Th``, or a further resource of a TB its SCI announced;
    * step 7: while fewer than ``X M_total`` remain, ``Th += rsrp_step_db`` and redo step 6.

    ``Th``: with ``prio_tx`` (1..8) and a 64-entry ``rsrp_threshold_list`` (default: the
    database's ``Mode2Config.rsrp_threshold_list``), ``Th(prio_RX, prio_TX)`` is entry
    ``prio_RX + (prio_TX - 1) 8`` (1-based, step 3) for each sensed SCI and every pair moves
    by the same steps; otherwise ``rsrp_threshold_dbm`` for every pair. The returned
    ``threshold_dbm`` is then the increment over the list (``steps x rsrp_step_db``).
    RSRPs and thresholds are compared in float32 (the precision the database stores).

    ``busy_slots`` (absolute) are slots in which the radio already transmits: never candidates
    (a radio sends one PSSCH per slot), and not subject to the step 5a reset. The threshold
    loop also stops when every candidate allowed by steps 5/5a is back, even if busy slots
    keep the set below ``X M_total``.

    ``sensing`` (default: the database's ``Mode2Config.sensing``) False skips steps 5-7:
    S_A is every resource of the window except the busy slots (:func:`_unsensed_candidates`).
    """
    n = int(n_slot_now)
    K = db.n_subch
    L = int(n_subch_L)
    t1, t2 = int(t1_slots), int(t2_slots)
    if not 1 <= L <= K:
        raise ValueError(f"L_subCH={L} outside 1..{K}")
    if t2 < t1:
        raise ValueError(f"empty selection window [n+{t1}, n+{t2}]")
    p_tx = max(int(rri_slots), 0)
    n_j = max(int(c_resel), 1) if p_tx > 0 else 1
    n_rows, n_starts = t2 - t1 + 1, K - L + 1
    # M_total counts the pool slots of the window only (sl_bitmap / tdd_pattern)
    if db.pool_period is None:
        pool = None
        in_pool = db.all_rows(n_rows)
        total = n_rows * n_starts
    else:
        pool = in_pool = db.pool_rows(n + t1, n + t2)
        total = int(np.count_nonzero(in_pool)) * n_starts
    x_needed = min_candidate_ratio * total
    busy = _EMPTY if busy_slots is None else np.ascontiguousarray(busy_slots, dtype=np.int64)
    if not (db.sensing if sensing is None else sensing):
        th_list = db.rsrp_threshold_list if rsrp_threshold_list is None else rsrp_threshold_list
        return _unsensed_candidates(in_pool & ~busy_rows(busy, n + t1, n_rows), n_starts,
                                    n + t1, L, rsrp_threshold_dbm,
                                    prio_tx is not None and len(th_list) > 0, total, n, pool)
    th_rx, use_margin, th0 = _threshold_vector(db, rsrp_threshold_dbm, prio_tx,
                                               rsrp_threshold_list)

    # ---- steps 5-7 (5a included) in one compiled pass over the radio's history
    periods = db.periods_array((p_tx,) if periods_slots is None else tuple(periods_slots))
    own_any_row, own_tags, e_int, e_rtx, rsrp_row, n_e, ann = db.selection_view(int(radio))
    mask, th, steps, reset = select_mask(
        own_any_row, own_tags, periods, e_int, e_rtx, rsrp_row, n_e, ann, db.tags, n,
        n - db.window_slots, n - db.t_proc0, K, t1, t2, p_tx, n_j, L, th_rx, use_margin, th0,
        float(rsrp_step_db), float(x_needed), in_pool, busy, db.rri_max)
    return CandidateSet(mask, n + t1, L, float(th), int(steps), total, bool(reset), n, pool)


_EMPTY = np.zeros(0, dtype=np.int64)


def thresholds_for(th_list: Sequence[float], prio_rx: np.ndarray, prio_tx: int) -> np.ndarray:
    """``Th(prio_RX, prio_TX)`` (dBm) of TS 38.214 8.1.4 step 3 for each ``prio_rx``: entry
    ``i = prio_RX + (prio_TX - 1) 8`` (1-based) of the 64-entry ``sl-Thres-RSRP-List``."""
    th = np.asarray(th_list, dtype=np.float64)
    if th.size != N_PRIORITIES * N_PRIORITIES:
        raise ValueError(f"sl-Thres-RSRP-List has {th.size} entries, expected 64")
    p_tx = int(prio_tx)
    if not 1 <= p_tx <= N_PRIORITIES:
        raise ValueError(f"prio_TX={p_tx} outside 1..8")
    p_rx = np.clip(np.asarray(prio_rx, dtype=np.int64), 1, N_PRIORITIES)
    return th[p_rx + (p_tx - 1) * N_PRIORITIES - 1]


def reevaluation(cs: CandidateSet, resources: Sequence[tuple[int, int]]) -> np.ndarray:
    """Re-evaluation (TS 38.214 8.1.4, after step 7): which selected but not yet signalled
    resources ``(slot, start subchannel)`` are no longer in S_A, i.e. must be reselected.

    The caller computes ``cs`` with :func:`select_candidates` in slot ``n = r'' - T3`` (``T3 =
    T_proc,1``, :attr:`SensingDatabase.t_proc1`; ``r''`` the earliest resource checked) with
    the resources' own ``L_subCH``, priority and window, and without marking their slots as
    busy. A resource outside the window of ``cs`` is not reported.
    """
    out = np.zeros(len(resources), dtype=bool)
    rows, starts = cs.mask.shape
    for q, (slot, start) in enumerate(resources):
        y = int(slot) - cs.slot0
        if 0 <= y < rows and 0 <= int(start) < starts:
            out[q] = not cs.mask[y, int(start)]
    return out


def preemption(db: SensingDatabase, radio: int, n_slot_now: int, cs: CandidateSet,
               resources: Sequence[tuple[int, int]], prio_tx: int, rsrp_threshold_dbm: float,
               *, rri_slots: int = 0, c_resel: int = 1, prio_pre: int | None = None,
               per_pair: bool = False,
               rsrp_threshold_list: Sequence[float] | None = None) -> np.ndarray:
    """Pre-emption (TS 38.214 8.1.4, after step 7): which reserved resources ``(slot, start
    subchannel)`` another UE's higher-priority reservation takes.

    A resource is reported when it is not in S_A (``cs``, computed in ``n_slot_now`` with the
    same arguments as here) and meets the step 6 exclusion with the final threshold of
    ``cs`` through an SCI whose priority ``prio_RX`` satisfies ``prio_TX > prio_RX``
    (``sl-PreemptionEnable`` = enabled) and, when a level ``prio_pre`` is configured,
    ``prio_RX < prio_pre``. ``per_pair``: ``cs`` was computed with per-pair thresholds
    (``prio_tx`` given to :func:`select_candidates` and a 64-entry list).
    """
    n = int(n_slot_now)
    rows, n_starts = cs.mask.shape
    t1 = cs.slot0 - n
    t2 = t1 + rows - 1
    p_tx = max(int(rri_slots), 0)
    n_j = max(int(c_resel), 1) if p_tx > 0 else 1
    below = int(prio_tx) if prio_pre is None else min(int(prio_tx), int(prio_pre))
    th_rx, use_margin, _ = _threshold_vector(db, rsrp_threshold_dbm,
                                             int(prio_tx) if per_pair else None,
                                             rsrp_threshold_list)
    block = _block(db, radio, n, t1, t2, p_tx, n_j, cs.n_subch, th_rx, use_margin, below)
    out = np.zeros(len(resources), dtype=bool)
    for q, (slot, start) in enumerate(resources):
        y, x = int(slot) - cs.slot0, int(start)
        if 0 <= y < rows and 0 <= x < n_starts:
            out[q] = (not cs.mask[y, x]) and block[y, x] > cs.threshold_dbm
    return out


def srssi_step_slots(rri_slots: int, mu: int) -> int:
    """``P_step`` of TS 36.213 14.1.1.6 step 8 in slots: 100 ms, or the reservation period
    when it is shorter (``P'_rsvp_TX``); 100 ms without a reservation."""
    p100 = ms_to_slots(100.0, mu)
    rri = int(rri_slots)
    return rri if 0 < rri < p100 else p100


def srssi_metric(db: SensingDatabase, radio: int, cs: CandidateSet, p_step: int) -> np.ndarray:
    """``E[y, s]`` (mW) of TS 36.213 14.1.1.6 step 8: the linear average of the S-RSSI
    ``radio`` measured on the subchannels ``s .. s + L - 1`` of candidate ``(slot0 + y, s)``
    in the monitored slots ``slot0 + y - j P_step`` (``j >= 1``) that lie in the sensing
    window ``[n - W, n - T_proc,0)`` of the selection slot ``n = cs.n_slot``; a candidate
    without any monitored sample gets the noise floor."""
    rows, n_starts = cs.mask.shape
    L, p = cs.n_subch, max(int(p_step), 1)
    n = cs.n_slot
    lo, hi = n - db.window_slots, n - db.t_proc0  # window [lo, hi)
    y_abs = cs.slot0 + np.arange(rows, dtype=np.int64)
    j_max = max(int((y_abs[-1] - lo) // p), 1)
    m = y_abs[:, None] - p * np.arange(1, j_max + 1, dtype=np.int64)[None, :]
    in_win = (m >= lo) & (m < hi)
    x = db.srssi_mw(radio, np.where(in_win, m, lo))  # (rows, J, K)
    use = in_win[:, :, None] & np.isfinite(x)
    tot = np.where(use, x, 0.0).sum(axis=1)  # (rows, K)
    cnt = use.sum(axis=1).astype(np.float64)
    c_tot = np.concatenate([np.zeros((rows, 1)), np.cumsum(tot, axis=1)], axis=1)
    c_cnt = np.concatenate([np.zeros((rows, 1)), np.cumsum(cnt, axis=1)], axis=1)
    s_tot = c_tot[:, L:L + n_starts] - c_tot[:, :n_starts]
    s_cnt = c_cnt[:, L:L + n_starts] - c_cnt[:, :n_starts]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(s_cnt > 0, s_tot / np.maximum(s_cnt, 1.0), db.noise_mw)


def keep_lowest_srssi(mask: np.ndarray, metric: np.ndarray, ratio: float,
                      n_total: int) -> np.ndarray:
    """S_B of TS 36.213 14.1.1.6 step 8: the candidates of ``mask`` moved in ascending order
    of ``metric`` until ``ceil(ratio M_total)`` are in S_B (all of them if fewer remain);
    exact ties go by slot, then subchannel."""
    flat = np.flatnonzero(mask)
    need = int(math.ceil(float(ratio) * int(n_total) - 1e-9))
    if flat.size <= need:
        return np.asarray(mask, dtype=bool).copy()
    order = np.argsort(np.asarray(metric).ravel()[flat], kind="stable")
    out = np.zeros(mask.size, dtype=bool)
    out[flat[order[:need]]] = True
    return out.reshape(mask.shape)


def choose(mask: np.ndarray, rng: np.random.Generator, n: int = 1,
           distinct_slots: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Uniform random choice of ``n`` candidates of ``mask[y, s]`` (TS 38.321 5.22.1.2: the
    MAC selects randomly with equal probability among the resources reported in S_A).

    With ``distinct_slots`` every pick is uniform among the candidates whose slot (row) was not
    picked yet (several TBs / retransmissions of one packet go in distinct slots): a row with
    probability (its count / total) from one uniform draw, then a uniform candidate inside it
    from one integer draw. Returns ``(rows, starts)`` sorted by row; fewer than ``n`` when
    the mask runs out.
    """
    m = np.ascontiguousarray(mask, dtype=bool)
    if not distinct_slots:
        flat = np.flatnonzero(m)
        if flat.size == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        pick = rng.choice(flat, size=min(n, flat.size), replace=False)
        rows, starts = np.divmod(np.sort(pick), m.shape[1])
        return rows.astype(np.int64), starts.astype(np.int64)
    weights, left = row_counts(m)
    k = min(n, left)
    if k == 1:  # the common case (one resource): no list, no sort
        r = int(pick_row(weights, rng.random()))
        s = int(nth_candidate(m, r, rng.integers(int(weights[r]))))
        return np.array((r,), np.int64), np.array((s,), np.int64)
    picks: list[tuple[int, int]] = []
    for _ in range(k):
        r = int(pick_row(weights, rng.random()))
        # the row's k-th candidate, k uniform among its weights[r] candidates
        picks.append((r, int(nth_candidate(m, r, rng.integers(int(weights[r]))))))
        weights[r] = 0.0
    picks.sort(key=lambda rs: rs[0])  # rows are distinct
    return (np.asarray([r for r, _ in picks], np.int64),
            np.asarray([s for _, s in picks], np.int64))
