"""Medium: SINR against a brute-force loop, causes, half-duplex, idle slots, culling, tracing."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
import simpy
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sgcp_des.config import ChannelConfig, PhyConfig, Scenario, SimConfig
from sgcp_des.radio import fading
from sgcp_des.radio.channel import GainModel
from sgcp_des.radio.medium import Medium
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.slot_interfaces import PerSlotSensing
from sgcp_des.radio.types import BROADCAST, CAUSES, TB, Packet
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks


class Recorder:
    """Listener and sensing stub that keep what the medium hands them."""

    def __init__(self) -> None:
        self.outcomes = []
        self.sensed = []

    def on_slot(self, out) -> None:
        self.outcomes.append(out)

    def record(self, slot, tbs, rsrp, sci_ok, rssi) -> None:
        self.sensed.append((slot, list(tbs), rsrp.copy(), sci_ok.copy(), rssi.copy()))


def fading_of(med: Medium, slot: int, tbs: list[TB]) -> np.ndarray:
    """(TB, present radio, subchannel) fading gains of ``slot``: the counter-based values of
    the run's key and the node ids (:func:`fading.exp_gains`) on the TB's own subchannels
    ``f .. f+L-1``; on another subchannel ``k`` (its in-band emission leakage) the value of
    the own subchannel ``f + ((k - f) mod L)``; which the kernel must use."""
    alive = [r for r in range(med.gains.capacity) if med.is_alive(r)]
    f = np.empty((len(tbs), len(alive), med.phy.n_subch))
    k0, k1 = med.fading_key
    drawn = np.empty(med.phy.n_subch)
    for i, t in enumerate(tbs):
        f0, n = t.subch_first, t.subch_count
        for ai, r in enumerate(alive):
            fading.exp_gains(k0, k1, slot, med.node_of(t.tx), med.node_of(r), drawn)
            for k in range(med.phy.n_subch):
                f[i, ai, k] = drawn[f0 + (k - f0) % n]  # Python's % is in [0, n)
    return f


def build(channel: dict | None = None, phy: dict | None = None, sim: dict | None = None,
          positions=(), heights=None, seed: int = 5, trace: str = "full"):
    sc = Scenario(channel=replace(ChannelConfig(), **(channel or {})),
                  phy=replace(PhyConfig(), **(phy or {})),
                  sim=replace(SimConfig(), **(sim or {})))
    env = simpy.Environment()
    rng = RngStreams(seed)
    p = Phy(sc.phy)
    g = GainModel(sc.channel, rng, capacity=4)
    rec = Recorder()
    sinks = TraceSinks(trace)
    med = Medium(env, sc, p, g, rng, sinks, sensing=PerSlotSensing(rec), listener=rec)
    for i, xy in enumerate(positions):
        med.add_radio(100 + i, xy, 1.5 if heights is None else heights[i])
    return env, med, rec, sinks


def pkt(dst: int = BROADCAST, msg_id: int = 1) -> Packet:
    return Packet(msg_id, "beacon", 0, dst, 300, 0, 10**9)


def tb(tx: int, slot: int, first: int, count: int, mcs: int = 11, dst: int = BROADCAST,
       msg_id: int = 1) -> TB:
    return TB(tx, slot, first, count, mcs, 300, pkt(dst, msg_id))


# ------------------------------------------------------------------ brute force
def brute_force(med: Medium, tbs: list[TB], fading: np.ndarray | None):
    """Per-pair loops: SINR per subchannel, mean ESM, thresholds, RSRP and S-RSSI."""
    phy = med.phy
    ch = med.ch
    K = phy.n_subch
    alive = [r for r in range(med.gains.capacity) if med.is_alive(r)]
    G = med.gains.mean_gain_lin
    N = 10 ** (med.noise_subch_dbm / 10)
    tx_set = {t.tx for t in tbs}
    emis = []
    for t in tbs:
        qm = phy.qm(t.mcs)
        e = [1.0 if t.subch_first <= k < t.subch_first + t.subch_count else 0.0
             for k in range(K)]
        if ch.inband_emission:
            leak = phy.inband_leak_lin(t.subch_first, t.subch_count, qm, t.power_dbm)
            e = [e[k] + leak[k] for k in range(K)]
        emis.append(e)
    res = {}
    rssi = {}
    rsrp = {}
    for ai, r in enumerate(alive):
        for k in range(K):
            tot = 0.0
            for i, t in enumerate(tbs):
                p_sub = 10 ** (t.power_dbm / 10) / t.subch_count
                f = 1.0 if fading is None else fading[i, ai, k]
                tot += p_sub * G[t.tx, r] * f * emis[i][k]
            rssi[(r, k)] = 10 * math.log10(tot + N)
        for i, t in enumerate(tbs):
            p_sub = 10 ** (t.power_dbm / 10) / t.subch_count
            sinrs = []
            alone = []  # the same TB with no other transmission in the slot
            srx = 0.0
            for k in range(t.subch_first, t.subch_first + t.subch_count):
                f = 1.0 if fading is None else fading[i, ai, k]
                s = p_sub * G[t.tx, r] * f
                srx += s
                interf = 0.0
                for j, u in enumerate(tbs):
                    if j == i:
                        continue
                    pj = 10 ** (u.power_dbm / 10) / u.subch_count
                    fj = 1.0 if fading is None else fading[j, ai, k]
                    interf += pj * G[u.tx, r] * fj * emis[j][k]
                sinrs.append(s / (interf + N))
                alone.append(s / N)

            def esm(xs, t=t):
                if phy.cfg.esm == "mean":
                    return sum(xs) / len(xs)
                beta = float(phy.esm_beta(t.mcs))
                acc = sum(math.exp(-x / beta) for x in xs) / len(xs)
                return -beta * math.log(acc) if acc > 0 else math.inf

            eff, eff0 = esm(sinrs), esm(alone)
            thr = phy.threshold_lin(t.mcs, t.subch_count)
            res[(i, r)] = (10 * math.log10(eff) if eff > 0 else -math.inf, eff >= thr,
                           10 * math.log10(sinrs[0]) if sinrs[0] > 0 else -math.inf,
                           r in tx_set, eff0 >= thr,
                           10 * math.log10(alone[0]) if alone[0] > 0 else -math.inf)
            if r != t.tx:
                rsrp[(i, r)] = 10 * math.log10(srx / (t.subch_count * phy.subch_prbs * 12))
    return res, rssi, rsrp


@pytest.mark.parametrize("esm", ["mean", "eesm"])
def test_sinr_matches_brute_force_random_slot(esm):
    rng = np.random.default_rng(42)
    pos = rng.uniform(0, 300, size=(9, 2))
    env, med, rec, _ = build(channel={"cull_below_noise_db": 0.0}, phy={"esm": esm},
                             positions=pos)
    # five TBs from distinct radios: overlapping, adjacent, and one unicast
    tbs = [tb(0, 0, 0, 3), tb(1, 0, 2, 2, mcs=5), tb(2, 0, 5, 1, mcs=20),
           tb(3, 0, 2, 1, dst=100 + 7), tb(4, 0, 6, 4, mcs=0)]
    for t in tbs:
        med.submit(t)
    env.run()
    out = rec.outcomes[0]
    ref, rssi, rsrp = brute_force(med, tbs, fading_of(med, 0, tbs))
    # evaluated pairs: broadcasts at all but their transmitter, unicast only at radio 7
    pairs = set(zip(out.tb_index.tolist(), out.rx.tolist(), strict=True))
    want = {(i, r) for i in (0, 1, 2, 4) for r in range(9) if r != tbs[i].tx} | {(3, 7)}
    assert pairs == want
    seen = set()
    for j, (i, r) in enumerate(zip(out.tb_index.tolist(), out.rx.tolist(), strict=True)):
        eff_db, dec, sci_db, hd, dec0, sci0_db = ref[(i, r)]
        assert out.sinr_db[j] == pytest.approx(eff_db, rel=1e-9, abs=1e-9)
        sci_thr = med.phy.sci_threshold_db
        # the counterfactual chain (README, loss causes), straight from its definition
        if hd:
            want = "half_duplex"
        elif dec and sci_db >= sci_thr:
            want = "ok"
        elif not (dec0 and sci0_db >= sci_thr):
            want = "propagation"
        elif not dec:
            want = "collision"
        else:
            want = "sci"
        assert CAUSES[out.cause[j]] == want
        assert out.delivered[j] == (want == "ok")
        seen.add(want)
    assert {"ok", "half_duplex", "collision"} <= seen
    # sensing: every alive radio, every TB; transmitters get NaN
    slot, stbs, rsrp_a, sci_a, rssi_a = rec.sensed[0]
    assert rsrp_a.shape == (5, med.gains.capacity) and rssi_a.shape == (med.gains.capacity, 10)
    for r in range(9):
        for k in range(10):
            if r < 5:
                assert np.isnan(rssi_a[r, k])
            else:
                assert rssi_a[r, k] == pytest.approx(rssi[(r, k)], abs=1e-9)
        for i in range(5):
            if r < 5:
                assert np.isnan(rsrp_a[i, r]) and not sci_a[i, r]
            else:
                assert rsrp_a[i, r] == pytest.approx(rsrp[(i, r)], abs=1e-9)
                assert sci_a[i, r] == (ref[(i, r)][2] >= med.phy.sci_threshold_db)


def test_two_tbs_of_one_radio_share_fading():
    """A radio's TBs in one slot (here not in radio order) see its one channel: the
    link's gains of the slot, whichever subchannels they use."""
    env, med, rec, _ = build(channel={"cull_below_noise_db": 0.0},
                             positions=[(0, 0), (50, 0), (400, 0)])
    tbs = [tb(0, 0, 0, 2), tb(1, 0, 7, 1), tb(0, 0, 4, 2)]
    for t in tbs:
        med.submit(t)
    env.run()
    f = fading_of(med, 0, tbs)
    # both from the link's one set of gains (a TB on every subchannel draws all of them)
    full = fading_of(med, 0, [tb(0, 0, 0, med.phy.n_subch)])[0]
    assert np.array_equal(f[0][:, :2], full[:, :2]) and np.array_equal(f[2][:, 4:6], full[:, 4:6])
    _, _, rsrp = brute_force(med, tbs, f)
    rsrp_a = rec.sensed[0][2]
    for i in range(3):
        assert rsrp_a[i, 2] == pytest.approx(rsrp[(i, 2)], abs=1e-9)


