"""Slot physics kernels (radio/physics.py) against closed forms and a brute-force loop."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sgcp_des.radio import fading, fastmath, link_kernels, physics
from sgcp_des.radio.types import CAUSES

ROOT = Path(__file__).resolve().parents[2]


def test_named_functions_closed_forms() -> None:
    assert physics.received_power_mw(0.5, 2.0, 1e-9, 1.0) == 0.5 * (2.0 * 1e-9)
    assert physics.slot_power_mw(np.array([1.0]), 1) == 1.0
    x = np.array([1e-3, 1e-9, 2e-9, 5.0])
    assert physics.slot_power_mw(x, 4) == x[0] + ((x[1] + x[2]) + x[3])
    assert physics.sinr_subchannel(2.0, 3.0, 1.0) == 1.0  # 2 / (1 + 1)
    assert physics.sinr_subchannel(2.0, 1.999, 0.5) == 4.0  # negative interference clamped
    assert physics.esm_term(3.0, 2.0, False) == 3.0
    assert physics.esm_term(3.0, 2.0, True) == pytest.approx(math.exp(-1.5))
    assert physics.effective_sinr_lin(6.0, 3, 1.0, False) == 2.0
    beta = 1.7
    terms = sum(math.exp(-s / beta) for s in (1.0, 4.0))
    assert physics.effective_sinr_lin(terms, 2, beta, True) == pytest.approx(
        -beta * math.log(terms / 2))
    assert physics.effective_sinr_lin(0.0, 2, beta, True) == math.inf
    assert physics.pssch_rsrp_mw(240.0, 120) == 2.0


@pytest.mark.parametrize("hd,rng_,sci,dec,sci0,dec0,want", [
    # half-duplex and range come first, whatever the SINRs
    (True, False, False, False, False, False, "half_duplex"),
    (True, True, True, True, True, True, "half_duplex"),
    (False, False, True, True, True, True, "out_of_range"),
    (False, True, True, True, True, True, "ok"),
    # fails on noise alone (PSSCH, PSCCH, or both): propagation, even with interference too
    (False, True, True, False, True, False, "propagation"),
    (False, True, False, True, False, True, "propagation"),
    (False, True, False, False, False, False, "propagation"),
    # decodes alone, the PSSCH fails with the others (the old code said "sci" when the
    # PSCCH failed too): collision
    (False, True, True, False, True, True, "collision"),
    (False, True, False, False, True, True, "collision"),
    # decodes alone, the PSSCH would survive the interference, only the PSCCH is lost to it
    (False, True, False, True, True, True, "sci")])
def test_loss_cause_chain(hd, rng_, sci, dec, sci0, dec0, want) -> None:
    assert CAUSES[physics.loss_cause(hd, rng_, sci, dec, sci0, dec0)] == want


def fading_of(args, leakage_faded=False):
    """(TB, column, subchannel) fading gains of a block (``args`` with the profile tables in
    TB order) from :func:`fading.exp_gains` of its key, slots and node ids, drawn on every
    subchannel: kept on the TB's own subchannels ``f .. f+L-1``, and on another subchannel
    ``k`` the value of the own subchannel ``f + ((k - f) mod L)`` (the model: leakage with the
    fading of the TB's own subchannels, repeated with period L), or kept everywhere
    (``leakage_faded``: the model before, leakage with each subchannel's fading); ones
    without fast fading."""
    tb0, tx, ff, fkey, slots, node, alive, emis = (args[0], args[1], args[4], args[5], args[6],
                                                   args[7], args[10], args[15])
    first, count = args[16], args[17]
    f = np.ones((tx.size, alive.size, emis.shape[1]))
    if ff:
        for b in range(tb0.size - 1):
            for i in range(tb0[b], tb0[b + 1]):
                for c, r in enumerate(alive):
                    fading.exp_gains(fkey[0], fkey[1], slots[b], node[tx[i]], node[r], f[i, c])
                    if not leakage_faded:
                        drawn = f[i, c].copy()
                        f0, n = int(first[i]), int(count[i])
                        for k in range(emis.shape[1]):
                            if not f0 <= k < f0 + n:
                                f[i, c, k] = drawn[f0 + (k - f0) % n]  # Python's % is in [0, n)
    return f


def brute(args):
    """Per (TB, radio) loops straight from the equations of the medium's module doc."""
    (tb0, tx, _pid, _fad_row, ff, _key, _slots, _node, gain, dist, alive, _col, listening, dst,
     p_sub, emis, first, count, beta, thr, eesm, sens, cull, noise, sci_on, sci_thr, re,
     _keep) = args
    fad = fading_of(args)
    out = {}
    for b in range(tb0.size - 1):
        tbs = range(tb0[b], tb0[b + 1])
        txs = {int(tx[i]) for i in tbs}
        for c, r in enumerate(alive):
            def p(i, k, c=c, r=r):
                return fad[i, c, k] * p_sub[i] * gain[tx[i], r] * emis[i, k]

            def kept(i, r=r):
                return cull <= 0 or p_sub[i] * gain[tx[i], r] >= cull

            for i in tbs:
                own = range(first[i], first[i] + count[i])
                sinrs, alone, ssum, isum = [], [], 0.0, 0.0
                for k in own:
                    s = p(i, k)
                    interf = sum(p(j, k) for j in tbs if j != i and kept(j))
                    sinrs.append(s / (interf + noise))
                    alone.append(s / noise)
                    ssum += s
                    isum += interf + noise

                def esm(xs, i=i):
                    if eesm:
                        acc = sum(math.exp(-x / beta[i]) for x in xs) / len(xs)
                        return -beta[i] * math.log(acc) if acc > 0 else math.inf
                    return sum(xs) / len(xs)

                eff, eff0 = esm(sinrs), esm(alone)
                hd = int(r) in txs
                in_range = p_sub[i] * count[i] * gain[tx[i], r] >= sens
                sci_ok = (not sci_on) or sinrs[0] >= sci_thr
                sci0 = (not sci_on) or alone[0] >= sci_thr
                cause = physics.loss_cause(hd, in_range, sci_ok, eff >= thr[i], sci0,
                                           eff0 >= thr[i])
                ev = (listening[c] and r != tx[i]) if dst[i] == physics.DST_BROADCAST \
                    else r == dst[i]
                out[(i, int(r))] = (eff, cause, isum / count[i], ev, hd,
                                    ssum / (count[i] * re), in_range and not hd and sci_ok)
    return out


#: EWMA weight of the link estimates in these tests: not 1/2, with which the mean of two samples
#: is the same whichever comes first
LINK_WEIGHT = 0.3


def random_block(seed: int, cull: float, eesm: bool, ff: bool, dup: bool = False,
                 ibe: bool = True, cols: int = 7):
    """A random block of three slots of 1-3 TBs (``ibe``: with in-band emission leakage
    outside each TB's subchannels, else 0 there); ``dup``: the transmitters of a slot drawn
    with replacement from two radios (one of them, sometimes, not among the columns), so
    several TBs of one radio share a slot and its row of fading gains (``fad_row``: the rank
    among the slot's sorted distinct transmitters, as :func:`physics._tb_rows` makes it)."""
    rng = np.random.default_rng(seed)
    K, cap = 6, cols + 2
    alive = np.sort(rng.choice(cap, size=cols, replace=False)).astype(np.int64)
    col = np.full(cap, -1, dtype=np.int64)
    col[alive] = np.arange(alive.size)
    per = rng.integers(1, 4, size=3)
    tb0 = np.concatenate([[0], np.cumsum(per)]).astype(np.int64)
    n = int(tb0[-1])
    tx = np.concatenate([rng.choice(alive, size=k, replace=False) for k in per]).astype(np.int64)
    first = rng.integers(0, K - 1, size=n).astype(np.int64)
    count = np.minimum(rng.integers(1, 4, size=n), K - first).astype(np.int64)
    emis = rng.uniform(0, 1e-3, size=(n, K)) * ibe
    for i in range(n):
        emis[i, first[i]:first[i] + count[i]] = 1.0
    gain = 10 ** rng.uniform(-12, -7, size=(cap, cap))
    dist = rng.uniform(1, 500, size=(cap, cap))
    dst = np.where(rng.random(n) < 0.7, physics.DST_BROADCAST,
                   rng.choice(alive, size=n)).astype(np.int64)
    # the profile tables hold one row per TB, in reverse order (pid maps TB i to row n-1-i)
    pid = np.arange(n - 1, -1, -1, dtype=np.int64)
    fad_row = np.arange(n, dtype=np.int64) - np.repeat(tb0[:-1], per)  # distinct transmitters
    if dup:  # its own stream: the rest of the block is the one without ``dup``
        rng_d = np.random.default_rng([seed, 1])
        absent = np.setdiff1d(np.arange(cap), alive)
        for b, k in enumerate(per):
            a, z = tb0[b], tb0[b + 1]
            pool = rng_d.choice(alive, size=2, replace=False)
            if rng_d.random() < 0.3:
                pool[1] = rng_d.choice(absent)
            tx[a:z] = rng_d.choice(pool, size=k)
            if k > 1 and b == int(np.argmax(per > 1)):  # at least one slot repeats a radio
                tx[a + 1] = tx[a]
            fad_row[a:z] = np.searchsorted(np.unique(tx[a:z]), tx[a:z])
    slots = np.sort(rng.choice(10**6, size=per.size, replace=False)).astype(np.int64)
    node = rng.choice(10**5, size=cap, replace=False).astype(np.int64)
    fkey = rng.integers(0, 2**32, size=2).astype(np.uint64)
    return (tb0, tx, pid, fad_row, ff, fkey, slots, node, gain, dist, alive, col,
            rng.random(alive.size) < 0.8, dst, np.full(n, 40.0), emis[::-1].copy(),
            first[::-1].copy(), count[::-1].copy(), rng.uniform(1, 3, n),
            10 ** rng.uniform(-0.5, 1.0, n), eesm, 1e-10, cull, 1e-11, True, 0.8, 120, True)


def per_tb(args):
    """The block's arguments with the profile tables in TB order (pid the identity)."""
    a = list(args)
    pid = a[2]
    for j in (14, 15, 16, 17, 18, 19):
        a[j] = a[j][pid]
    a[2] = np.arange(pid.size, dtype=np.int64)
    return tuple(a)


def initial_links(args):
    """Link estimates (last SINR dB, EWMA mW; flat cap-square) as earlier blocks left them:
    most links measured already (so the block updates existing estimates), some not (NaN:
    the block's first sample starts them); a function of the block's node ids."""
    cap = args[8].shape[0]
    rng = np.random.default_rng(int(args[7].sum()))
    sinr = rng.uniform(-5.0, 25.0, cap * cap)
    inn = 10 ** rng.uniform(-12.0, -9.0, cap * cap)
    none = rng.random(cap * cap) < 0.25
    sinr[none] = np.nan
    inn[none] = np.nan
    return sinr, inn


def resolve(args, parallel=False):
    """Run :func:`physics.resolve_block` on fresh outputs and :func:`initial_links`; returns
    the outputs, the pair count, the largest distance and the links."""
    tb0, alive, emis = args[0], args[10], args[15]
    out = physics.block_outputs(tb0.size - 1, args[1].size, alive.size, emis.shape[1], True)
    cap = args[8].shape[0]
    links = initial_links(args)
    q, dmax = physics.resolve_block(*args, *out, *links, cap, LINK_WEIGHT, parallel, 2)
    return out, int(q), float(dmax), links


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), cull=st.sampled_from([0.0, 1e-9]), eesm=st.booleans(),
       ff=st.booleans(), dup=st.booleans())
