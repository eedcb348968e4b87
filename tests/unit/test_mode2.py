"""Mode 2 resource selection (TS 38.214 8.1.4), SB-SPS counters and congestion control.

Sensing databases are built by hand through :meth:`SensingDatabase.record` (the call the
medium makes), and results are checked against hand counts and a brute-force loop.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from sgcp_des.config import Scenario, ScenarioError, scenario_from_dict, t_proc_slots
from sgcp_des.radio.mode2 import (
    SensingDatabase,
    SpsState,
    channel_occupancy_ratio,
    choose,
    cr_limit,
    cr_window_slots,
    draw_reselection_counter,
    preemption,
    reevaluation,
    reselection_counter_bounds,
    select_candidates,
    thresholds_for,
)
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.sensing_database import busy_threshold_mw
from sgcp_des.radio.types import BROADCAST, TB, Packet

SC_SPEC = Scenario()
# the hand-made histories below sense in slot n - 1; T_proc,0 = 0 keeps that slot in the
# sensing window (the T_proc tests use the Table 8.1.4-1 default, SC_SPEC)
SC = dataclasses.replace(SC_SPEC, mode2=dataclasses.replace(SC_SPEC.mode2, t_proc0_slots=0))
PHY = Phy(SC.phy)
K = PHY.n_subch
N_RADIOS = 4


def make_db(capacity: int = N_RADIOS, sc: Scenario = SC) -> SensingDatabase:
    db = SensingDatabase(sc, PHY, capacity=capacity)
    for r in range(N_RADIOS):
        db.add_radio(r)
    return db


def sense(db: SensingDatabase, slot: int, tx: int, first: int, count: int, rri: int,
          reserved_next: bool, rsrp_at: dict[int, float], priority: int = 2) -> None:
    """One TB of ``tx`` in ``slot`` sensed with the given RSRP (dBm) by the given radios."""
    pkt = Packet(1, "t", tx, BROADCAST, 100, 0, 10**9, priority=priority)
    tb = TB(tx=tx, slot=slot, subch_first=first, subch_count=count, mcs=11, tb_bytes=100,
            packet=pkt, rri_slots=rri, reserved_next=reserved_next)
    rsrp = np.full((1, N_RADIOS), np.nan)
    ok = np.zeros((1, N_RADIOS), dtype=bool)
    for r, v in rsrp_at.items():
        rsrp[0, r] = v
        ok[0, r] = True
    rssi = np.full((N_RADIOS, K), -120.0)
    rssi[tx] = np.nan
    db.record(slot, [tb], rsrp, ok, rssi)


N = 5000  # the selection slot n used throughout


def test_candidate_count_without_sensing_is_the_full_grid():
    db = make_db()
    cs = select_candidates(db, 0, N, 3, 2, 200, 200, -128.0)
    assert cs.n_total == (200 - 2 + 1) * (K - 3 + 1)
    assert cs.n_remaining == cs.n_total and cs.steps == 0 and cs.slot0 == N + 2


@settings(max_examples=40, deadline=None)
@given(t1=st.integers(0, 10), width=st.integers(0, 60), L=st.integers(1, K))
def test_candidate_count_brute_force(t1, width, L):
    db = make_db()
    t2 = t1 + width
    cs = select_candidates(db, 1, N, L, t1, t2, 0, -128.0)
    brute = sum(1 for _y in range(t1, t2 + 1) for s in range(K) if s + L <= K)
    assert cs.n_total == brute == cs.mask.size
    assert cs.n_remaining == brute


def test_strong_reservation_is_excluded_and_weak_is_not():
    db = make_db()
    rri = 200  # 100 ms at mu = 1
    # radio 1 reserves subchannels 3-4 at slot N + 50 (sensed at N - 150); radio 2 reserves
    # subchannels 7-8 at N + 80 but radio 0 hears it below the threshold
    sense(db, N - 150, 1, 3, 2, rri, True, {0: -100.0})
    sense(db, N - 120, 2, 7, 2, rri, True, {0: -130.0})
    L = 2
    cs = select_candidates(db, 0, N, L, 2, 200, rri, -128.0)
    expect = np.ones((199, K - L + 1), dtype=bool)
    expect[50 - 2, [2, 3, 4]] = False  # starts whose 2 subchannels overlap {3, 4}
    np.testing.assert_array_equal(cs.mask, expect)
    assert cs.steps == 0
    # a TB whose SCI announced no further reservation excludes nothing
    db2 = make_db()
    sense(db2, N - 150, 1, 3, 2, rri, False, {0: -100.0})
    assert select_candidates(db2, 0, N, L, 2, 200, rri, -128.0).n_remaining == 199 * 9
    # an undecoded SCI is not in the database
    db3 = make_db()
    sense(db3, N - 150, 1, 3, 2, rri, True, {})
    assert select_candidates(db3, 0, N, L, 2, 200, rri, -128.0).n_remaining == 199 * 9


def test_threshold_rises_in_steps_until_twenty_percent_remain():
    # window [n+2, n+11] (10 slots) x K = 10 single-subchannel candidates: M_total = 100.
    # Slots n+2 .. n+10 are fully reserved (period 20 slots, sensed 20 slots earlier): the one
    # at n+2 with RSRP -119 dBm, the others at -100 dBm; slot n+11 is free (10 candidates).
    # Th = -128: 10 remain; -125: 10; -122: 10; -119: 20 >= 20 -> 3 steps, Th = -119 dBm.
    db = make_db()
    for y in range(2, 11):
        sense(db, N + y - 20, 1, 0, K, 20, True, {0: -119.0 if y == 2 else -100.0})
    cs = select_candidates(db, 0, N, 1, 2, 11, 20, -128.0, rsrp_step_db=3.0,
                           min_candidate_ratio=0.2)
    assert cs.n_total == 100
    assert cs.steps == 3
    assert cs.threshold_dbm == pytest.approx(-119.0)
    assert cs.n_remaining == 20
    assert cs.mask[0].all() and cs.mask[9].all() and not cs.mask[1:9].any()


def test_unmonitored_slot_excludes_the_projected_slot():
    db = make_db()
    # radio 0 transmitted at N - 100 (half-duplex: not monitored); with P = 200 slots the
    # hypothetical reservation lands at N + 100 -> that whole slot is excluded
    sense(db, N - 100, 0, 0, 2, 200, True, {1: -90.0})
    cs = select_candidates(db, 0, N, 2, 2, 200, 200, -128.0, c_resel=10)
    rows_out = np.flatnonzero(~cs.mask.any(axis=1))
    np.testing.assert_array_equal(rows_out + cs.slot0, [N + 100])
    assert cs.mask.sum() == (199 - 1) * 9
    # a short period P = 40 < T_scal = 100 with n - m = 30 <= P repeats Q = ceil(100/40) = 3
    db2 = make_db()
    sense(db2, N - 30, 0, 0, 2, 40, True, {1: -90.0})
    cs2 = select_candidates(db2, 0, N, 2, 2, 100, 0, -128.0, periods_slots=[40])
    out = np.flatnonzero(~cs2.mask.any(axis=1)) + cs2.slot0
    np.testing.assert_array_equal(out, [N + 10, N + 50, N + 90])
    # radio 1 monitored that slot: nothing excluded for it (and it sensed radio 0's SCI, which
    # reserved N - 100 + 200 = N + 100 on subchannels 0-1)
    cs1 = select_candidates(db, 1, N, 2, 2, 200, 200, -128.0)
    assert cs1.n_remaining == cs1.n_total - 2  # starts 0 and 1 in slot N + 100


def test_step_5a_reinitialises_when_unmonitored_exclusion_leaves_too_few():
    db = make_db()
    sense(db, N - 1, 0, 0, 1, 1, True, {})
    # periods {1, 2}: m = N - 1 projects onto N..N+2 (P = 1, Q = 3) and N+1, N+3 (P = 2, Q = 2)
    cs = select_candidates(db, 0, N, 1, 1, 3, 0, -128.0, periods_slots=[1, 2])
    assert cs.reset_unmonitored
    assert cs.n_remaining == cs.n_total == 3 * K


def test_busy_slots_are_never_candidates():
    db = make_db()
    cs = select_candidates(db, 0, N, 1, 2, 20, 0, -128.0, busy_slots=[N + 5, N + 7, N + 99])
    rows_out = np.flatnonzero(~cs.mask.any(axis=1)) + cs.slot0
    np.testing.assert_array_equal(rows_out, [N + 5, N + 7])


def _brute_exclusion(db, radio, n, L, t1, t2, p_tx, c_resel, th):
    """Step 6 by explicit loops over sensed cells and candidates (no step 5 involved)."""
    m_all, rsrp, rri, _ = db.window(radio, n)
    keep = np.ones((t2 - t1 + 1, K - L + 1), dtype=bool)
    for a in range(len(m_all)):
        for c in range(K):
            p_rx = int(rri[a, c])
            if p_rx <= 0 or not rsrp[a, c] > th:
                continue
            m = int(m_all[a])
            q_max = math.ceil(t2 / p_rx) if (p_rx < t2 and n - m <= p_rx) else 1
            reserved = {m + q * p_rx for q in range(1, q_max + 1)}
            for yi, y in enumerate(range(t1, t2 + 1)):
                js = range(c_resel) if p_tx > 0 else range(1)
                if any(n + y + j * p_tx in reserved for j in js):
                    for s in range(K - L + 1):
                        if s <= c < s + L:
                            keep[yi, s] = False
    return keep


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_exclusion_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    db = make_db()
    n, t1, t2, p_tx, c_resel, L = 3000, 2, 40, 25, 3, 3
    for _ in range(60):
        m = int(rng.integers(n - 120, n))
        first = int(rng.integers(0, K))
        cnt = int(rng.integers(1, K - first + 1))
        rri = int(rng.choice([10, 20, 25, 50, 100]))
        sense(db, m, int(rng.integers(1, N_RADIOS)), first, cnt, rri, bool(rng.random() < .8),
              {0: float(rng.uniform(-140, -90))})
    th = -115.0
    cs = select_candidates(db, 0, n, L, t1, t2, p_tx, th, min_candidate_ratio=0.01,
                           c_resel=c_resel)
    ref = _brute_exclusion(db, 0, n, L, t1, t2, p_tx, c_resel, th)
    assert cs.steps == 0  # X = 1 %: the first pass suffices for these loads
    np.testing.assert_array_equal(cs.mask, ref)


def test_choose_distinct_slots_and_uniform():
    rng = np.random.default_rng(7)
    mask = np.zeros((6, 4), dtype=bool)
    mask[0, :] = True
    mask[2, 1] = True
    mask[3, :2] = True
    mask[5, 3] = True  # 4 + 1 + 2 + 1 = 8 candidates
    rows, starts = choose(mask, rng, n=3)
    assert len(set(rows.tolist())) == 3 and mask[rows, starts].all()
    assert (np.diff(rows) > 0).all()
    rows, _ = choose(mask, rng, n=10)
    assert rows.size == 4  # only 4 distinct slots exist
    counts = np.zeros(mask.shape)
    trials = 8000
    for _ in range(trials):
        r, s = choose(mask, rng, n=1)
        counts[r[0], s[0]] += 1
    obs = counts[mask]
    assert stats.chisquare(obs).pvalue > 1e-4  # uniform over the 8 candidates


# ------------------------------------------------------------------------- SB-SPS counters


def test_reselection_counter_uniform_5_15():
    rng = np.random.default_rng(11)
    n = 22000
    draws = np.array([draw_reselection_counter(rng, 100.0, 5, 15) for _ in range(n)])
    assert draws.min() == 5 and draws.max() == 15
    obs = np.bincount(draws, minlength=16)[5:16]
    assert stats.chisquare(obs).pvalue > 1e-4
    sd = math.sqrt((11 ** 2 - 1) / 12)
    assert abs(draws.mean() - 10.0) < 4.5 * sd / math.sqrt(n)


# TS 38.321 5.22.1.1: [5, 15] for RRI >= 100 ms, [5 c, 15 c] with c = ceil(100 / max(20, RRI))
# below; c by hand: 100/99 -> 2, 100/50 = 2, 100/40 = 2.5 -> 3, 100/30 = 3.33 -> 4,
# 100/25 = 4, 100/20 = 5, max(20, 10) = 20 -> 5, max(20, 1) = 20 -> 5
@pytest.mark.parametrize("rri_ms, bounds", [
    (1000.0, (5, 15)), (500.0, (5, 15)), (100.0, (5, 15)), (99.0, (10, 30)), (60.0, (10, 30)),
    (50.0, (10, 30)), (40.0, (15, 45)), (30.0, (20, 60)), (25.0, (20, 60)), (20.0, (25, 75)),
    (10.0, (25, 75)), (1.0, (25, 75)),
])
def test_reselection_counter_range_per_rri(rri_ms, bounds):
    assert reselection_counter_bounds(rri_ms, 5, 15) == bounds
    rng = np.random.default_rng(int(rri_ms))
    draws = np.array([draw_reselection_counter(rng, rri_ms, 5, 15) for _ in range(4000)])
    # every value of the range is drawn (4000 draws over at most 51 values) and nothing else
    assert set(draws.tolist()) == set(range(bounds[0], bounds[1] + 1))


@given(rri_ms=st.one_of(st.sampled_from([1.0, 20.0, 40.0, 99.0, 100.0, 1000.0]),
                        st.floats(0.5, 1500.0)),
       lo=st.integers(1, 20), width=st.integers(0, 30),
       seed=st.integers(0, 2**32 - 1))
@settings(max_examples=200, deadline=None)
def test_reselection_counter_is_one_draw_in_the_bounds(rri_ms, lo, width, seed):
    # the draw writes the bounds out: the same value and the same generator state as one
    # rng.integers over reselection_counter_bounds (the stream the MAC shares goes on alike)
    hi = lo + width
    a, b = reselection_counter_bounds(rri_ms, lo, hi)
    rng, ref = np.random.default_rng(seed), np.random.default_rng(seed)
    for _ in range(3):
        assert draw_reselection_counter(rng, rri_ms, lo, hi) == int(ref.integers(a, b + 1))
        assert rng.random() == ref.random()
    assert rng.bit_generator.state == ref.bit_generator.state


@pytest.mark.parametrize("p_keep", [0.0, 0.4, 0.8])
def test_keep_probability(p_keep):
    rng = np.random.default_rng(5)
    sps = SpsState(rri_slots=200, rri_ms=100.0)
    n = 4000
    keeps = 0
    for k in range(n):  # each reservation has counter 1: every transmission is an expiry
        sps.reserve(200 * k, 0, 2, 1)
        kept = sps.on_transmission(200 * k, rng, p_keep, 5, 15)
        assert kept == sps.active
        if kept:
            keeps += 1
            assert 5 <= sps.counter <= 15  # a kept resource gets a fresh counter
    if p_keep == 0.0:
        assert keeps == 0
    else:
        ph = keeps / n
        assert abs(ph - p_keep) < 4.5 * math.sqrt(p_keep * (1 - p_keep) / n)


def test_sps_state_occasions_and_release():
    rng = np.random.default_rng(0)
    sps = SpsState(rri_slots=200, rri_ms=100.0)
    sps.reserve(1000, 4, 2, 3)
    assert sps.next_occasion(0) == 1000 and sps.next_occasion(1001) == 1200
    np.testing.assert_array_equal(sps.occasions_between(900, 1700), [1000, 1200, 1400, 1600])
    assert sps.on_transmission(1000, rng, 0.0, 5, 15)
    assert sps.next_occasion(1000) == 1200  # 1000 used
    assert sps.on_transmission(1200, rng, 0.0, 5, 15)
    assert not sps.on_transmission(1400, rng, 0.0, 5, 15)  # counter 0, p_keep 0: released
    assert not sps.active and sps.next_occasion(0) == -1


# ------------------------------------------------------------------------- CBR and CR


def test_cbr_of_a_known_synthetic_load():
    db = make_db()
    U = db.cbr_slots  # 200 slots = 100 ms at mu = 1
    n = 10_000
    thr = SC.mode2.cbr_rssi_threshold_dbm
    busy = 0
    for s in range(n - U - 50, n):
        rssi = np.full((N_RADIOS, K), thr - 10.0)
        if s % 4 == 0:
            rssi[0, :3] = thr + 1.0  # 3 busy subchannels every 4th slot
            if s >= n - U:
                busy += 3
        rssi[0, 9] = thr  # exactly at the threshold: not busy (strictly greater)
        db.record(s, [], np.zeros((0, N_RADIOS)), np.zeros((0, N_RADIOS), bool), rssi)
    assert busy == 150
    assert db.cbr(0, n) == pytest.approx(busy / (U * K), abs=1e-15)
    assert db.cbr(1, n) == 0.0
    assert db.cbr(0, n + 10 * U) == 0.0  # old measurements leave the window


def _dbm32(mw: np.ndarray) -> np.ndarray:
    """The reference: float32 dBm of float32 mW, as the S-RSSI is stored."""
    with np.errstate(divide="ignore"):
        return np.float32(10.0) * np.log10(np.asarray(mw, dtype=np.float32))


@settings(max_examples=40, deadline=None)
@given(st.floats(-130.0, 10.0, allow_nan=False))
def test_busy_threshold_is_the_float32_boundary_of_the_dbm_comparison(thr):
    x = busy_threshold_mw(thr)
    assert x is not None and x.dtype == np.float32
    below = np.nextafter(x, np.float32(0.0))
    assert _dbm32(np.array([x]))[0] > thr  # busy
    assert not _dbm32(np.array([below]))[0] > thr  # the next float32 down is not


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-110.0, -60.0))
def test_cbr_counts_as_the_dbm_comparison_would(seed, thr):
    """S-RSSI values scattered within a few float32 steps of the threshold: the CBR (compared
    in mW) counts exactly the cells whose float32 dBm exceeds the threshold."""
    sc = dataclasses.replace(SC, mode2=dataclasses.replace(SC.mode2,
                                                            cbr_rssi_threshold_dbm=thr))
    db = make_db(sc=sc)
    rng = np.random.default_rng(seed)
    U, n = db.cbr_slots, 10_000
    edge = np.float32(10.0 ** (thr / 10.0))
    busy = 0
    for s in range(n - U - 5, n, 3):
        steps = rng.integers(-4, 5, size=(N_RADIOS, K))
        mw = edge + steps.astype(np.float32) * np.spacing(edge)
        mw[rng.random((N_RADIOS, K)) < 0.3] = np.float32(10.0 ** ((thr - 3.0) / 10.0))
        db.record_batch(np.array([s]), [], np.zeros(0, np.int64), np.arange(N_RADIOS),
                        np.zeros((0, N_RADIOS)), np.zeros((0, N_RADIOS), bool),
                        mw.astype(np.float32)[None], rssi_linear=True)
        if s >= n - U:
            busy += int(np.count_nonzero(_dbm32(mw[2]) > thr))
    assert db.cbr(2, n) == busy / (U * K)


def test_cr_limits_table_and_occupancy():
    assert math.isinf(cr_limit(0.3, 5))
    assert cr_limit(0.31, 5) == 0.03 and cr_limit(0.65, 5) == 0.03
    assert cr_limit(0.7, 5) == 0.006 and cr_limit(0.9, 5) == 0.003
    assert math.isinf(cr_limit(0.5, 1)) and cr_limit(0.9, 2) == 0.02
    assert cr_limit(0.5, 8) == 0.02 and cr_limit(0.9, 6) == 0.002
    a, b = cr_window_slots(1)
    assert a + b + 1 == 2000 and a >= 1000 and b < 1000
    past = np.zeros(8, np.int64)
    past[[1, 4, 7]] = [100, 40, 20]  # priorities 2, 5, 8
    planned = np.zeros(8, np.int64)
    planned[4] = 10
    cr = channel_occupancy_ratio(past, planned, 1, K)
    tot = 2000 * K
    assert cr[0] == pytest.approx(170 / tot) and cr[1] == pytest.approx(170 / tot)
    assert cr[4] == pytest.approx(70 / tot) and cr[7] == pytest.approx(20 / tot)


def test_own_subchannels_by_priority():
    db = make_db()
    sense(db, 100, 0, 0, 3, 0, False, {1: -90.0}, priority=5)
    sense(db, 150, 0, 2, 4, 0, False, {1: -90.0}, priority=2)
    got = db.own_subchannels(0, 0, 200)
    assert got[4] == 3 and got[1] == 4 and got.sum() == 7
    assert db.own_subchannels(0, 120, 200).sum() == 4


def test_database_rows_are_reused_and_grow():
    db = SensingDatabase(SC, PHY, capacity=2)
    db.add_radio(0)
    db.add_radio(7)
    db.add_radio(9)  # grows
    assert db.capacity >= 3
    db.remove_radio(7)
    r = db.add_radio(12)
    assert r == 1  # the row of the removed radio 7
    m, rsrp, rri, unmon = db.window(12, 5000)
    assert np.isneginf(rsrp).all() and not unmon.any()


# ------------------------------------------------------------------ T_proc,0 and T_proc,1


@pytest.mark.parametrize("mu, t0, t1", [(0, 1, 3), (1, 1, 5), (2, 2, 9), (3, 4, 17)])
def test_t_proc_defaults_from_ts38214_tables(mu, t0, t1):
    # TS 38.214 Table 8.1.4-1 (T_proc,0) and Table 8.1.4-2 (T_proc,1), slots
    assert t_proc_slots(SC_SPEC.mode2, mu) == (t0, t1)
    m2 = dataclasses.replace(SC_SPEC.mode2, t_proc0_slots=7, t_proc1_slots=0)
    assert t_proc_slots(m2, mu) == (7, 0)


def test_sensing_window_ends_at_n_minus_t_proc0():
    # mu = 1: T_proc,0 = 1 slot, so an SCI decoded in n - 1 is not yet known at n, one in
    # n - 2 is; the same for an own transmission (unmonitored slot)
    db = make_db(sc=SC_SPEC)
    assert db.t_proc0 == 1
    sense(db, N - 1, 1, 0, 1, 100, True, {0: -90.0})
    sense(db, N - 2, 2, 3, 1, 100, True, {0: -90.0})
    sense(db, N - 1, 0, 5, 1, 100, True, {})
    sense(db, N - 3, 0, 6, 1, 100, True, {})
    m, ci, _p, _v, _pr = db.sensed_reservations(0, N)
    assert m.tolist() == [N - 2] and ci.tolist() == [3]
    assert db.unmonitored_slots(0, N).tolist() == [N - 3]
    mw, rsrp, _rri, unmon = db.window(0, N)
    assert mw[-1] == N - 2 and mw[0] == N - db.window_slots
    assert np.isfinite(rsrp[mw == N - 2, 3]).all() and unmon[mw == N - 3].all()
    # with T_proc,0 = 0 (the legacy histories) slot n - 1 is in the window
    db0 = make_db()
    sense(db0, N - 1, 1, 0, 1, 100, True, {0: -90.0})
    assert db0.sensed_reservations(0, N)[0].tolist() == [N - 1]


def test_t1_above_t_proc1_is_rejected():
    assert scenario_from_dict({"mode2": {"t1_slots": 5}}).mode2.t1_slots == 5  # mu 1: 5
    with pytest.raises(ScenarioError, match=r"mode2\.t1_slots: 6 exceeds T_proc,1 = 5"):
        scenario_from_dict({"mode2": {"t1_slots": 6}})
    sc = scenario_from_dict({"mode2": {"t1_slots": 6, "t_proc1_slots": 6}})
    assert sc.mode2.t1_slots == 6
    with pytest.raises(ScenarioError, match="T_proc,1 = 3"):
        scenario_from_dict({"phy": {"numerology": 0}, "mode2": {"t1_slots": 4}})


# ------------------------------------------------------------------ sl-Thres-RSRP-List


def test_threshold_list_index_by_hand():
    # entry i = prio_RX + (prio_TX - 1) * 8, 1-based (TS 38.214 8.1.4 step 3): position i - 1
    th = [-200.0 + i for i in range(64)]  # position p holds -200 + p
    assert thresholds_for(th, np.array([1]), 1).tolist() == [-200.0]       # i = 1
    assert thresholds_for(th, np.array([3]), 1).tolist() == [-198.0]       # i = 3
    assert thresholds_for(th, np.array([1]), 2).tolist() == [-192.0]       # i = 9
    assert thresholds_for(th, np.array([8, 5]), 8).tolist() == [-137.0, -140.0]  # 64, 61
    with pytest.raises(ValueError):
        thresholds_for(th[:8], np.array([1]), 1)
    with pytest.raises(ValueError):
        thresholds_for(th, np.array([1]), 9)


def _two_reservations(db):
    # radio 0 senses two reservations for the selection window (period 100 slots): subchannel
    # 2 at -100 dBm with priority 1, subchannel 6 at -100 dBm with priority 7
    sense(db, N - 50, 1, 2, 1, 100, True, {0: -100.0}, priority=1)
    sense(db, N - 50, 2, 6, 1, 100, True, {0: -100.0}, priority=7)


def test_threshold_per_priority_pair_excludes_by_prio_rx():
    db = make_db()
    _two_reservations(db)
    y = 50 - 1  # row of slot N + 50 in a window starting at N + 1
    # Th(prio_RX = 1, prio_TX = 3) = -110 dBm (the -100 dBm reservation is excluded),
    # Th(prio_RX = 7, prio_TX = 3) = -90 dBm (kept); every other pair -128 dBm
    th = [-128.0] * 64
    th[1 + (3 - 1) * 8 - 1] = -110.0
    th[7 + (3 - 1) * 8 - 1] = -90.0
    cs = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, prio_tx=3,
                           rsrp_threshold_list=th, min_candidate_ratio=0.01)
    assert cs.steps == 0
    assert not cs.mask[y, 2] and cs.mask[y, 6]
    assert cs.n_remaining == cs.n_total - 1
    # without prio_tx (or with an empty list) the single threshold excludes both
    for kw in ({}, {"prio_tx": 3, "rsrp_threshold_list": []}):
        cs1 = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=0.01, **kw)
        assert not cs1.mask[y, 2] and not cs1.mask[y, 6]
    # a list with the single value everywhere gives the single-threshold mask
    cs2 = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, prio_tx=3,
                            rsrp_threshold_list=[-128.0] * 64, min_candidate_ratio=0.01)
    assert np.array_equal(cs2.mask, cs1.mask)


def test_threshold_list_steps_move_every_pair():
    # X = 100 %: the loop raises every Th by 3 dB until both reservations are back; the one
    # at -100 dBm over a -110 dBm threshold needs 4 steps (-98 dBm), the other none
    db = make_db()
    _two_reservations(db)
    th = [-128.0] * 64
    th[1 + (3 - 1) * 8 - 1] = -110.0
    th[7 + (3 - 1) * 8 - 1] = -90.0
    cs = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, prio_tx=3,
                           rsrp_threshold_list=th, min_candidate_ratio=1.0)
    assert cs.steps == 4 and cs.n_remaining == cs.n_total


def test_threshold_list_from_the_scenario():
    sc = scenario_from_dict({"mode2": {"rsrp_threshold_list": [-120.0] * 64}})
    db = SensingDatabase(sc, PHY, capacity=N_RADIOS)
    assert db.rsrp_threshold_list == (-120.0,) * 64
    with pytest.raises(ScenarioError, match=r"mode2\.rsrp_threshold_list: 3 elements"):
        scenario_from_dict({"mode2": {"rsrp_threshold_list": [-120.0] * 3}})
    with pytest.raises(ScenarioError, match=r"rsrp_threshold_list\[5\]"):
        scenario_from_dict({"mode2": {"rsrp_threshold_list": [-120.0] * 5 + [10.0] * 59}})


# ------------------------------------------------------------------ re-evaluation, pre-emption
# Radio 0 holds two resources in slot N + 50 (subchannels 2 and 3) and one in N + 60
# (subchannel 2). In slot N - 50 it decoded an SCI of radio 1 on subchannel 2 reserving the
# same resource 100 slots later (N + 50) at -100 dBm, above Th = -128 dBm.


def _history(prio_rx: int) -> SensingDatabase:
    db = make_db()
    sense(db, N - 50, 1, 2, 1, 100, True, {0: -100.0}, priority=prio_rx)
    return db


MINE = [(N + 50, 2), (N + 50, 3), (N + 60, 2)]


def test_reevaluation_reports_only_the_newly_reserved_resource():
    db = _history(prio_rx=5)
    cs = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=0.01)
    assert reevaluation(cs, MINE).tolist() == [True, False, False]
    # with X = 100 % the threshold climbs over -100 dBm (10 steps of 3 dB: -98 dBm) and the
    # resource is back in S_A: nothing to reselect
    cs_all = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=1.0)
    assert cs_all.steps == 10 and not reevaluation(cs_all, MINE).any()
    # a resource outside the window [n + 1, n + 100] is not assessed
    assert reevaluation(cs, [(N + 101, 2)]).tolist() == [False]
    # the SCI decoded in the last T_proc,0 slots before n is not seen yet (mu = 1: 1 slot)
    db_spec = make_db(sc=SC_SPEC)
    sense(db_spec, N - 1, 1, 2, 1, 51, True, {0: -100.0})  # reserves N + 50
    cs_spec = select_candidates(db_spec, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=0.01)
    assert not reevaluation(cs_spec, MINE).any()
    cs_next = select_candidates(db_spec, 0, N + 1, 1, 1, 100, 0, -128.0,
                                min_candidate_ratio=0.01)
    assert reevaluation(cs_next, MINE).tolist() == [True, False, False]


@pytest.mark.parametrize("prio_rx, prio_tx, prio_pre, want", [
    (1, 3, None, True),    # higher priority (lower value) reservation: pre-empted
    (3, 3, None, False),   # equal priority: no pre-emption (prio_TX > prio_RX fails)
    (5, 3, None, False),   # lower priority: excluded from S_A, but not pre-empted
    (1, 3, 2, True),       # sl-PreemptionEnable = pl2: prio_RX 1 < 2
    (2, 3, 2, False),      # prio_RX 2 is not below the level 2
])
def test_preemption_by_priority(prio_rx, prio_tx, prio_pre, want):
    db = _history(prio_rx)
    cs = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=0.01)
    got = preemption(db, 0, N, cs, MINE, prio_tx, -128.0, prio_pre=prio_pre)
    assert got.tolist() == [want, False, False]


def test_preemption_uses_the_final_threshold_and_pair_thresholds():
    db = _history(prio_rx=1)
    cs_all = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=1.0)
    assert not preemption(db, 0, N, cs_all, MINE, 3, -128.0).any()  # back in S_A at -98 dBm
    # per pair: Th(1, 3) = -95 dBm keeps the -100 dBm reservation below the threshold
    th = [-128.0] * 64
    th[1 + (3 - 1) * 8 - 1] = -95.0
    cs = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=0.01,
                           prio_tx=3, rsrp_threshold_list=th)
    assert not reevaluation(cs, MINE).any()
    assert not preemption(db, 0, N, cs, MINE, 3, -128.0, per_pair=True,
                          rsrp_threshold_list=th).any()
    th[1 + (3 - 1) * 8 - 1] = -105.0
    cs = select_candidates(db, 0, N, 1, 1, 100, 0, -128.0, min_candidate_ratio=0.01,
                           prio_tx=3, rsrp_threshold_list=th)
    assert preemption(db, 0, N, cs, MINE, 3, -128.0, per_pair=True,
                      rsrp_threshold_list=th).tolist() == [True, False, False]
