"""Slot physics of the sidelink medium as pure, compiled functions (no SimPy, no state).

One named function per equation of :mod:`~sgcp_des.radio.medium` (symbols there):

* :func:`received_power_mw` -- ``P_irk = F_irk (p_i G_ir) E_ik``, mW;
* :func:`slot_power_mw` -- total power of a slot on one subchannel at one radio;
* :func:`sinr_subchannel` -- ``S / (max(I_total - S, 0) + N)`` (linear);
* :func:`esm_term` and :func:`effective_sinr_lin` -- the effective SINR over a TB's
  subchannels (linear mean, or EESM ``-beta ln(mean exp(-SINR / beta))``);
* :func:`loss_cause` -- one cause per (TB, receiver), a counterfactual chain (half-duplex,
  out of range, propagation, collision, SCI lost);
* :func:`pssch_rsrp_mw` -- PSSCH-RSRP per resource element (linear, mW).

:func:`resolve_block` fuses them over every (TB, radio, subchannel) of a block of slots in one
compiled pass (numba, ``cache=True``); a slot of a few TBs costs microseconds instead of the
hundred numpy calls of an array formulation. It writes into arrays the caller allocates
(:func:`block_outputs`), so a call returns no new arrays. The pass is split into named steps
(the transmitters of each slot, the position of every evaluated pair from prefix counts, the
per-column powers, outcomes and pairs of :func:`_columns`, the link estimates); a large block
can run its columns on numba's threads, one contiguous range per thread, with results that do
not depend on the thread count (nothing is summed across columns, no pair counter is shared).
With ``NUMBA_DISABLE_JIT=1`` the same code runs as plain Python (slow, for debugging).

The Rayleigh fading gains are computed inside the pass, per slot for each of its distinct
transmitters at the columns of the range (:func:`_slot_fading`), from the counter-based
generator of :mod:`~sgcp_des.radio.fading`: a pure function of the run's key, the slot and the
two node ids, so neither the blocks, nor the set of present radios, nor the threads change
them, and no (rows, radios, subchannels) array of draws goes through memory.

The floating-point operations are done in the order the earlier numpy formulation did them
(products ``(F (p G)) E``; slot totals ``x_0 + (x_1 + ... + x_n)``; sums over a TB's
subchannels in ascending order), so results are bit-identical to it; the logarithms (dB) call
the same C library function numpy calls on a CPU without AVX-512 (checked on this project's
machine: ``tests/unit/test_physics.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import fading
from .link_kernels import update_links
from .types import CAUSES

OK, HALF_DUPLEX, OUT_OF_RANGE, PROPAGATION, COLLISION, SCI = (
    CAUSES.index(c) for c in ("ok", "half_duplex", "out_of_range", "propagation", "collision",
                              "sci"))

#: ``dst`` code of a broadcast TB in :func:`resolve_block`
DST_BROADCAST = -2


@njit(cache=True)
def received_power_mw(fade: float, p_sub_mw: float, gain_lin: float, emission: float) -> float:
    """Received power on one subchannel, mW: ``F (p_sub G) E`` with ``F`` the fading power
    gain, ``p_sub`` the transmit power per occupied subchannel (mW), ``G`` the mean gain
    (linear) and ``E`` the emission profile on the subchannel (1 in band, leakage outside)."""
    return fade * (p_sub_mw * gain_lin) * emission


@njit(cache=True)
def slot_power_mw(powers: np.ndarray, n: int) -> float:
    """Sum of ``powers[0 .. n-1]`` (mW) in the order ``x_0 + (x_1 + ... + x_{n-1})``."""
    if n == 1:
        return powers[0]
    s = powers[1]
    for j in range(2, n):
        s += powers[j]
    return powers[0] + s


@njit(cache=True)
def sinr_subchannel(signal_mw: float, total_mw: float, noise_mw: float) -> float:
    """Linear SINR of a wanted signal within a subchannel's total received power:
    ``S / (max(P_total - S, 0) + N)`` (the clamp absorbs rounding of the difference)."""
    interf = total_mw - signal_mw
    if interf < 0.0:
        interf = 0.0
    return signal_mw / (interf + noise_mw)


@njit(cache=True)
def esm_term(sinr_lin: float, beta: float, eesm: bool) -> float:
    """Per-subchannel term of the effective-SINR mapping: the SINR itself (linear mean) or
    ``exp(-SINR / beta)`` (EESM)."""
    if eesm:
        return np.exp(-sinr_lin / beta)
    return sinr_lin


@njit(cache=True)
def effective_sinr_lin(term_sum: float, count: int, beta: float, eesm: bool) -> float:
    """Effective SINR (linear) from the sum of :func:`esm_term` over ``count`` subchannels:
    the mean, or ``-beta ln(mean)`` (EESM)."""
    acc = term_sum / count
    if eesm:
        return np.inf if acc <= 0.0 else -beta * np.log(acc)
    return acc


@njit(cache=True)
def loss_cause(half_duplex: bool, in_range: bool, sci_ok: bool, decoded: bool,
               sci_alone_ok: bool, decoded_alone: bool) -> int:
    """Index into :data:`~sgcp_des.radio.types.CAUSES` of a (TB, receiver) outcome.

    ``sci_ok`` / ``decoded``: the PSCCH / PSSCH pass their thresholds under the slot's actual
    interference; ``sci_alone_ok`` / ``decoded_alone``: they would with no other transmission
    in the slot (noise only). The first that applies:

    1. ``half_duplex`` -- the receiver transmits in the slot;
    2. ``out_of_range`` -- mean received power below the sensitivity;
    3. ``ok`` -- SCI and TB decoded;
    4. ``propagation`` -- it would fail even with no other transmission in the slot (path
       loss, shadowing, fading: PSCCH or PSSCH below threshold on noise alone);
    5. ``collision`` -- the PSSCH fails under the slot's other transmissions (co-channel on
       its subchannels or in-band emission from adjacent ones) and would decode without them;
    6. ``sci`` -- the PSSCH would have been decoded even under that interference; only the
       PSCCH was lost to it.
    """
    if half_duplex:
        return HALF_DUPLEX
    if not in_range:
        return OUT_OF_RANGE
    if sci_ok and decoded:
        return OK
    if not (sci_alone_ok and decoded_alone):
        return PROPAGATION
    if not decoded:
        return COLLISION
    return SCI


@njit(cache=True)
def pssch_rsrp_mw(signal_sum_mw: float, n_re: int) -> float:
    """PSSCH-RSRP (TS 38.215: mean power per resource element), mW, from the received power
    summed over the TB's subchannels and its number of resource elements per symbol."""
    return signal_sum_mw / n_re