@example(seed=7, cull=0.0, eesm=False, ff=True, dup=True)
def test_resolve_block_matches_brute_force(seed, cull, eesm, ff, dup) -> None:
    args = random_block(seed, cull, eesm, ff, dup)
    (total, rssi, rsrp, sci_loc, pint, pflt, pcode, bounds), q, dmax, links = resolve(args)
    pi, local, pr, rx = pint[0, :q], pint[1, :q], pint[2, :q], pint[3, :q]
    sinr_db, inn, dist = pflt[0, :q], pflt[1, :q], pflt[2, :q]
    cause, delivered = pcode[0, :q], pcode[1, :q]
    args = per_tb(args)
    ref = brute(args)
    alive, tx, dist_all = args[10], args[1], args[9]
    assert np.array_equal(rx, alive[pr])
    assert np.array_equal(delivered, cause == physics.OK)
    assert np.array_equal(bounds, np.searchsorted(pi, args[0]))
    assert np.array_equal(local, pi - args[0][np.searchsorted(args[0], pi, side="right") - 1])
    assert dmax == (dist.max() if q else -np.inf)
    # the link estimates take every pair but the half-duplex ones, the newest last; the
    # others keep what earlier blocks left
    cap = args[8].shape[0]
    want_sinr = initial_links(args)[0]
    for j in range(q):
        if cause[j] != physics.HALF_DUPLEX:
            want_sinr[int(tx[pi[j]]) * cap + int(rx[j])] = sinr_db[j]
    np.testing.assert_array_equal(links[0], want_sinr)
    # ... bit for bit, with the EWMA of the interference, what one pass over the pairs in pair
    # order (the separate update the kernel made before it fused it) gives from the same
    # estimates
    ref_links = initial_links(args)
    link_kernels.update_links(pi, pr, tx, alive, sinr_db, inn, cause, physics.HALF_DUPLEX, cap,
                              *ref_links, LINK_WEIGHT)
    for a, b in zip(links, ref_links, strict=True):
        np.testing.assert_array_equal(a, b)
    want = [(i, c) for (i, r), v in sorted(ref.items()) if v[3]
            for c in [int(np.flatnonzero(alive == r)[0])]]
    assert sorted(zip(pi.tolist(), pr.tolist(), strict=True)) == sorted(want)
    for j in range(q):
        i, r = int(pi[j]), int(alive[pr[j]])
        eff, c_ref, inn_ref, _, _, _, _ = ref[(i, r)]
        assert sinr_db[j] == pytest.approx(10 * math.log10(eff), rel=1e-9, abs=1e-9)
        assert cause[j] == c_ref or abs(eff / args[19][i] - 1) < 1e-12  # threshold tie
        assert inn[j] == pytest.approx(inn_ref, rel=1e-9)
        assert dist[j] == dist_all[tx[i], r]
    for (i, r), v in ref.items():
        c = int(np.flatnonzero(alive == r)[0])
        if v[4]:
            assert np.isnan(rsrp[i, c]) and not sci_loc[i, c]
        else:
            assert rsrp[i, c] == pytest.approx(10 * math.log10(v[5]), rel=1e-9)
            assert sci_loc[i, c] == v[6]
    # S-RSSI: every TB on the subchannel plus noise, NaN where the radio transmits
    fad, gain, emis, p_sub, tb0 = fading_of(args), args[8], args[15], args[14], args[0]
    for b in range(tb0.size - 1):
        txs = set(tx[tb0[b]:tb0[b + 1]].tolist())
        for c, r in enumerate(alive):
            for k in range(emis.shape[1]):
                t = sum(fad[i, c, k] * p_sub[i] * gain[tx[i], r]
                        * emis[i, k] for i in range(tb0[b], tb0[b + 1]))
                assert total[b, c, k] == pytest.approx(t, rel=1e-12)
                if int(r) in txs:
                    assert np.isnan(rssi[b, c, k])
                else:
                    assert rssi[b, c, k] == pytest.approx(t + args[23], rel=1e-6)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), cull=st.sampled_from([0.0, 1e-9]), eesm=st.booleans(),
       dup=st.booleans())