def test_half_duplex():
    env, med, rec, _ = build(positions=[(0, 0), (20, 0), (40, 0)])
    med.submit(tb(0, 3, 0, 2))
    med.submit(tb(1, 3, 5, 2))
    env.run()
    out = rec.outcomes[0]
    causes = {(int(i), int(r)): CAUSES[c] for i, r, c in zip(out.tb_index, out.rx, out.cause,
                                                              strict=True)}
    assert causes[(0, 1)] == "half_duplex" and causes[(1, 0)] == "half_duplex"
    assert causes[(0, 2)] != "half_duplex" and causes[(1, 2)] != "half_duplex"
    assert np.isnan(med.link_sinr_db(0, 1)) and np.isfinite(med.link_sinr_db(0, 2))


def test_same_resource_collision():
    # equal powers at the receiver halfway: SINR ~ 0 dB < threshold 2.5 dB of MCS 11 on L=2
    env, med, rec, _ = build(channel={"fast_fading": False, "shadowing_std_db": 0.0},
                             positions=[(0, 0), (40, 0), (20, 0)])
    med.submit(tb(0, 0, 3, 2))
    med.submit(tb(1, 0, 3, 2))
    env.run()
    out = rec.outcomes[0]
    sel = out.rx == 2
    assert [CAUSES[c] for c in out.cause[sel]] == ["collision", "collision"]
    # no fading, no shadowing, equal distances: S / (S + N) just under 0 dB
    assert np.all((out.sinr_db[sel] < 0.0) & (out.sinr_db[sel] > -0.01))
    # the same pair on disjoint subchannels decodes
    env, med, rec, _ = build(channel={"fast_fading": False, "shadowing_std_db": 0.0},
                             positions=[(0, 0), (40, 0), (20, 0)])
    med.submit(tb(0, 0, 0, 2))
    med.submit(tb(1, 0, 6, 2))
    env.run()
    out = rec.outcomes[0]
    assert [CAUSES[c] for c in out.cause[out.rx == 2]] == ["ok", "ok"]