@njit(cache=True)
def _transmitters(tb0, tx, col_of, m):
    """(B, m) flags: column c transmits in slot b of the block (half-duplex)."""
    B = tb0.size - 1
    is_tx_b = np.zeros((B, m), dtype=np.bool_)
    for b in range(B):
        for i in range(tb0[b], tb0[b + 1]):
            c = col_of[tx[i]]
            if c >= 0:
                is_tx_b[b, c] = True
    return is_tx_b


@njit(cache=True)
def block_rows(tb0, f, pid_lut):
    """Per TB of a block (``f`` rows: transmitter, first subchannel, count, MCS): the row of
    its transmitter among the distinct transmitters of its slot (the TBs of one radio in a
    slot share its channel, so they share a row of fading gains: in the order the TBs come
    when they all differ, else in ascending radio order), its slot's position b and its
    profile id from ``pid_lut[first, count, mcs]`` (-1: not yet known); and the number of
    unknown profiles."""
    tx = f[0]
    n = tx.size
    rows = np.empty(n, dtype=np.int64)
    si = np.empty(n, dtype=np.int64)
    pid = np.empty(n, dtype=np.int64)
    unknown = 0
    for i in range(n):
        pid[i] = pid_lut[f[1, i], f[2, i], f[3, i]]
        unknown += pid[i] < 0
    for b in range(tb0.size - 1):
        a, z = tb0[b], tb0[b + 1]
        si[a:z] = b
        distinct = True
        for i in range(a + 1, z):
            for j in range(a, i):
                if tx[j] == tx[i]:
                    distinct = False
        if distinct:
            for i in range(a, z):
                rows[i] = i - a
            continue
        u = np.unique(tx[a:z])
        for i in range(a, z):
            rows[i] = np.searchsorted(u, tx[i])
    return rows, si, pid, unknown