def test_parallel_kernel_gives_the_serial_results_bit_for_bit(seed, cull, eesm, dup) -> None:
    """Columns on numba's threads: every output identical to the one-thread pass."""
    args = random_block(seed, cull, eesm, True, dup)
    ser, q_s, d_s, links_s = resolve(args, False)
    par, q_p, d_p, links_p = resolve(args, True)
    assert (q_s, d_s) == (q_p, d_p)
    for j, (a, b) in enumerate(zip(ser, par, strict=True)):
        if j in (4, 5, 6):  # the pair arrays: their first q entries
            a, b = a[:, :q_s], b[:, :q_s]
        np.testing.assert_array_equal(a, b)
    for a, b in zip(links_s, links_p, strict=True):
        np.testing.assert_array_equal(a, b)


_THREADS_RUN = """
import json
from tests.perf.test_reference_hashes import CASES, run_hashes
import sgcp_des.radio.medium as medium
medium.PARALLEL_MIN_PAIRS = 1  # every block on the parallel kernel
path, sets = CASES["highway-eesm-inband"]
print(json.dumps(run_hashes(path, sets), sort_keys=True))
"""


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="needs the JIT")
def test_tables_do_not_depend_on_the_number_of_threads() -> None:
    """A run whose every block takes the parallel kernel gives the same tables on one
    thread and on two (NUMBA_NUM_THREADS), and the reference ones of the serial kernel."""
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        res = subprocess.run([sys.executable, "-c", _THREADS_RUN], capture_output=True,
                             text=True, env=env, cwd=ROOT, check=True)
        out.append(res.stdout.strip().splitlines()[-1])
    assert out[0] == out[1]
    ref = json.loads((ROOT / "tests" / "perf" / "reference_hashes.json").read_text())
    assert json.loads(out[0]) == ref["highway-eesm-inband"]


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), cull=st.sampled_from([0.0, 1e-9]))
def test_rsrp_of_undecoded_scis_is_left_out_for_the_sensing_database(seed, cull) -> None:
    """Without ``keep_total`` (a SensingDatabase, which reads the RSRP of decoded SCIs only)
    the RSRP is NaN where the SCI was not decoded and the full value where it was; every
    other output is unchanged."""
    args = random_block(seed, cull, False, True)
    full, q, dmax, links = resolve(args)
    lean_args = args[:-1] + (False,)
    tb0, alive, emis = args[0], args[10], args[15]
    out = physics.block_outputs(tb0.size - 1, args[1].size, alive.size, emis.shape[1], False)
    cap = args[8].shape[0]
    links2 = initial_links(args)
    q2, dmax2 = physics.resolve_block(*lean_args, *out, *links2, cap, LINK_WEIGHT, False, 2)
    assert (int(q2), float(dmax2)) == (q, dmax)
    sci = full[3]
    np.testing.assert_array_equal(out[3], sci)
    np.testing.assert_array_equal(out[2][sci], full[2][sci])
    assert np.isnan(out[2][~sci]).all()
    np.testing.assert_array_equal(out[1], full[1])
    for j in (4, 5, 6):
        np.testing.assert_array_equal(out[j][:, :q], full[j][:, :q])
    for a, b in zip(links, links2, strict=True):
        np.testing.assert_array_equal(a, b)