def test_victim_sinr_drops_by_leaked_power():
    pos = [(0, 0), (30, 0), (60, 0)]  # victim tx 0 -> rx 1, interferer 2 on the next subchannel
    results = {}
    for inband in (False, True):
        env, med, rec, _ = build(channel={"fast_fading": False, "shadowing_std_db": 0.0,
                                          "inband_emission": inband,
                                          "cull_below_noise_db": 0.0}, positions=pos)
        med.submit(tb(0, 0, 0, 1))
        med.submit(tb(2, 0, 1, 1))
        env.run()
        out = rec.outcomes[0]
        j = int(np.flatnonzero((out.tb_index == 0) & (out.rx == 1))[0])
        results[inband] = out.sinr_db[j]
        G = med.gains.mean_gain_lin
        N = 10 ** (med.noise_subch_dbm / 10)
        P = 10 ** (23 / 10)
        leak = med.phy.inband_leak_lin(1, 1, 4, 23.0)[0]
        S = P * G[0, 1]
        want = S / N if not inband else S / (N + P * G[2, 1] * leak)
        assert out.sinr_db[j] == pytest.approx(10 * math.log10(want), abs=1e-9)
    assert results[True] < results[False] - 1.0


def test_idle_slots_never_wake():
    env, med, rec, _ = build(positions=[(0, 0), (50, 0)])
    med.submit(tb(0, 5, 0, 1))
    med.submit(tb(0, 5, 4, 1))  # same slot: no second event
    med.submit(tb(1, 1000, 0, 1))
    events = 0
    while True:
        try:
            env.step()
        except simpy.core.EmptySchedule:
            break
        events += 1
    assert events == 2
    assert med.busy_slots == 2 and med.tbs_total == 3
    assert [o.slot for o in rec.outcomes] == [5, 1000]
    assert env.now == 1001 * 500