@njit(cache=True)
def _pair_offsets(tb0, tx, dst, col_of, listening, lcum, bounds):
    """Offset of every TB's first evaluated pair (n+1,; TB-major, columns ascending:
    broadcasts at every listening column but the sender's, unicast TBs at their
    destination's column only) and of every slot's first pair in ``bounds`` (B+1,)."""
    n = tx.size
    m = listening.size
    off = np.empty(n + 1, dtype=np.int64)
    q = 0
    for i in range(n):
        off[i] = q
        d = dst[i]
        if d == DST_BROADCAST:
            ct = col_of[tx[i]]
            q += lcum[m] - (1 if ct >= 0 and listening[ct] else 0)
        elif d >= 0 and col_of[d] >= 0:
            q += 1
    off[n] = q
    for b in range(tb0.size):
        bounds[b] = off[tb0[b]]
    return off


@njit(cache=True, inline="always")
def _pair_slot(i, c, r, tx_i, dst_i, col_of, listening, lcum, off):
    """Position of the pair (TB i, column c, radio r) among the evaluated pairs, -1 if it is
    not evaluated (its rank among the TB's evaluated columns needs no counter, so column
    ranges can run on different threads)."""
    if dst_i == DST_BROADCAST:
        if not listening[c] or r == tx_i:
            return -1
        ct = col_of[tx_i]
        return off[i] + lcum[c] - (1 if 0 <= ct < c and listening[ct] else 0)
    return off[i] if r == dst_i else -1


@njit(cache=True)
def _columns(c0, c1, tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist, alive,
             col_of, is_tx_b, listening, lcum, off, dst, p_sub, emis, first, count, beta, thr,
             eesm, sens_mw, cull_mw, noise_mw, sci_on, sci_thr, re_per_subch, keep_total, total,
             rssi, rsrp, sci_loc, pint, pflt, pcode):
    """Every slot of the block at columns ``c0 .. c1-1``: received powers, slot totals
    (:func:`slot_power_mw`), S-RSSI, sensing values and the outcome of each evaluated pair.
    Writes only these columns of the outputs (and their pairs), so column ranges can run in
    parallel with the same results. (One loop body, no call per column or TB: a call passing
    the arrays costs more than the work.) The fading gains of each slot's transmitters at these
    columns are computed first (:func:`_slot_fading`)."""
    K = emis.shape[1]
    nt_max = 1
    for b in range(tb0.size - 1):
        nt_max = max(nt_max, tb0[b + 1] - tb0[b])
    prx = np.empty((nt_max, K))
    keep = np.empty(nt_max, dtype=np.bool_)
    tot_c = np.empty(K)
    noise32 = np.float32(noise_mw)
    culling = cull_mw > 0.0
    fad = np.ones((nt_max if fast_fading else 0, c1 - c0, K))
    rx_nodes = np.empty(c1 - c0, dtype=np.int64)
    for c in range(c0, c1):
        rx_nodes[c - c0] = node[alive[c]]
    C2, C3, O, rej = fading.lane_scratch(c1 - c0, K)
    hi = -1
    for b in range(tb0.size - 1):  # slots outer: ``fad`` holds the current slot's gains only
        a = tb0[b]
        nt = tb0[b + 1] - a
        if fast_fading:
            if slots[b] >> 32 != hi:
                hi = slots[b] >> 32
                fading.lane_counters(rx_nodes, slots[b], K, C2, C3)
            _slot_fading(a, nt, tx, fad_row, node, fkey, slots[b], rx_nodes, fad, C2, C3, O,
                         rej)
        for c in range(c0, c1):
            r = alive[c]
            for j in range(nt):
                i = a + j
                p = pid[i]
                pg = p_sub[p] * gain[tx[i], r]
                keep[j] = (pg >= cull_mw) if culling else True
                fr = fad_row[i]
                for k in range(K):
                    f = fad[fr, c - c0, k] if fast_fading else 1.0
                    prx[j, k] = f * pg * emis[p, k]  # received_power_mw
            hd = is_tx_b[b, c]
            for k in range(K):
                # slot_power_mw over every TB and over the kept ones: x_0 + (x_1 + ...)
                t = prx[0, k]
                tc = t if keep[0] else 0.0
                if nt > 1:
                    s = prx[1, k]
                    sc = s if keep[1] else 0.0
                    for j in range(2, nt):
                        x = prx[j, k]
                        s += x
                        sc += x if keep[j] else 0.0
                    t = t + s
                    tc = tc + sc
                if keep_total:
                    total[b, c, k] = t
                rssi[b, c, k] = np.nan if hd else np.float32(t) + noise32
                tot_c[k] = tc if culling else t
            for j in range(nt):
                i = a + j
                p = pid[i]
                L = count[p]
                s_sum, t_sum, t_alone, i_sum, sci_ok, sci_alone = _tb_sums(
                    prx, j, tot_c, keep[j], first[p], L, noise_mw, beta[p], eesm, sci_on,
                    sci_thr)
                in_range = (p_sub[p] * L) * gain[tx[i], r] >= sens_mw
                decoded_sci = in_range and not hd and sci_ok
                sci_loc[i, c] = decoded_sci
                # the sensing database reads the RSRP of decoded SCIs only (keep_total: a
                # per-slot recorder, which gets every one)
                rsrp[i, c] = 10.0 * np.log10(pssch_rsrp_mw(s_sum, L * re_per_subch)) \
                    if decoded_sci or (keep_total and not hd) else np.nan
                q = _pair_slot(i, c, r, tx[i], dst[i], col_of, listening, lcum, off)
                if q < 0:
                    continue
                eff = effective_sinr_lin(t_sum, L, beta[p], eesm)
                eff0 = effective_sinr_lin(t_alone, L, beta[p], eesm)
                cause = loss_cause(hd, in_range, sci_ok, eff >= thr[p], sci_alone,
                                   eff0 >= thr[p])
                pint[0, q] = i
                pint[1, q] = j
                pint[2, q] = c
                pint[3, q] = r
                pflt[0, q] = 10.0 * np.log10(eff)
                pflt[1, q] = i_sum / L
                pflt[2, q] = dist[tx[i], r]
                pcode[0, q] = cause
                pcode[1, q] = cause == OK