# ----------------------------------------------- bit for bit against a plain-Python evaluation
def _chain(xs):
    """:func:`physics.slot_power_mw`'s order: ``x_0 + (x_1 + ... + x_n)``, left to right."""
    if len(xs) == 1:
        return xs[0]
    s = xs[1]
    for x in xs[2:]:
        s += x
    return xs[0] + s


def _db(x):
    return float(fastmath.lin_to_db(float(x)))


def brute_bits(args, weight, links0, leakage_faded=False):
    """Every output of :func:`physics.resolve_block` from the named equations, one (slot,
    column, subchannel) and one (TB, column) at a time in plain Python floats, in the
    documented expression order (products ``(F (p G)) E``, totals ``x_0 + (x_1 + ...)``, sums
    over a TB's subchannels ascending); ``args`` with the profile tables in TB order, the
    link estimates updated from (copies of) ``links0``; the fading of :func:`fading_of`."""
    (tb0, tx, _pid, _fr, _ff, _key, _slots, _node, gain, dist, alive, _col, listening, dst,
     p_sub, emis, first, count, beta, thr, eesm, sens, cull, noise, sci_on, sci_thr, re,
     keep_total) = args
    fad = fading_of(args, leakage_faded)
    n, m, K = tx.size, alive.size, emis.shape[1]
    B = tb0.size - 1
    total = np.zeros((B, m, K))
    rssi = np.zeros((B, m, K), dtype=np.float32)
    rsrp = np.zeros((n, m))
    sci = np.zeros((n, m), dtype=np.bool_)
    pairs = []
    culling = cull > 0.0

    def esm(x, i):
        return math.exp(-x / beta[i]) if eesm else x

    def eff_of(acc, i):
        a = acc / count[i]
        if eesm:
            return math.inf if a <= 0.0 else -beta[i] * math.log(a)
        return a

    for b in range(B):
        tbs = list(range(tb0[b], tb0[b + 1]))
        txs = {int(tx[i]) for i in tbs}
        for c, r in enumerate(alive.tolist()):
            hd = r in txs
            prx = {i: [float(fad[i, c, k]) * (float(p_sub[i]) * float(gain[tx[i], r]))
                       * float(emis[i, k]) for k in range(K)] for i in tbs}
            keep = {i: (not culling) or float(p_sub[i]) * float(gain[tx[i], r]) >= cull
                    for i in tbs}
            tot_c = []
            for k in range(K):
                t = _chain([prx[i][k] for i in tbs])
                tot_c.append(_chain([prx[i][k] if keep[i] else 0.0 for i in tbs])
                             if culling else t)
                total[b, c, k] = t
                rssi[b, c, k] = np.nan if hd else np.float32(t) + np.float32(noise)
            for j, i in enumerate(tbs):
                L, f0 = int(count[i]), int(first[i])
                s_sum = t_sum = t_alone = i_sum = 0.0
                sci_ok = sci0 = True
                for k in range(f0, f0 + L):
                    s = prx[i][k]
                    interf = tot_c[k] - (s if keep[i] else 0.0)
                    interf = (0.0 if interf < 0.0 else interf) + noise
                    s_sum += s
                    t_sum += esm(s / interf, i)
                    t_alone += esm(s / noise, i)
                    i_sum += interf
                    if k == f0 and sci_on:
                        sci_ok, sci0 = s / interf >= sci_thr, s / noise >= sci_thr
                in_range = (float(p_sub[i]) * L) * float(gain[tx[i], r]) >= sens
                dec = in_range and not hd and sci_ok
                sci[i, c] = dec
                rsrp[i, c] = _db(s_sum / (L * re)) if dec or (keep_total and not hd) \
                    else np.nan
                ev = (listening[c] and r != tx[i]) if dst[i] == physics.DST_BROADCAST \
                    else r == dst[i]
                if ev:
                    eff, eff0 = eff_of(t_sum, i), eff_of(t_alone, i)
                    cause = physics.loss_cause(hd, in_range, sci_ok, eff >= thr[i], sci0,
                                               eff0 >= thr[i])
                    pairs.append(((i, c), (i, j, c, r), (_db(eff), i_sum / L,
                                                         float(dist[tx[i], r])),
                                  (cause, cause == physics.OK)))
    pairs.sort(key=lambda p: p[0])
    cap = gain.shape[0]
    links = (links0[0].copy(), links0[1].copy())
    for _, (i, _j, _c, r), (sdb, inn, _d), (cause, _ok) in pairs:
        if cause != physics.HALF_DUPLEX:
            li = int(tx[i]) * cap + r
            links[0][li] = sdb
            cur = links[1][li]
            links[1][li] = inn if np.isnan(cur) else weight * inn + (1.0 - weight) * cur
    pint = np.array([p[1] for p in pairs], dtype=np.int64).reshape(-1, 4).T
    pflt = np.array([p[2] for p in pairs]).reshape(-1, 3).T
    pcode = np.array([p[3] for p in pairs], dtype=np.int8).reshape(-1, 2).T
    return total, rssi, rsrp, sci, pint, pflt, pcode, links


