"""A lone link (no co-channel transmission) under in-band emission: delivery vs closed forms.

Transmitter A sends one-subchannel TBs on subchannel 0 to a receiver at distance d_A (no
shadowing). Alone, A's TB is decoded when ``P G_A F_A / N >= gamma`` (``gamma`` the larger of
the MCS and the SCI threshold: with one subchannel both are judged on the same SINR), so

    P[deliver] = exp(-gamma N / (P G_A)).

With a second transmitter B on subchannel ``k_B != 0`` (no co-channel overlap), B's TS 38.101-1
in-band emission leaks ``l P G_B F_B`` into subchannel 0 at the receiver (``l`` the leakage of
B's allocation there, :meth:`~sgcp_des.radio.phy.Phy.inband_leak_lin`; ``F_B ~ Exp(1)`` B's
fading: the model receives a TB's leakage with the fading of its own subchannels, here B's one
subchannel ``k_B``, an Exp(1) independent of ``F_A``), so

    P[deliver] = exp(-gamma N / (P G_A)) / (1 + gamma l G_B / G_A).

Every slot is an independent Bernoulli trial; the binomial 99.9 % interval applies. The lone
case also pins that the in-band knob changes nothing for a TB alone in its slot.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import simpy
from scipy.stats import norm

from sgcp_des.config import ChannelConfig, MacConfig, Scenario
from sgcp_des.radio.channel import GainModel
from sgcp_des.radio.medium import Medium
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.types import BROADCAST, CAUSES, TB, Packet
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks

SLOTS = 6000
MCS = 11


class Collect:
    def __init__(self) -> None:
        self.ok: list[bool] = []
        self.cause: list[int] = []

    def on_slot(self, out) -> None:
        for i, ok, c in zip(out.tb_index, out.delivered, out.cause, strict=True):
            if out.tbs[int(i)].tx == 0:
                self.ok.append(bool(ok))
                self.cause.append(int(c))


def deliveries(inband: bool, x_rx: float, x_b: float | None, k_b: int, seed: int):
    sc = Scenario(channel=replace(ChannelConfig(), shadowing_std_db=0.0,
                                  cull_below_noise_db=0.0, inband_emission=inband),
                  mac=replace(MacConfig(), resolve_batch_slots=64))
    env = simpy.Environment()
    rng = RngStreams(seed)
    phy = Phy(sc.phy)
    gains = GainModel(sc.channel, rng, capacity=4)
    col = Collect()
    med = Medium(env, sc, phy, gains, rng, TraceSinks("summary"), listener=col)
    a = med.add_radio(1, (0.0, 0.0), 1.5)
    r = med.add_radio(3, (x_rx, 0.0), 1.5)
    b = med.add_radio(2, (x_b, 0.0), 1.5) if x_b is not None else None
    if b is not None:
        med.set_listening(b, False)
    pkt = Packet(1, "beacon", 1, BROADCAST, 30, 0, 10**12)
    for s in range(SLOTS):
        med.submit(TB(a, s, 0, 1, MCS, 30, pkt), urgent=False)
        if b is not None:
            med.submit(TB(b, s, k_b, 1, MCS, 30, pkt), urgent=False)
    env.run()
    med.flush()
    gamma = max(float(phy.threshold_lin(MCS, 1)), 10 ** (phy.sci_threshold_db / 10))
    p_mw = 10 ** (med.tb_power_dbm(1) / 10)
    n_mw = 10 ** (med.noise_subch_dbm / 10)
    g = gains.mean_gain_lin
    want = math.exp(-gamma * n_mw / (p_mw * g[a, r]))
    if b is not None and inband:
        leak = float(phy.inband_leak_lin(k_b, 1, int(phy.qm_table[MCS]), med.tb_power_dbm(1))[0])
        want /= 1.0 + gamma * leak * g[b, r] / g[a, r]
    return np.asarray(col.ok), np.asarray(col.cause), want


def within(ok: np.ndarray, want: float) -> bool:
    z = norm.ppf(0.9995)
    half = z * math.sqrt(want * (1 - want) / ok.size) + 1.0 / ok.size
    return abs(ok.mean() - want) <= half


@pytest.mark.parametrize("inband", [False, True])
def test_lone_link_matches_the_noise_only_closed_form(inband):
    ok, cause, want = deliveries(inband, 900.0, None, 0, seed=21)
    assert ok.size == SLOTS and within(ok, want), (ok.mean(), want)
    assert {CAUSES[c] for c in cause[~ok]} <= {"propagation"}


@pytest.mark.parametrize("x_rx,x_b,k_b", [(400.0, 405.0, 1), (300.0, 310.0, 2),
                                          (400.0, 420.0, 5)])
def test_adjacent_leakage_matches_the_closed_form_with_a_fading_interferer(x_rx, x_b, k_b):
    ok, cause, want = deliveries(True, x_rx, x_b, k_b, seed=22)
    assert ok.size == SLOTS and within(ok, want), (ok.mean(), want)
    # the leakage costs PRR against the lone link: a loss a noise-only closed form misses
    _, _, lone = deliveries(True, x_rx, None, 0, seed=22)
    assert want < lone - 5 * math.sqrt(lone * (1 - lone) / SLOTS)
    assert {CAUSES[c] for c in cause[~ok]} <= {"propagation", "collision"}