def test_submit_in_the_past_raises():
    env, med, rec, _ = build(positions=[(0, 0), (50, 0)])
    env.run(until=10 * 500 + 1)
    with pytest.raises(ValueError):
        med.submit(tb(0, 9, 0, 1))
    med.submit(tb(0, 10, 0, 1))  # the current slot is fine
    with pytest.raises(ValueError):
        med.submit(tb(0, 20, 9, 2))  # beyond the pool


def test_culling_off_is_exact_and_on_skips_far_interferers():
    # radio 2 is far: 100 km, about 33 dB under the noise at radio 1 (culled at 20 dB)
    pos = [(0, 0), (50, 0), (100000, 0)]
    outs = {}
    for cull in (0.0, 20.0):
        env, med, rec, _ = build(channel={"fast_fading": False, "shadowing_std_db": 0.0,
                                          "cull_below_noise_db": cull}, positions=pos)
        med.submit(tb(0, 0, 0, 2))
        med.submit(tb(2, 0, 0, 2))
        env.run()
        out = rec.outcomes[0]
        j = int(np.flatnonzero((out.tb_index == 0) & (out.rx == 1))[0])
        outs[cull] = (out.sinr_db[j], CAUSES[out.cause[j]])
        G = med.gains.mean_gain_lin
        N = 10 ** (med.noise_subch_dbm / 10)
        P = 10 ** (23 / 10) / 2
        exact = 10 * math.log10(P * G[0, 1] / (N + P * G[2, 1]))
        noise_only = 10 * math.log10(P * G[0, 1] / N)
        assert outs[cull][0] == pytest.approx(exact if cull == 0 else noise_only, abs=1e-12)
    assert outs[0.0][0] < outs[20.0][0]
    assert outs[0.0][1] == "ok" and outs[20.0][1] == "ok"


def test_unicast_only_at_destination_and_link_sinr():
    env, med, rec, _ = build(positions=[(0, 0), (30, 0), (60, 0)])
    med.submit(tb(0, 0, 0, 2, dst=102))
    env.run()
    out = rec.outcomes[0]
    assert out.rx.tolist() == [2] and out.tb_index.tolist() == [0]
    assert med.link_sinr_db(0, 2) == pytest.approx(out.sinr_db[0])
    assert np.isnan(med.link_sinr_db(0, 1))
    assert np.isnan(med.link_sinr_db(0, 999))


def test_out_of_range_and_sci_causes():
    env, med, rec, _ = build(channel={"sensitivity_dbm": -60.0}, positions=[(0, 0), (500, 0)])
    med.submit(tb(0, 0, 0, 1))
    env.run()
    assert CAUSES[rec.outcomes[0].cause[0]] == "out_of_range"
    env, med, rec, _ = build(channel={"fast_fading": False}, phy={"sci_threshold_db": 30.0},
                             positions=[(0, 0), (300, 0)])
    med.submit(tb(0, 0, 0, 1, mcs=0))
    env.run()
    # a 30 dB PSCCH threshold fails on noise alone: propagation, not an SCI lost to others
    assert CAUSES[rec.outcomes[0].cause[0]] == "propagation"
    assert not rec.sensed[0][3][0, 1]
    env, med, rec, _ = build(channel={"fast_fading": False},
                             phy={"sci_threshold_db": 30.0, "sci_decoding": False},
                             positions=[(0, 0), (300, 0)])
    med.submit(tb(0, 0, 0, 1, mcs=0))
    env.run()
    assert CAUSES[rec.outcomes[0].cause[0]] == "ok"


def test_listening_remove_and_drop_counts():
    env, med, rec, _ = build(positions=[(0, 0), (30, 0), (60, 0)])
    med.set_listening(1, False)
    med.submit(tb(0, 0, 0, 1))
    med.submit(tb(2, 4, 0, 1))
    med.submit(tb(2, 6, 0, 1))
    med.remove_radio(2)
    assert med.tbs_dropped == 2
    env.run()
    assert len(rec.outcomes) == 1 and rec.outcomes[0].rx.tolist() == []
    assert med.radio_of(102) is None and med.node_of(2) == 102
    idx = med.add_radio(102, (10, 0), 1.5)
    assert idx == 3  # a freed index is not reused before the hold time
    with pytest.raises(ValueError):
        med.submit(tb(2, 10, 0, 1))