def same_bits(a, b) -> bool:
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), cull=st.sampled_from([0.0, 1e-9]), eesm=st.booleans(),
       ff=st.booleans(), keep_total=st.booleans(), wide=st.booleans(),
       parallel=st.booleans(), dup=st.booleans(), all_listen=st.booleans())
@example(seed=7, cull=0.0, eesm=False, ff=True, keep_total=True, wide=False, parallel=False,
         dup=True, all_listen=False)
@example(seed=11, cull=1e-9, eesm=True, ff=True, keep_total=False, wide=True, parallel=True,
         dup=True, all_listen=False)
@example(seed=7, cull=1e-9, eesm=False, ff=True, keep_total=False, wide=False, parallel=True,
         dup=True, all_listen=True)
@example(seed=3, cull=0.0, eesm=False, ff=True, keep_total=True, wide=False, parallel=False,
         dup=False, all_listen=True)
def test_kernel_is_the_named_equations_bit_for_bit(seed, cull, eesm, ff, keep_total, wide,
                                                   parallel, dup, all_listen) -> None:
    """Every output element of the compiled kernel (serial or on threads) has the bits of a
    plain-Python evaluation of the equations in their documented order, with and without
    fast fading, culling, EESM and ``keep_total``, on blocks whose slots may straddle a
    2^32-slot boundary of the fading counter (``wide``), with distinct transmitters in a
    slot or (``dup``) several TBs of one radio (sharing its fading row; a link measured more
    than once in a slot, in TB order), links measured in earlier blocks or not; with every
    column listening (``all_listen``, 515 columns: broadcasts without EESM take the kernel's
    run-wise pair stores, the sender's column before, inside or after a thread's column
    range, or absent)."""
    # all_listen: wide enough that both column ranges of the threaded kernel take that path
    cols = 2 * physics.RUN_MIN_COLUMNS + 3 if all_listen else 7
    a = list(random_block(seed, cull, eesm, ff, dup, cols=cols))
    a[27] = keep_total
    if all_listen:
        a[12] = np.ones_like(a[12])
    if wide:
        a[6] = a[6] + (2**32 - 500_000)
    args = tuple(a)
    out, q, dmax, links = resolve(args, parallel)
    total, rssi, rsrp, sci, pint, pflt, pcode, bounds = out
    ref = brute_bits(per_tb(args), LINK_WEIGHT, initial_links(args))
    assert q == ref[4].shape[1]
    if keep_total:  # else not written
        assert same_bits(total, ref[0])
    for got, want in ((rssi, ref[1]), (rsrp, ref[2]), (sci, ref[3]), (pint[:, :q], ref[4]),
                      (pflt[:, :q], ref[5]), (pcode[:, :q], ref[6]), (links[0], ref[7][0]),
                      (links[1], ref[7][1])):
        assert same_bits(got, want)
    assert dmax == (ref[5][2].max() if q else -np.inf)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), cull=st.sampled_from([0.0, 1e-9]), eesm=st.booleans(),
       keep_total=st.booleans(), parallel=st.booleans(), dup=st.booleans())
