"""Every channel knob of issue 7 item 4 changes what it should and nothing else.

Each test builds the same world twice with one knob flipped (same seed) and checks that the
affected quantity moves as the model says while the tables the knob must not touch stay
identical: fast fading, WINNER+ B1 effective antenna height, shadowing standard deviation and
decorrelation distance, antenna gains, the sensitivity floor, total power vs fixed PSD, in-band
emission, highway wrap-around, and statistics from the warm-up on.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import simpy

from sgcp_des.config import ChannelConfig, PhyConfig, Scenario, SimConfig, scenario_from_dict
from sgcp_des.radio.channel import GainModel, pathloss_winner_b1, winner_b1_breakpoint_m
from sgcp_des.radio.medium import Medium
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.slot_interfaces import PerSlotSensing
from sgcp_des.radio.types import BROADCAST, CAUSES, TB, Packet
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks


class Keep:
    def __init__(self) -> None:
        self.out = []

    def on_slot(self, out) -> None:
        self.out.append(out)


def world(channel=None, phy=None, sim=None, positions=((0, 0), (80, 0), (300, 0), (900, 0)),
          seed=3, wrap=None):
    sc = Scenario(channel=replace(ChannelConfig(), **(channel or {})),
                  phy=replace(PhyConfig(), **(phy or {})), sim=replace(SimConfig(), **(sim or {})))
    env = simpy.Environment()
    rng = RngStreams(seed)
    g = GainModel(sc.channel, rng, capacity=8, wrap_length_m=wrap)
    keep = Keep()
    sinks = TraceSinks("full")
    med = Medium(env, sc, Phy(sc.phy), g, rng, sinks, listener=keep)
    for i, xy in enumerate(positions):
        med.add_radio(10 + i, xy, 1.5)
    return env, med, keep, sinks


def beacon_slots(env, med, slots=40, tx=0, count=2):
    p = Packet(1, "beacon", 10 + tx, BROADCAST, 300, 0, 10**12)
    for s in range(slots):
        med.submit(TB(tx, s, 0, count, 11, 300, p))
    env.run()


def pair_sinr(keep, rx):
    return np.array([o.sinr_db[o.rx == rx][0] for o in keep.out])


# ---------------------------------------------------------------- fast fading
def test_fast_fading_switch():
    on = world()
    off = world(channel={"fast_fading": False})
    for env, med, _, _ in (on, off):
        beacon_slots(env, med, slots=400, count=1)
    s_on, s_off = pair_sinr(on[2], 2), pair_sinr(off[2], 2)
    med = off[1]
    snr = (10 ** (23 / 10) * med.gains.mean_gain_lin[0, 2]) / 10 ** (med.noise_subch_dbm / 10)
    assert np.allclose(s_off, 10 * np.log10(snr), atol=1e-12)  # no fading: the mean, always
    lin = 10 ** (s_on / 10) / snr  # with fading: |h|^2 ~ Exp(1) around the same mean
    assert lin.std() > 0.5 and abs(lin.mean() - 1) < 4 / math.sqrt(lin.size)
    # the slow channel is untouched (separate RNG stream)
    assert np.array_equal(on[1].gains.mean_gain_db, off[1].gains.mean_gain_db)


# ---------------------------------------------------------------- WINNER+ B1 heights
def test_winner_effective_height_moves_only_the_breakpoint_window():
    d = np.array([5.0, 15.0, 60.0, 150.0, 400.0])
    eff = pathloss_winner_b1(d, 5.9, 1.5, 1.5, effective_height=True)
    act = pathloss_winner_b1(d, 5.9, 1.5, 1.5, effective_height=False)
    bp_eff = float(winner_b1_breakpoint_m(5.9, 1.5, 1.5, True))  # ~19.7 m
    bp_act = float(winner_b1_breakpoint_m(5.9, 1.5, 1.5, False))  # ~177 m
    assert bp_eff < 20 < 170 < bp_act
    below = d < bp_eff
    assert np.array_equal(eff[below], act[below])  # below both breakpoints: one formula
    window = (d >= bp_eff) & (d < bp_act)
    assert np.all(eff[window] > act[window] + 3.0)  # the 40 log10 branch starts earlier
    # through the gain cache: only the mean gains change, distances and shadowing do not
    pos = [(0, 0), (10, 0), (60, 0), (400, 0)]
    a = world(channel={"pathloss": "winner-b1"}, positions=pos)[1].gains
    b = world(channel={"pathloss": "winner-b1", "winner_effective_height": False},
              positions=pos)[1].gains
    assert np.array_equal(a.shadowing_db, b.shadowing_db)
    assert np.array_equal(a.distance_m, b.distance_m, equal_nan=True)
    assert a.mean_gain_db[0, 1] == b.mean_gain_db[0, 1]  # 10 m: below both breakpoints
    assert a.mean_gain_db[0, 2] < b.mean_gain_db[0, 2] - 3.0  # 60 m: in the window


# ---------------------------------------------------------------- shadowing
def test_shadowing_std_scales_the_same_draws_and_nothing_else():
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 500, size=(40, 2))
    g = {s: world(channel={"shadowing_std_db": s}, positions=pos)[1].gains for s in (0.0, 4.0,
                                                                                        8.0)}
    iu = np.triu_indices(40, 1)
    assert np.all(g[0.0].shadowing_db == 0.0)
    pl0 = -g[0.0].mean_gain_db[:40, :40][iu]  # = path loss exactly
    for s in (4.0, 8.0):
        sh = g[s].shadowing_db[:40, :40][iu]
        assert np.allclose(-g[s].mean_gain_db[:40, :40][iu], pl0 + sh, atol=1e-9)
        assert np.allclose(sh, g[4.0].shadowing_db[:40, :40][iu] * s / 4.0, atol=1e-12)
        # sample std within a chi-square 99.9 % band (780 pairs)
        n = sh.size
        assert abs(sh.std() / s - 1) < 3.3 / math.sqrt(2 * n)
        assert np.array_equal(g[s].distance_m, g[0.0].distance_m, equal_nan=True)


@pytest.mark.parametrize("d_corr", [10.0, 50.0])
def test_shadowing_decorrelation_distance(d_corr):
    n = 60
    rng = np.random.default_rng(2)
    pos = np.column_stack([np.arange(n) * 30.0, rng.uniform(0, 5, n)])
    _, med, _, _ = world(channel={"shadowing_std_db": 4.0, "shadowing_decorr_m": d_corr},
                         positions=pos)
    g = med.gains
    iu = np.triu_indices(n, 1)
    before = g.shadowing_db[:n, :n][iu].copy()
    med.update_positions(np.arange(n), pos + np.array([5.0, 0.0]))  # every radio moves 5 m
    after = g.shadowing_db[:n, :n][iu]
    a = math.exp(-10.0 / d_corr)  # both endpoints moved: d_move = 10 m
    r = np.corrcoef(before, after)[0, 1]
    se = (1 - a * a) / math.sqrt(before.size)  # std error of a correlation coefficient
    assert abs(r - a) < 4 * se + 0.01
    # the initial shadowing does not depend on the decorrelation distance
    other = world(channel={"shadowing_std_db": 4.0, "shadowing_decorr_m": 3 * d_corr},
                  positions=pos)[1].gains
    assert np.array_equal(other.shadowing_db[:n, :n][iu], before)


# ---------------------------------------------------------------- antenna gains
def test_antenna_gains_shift_every_mean_gain_exactly():
    a = world()[1].gains
    b = world(channel={"antenna_gain_tx_db": 3.0, "antenna_gain_rx_db": 2.0})[1].gains
    m = np.isfinite(a.mean_gain_db)
    assert np.allclose(b.mean_gain_db[m] - a.mean_gain_db[m], 5.0, atol=1e-12)
    assert np.array_equal(a.shadowing_db, b.shadowing_db)
    assert np.array_equal(np.isfinite(a.mean_gain_db), np.isfinite(b.mean_gain_db))


# ---------------------------------------------------------------- sensitivity floor
def test_sensitivity_floor_marks_only_far_pairs_out_of_range():
    base = world()
    floor = world(channel={"sensitivity_dbm": -85.0})
    for env, med, _, _ in (base, floor):
        beacon_slots(env, med, slots=30)
    g = floor[1].gains.mean_gain_db
    p_rx = 23.0 + g[0]  # mean received TB power at each radio, dBm
    for ob, of in zip(base[2].out, floor[2].out, strict=True):
        assert np.array_equal(ob.sinr_db, of.sinr_db)  # the physics is the same
        for r, cb, cf in zip(of.rx, ob.cause, of.cause, strict=True):
            if p_rx[r] < -85.0:
                assert CAUSES[cf] == "out_of_range"
            else:
                assert cf == cb
    assert (p_rx[3] < -85.0) and (p_rx[1] > -85.0)  # the knob bit on radio 3 only


# ---------------------------------------------------------------- power total or PSD
def test_power_total_vs_fixed_psd():
    tot = world()[1]
    psd = world(channel={"power_mode": "psd", "tx_psd_dbm_per_mhz": 13.0})[1]
    bw = tot.phy.subch_bw_hz / 1e6
    for L in range(1, 11):
        assert tot.tb_power_dbm(L) == 23.0
        assert psd.tb_power_dbm(L) == pytest.approx(13.0 + 10 * math.log10(L * bw))
    # the PSD mode keeps the power per subchannel, hence the SINR, independent of L
    sinr = {}
    for mode, L in (("total", 1), ("total", 4), ("psd", 1), ("psd", 4)):
        env, med, keep, _ = world(channel={"power_mode": mode, "fast_fading": False})
        beacon_slots(env, med, slots=1, count=L)
        sinr[(mode, L)] = float(pair_sinr(keep, 1)[0])
    assert sinr[("psd", 1)] == pytest.approx(sinr[("psd", 4)], abs=1e-9)
    assert sinr[("total", 1)] - sinr[("total", 4)] == pytest.approx(10 * math.log10(4), abs=1e-9)
    assert tot.gains.mean_gain_db[0, 1] == psd.gains.mean_gain_db[0, 1]


# ---------------------------------------------------------------- in-band emission
def test_inband_emission_only_adds_power_outside_the_allocation():
    class Sense:
        def __init__(self):
            self.rssi = []

        def record(self, slot, tbs, rsrp, sci_ok, rssi):
            self.rssi.append(rssi.copy())

    res = {}
    for inband in (True, False):
        env, med, keep, _ = world(channel={"inband_emission": inband, "fast_fading": False})
        sense = Sense()
        med.sensing = PerSlotSensing(sense)
        beacon_slots(env, med, slots=1, count=2)
        res[inband] = (keep.out[0].sinr_db.copy(), sense.rssi[0][1])
    assert np.array_equal(res[True][0], res[False][0])  # a lone TB: same SINR
    on, off = res[True][1], res[False][1]
    assert np.array_equal(on[:2], off[:2])  # its own subchannels: same power
    assert np.all(on[2:] > off[2:])  # elsewhere: the leakage above the noise floor


# ---------------------------------------------------------------- wrap-around
def test_highway_wraparound_knob_reaches_the_gain_model():
    from sgcp_des.sim import Simulation

    sims = {}
    for wrap in (True, False):
        sc = scenario_from_dict({"sim": {"method": "beacons", "duration_s": 0.1},
                                 "mobility": {"kind": "highway", "road_length_m": 1000.0,
                                              "density_per_km": 10.0, "wraparound": wrap},
                                 "traffic": {"beacon_senders": "all"}})
        sims[wrap] = Simulation(sc)
    assert sims[True].sidelink.gains.wrap_length_m == 1000.0
    assert sims[False].sidelink.gains.wrap_length_m is None
    for s in sims.values():
        s.close()
    # in the gain model: ends of the road are close with wrap-around, 980 m apart without
    pos = [(10.0, 0.0), (990.0, 0.0), (500.0, 0.0)]
    a = world(positions=pos, wrap=1000.0)[1].gains
    b = world(positions=pos)[1].gains
    assert a.distance_m[0, 1] == pytest.approx(20.0) and b.distance_m[0, 1] == 980.0
    assert a.mean_gain_db[0, 1] > b.mean_gain_db[0, 1] + 30.0
    assert a.distance_m[0, 2] == b.distance_m[0, 2]  # pairs that do not wrap: unchanged
    assert a.mean_gain_db[0, 2] == b.mean_gain_db[0, 2]


# ---------------------------------------------------------------- warm-up
def test_statistics_from_warmup_drop_only_early_rows():
    full = world()
    warm = world(sim={"warmup_s": 0.01})  # 10 ms = 20 slots
    for env, med, _, _ in (full, warm):
        beacon_slots(env, med, slots=40)
    for a, b in zip(full[2].out, warm[2].out, strict=True):  # the radio is identical
        assert np.array_equal(a.sinr_db, b.sinr_db) and np.array_equal(a.cause, b.cause)
    for name in ("transmissions", "receptions"):
        fa, fb = full[3][name].frame(), warm[3][name].frame()
        end = (fa.slot + 1) * 500
        kept = fa[end >= 10_000].reset_index(drop=True)
        assert len(kept) < len(fa) and len(fb) == len(kept)
        for c in fa.columns:
            assert fb[c].astype(str).tolist() == kept[c].astype(str).tolist()