def test_radio_indices_reused_after_the_hold_and_state_reset():
    """Churn: a removed radio's index goes to a later radio once it has been free for
    RADIO_REUSE_HOLD_US, with fresh gains, no link history and no stale TBs; the capacity
    follows the most radios present at once."""
    from sgcp_des.radio.medium import RADIO_REUSE_HOLD_US

    env, med, rec, _ = build(positions=[(0, 0), (30, 0), (60, 0)])
    med.submit(tb(0, 0, 0, 1, dst=101), urgent=True)
    env.run(until=1000)
    assert np.isfinite(med.link_sinr_db(0, 1))
    med.remove_radio(1)
    assert med.add_radio(200, (500, 0), 1.5) == 3  # held
    env.run(until=1000 + RADIO_REUSE_HOLD_US)
    idx = med.add_radio(201, (5, 0), 1.5)
    assert idx == 1 and med.node_of(1) == 201 and med.radio_of(201) == 1
    assert math.isnan(med.link_sinr_db(0, 1)) and math.isnan(med.link_interference_mw(0, 1))
    assert med.gains.distance_m[0, 1] == pytest.approx(5.0)
    seen = set()
    for k in range(40):  # one radio out, one in, forever: two indices take turns
        env.run(until=int(env.now) + RADIO_REUSE_HOLD_US)
        med.remove_radio(med.radio_of(201 + k))
        seen.add(med.add_radio(202 + k, (float(k), 3.0), 1.5))
    assert seen == {1, 4} and med.gains.capacity == 8 and med.n_radios == 4


def test_power_modes():
    env, med, rec, _ = build(positions=[(0, 0), (30, 0)])
    t = tb(0, 0, 0, 3)
    med.submit(t)
    assert t.power_dbm == 23.0 and t.tb_id == 0
    env, med, rec, _ = build(channel={"power_mode": "psd", "tx_psd_dbm_per_mhz": 10.0},
                             positions=[(0, 0), (30, 0)])
    t = tb(0, 0, 0, 3)
    med.submit(t)
    assert t.power_dbm == pytest.approx(10.0 + 10 * math.log10(3 * 3.6))


def test_tracing_warmup_and_report_range():
    env, med, rec, sinks = build(sim={"warmup_s": 0.001, "report_range_m": 100.0},
                                 positions=[(0, 0), (50, 0), (150, 0)])
    med.submit(tb(0, 0, 0, 1, msg_id=7))  # ends at 500 us < warm-up 1000 us
    med.submit(tb(0, 1, 0, 1, msg_id=8))  # ends at 1000 us
    env.run()
    tx = sinks["transmissions"].frame()
    rx = sinks["receptions"].frame()
    assert tx["msg_id"].tolist() == [8] and tx["tx"].tolist() == [100]
    assert tx["t_us"].tolist() == [500] and tx["subch_count"].tolist() == [1]
    assert rx["rx"].tolist() == [101]  # the radio at 150 m is beyond the reporting range
    assert rx["distance_m"].tolist() == [50.0] and rx["t_us"].tolist() == [1000]
    assert set(rx["cause"].astype(str)) <= set(CAUSES)
    assert med.counters()["pairs_evaluated"] == 4


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_sinr_brute_force_property(data):
    n_rad = data.draw(st.integers(2, 6))
    xy = data.draw(st.lists(st.tuples(st.floats(0, 400), st.floats(0, 400)), min_size=n_rad,
                            max_size=n_rad))
    n_tb = data.draw(st.integers(1, n_rad))
    txs = data.draw(st.permutations(range(n_rad)))[:n_tb]
    inband = data.draw(st.booleans())
    env, med, rec, _ = build(channel={"cull_below_noise_db": 0.0, "inband_emission": inband},
                             positions=xy, seed=data.draw(st.integers(0, 1000)))
    tbs = []
    for t in txs:
        count = data.draw(st.integers(1, 10))
        first = data.draw(st.integers(0, 10 - count))
        tbs.append(tb(t, 0, first, count, mcs=data.draw(st.integers(0, 28))))
        med.submit(tbs[-1])
    env.run()
    out = rec.outcomes[0]
    ref, _, _ = brute_force(med, tbs, fading_of(med, 0, tbs))
    for j, (i, r) in enumerate(zip(out.tb_index.tolist(), out.rx.tolist(), strict=True)):
        eff_db, dec, _, hd, _, _ = ref[(i, r)]
        assert out.sinr_db[j] == pytest.approx(eff_db, rel=1e-9, abs=1e-9)
        assert out.delivered[j] == (dec and not hd and
                                    ref[(i, r)][2] >= med.phy.sci_threshold_db)