@example(seed=7, cull=0.0, eesm=False, keep_total=True, parallel=False, dup=True)
def test_without_inband_emission_the_kernel_is_the_every_subchannel_model(
        seed, cull, eesm, keep_total, parallel, dup) -> None:
    """Without in-band emission (no leakage: 0 outside a TB's subchannels) every output has
    the bits of the plain-Python evaluation that draws the fading of every subchannel and
    multiplies each subchannel's power by it (the model before leakage took the mean gain):
    the draws the kernel skips only ever multiplied a zero. With leakage the two models
    differ (the check that the comparison can fail)."""
    a = list(random_block(seed, cull, eesm, True, dup, ibe=False))
    a[27] = keep_total
    args = tuple(a)
    out, q, _dmax, links = resolve(args, parallel)
    ref = brute_bits(per_tb(args), LINK_WEIGHT, initial_links(args), leakage_faded=True)
    assert q == ref[4].shape[1]
    if keep_total:
        assert same_bits(out[0], ref[0])
    for got, want in ((out[1], ref[1]), (out[2], ref[2]), (out[3], ref[3]),
                      (out[4][:, :q], ref[4]), (out[5][:, :q], ref[5]),
                      (out[6][:, :q], ref[6]), (links[0], ref[7][0]), (links[1], ref[7][1])):
        assert same_bits(got, want)
    a = list(random_block(seed, cull, eesm, True, dup, ibe=True))
    a[27] = True
    args = tuple(a)
    out = resolve(args, parallel)[0]
    old = brute_bits(per_tb(args), LINK_WEIGHT, initial_links(args), leakage_faded=True)
    new = brute_bits(per_tb(args), LINK_WEIGHT, initial_links(args))
    assert same_bits(out[0], new[0]) and not same_bits(out[0], old[0])


