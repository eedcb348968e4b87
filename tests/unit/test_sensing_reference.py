"""The compiled selection path against a plain-Python reading of TS 38.214 8.1.4.

Random small sensing histories (a 100 ms window, a few TBs of other radios and of the
selecting radio itself, several TBs per slot, further resources announced by the SCI) are
written into a :class:`SensingDatabase` through :meth:`record_batch` (the medium's call);
:func:`reference` applies the spec steps literally to the same list of TBs (loops over
candidates, no arrays shared with the implementation). RSRPs are whole dB plus 0.5 (a few
levels, so that exact ties are common) and the thresholds whole dB, so every comparison is
exact in any precision.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import Scenario
from sgcp_des.radio.mode2 import SensingDatabase, preemption, select_candidates
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.types import BROADCAST, TB, Packet

BASE = Scenario()
SC = dataclasses.replace(BASE, mode2=dataclasses.replace(BASE.mode2, sensing_window_ms=100.0))
PHY = Phy(SC.phy)
K = PHY.n_subch
RADIOS = 3  # radio 0 selects; 1 and 2 transmit (radio 0 too: its unmonitored slots)
N = 1000  # the selection slot
STEP = 3.0


@dataclass(frozen=True)
class Sci:
    """One TB as radio 0 sensed it (``rsrp`` None: not decoded, or sent by radio 0)."""

    slot: int
    tx: int
    first: int
    count: int
    rri: int
    reserved_next: bool
    prio: int
    rsrp: float | None
    rtx: tuple[tuple[int, int], ...]  # (slot, first subchannel) announced by the SCI


def tbs(draw, db: SensingDatabase) -> list[list[Sci]]:
    """Recording calls (each a list of TBs in ascending slots) spanning less than W."""
    W = db.window_slots
    calls: list[list[Sci]] = []
    for _ in range(draw(st.integers(0, 6))):
        # slots where the window and the Q = ceil(T2 / P) rule have their edges, or anywhere
        edge = st.sampled_from([N - W, N - 100, N - 50, N - 20, N - 2, N - 1])
        slots = sorted(draw(st.sets(edge | st.integers(N - W, N - 1), min_size=1,
                                    max_size=3)))
        call = []
        for s in slots:
            for _ in range(draw(st.integers(1, 3))):
                tx = draw(st.integers(0, RADIOS - 1))
                count = draw(st.integers(1, 3))
                first = draw(st.integers(0, 3))  # low subchannels: TBs overlap often
                rtx = tuple((s + d, draw(st.integers(0, K - count)))
                            for d in sorted(draw(st.sets(st.sampled_from([N - s, N - s + 1])
                                                         | st.integers(1, 31), max_size=2)))
                            if d <= 31)
                decoded = tx != 0 and draw(st.integers(0, 3)) > 0
                call.append(Sci(s, tx, first, count, draw(st.sampled_from([0, 20, 50, 100, 200])),
                                draw(st.booleans()), draw(st.integers(1, 8)),
                                # few levels: exact ties between SCIs are common
                                draw(st.sampled_from([-120.5, -100.5, -90.5, -80.5]))
                                if decoded else None, rtx))
        calls.append(call)
    return calls


def record(db: SensingDatabase, calls: list[list[Sci]]) -> None:
    for call in calls:
        slots = sorted({c.slot for c in call})
        tb_list, tb_slot = [], []
        rsrp = np.full((len(call), RADIOS), np.nan)
        ok = np.zeros((len(call), RADIOS), dtype=bool)
        for i, c in enumerate(call):
            pkt = Packet(1, "t", c.tx, BROADCAST, 100, 0, 10**9, priority=c.prio)
            tb_list.append(TB(tx=c.tx, slot=c.slot, subch_first=c.first, subch_count=c.count,
                              mcs=11, tb_bytes=100, packet=pkt, rri_slots=c.rri,
                              reserved_next=c.reserved_next,
                              rtx_slots=tuple(s for s, _ in c.rtx),
                              rtx_first=tuple(f for _, f in c.rtx)))
            tb_slot.append(slots.index(c.slot))
            if c.rsrp is not None:
                rsrp[i, 0], ok[i, 0] = c.rsrp, True
        rssi = np.full((len(slots), RADIOS, K), 1e-12, dtype=np.float32)
        db.record_batch(np.asarray(slots), tb_list, np.asarray(tb_slot), np.arange(RADIOS),
                        rsrp, ok, rssi, rssi_linear=True)


def q_count(p: int, m: int, t2: int) -> int:
    """Q of step 6 (and step 5): ceil(T_scal / P) for a short period sensed within one
    period of n, else 1 (T_scal = T2)."""
    return math.ceil(t2 / p) if p < t2 and N - m <= p else 1


def sensed_cells(calls: list[list[Sci]], lo: int, hi: int) -> dict:
    """(slot, subchannel) -> the SCI that counts there: the strongest of a call (a tie: the
    longer reservation) replaces an earlier call's only when strictly stronger."""
    cells: dict[tuple[int, int], Sci] = {}
    for call in calls:
        best: dict[tuple[int, int], Sci] = {}
        for c in call:
            if c.rsrp is None or not lo <= c.slot < hi:
                continue
            for k in range(c.first, c.first + c.count):
                b = best.get((c.slot, k))
                if b is None or rsrp(c) > rsrp(b) or (c.rsrp == b.rsrp and eff(c) > eff(b)):
                    best[(c.slot, k)] = c
        for key, c in best.items():
            if key not in cells or rsrp(c) > rsrp(cells[key]):
                cells[key] = c
    return cells


