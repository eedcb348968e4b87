"""Counter-based fading (radio/fading.py): Philox4x32-10 against its published known answers
and a plain-integer transcription, the Exp(1) law of the gains, and their independence of how
the medium groups slots and radios."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import simpy
from scipy import stats

from sgcp_des.config import ChannelConfig, PhyConfig, Scenario, SimConfig
from sgcp_des.radio import fading
from sgcp_des.radio.channel import GainModel
from sgcp_des.radio.medium import Medium
from sgcp_des.radio.phy import Phy
from sgcp_des.radio.types import BROADCAST, TB, Packet
from sgcp_des.rng import RngStreams
from sgcp_des.trace import TraceSinks

U = np.uint64

#: Random123's known-answer vectors of philox4x32 with 10 rounds (counter, key, result), as
#: published with the generator by its authors (file ``kat_vectors`` of Random123 1.14)
KAT = [((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
       ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
       ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
        (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1))]


def philox_ref(ctr, key):
    """Philox4x32-10 in Python integers, straight from Salmon et al. (SC'11), Sec. 4: the
    S-box ``(L, R) -> (hi(M R) ^ k ^ L', lo(M R))`` on the pairs (c1, c0) and (c3, c2) with the
    word permutation of Philox-4, Weyl key schedule."""
    c = list(ctr)
    k0, k1 = key
    for _ in range(10):
        p0 = 0xD2511F53 * c[0]
        p1 = 0xCD9E8D57 * c[2]
        c = [(p1 >> 32) ^ c[1] ^ k0, p1 & 0xFFFFFFFF, (p0 >> 32) ^ c[3] ^ k1, p0 & 0xFFFFFFFF]
        k0 = (k0 + 0x9E3779B9) & 0xFFFFFFFF
        k1 = (k1 + 0xBB67AE85) & 0xFFFFFFFF
    return tuple(c)


@pytest.mark.parametrize("ctr,key,want", KAT)
def test_philox_known_answers(ctr, key, want) -> None:
    got = fading.philox4x32(*(U(x) for x in ctr), *(U(x) for x in key))
    assert tuple(int(x) for x in got) == want
    assert philox_ref(ctr, key) == want


def test_philox_lanes_match_the_reference() -> None:
    """The SIMD lane pass gives the scalar function's words for arbitrary counters."""
    rng = np.random.default_rng(3)
    L = 37
    c0, c1 = (int(x) for x in rng.integers(0, 2**32, 2))
    C2 = rng.integers(0, 2**32, L).astype(np.uint32)
    C3 = rng.integers(0, 2**32, L).astype(np.uint32)
    key = tuple(int(x) for x in rng.integers(0, 2**32, 2))
    O = np.zeros((4, L), dtype=np.uint32)
    fading._philox_lanes(U(c0), U(c1), C2, C3, U(key[0]), U(key[1]), O, 0, L)
    for q in range(L):
        assert tuple(int(x) for x in O[:, q]) == philox_ref((c0, c1, int(C2[q]), int(C3[q])),
                                                            key)


def test_column_pass_equals_the_link_function() -> None:
    """:func:`exp_gains_to` (all receivers at once) gives :func:`exp_gains` per link, the
    ziggurat's rare paths included (about 2 % of the words take them)."""
    k0, k1 = U(0x1234567), U(0x89ABCDEF)
    rx = np.arange(300, dtype=np.int64) * 13 + 5
    K = 10
    out = np.empty((K, rx.size))  # (subchannels, receivers)
    C2, C3, O, rej = fading.lane_scratch(rx.size, K)
    slot = (1 << 33) + 77  # a slot index beyond 32 bits
    fading.lane_counters(rx, slot, K, C2, C3)
    fading.exp_gains_to(k0, k1, slot, 42, rx, out, C2, C3, O, rej, np.ones(K, dtype=np.bool_))
    ref = np.empty(K)
    for c in range(rx.size):
        fading.exp_gains(k0, k1, slot, 42, rx[c], ref)
        assert np.array_equal(out[:, c], ref)
    # the counter's slot word is the slot modulo 2^32 with its high part elsewhere
    fading.exp_gains(k0, k1, 77, 42, rx[0], ref)
    assert not np.array_equal(out[:, 0], ref)


def test_philox_lanes_of_a_range_leave_the_other_lanes() -> None:
    """Lanes ``q0 .. q1-1`` only: the reference's words there, the other lanes untouched."""
    rng = np.random.default_rng(4)
    L = 29
    C2 = rng.integers(0, 2**32, L).astype(np.uint32)
    C3 = rng.integers(0, 2**32, L).astype(np.uint32)
    O = np.full((4, L), 7, dtype=np.uint32)
    fading._philox_lanes(U(5), U(6), C2, C3, U(8), U(9), O, 11, 23)
    for q in range(L):
        want = philox_ref((5, 6, int(C2[q]), int(C3[q])), (8, 9)) if 11 <= q < 23 \
            else (7, 7, 7, 7)
        assert tuple(int(x) for x in O[:, q]) == want


@pytest.mark.parametrize("need", [
    [2, 3], [3, 4], [0], [9], [1, 2, 3, 4, 5, 6], [0, 9], [2, 7, 8], list(range(10)), []])
def test_masked_column_pass_gives_the_link_function_on_the_needed_subchannels(need) -> None:
    """With a mask, :func:`exp_gains_to` computes only the needed subchannels (each one the
    value :func:`exp_gains`, the reference, gives, rare paths included), leaves the other rows
    of ``out`` as they were, and computes the Philox words only of the groups of four that
    hold a needed subchannel (the other lanes of ``O`` untouched)."""
    k0, k1 = U(0x2468ACE), U(0x13579BDF)
    rx = np.arange(300, dtype=np.int64) * 11 + 3
    K = 10
    mask = np.zeros(K, dtype=np.bool_)
    mask[need] = True
    out = np.full((K, rx.size), np.nan)
    C2, C3, O, rej = fading.lane_scratch(rx.size, K)
    O[:] = 0xDEADBEEF
    slot = 5_000_123
    fading.lane_counters(rx, slot, K, C2, C3)
    fading.exp_gains_to(k0, k1, slot, 42, rx, out, C2, C3, O, rej, mask)
    ref = np.empty(K)
    for c in range(rx.size):
        fading.exp_gains(k0, k1, slot, 42, rx[c], ref)
        assert np.array_equal(out[mask, c], ref[mask])
        assert np.isnan(out[~mask, c]).all()
    groups = {k // 4 for k in need}
    for g in range((K + 3) // 4):
        lanes = O[:, g * rx.size:(g + 1) * rx.size]
        assert (lanes == 0xDEADBEEF).all() != (g in groups)


def gains_sample(n_links: int, K: int = 10, seed: int = 11) -> np.ndarray:
    key = fading.run_key(RngStreams(seed).seed_sequence("fading"))
    out = np.empty((n_links, K))
    for q in range(n_links):
        fading.exp_gains(key[0], key[1], 1000 + q // 50, q % 50, 50 + q % 7, out[q])
    return out


def test_gains_are_exponential() -> None:
    """Mean 1, the Exp(1) law (Kolmogorov-Smirnov), the tail beyond the ziggurat's base strip,
    and no correlation across subchannels, at a fixed key (deterministic: not flaky)."""
    x = gains_sample(20_000)
    v = x.ravel()
    assert abs(v.mean() - 1.0) < 4.5 / np.sqrt(v.size)  # 4.5 standard errors
    assert abs(v.var() - 1.0) < 0.02
    assert stats.kstest(v, "expon").pvalue > 1e-3
    tail = np.count_nonzero(v > 8.0)  # beyond R = 7.697: the tail branch
    want = v.size * np.exp(-8.0)
    assert abs(tail - want) < 5 * np.sqrt(want)
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 0.03
    assert abs(np.corrcoef(x[:-1, 3], x[1:, 3])[0, 1]) < 0.03


def test_key_follows_the_seed() -> None:
    a = fading.run_key(RngStreams(5).seed_sequence("fading"))
    assert a == fading.run_key(RngStreams(5).seed_sequence("fading"))
    assert a != fading.run_key(RngStreams(6).seed_sequence("fading"))
    assert all(isinstance(w, np.uint64) and int(w) < 2**32 for w in a)


# ------------------------------------------------------------------ independence in the medium
def medium(batch_slots: int, extra: bool) -> tuple[simpy.Environment, Medium, list]:
    # no shadowing: its draws follow the order radios come in, the fading must not
    sc = Scenario(channel=replace(ChannelConfig(), shadowing_std_db=0.0), phy=PhyConfig(),
                  sim=SimConfig())
    sc = replace(sc, mac=replace(sc.mac, resolve_batch_slots=batch_slots))
    env = simpy.Environment()
    rng = RngStreams(9)
    g = GainModel(sc.channel, rng, capacity=4)
    sensed: list = []

    class Sink:
        def record_batch(self, slots, tbs, si, alive, rsrp, sci_ok, rssi, rssi_linear=True,
                         fields=None):
            for i, t in enumerate(tbs):
                for c, r in enumerate(alive.tolist()):
                    v = float(rsrp[i, c])  # NaN at the transmitter
                    sensed.append((int(slots[si[i]]), t.tb_id, int(med.node_of(r)),
                                   -1e300 if np.isnan(v) else v))

    med = Medium(env, sc, Phy(sc.phy), g, rng, TraceSinks("summary"), sensing=Sink())
    # the extra radio comes first: every other radio gets another index and column
    for n in ([99] if extra else []) + [10, 11, 12, 13]:
        med.add_radio(n, (30.0 * (n - 10), 5.0), 1.5)
    return env, med, sensed


def run_slots(batch_slots: int, urgent: bool, extra: bool) -> list:
    env, med, sensed = medium(batch_slots, extra)
    plan = [(s, tx, first) for s in range(12) for tx, first in ((s % 4, 0), ((s + 1) % 4, 3))]
    for s, tx, first in plan:
        pkt = Packet(s, "beacon", 0, BROADCAST, 300, 0, 10**9)
        med.submit(TB(med.radio_of(10 + tx), s, first, 2, 11, 300, pkt), urgent=urgent)
    env.run(until=20_000)
    med.flush()
    # RSRP is the TB's own received power: it depends on its link's fading only
    return sorted(x for x in sensed if x[2] != 99)


def test_fading_does_not_depend_on_blocks_or_other_radios() -> None:
    """The same TBs resolved slot by slot, in lazy blocks of several slots, or with one more
    radio present (which shifts the kernel's columns) sense the same RSRP at every radio."""
    ref = run_slots(0, True, False)
    assert len(ref) > 0
    assert run_slots(8, False, False) == ref
    assert run_slots(0, True, True) == ref


# ------------------------------------------------------- a plain-Python reference of the gains
def exp1_ref(key, slot, tx, rx, k) -> tuple[float, int]:
    """Exp(1) gain of subchannel ``k`` of the link ``tx -> rx`` in ``slot`` straight from the
    module doc (the counter ``(s mod 2^32, tx, rx, k div 4 + 2^16 (s div 2^32))``, Marsaglia
    and Tsang's REXP with redraws from ``g = 256 a + k``), in Python integers and floats;
    and the number of redraw attempts it took (0: the fast path)."""
    c0, c1, c2, hi = slot % 2**32, tx % 2**32, rx % 2**32, (slot >> 32) << 16
    w = philox_ref((c0, c1, c2, hi + k // 4), key)[k % 4]
    ke, we, fe = fading._KE, fading._WE, fading._FE
    if (w >> 8) < ke[w & 255]:
        return (w >> 8) * float(we[w & 255]), 0
    a = 0
    while True:
        a += 1
        r0, r1, _, _ = philox_ref((c0, c1, c2, hi | (a << 8) | k), key)
        u = (r0 + 0.5) * 2.0**-32
        iz = w & 255
        if iz == 0:
            return fading._ZIG_R - math.log(u), a
        x = (w >> 8) * float(we[iz])
        if fe[iz] + u * (fe[iz - 1] - fe[iz]) < math.exp(-x):
            return x, a
        w = r1
        if (w >> 8) < ke[w & 255]:
            return (w >> 8) * float(we[w & 255]), a


def test_second_redraw_rare_path_against_the_reference() -> None:
    """Words that need two or more redraws (about 1 in 5000) exist among these links at this
    fixed key, and :func:`exp_gains_to` and :func:`exp_gains` give the reference's values
    there bit for bit (as at the words of the fast path and of one redraw)."""
    key = (0x0BADF00D, 0x5EED1234)
    k0, k1 = U(key[0]), U(key[1])
    slot, tx, K = 123_456, 77, 10
    rx = np.arange(4000, dtype=np.int64) * 7 + 3
    out = np.empty((K, rx.size))
    C2, C3, O, rej = fading.lane_scratch(rx.size, K)
    fading.lane_counters(rx, slot, K, C2, C3)
    fading.exp_gains_to(k0, k1, slot, tx, rx, out, C2, C3, O, rej, np.ones(K, dtype=np.bool_))
    # the first words of every link, from the SIMD lanes (checked against the reference above)
    first = {(int(c), k): int(O[k % 4, (k // 4) * rx.size + c]) for c in range(rx.size)
             for k in range(K)}
    attempts = {1: 0, 2: 0}
    one = np.empty(K)
    for (c, k), w in first.items():
        if (w >> 8) < fading._KE[w & 255]:
            continue
        x, a = exp1_ref(key, slot, tx, int(rx[c]), k)
        attempts[min(a, 2)] += 1
        assert out[k, c] == x
        fading.exp_gains(k0, k1, slot, tx, rx[c], one)
        assert one[k] == x
    assert attempts[2] >= 1  # the second-level rare path ran
    assert attempts[1] > 100
    for c in range(0, rx.size, 397):  # and the fast path
        for k in range(K):
            assert out[k, c] == exp1_ref(key, slot, tx, int(rx[c]), k)[0]


@pytest.mark.parametrize("slot", [2**32 - 2, 2**32 - 1, 2**32, 2**32 + 1, 3 * 2**32 + 5])
def test_gains_across_the_32_bit_slot_boundary(slot) -> None:
    """Just below and above a 2^32-slot boundary the gains are the documented counter's
    ``(s mod 2^32, tx, rx, k div 4 + 2^16 (s div 2^32))``: the reference gives them, and
    a slot and the one 2^32 later differ."""
    key = (0x01234567, 0x89ABCDEF)
    rx = np.array([5, 2**31 + 9, 2**32 - 1], dtype=np.int64)
    K = 10
    out = np.empty((K, rx.size))
    C2, C3, O, rej = fading.lane_scratch(rx.size, K)
    fading.lane_counters(rx, slot, K, C2, C3)
    every = np.ones(K, dtype=np.bool_)
    fading.exp_gains_to(U(key[0]), U(key[1]), slot, 42, rx, out, C2, C3, O, rej, every)
    other = np.empty((K, rx.size))  # the slot 2^32 away, through the kernel as well
    fading.lane_counters(rx, slot ^ 2**32, K, C2, C3)
    fading.exp_gains_to(U(key[0]), U(key[1]), slot ^ 2**32, 42, rx, other, C2, C3, O, rej,
                        every)
    for c, r in enumerate(rx.tolist()):
        want = [exp1_ref(key, slot, 42, r, k)[0] for k in range(K)]
        assert out[:, c].tolist() == want
        assert other[:, c].tolist() == [exp1_ref(key, slot ^ 2**32, 42, r, k)[0]
                                        for k in range(K)]
        assert other[:, c].tolist() != want