@pytest.mark.parametrize("f0,L", [(0, 1), (3, 1), (2, 3), (4, 2), (7, 3), (0, 10), (9, 1)])
def test_own_subchannel_wraps_into_the_tbs_subchannels(f0, L) -> None:
    """The leakage of a TB on ``f0 .. f0+L-1`` onto subchannel ``k`` takes the fading of
    ``f0 + ((k - f0) mod L)``: itself in-band, periodic with period L, always one of the TB's
    subchannels, also below ``f0`` (a negative ``k - f0``)."""
    got = [int(physics.own_subchannel(k, f0, L)) for k in range(10)]
    for k in range(10):
        assert f0 <= got[k] < f0 + L
        if f0 <= k < f0 + L:
            assert got[k] == k
        if k + L < 10:
            assert got[k + L] == got[k]


def test_own_subchannel_hand_values() -> None:
    # TB on 3..4: subchannel 0 is 3 below f0, odd, so 4; 1 -> 3; 2 -> 4; 5 -> 3; 6 -> 4
    assert [int(physics.own_subchannel(k, 3, 2)) for k in (0, 1, 2, 5, 6)] == [4, 3, 4, 3, 4]
    # TB on 7..9: 0 -> 7 + (-7 mod 3) = 7 + 2 = 9
    assert int(physics.own_subchannel(0, 7, 3)) == 9