def rsrp(c: Sci) -> float:
    """RSRP (dBm) of a decoded SCI."""
    assert c.rsrp is not None
    return c.rsrp


def eff(c: Sci) -> int:
    """P_rsvp_RX the SCI announces (0: it reserves nothing further)."""
    return c.rri if c.reserved_next and c.rri > 0 else 0


def reserved(calls, db, t2, prio_below=9):
    """(slot, subchannel, RSRP, prio_RX) of every resource reserved at or after n by the
    SCIs of the sensing window (step 6 projections and announced further resources)."""
    lo, hi = N - db.window_slots, N - db.t_proc0
    out = []
    for (m, k), c in sensed_cells(calls, lo, hi).items():
        p = eff(c)
        if p > 0 and c.prio < prio_below:
            out += [(m + q * p, k, c.rsrp, c.prio) for q in range(1, q_count(p, m, t2) + 1)]
    for call in calls:
        for c in call:
            if c.rsrp is None or not lo <= c.slot < hi or c.prio >= prio_below:
                continue
            out += [(s, k, c.rsrp, c.prio) for s, f in c.rtx if s >= N
                    for k in range(f, f + c.count)]
    return out


def reference(calls, db, L, t1, t2, p_tx, c_resel, periods, th_of, x):
    """``(mask, steps, reset)`` of steps 4-7, candidate by candidate."""
    n_j = c_resel if p_tx > 0 else 1
    lo, hi = N - db.window_slots, N - db.t_proc0
    ys, starts = range(N + t1, N + t2 + 1), range(K - L + 1)
    total = len(ys) * len(starts)
    unmon = {c.slot for call in calls for c in call if c.tx == 0 and lo <= c.slot < hi}
    hit = {m + q * p for m in unmon for p in periods for q in range(1, q_count(p, m, t2) + 1)}
    excl = {y for y in ys if any(y + j * p_tx in hit for j in range(n_j))}
    reset = (len(ys) - len(excl)) * len(starts) < x * total
    if reset:
        excl = set()
    res = reserved(calls, db, t2)
    steps = 0
    while True:
        mask = np.zeros((len(ys), len(starts)), dtype=bool)
        for iy, y in enumerate(ys):
            if y in excl:
                continue
            for s in starts:
                mask[iy, s] = not any(
                    r_slot == y + j * p_tx and s <= k < s + L and v > th_of(pr) + steps * STEP
                    for r_slot, k, v, pr in res for j in range(n_j))
        n = int(mask.sum())
        if n >= x * total or n >= (len(ys) - len(excl)) * len(starts):
            return mask, steps, reset
        steps += 1


@st.composite
def cases(draw):
    db = SensingDatabase(SC, PHY, capacity=RADIOS)
    for r in range(RADIOS):
        db.add_radio(r)
    calls = tbs(draw, db)
    t1 = draw(st.integers(1, 4))
    t2 = t1 + draw(st.integers(0, 60))
    p_tx = draw(st.sampled_from([0, 20, 50, 100]))
    params = dict(L=draw(st.integers(1, 3)), t1=t1, t2=t2, p_tx=p_tx,
                  c_resel=draw(st.integers(1, 4)),
                  periods=draw(st.sampled_from([[20, 50, 100, 200], [100], []])),
                  prio_tx=draw(st.integers(1, 8)), x=draw(st.sampled_from([0.2, 0.5, 0.9])),
                  th=float(draw(st.sampled_from([-128, -110, -100, -95, -85]))),
                  per_pair=draw(st.booleans()))
    return db, calls, params