@njit(cache=True)
def _slot_fading(a, nt, tx, fad_row, node, fkey, slot, rx_nodes, fad, C2, C3, O, rej):
    """Fading power gains of the slot's transmitters (TBs ``a .. a+nt-1``, one row per
    distinct transmitter, ``fad_row``) at the receivers ``rx_nodes`` into ``fad[row]``
    (:func:`~sgcp_des.radio.fading.exp_gains_to`: a function of the run's key, the slot and
    the two node ids)."""
    have = np.zeros(nt, dtype=np.bool_)
    for j in range(nt):
        fr = fad_row[a + j]
        if not have[fr]:
            have[fr] = True
            fading.exp_gains_to(fkey[0], fkey[1], slot, node[tx[a + j]], rx_nodes, fad[fr],
                                C2, C3, O, rej)


@njit(cache=True, inline="always")
def _tb_sums(prx, j, tot_c, kept, f0, L, noise_mw, beta, eesm, sci_on, sci_thr):
    """Sums over a TB's subchannels ``f0 .. f0+L-1`` at one radio: received power,
    :func:`esm_term` under the slot's interference and alone (noise only), interference plus
    noise; and whether its SCI (first subchannel) passes, under interference and alone.
    ``prx[j]`` the TB's received power per subchannel (mW), ``tot_c`` the slot total
    (culled interferers left out), ``kept`` whether the TB itself counts in that total."""
    s_sum = 0.0
    t_sum = 0.0
    t_alone = 0.0
    i_sum = 0.0
    sci_ok = True
    sci_alone = True
    for k in range(f0, f0 + L):
        s = prx[j, k]
        interf = tot_c[k] - (s if kept else 0.0)
        if interf < 0.0:
            interf = 0.0
        interf += noise_mw
        x = s / interf
        x0 = s / noise_mw
        s_sum += s
        t_sum += esm_term(x, beta, eesm)
        t_alone += esm_term(x0, beta, eesm)
        i_sum += interf
        if k == f0 and sci_on:
            sci_ok = x >= sci_thr
            sci_alone = x0 >= sci_thr
    return s_sum, t_sum, t_alone, i_sum, sci_ok, sci_alone