def test_link_mean_sinr_uses_mean_gain_over_measured_interference_ewma():
    # no fading: the interference plus noise of a link is exact, so the EWMA can be checked
    pos = [(0, 0), (60, 0), (150, 0)]
    env, med, rec, _ = build(channel={"fast_fading": False, "shadowing_std_db": 0.0,
                                      "cull_below_noise_db": 0.0, "inband_emission": False},
                             positions=pos)
    w = med.scenario.phy.la_ewma_weight
    G = med.gains.mean_gain_lin
    N = 10 ** (med.noise_subch_dbm / 10)
    P = 10 ** (23 / 10)
    assert np.isnan(med.link_mean_sinr_db(0, 1, 2))
    med.submit(tb(0, 0, 0, 2, dst=101))  # alone: I + N = N
    med.submit(tb(0, 1, 0, 2, dst=101))  # with radio 2 on one of its two subchannels
    med.submit(tb(2, 1, 1, 1))
    env.run()
    x1 = N
    x2 = ((P * G[2, 1] + N) + N) / 2  # mean over the TB's two subchannels
    want_in = w * x2 + (1 - w) * x1
    assert med.link_interference_mw(0, 1) == pytest.approx(want_in, rel=1e-12)
    for L in (1, 2, 5):
        want = 10 * math.log10(P / L * G[0, 1] / want_in)
        assert med.link_mean_sinr_db(0, 1, L) == pytest.approx(want, rel=1e-12)
    # the last SINR is the second measurement itself
    s2 = 0.5 * (P / 2 * G[0, 1] / N + P / 2 * G[0, 1] / (P * G[2, 1] + N))
    assert med.link_sinr_db(0, 1) == pytest.approx(10 * math.log10(s2), rel=1e-12)
    med.remove_radio(2)
    assert np.isnan(med.link_mean_sinr_db(0, 2, 1)) and np.isnan(med.link_interference_mw(2, 1))


def test_link_mean_sinr_many_is_the_per_link_widths_to_the_bit():
    """Medium.link_mean_sinr_db_many = link_mean_sinr_db_widths of each link, byte for byte
    (measured links, never measured ones, a removed radio, negative and out-of-range
    indices, a zero or NaN mean gain: -inf, an overflowing one: +inf), for several width
    counts."""
    pos = [(0, 0), (60, 0), (150, 0), (400, 30)]
    env, med, rec, _ = build(positions=pos)
    # (tx, slot, first, count, rx): unicast links (node id 100 + radio) in their own slots
    for tx, slot, first, count, rx in [(0, 0, 0, 2, 1), (2, 0, 3, 2, 1), (3, 0, 5, 4, 1),
                                       (1, 1, 2, 3, 0), (2, 2, 0, 1, 0), (0, 3, 1, 1, 2)]:
        med.submit(tb(tx, slot, first, count, dst=100 + rx))
    env.run()
    med.remove_radio(3)
    G = med.gains.mean_gain_lin
    # a finite estimate and gain of a removed radio: its aliveness rules
    med._link_in_mw[3, 1], G[3, 1] = 1e-9, 1e-10
    assert np.isfinite(med._link_in_mw[[0, 2], 1]).all()  # measured links
    G[0, 1] = 0.0  # no coupling: s = 0, -inf as in the per-link loop
    G[2, 1] = np.nan  # s NaN is not > 0: -inf there too
    G[0, 2] = 1e308  # s overflows: +inf
    txs = np.array([0, 1, 2, 3, -1, 99, 1, 0], dtype=np.int64)
    finite = 0
    for rx in (0, 1, 2, 3, 7, -1):
        for W in (1, 3, med.phy.n_subch):
            got = med.link_mean_sinr_db_many(txs if W > 1 else txs.tolist(), rx, W)
            ref = np.array([med.link_mean_sinr_db_widths(a, rx, W) for a in txs.tolist()],
                           dtype=float)
            assert got.shape == (len(txs), W) and got.tobytes() == ref.tobytes()
            # into a given array: the rows with an estimate written, the others untouched
            buf = np.full((len(txs), W + 1), 7.0)
            assert med.link_mean_sinr_db_many(txs, rx, W, buf[:, 1:]).base is buf
            known = ~np.isnan(ref).all(axis=1)
            assert buf[known, 1:].tobytes() == ref[known].tobytes()
            assert (buf[~known] == 7.0).all() and (buf[:, 0] == 7.0).all()
            finite += int(np.isfinite(got).sum())
            assert np.isneginf(got[[0, 2]]).all() == (rx == 1)
            if rx == 0:
                assert np.isfinite(got[[1, 2, 6]]).all()  # (row 2: its gain to 0 is kept)
    assert finite > 0
    assert med.link_mean_sinr_db_many(np.zeros(0, dtype=np.int64), 1, 4).shape == (0, 4)


def test_link_mean_sinr_many_resolves_the_ended_slots_first():
    """Like the per-link query, the one-pass query flushes first: a unicast in a lazy slot
    that ended but was not resolved yet is measured before the links are read."""
    env, med, rec, _ = build(positions=[(0, 0), (50, 0)])
    med.submit(tb(0, 2, 0, 2, dst=101), urgent=False)
    env.run(until=4 * 500)
    assert rec.outcomes == [] and np.isnan(med._link_in_mw[0, 1])  # pending, unmeasured
    got = med.link_mean_sinr_db_many([0, 1], 1, 3)
    assert len(rec.outcomes) == 1 and np.isfinite(got[0]).all() and np.isnan(got[1]).all()
    ref = np.array([med.link_mean_sinr_db_widths(a, 1, 3) for a in (0, 1)])
    assert got.tobytes() == ref.tobytes()