def th_list(th: float) -> list[float]:
    """A 64-entry sl-Thres-RSRP-List: entry prio_RX + (prio_TX - 1) 8, whole dB."""
    return [th + 2.0 * ((i % 8) - (i // 8)) for i in range(64)]


@settings(max_examples=200, deadline=None)
@given(cases())
def test_selection_matches_the_spec_steps(case):
    db, calls, p = case
    record(db, calls)
    lst = th_list(p["th"]) if p["per_pair"] else []
    if p["per_pair"]:
        def th_of(pr):
            return lst[pr + (p["prio_tx"] - 1) * 8 - 1]
    else:
        def th_of(pr):
            return p["th"]
    cs = select_candidates(db, 0, N, p["L"], p["t1"], p["t2"], p["p_tx"], p["th"],
                           rsrp_step_db=STEP, min_candidate_ratio=p["x"],
                           c_resel=p["c_resel"], periods_slots=p["periods"],
                           prio_tx=p["prio_tx"], rsrp_threshold_list=lst)
    mask, steps, reset = reference(calls, db, p["L"], p["t1"], p["t2"], p["p_tx"],
                                   p["c_resel"], p["periods"], th_of, p["x"])
    np.testing.assert_array_equal(cs.mask, mask)
    assert (cs.steps, cs.reset_unmonitored) == (steps, reset)

    # pre-emption of every candidate resource: excluded, and excluded through an SCI of
    # higher priority (prio_RX < prio_TX) with the final threshold
    res = [(N + p["t1"] + y, s) for y in range(cs.mask.shape[0])
           for s in range(cs.mask.shape[1])]
    got = preemption(db, 0, N, cs, res, p["prio_tx"], p["th"], rri_slots=p["p_tx"],
                     c_resel=p["c_resel"], per_pair=p["per_pair"], rsrp_threshold_list=lst)
    n_j = p["c_resel"] if p["p_tx"] > 0 else 1
    high = reserved(calls, db, p["t2"], prio_below=p["prio_tx"])
    want = [not cs.mask[slot - N - p["t1"], s] and any(
        r_slot == slot + j * p["p_tx"] and s <= k < s + p["L"]
        and v > th_of(pr) + steps * STEP for r_slot, k, v, pr in high for j in range(n_j))
        for slot, s in res]
    assert got.tolist() == want


def _db() -> SensingDatabase:
    db = SensingDatabase(SC, PHY, capacity=RADIOS)
    for r in range(RADIOS):
        db.add_radio(r)
    return db


def _sci(slot: int, rri: int, rsrp: float) -> Sci:
    return Sci(slot, 1, 2, 2, rri, True, 3, rsrp, ())


def test_exact_rsrp_ties_keep_the_earlier_call_and_the_longer_reservation_of_a_call():
    # slot N - 20, subchannels 2-3, the same RSRP twice: one SCI reserves nothing (P = 0),
    # the other P = 40 slots, i.e. N + 20, inside the window [N + 1, N + 30]
    a, b = _sci(N - 20, 0, -90.5), _sci(N - 20, 40, -90.5)
    excluded = []
    for calls in ([[a], [b]], [[b], [a]], [[a, b]], [[b, a]]):
        db = _db()
        record(db, calls)
        cs = select_candidates(db, 0, N, 1, 1, 30, 0, -110.0, min_candidate_ratio=0.2)
        excluded.append(int((~cs.mask).sum()))
    # across calls an equal RSRP does not replace the cell: the first call's SCI stays;
    # within one call the longer reservation wins the tie
    assert excluded == [0, 2, 2, 2]


@settings(max_examples=100, deadline=None)
@given(cases())
def test_the_scan_from_the_longest_logged_period_skips_nothing_that_counts(case):
    """The selection reads the log from ``n - rri_max`` on (the longest period any logged
    SCI announced): the same S_A, threshold, steps and pre-emption as reading the whole
    sensing window."""
    db, calls, p = case
    record(db, calls)
    assert db.rri_max == max((eff(c) for call in calls for c in call), default=0)
    lst = th_list(p["th"]) if p["per_pair"] else []
    outcomes = []
    for rri_max in (db.rri_max, 10**9):
        db.rri_max = rri_max
        cs = select_candidates(db, 0, N, p["L"], p["t1"], p["t2"], p["p_tx"], p["th"],
                               rsrp_step_db=STEP, min_candidate_ratio=p["x"],
                               c_resel=p["c_resel"], periods_slots=p["periods"],
                               prio_tx=p["prio_tx"], rsrp_threshold_list=lst)
        res = [(N + p["t1"] + y, s) for y in range(cs.mask.shape[0])
               for s in range(cs.mask.shape[1])]
        pre = preemption(db, 0, N, cs, res, p["prio_tx"], p["th"], rri_slots=p["p_tx"],
                         c_resel=p["c_resel"], per_pair=p["per_pair"],
                         rsrp_threshold_list=lst)
        outcomes.append((cs.mask.tolist(), cs.threshold_dbm, cs.steps, cs.reset_unmonitored,
                         pre.tolist()))
    assert outcomes[0] == outcomes[1]