@njit(cache=True, parallel=True)
def _columns_parallel(parts, tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist,
                      alive, col_of, is_tx_b, listening, lcum, off, dst, p_sub, emis, first, count,
                      beta, thr, eesm, sens_mw, cull_mw, noise_mw, sci_on, sci_thr,
                      re_per_subch, keep_total, total, rssi, rsrp, sci_loc, pint, pflt, pcode):
    """:func:`_columns` over every column in ``parts`` contiguous ranges spread over numba's
    threads (no shared accumulator: the results do not depend on the number of threads)."""
    m = alive.size
    for part in prange(parts):
        _columns(part * m // parts, (part + 1) * m // parts, tb0, tx, pid, fad_row,
                 fast_fading, fkey, slots, node, gain, dist, alive, col_of, is_tx_b, listening,
                 lcum, off, dst, p_sub, emis, first, count, beta, thr, eesm, sens_mw, cull_mw,
                 noise_mw, sci_on, sci_thr, re_per_subch, keep_total, total, rssi, rsrp, sci_loc,
                 pint, pflt, pcode)


@njit(cache=True)
def resolve_block(tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist, alive,
                  col_of, listening, dst, p_sub, emis, first, count, beta, thr, eesm, sens_mw,
                  cull_mw, noise_mw, sci_on, sci_thr, re_per_subch, keep_total, total, rssi, rsrp,
                  sci_loc, pint, pflt, pcode, bounds, link_sinr, link_inn, link_cap,
                  link_weight, parallel=False, threads=1):
    """Resolve a block of slots (all TBs of slot b in rows ``tb0[b] .. tb0[b+1]-1``) into the
    caller's arrays; returns ``(n_pairs, max_distance_m)``.

    Inputs per TB i: transmitter radio ``tx``, profile ``pid`` (a row of the profile tables:
    power per subchannel ``p_sub`` (mW), emission profile ``emis`` (rows, K), own subchannels
    ``first .. first+count-1``, EESM ``beta``, decoding threshold ``thr`` (linear)), the row
    of its transmitter among its slot's distinct ones ``fad_row`` (:func:`block_rows`),
    destination radio ``dst`` (``DST_BROADCAST`` for broadcast, -1 for an
    absent one). Per radio: ``alive`` (m,) radio indices of the columns, ``col_of`` (cap,)
    their column (-1 absent), ``listening`` (m,), ``node`` (cap,) the node id of each radio
    index. Per slot b its index ``slots[b]``. With ``fast_fading`` every received power has a
    Rayleigh fading gain, a function of ``fkey`` (two 32-bit words as uint64: the run's key),
    the slot and the transmitter's and receiver's node ids
    (:func:`~sgcp_des.radio.fading.exp_gains`). ``gain`` and ``dist`` (cap, cap) the mean
    gains (linear) and distances (m). Thresholds in mW / linear; ``cull_mw`` 0 disables
    culling; ``re_per_subch`` the REs of one subchannel. ``parallel``: spread the columns in
    ``threads`` ranges over numba's threads (same results; worth it for large blocks only).

    Outputs: ``total`` (B, m, K) the power per (slot, column, subchannel) (mW, every TB, no
    noise; written only when ``keep_total``), ``rssi`` (B, m, K) the S-RSSI ``total + N``
    (mW, float32 as the sensing database keeps it, NaN where the column transmits),
    ``rsrp`` (n, m) the PSSCH-RSRP (dBm, NaN at transmitters; without ``keep_total`` only
    where the SCI was decoded, NaN elsewhere: Mode 2 sensing measures it from decoded SCIs
    only) and ``sci_loc`` (n, m) the decoded-SCI flag for sensing; per evaluated pair q
    (TB-major, columns ascending; the first ``n_pairs`` entries, at least ``n m`` long)
    ``pint[:, q]`` its TB, the TB's index within its slot, column and receiver radio,
    ``pflt[:, q]`` its effective SINR (dB), mean interference plus noise on the TB's
    subchannels (mW) and distance (m), ``pcode[:, q]`` its cause and whether it was
    delivered; ``bounds`` (B+1,) each slot's first pair. Then the link estimates
    (``link_sinr``, ``link_inn``: flat ``link_cap``-square views) take every pair, in pair
    order (:func:`~sgcp_des.radio.link_kernels.update_links`).
    """
    m = alive.size
    is_tx_b = _transmitters(tb0, tx, col_of, m)
    lcum = np.empty(m + 1, dtype=np.int64)
    lcum[0] = 0
    for c in range(m):
        lcum[c + 1] = lcum[c] + (1 if listening[c] else 0)
    off = _pair_offsets(tb0, tx, dst, col_of, listening, lcum, bounds)
    if parallel:
        _columns_parallel(max(1, min(threads, m)), tb0, tx, pid, fad_row, fast_fading,
                          fkey, slots, node, gain, dist, alive, col_of, is_tx_b, listening, lcum,
                          off, dst, p_sub, emis, first, count, beta, thr, eesm, sens_mw,
                          cull_mw, noise_mw, sci_on, sci_thr, re_per_subch, keep_total, total,
                          rssi, rsrp, sci_loc, pint, pflt, pcode)
    else:
        _columns(0, m, tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist, alive,
                 col_of, is_tx_b, listening, lcum, off, dst, p_sub, emis, first, count, beta, thr,
                 eesm, sens_mw, cull_mw, noise_mw, sci_on, sci_thr, re_per_subch, keep_total,
                 total, rssi, rsrp, sci_loc, pint, pflt, pcode)
    q = off[tx.size]
    dmax = -np.inf
    for j in range(q):
        dmax = max(dmax, pflt[2, j])
    update_links(pint[0, :q], pint[2, :q], tx, alive, pflt[0, :q], pflt[1, :q], pcode[0, :q],
                 HALF_DUPLEX, link_cap, link_sinr, link_inn, link_weight)
    return q, dmax