def test_lazy_slots_resolve_on_flush_and_by_the_batch_timer():
    env, med, rec, _ = build(positions=[(0, 0), (50, 0)])
    B = med.scenario.mac.resolve_batch_slots
    med.submit(tb(0, 2, 0, 1), urgent=False)
    med.submit(tb(1, 5, 0, 1), urgent=False)
    env.run(until=7 * 500)
    assert rec.outcomes == []  # both ended, nobody asked
    assert med.flush() == 2 and [o.slot for o in rec.outcomes] == [2, 5]
    med.submit(tb(0, 10, 0, 1), urgent=False)
    env.run(until=12 * 500)
    assert len(rec.outcomes) == 2
    env.run(until=(10 + B) * 500)
    # resolved at the latest B slots after the first pending lazy slot (the timer armed
    # for slot 2 fired at (2 + B) slots and found slot 10 ended)
    assert [o.slot for o in rec.outcomes] == [2, 5, 10]
    assert med.slot_events == 1  # one timer, no per-slot events


# ----------------------------------------------------------------- loss causes, built by hand
QUIET = {"fast_fading": False, "shadowing_std_db": 0.0, "cull_below_noise_db": 0.0}


def _one_slot(positions, tbs, channel=None, phy=None):
    env, med, rec, _ = build(channel={**QUIET, **(channel or {})}, phy=phy, positions=positions)
    for t in tbs:
        med.submit(t)
    env.run()
    out = rec.outcomes[0]
    cause = {(int(i), int(r)): CAUSES[c] for i, r, c in zip(out.tb_index, out.rx, out.cause,
                                                             strict=True)}
    G = med.gains.mean_gain_lin
    N = 10 ** (med.noise_subch_dbm / 10)
    return med, cause, G, N


def _p_sub(count: int) -> float:
    return 10 ** (23 / 10) / count  # mW per subchannel of a 23 dBm TB


def test_cause_propagation_wins_over_an_overlapping_transmission():
    # victim 0 -> radio 1 at 1500 m on subchannels 0-1 (MCS 20), and radio 2, 100 m from radio 1,
    # on the same subchannels: the victim fails on noise alone, so the overlap is not to blame
    med, cause, G, N = _one_slot([(0, 0), (1500, 0), (1400, 0)],
                                 [tb(0, 0, 0, 2, mcs=20), tb(2, 0, 0, 2)])
    assert _p_sub(2) * G[0, 1] / N < med.phy.threshold_lin(20, 2)  # fails alone (by hand)
    assert cause[(0, 1)] == "propagation"
    assert cause[(1, 1)] == "ok"


def test_cause_collision_co_channel_and_in_band():
    # co-channel: equal powers on the same subchannels, each decodes alone (SNR >> 2.5 dB)
    med, cause, G, N = _one_slot([(0, 0), (40, 0), (20, 0)], [tb(0, 0, 3, 2), tb(1, 0, 3, 2)])
    assert _p_sub(2) * G[0, 2] / N > med.phy.threshold_lin(11, 2)
    assert cause[(0, 2)] == cause[(1, 2)] == "collision"
    # in-band: victim 0 -> 1 at 300 m on subchannel 0, radio 2 five metres from radio 1 on the
    # adjacent subchannel 1: no co-channel overlap, the leakage alone breaks the victim
    ch = {"inband_emission": True}
    med, cause, G, N = _one_slot([(0, 0), (300, 0), (305, 0)], [tb(0, 0, 0, 1), tb(2, 0, 1, 1)],
                                 channel=ch)
    S, thr = _p_sub(1) * G[0, 1], med.phy.threshold_lin(11, 1)
    leak = med.phy.inband_leak_lin(1, 1, 4, 23.0)[0] * _p_sub(1) * G[2, 1]
    assert S / N >= thr > S / (N + leak)  # decodes alone, fails with the neighbour (by hand)
    assert cause[(0, 1)] == "collision"  # was "sinr" (no overlap) before the chain
    # without in-band emission the neighbour is harmless
    _, cause, _, _ = _one_slot([(0, 0), (300, 0), (305, 0)], [tb(0, 0, 0, 1), tb(2, 0, 1, 1)],
                               channel={"inband_emission": False})
    assert cause[(0, 1)] == "ok"


def test_cause_sci_only_when_the_pssch_would_survive_the_interference():
    # victim 0 on subchannels 0-3 (MCS 0), radio 1 on subchannel 0 only, both 20 m from
    # radio 2: on subchannel 0 (the PSCCH) SINR ~ (P/4) / P = -6 dB < -1 dB, the other three
    # are clean, so the mean-SINR PSSCH decodes; alone both would decode
    med, cause, G, N = _one_slot([(0, 0), (40, 0), (20, 0)], [tb(0, 0, 0, 4, mcs=0),
                                                             tb(1, 0, 0, 1)])
    s_sub, i_sub = _p_sub(4) * G[0, 2], _p_sub(1) * G[1, 2]
    sci_thr = 10 ** (med.phy.sci_threshold_db / 10)
    assert s_sub / (i_sub + N) < sci_thr <= s_sub / N  # PSCCH lost to the interferer only
    eff = (s_sub / (i_sub + N) + 3 * s_sub / N) / 4
    assert eff >= med.phy.threshold_lin(0, 4)  # PSSCH would survive it (mean ESM, by hand)
    assert cause[(0, 2)] == "sci"
    # the same with the PSSCH also failing (MCS 28 on subchannel 0 only, overlapped): collision
    med, cause, G, N = _one_slot([(0, 0), (40, 0), (20, 0)], [tb(0, 0, 0, 1, mcs=28),
                                                             tb(1, 0, 0, 1)])
    assert _p_sub(1) * G[0, 2] / N >= med.phy.threshold_lin(28, 1)
    assert cause[(0, 2)] == "collision"  # the old order said "sci"


def test_cause_precedence_half_duplex_then_range():
    # radio 1 transmits in the slot and is far beyond the sensitivity: half-duplex first
    _, cause, _, _ = _one_slot([(0, 0), (5000, 0)], [tb(0, 0, 0, 1), tb(1, 0, 5, 1)],
                               channel={"sensitivity_dbm": -60.0})
    assert cause[(0, 1)] == "half_duplex"
    _, cause, _, _ = _one_slot([(0, 0), (5000, 0), (10, 0)], [tb(0, 0, 0, 1), tb(2, 0, 0, 1)],
                               channel={"sensitivity_dbm": -60.0})
    assert cause[(0, 1)] == "out_of_range"  # beyond range beats the overlap


@settings(max_examples=150, deadline=None)
@given(slot=st.integers(0, 8), first=st.integers(-2, 12), count=st.integers(-1, 12),
       tx=st.integers(-2, 6), mcs=st.integers(-2, 30))
# the edges (cur = 3, K = 10, max MCS 28): valid ones, then one past each bound, a radio below
# the capacity never issued (3) and a removed one (1)
@example(slot=3, first=0, count=10, tx=2, mcs=0)
@example(slot=3, first=9, count=1, tx=0, mcs=28)
@example(slot=8, first=4, count=6, tx=2, mcs=28)
@example(slot=2, first=0, count=1, tx=0, mcs=0)
@example(slot=3, first=9, count=2, tx=0, mcs=0)
@example(slot=3, first=0, count=0, tx=0, mcs=0)
@example(slot=3, first=-1, count=2, tx=0, mcs=0)
@example(slot=3, first=0, count=1, tx=3, mcs=0)
@example(slot=3, first=0, count=1, tx=1, mcs=0)
@example(slot=3, first=0, count=1, tx=4, mcs=0)
@example(slot=3, first=0, count=1, tx=-1, mcs=0)
@example(slot=3, first=0, count=1, tx=2, mcs=29)
@example(slot=3, first=0, count=1, tx=2, mcs=-1)
def test_submit_rejects_what_the_separate_checks_reject(slot, first, count, tx, mcs) -> None:
    """:meth:`Medium.submit`'s one test accepts exactly the TBs its separate checks accept
    (slot not past, subchannels in 0..K, a present radio, MCS in range) and names the first
    failed one; radio 1 was removed, radio 3 never issued (capacity 4)."""
    env, med, _, _ = build(positions=[(0.0, 0.0), (60.0, 0.0), (90.0, 0.0)])
    med.remove_radio(1)
    env.run(until=3 * med.slot_us + 7)
    K, cur = med.phy.n_subch, 3
    assert (K, med.phy.max_mcs, med.registry.issued, med._cap) == (10, 28, 3, 4)  # @examples
    reasons = [slot < cur, count < 1 or first < 0 or first + count > K,
               tx not in (0, 2), not 0 <= mcs <= med.phy.max_mcs]
    words = ["(the past)", "subchannels", "not present", "MCS"]
    t = tb(tx, slot, first, count, mcs)
    if not any(reasons):
        with pytest.raises(AssertionError, match="disagree"):
            med._reject(t)  # no check fails: _reject does not invent a reason
        assert med.submit(t, urgent=False) == t.tb_id >= 0
        return
    with pytest.raises(ValueError, match=re.escape(words[reasons.index(True)])):
        med.submit(t)
    assert t.tb_id == -1 and not med.pending_slots()