def thread_count() -> int:
    """Threads the parallel kernels may use (numba's, ``NUMBA_NUM_THREADS``; 1 without the
    JIT)."""
    try:
        import numba

        return int(numba.get_num_threads())
    except (ImportError, RuntimeError, ValueError):
        return 1


#: ``(total, rssi, rsrp, sci_loc, pint, pflt, pcode, bounds)`` of :func:`resolve_block`
BlockOutputs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                     np.ndarray, np.ndarray]


def block_outputs(n_slots: int, n_tbs: int, m: int, n_subch: int,
                  keep_total: bool) -> BlockOutputs:
    """Uninitialized output arrays of :func:`resolve_block` for a block of ``n_slots``
    slots, ``n_tbs`` TBs, ``m`` columns and ``n_subch`` subchannels: ``(total, rssi, rsrp,
    sci_loc, pint, pflt, pcode, bounds)``."""
    pairs = n_tbs * m
    return (np.empty((n_slots if keep_total else 0, m, n_subch)),
            np.empty((n_slots, m, n_subch), dtype=np.float32), np.empty((n_tbs, m)),
            np.empty((n_tbs, m), dtype=np.bool_), np.empty((4, pairs), dtype=np.int64),
            np.empty((3, pairs)), np.empty((2, pairs), dtype=np.int8),
            np.empty(n_slots + 1, dtype=np.int64))


def warm_up(n_subch: int) -> None:
    """Load (or compile, the first time) :func:`resolve_block` for the medium's argument types
    with a one-TB, one-radio block, so that the first busy slot of a run costs what the others
    do."""
    i1 = np.zeros(1, dtype=np.int64)
    f1 = np.ones(1)
    g = np.ones((1, 1))
    block_rows(np.array([0, 1], dtype=np.int64), np.zeros((8, 1), dtype=np.int64),
               np.zeros((1, 1, 1), dtype=np.int64))
    for parallel in (False, True):
        resolve_block(np.array([0, 1], dtype=np.int64), i1, i1, i1, True,
                      np.zeros(2, dtype=np.uint64), i1, i1, g, g, i1, i1,
                      np.ones(1, dtype=np.bool_), np.full(1, DST_BROADCAST),
                      f1, np.ones((1, n_subch)), i1, np.ones(1, dtype=np.int64), f1, f1, False,
                      0.0, 0.0, 1.0, True, 1.0, 1, False,
                      *block_outputs(1, 1, 1, n_subch, False),
                      np.full(1, np.nan), np.full(1, np.nan), 1, 0.5, parallel, 2)
