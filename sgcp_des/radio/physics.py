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
per-slot steps of :func:`_columns`, which also update the link estimates);
:func:`resolve_rows` is the medium's
entry: it reads the block as the medium gathered it (one int64 row per TB) and makes the
per-TB indices itself, so a block is one compiled call; a large block can run its columns on
numba's threads, one contiguous range per thread, with results that do not depend on the
thread count (nothing is summed across columns, no pair counter is shared). With
``NUMBA_DISABLE_JIT=1`` the same code runs as plain Python (slow, for debugging).

Within a slot every step but the S-RSSI is a loop over the receivers (columns) of the range,
innermost and contiguous in memory (scratch layouts (TB, subchannel, column)), so that the
compiler turns the received powers, slot totals and SINR sums into SIMD code; per-TB terms
are hoisted out of it, and the per-pair loops create no array views and make no call that
passes arrays (each would cost atomic reference counting per pair). The S-RSSI is written
column by column, its K values contiguous in the output (one view of ``rssi`` per slot and
column). Divisions use IEEE semantics
(``error_model="numpy"``: no zero-divisor test, which would keep the loops scalar; every
divisor here is at least the noise power or a subchannel count, so no result changes).

The Rayleigh fading gains are computed inside the pass, per slot for each of its distinct
transmitters at the columns of the range (:func:`_slot_fading`), from the counter-based
generator of :mod:`~sgcp_des.radio.fading`: a pure function of the run's key, the slot and the
two node ids, so neither the blocks, nor the set of present radios, nor the threads change
them, and no (rows, radios, subchannels) array of draws goes through memory. Only the
subchannels of a transmitter's TBs in the slot are drawn (most of a pool's subchannels carry
only leakage, 20-30 dB below the in-band power): a TB on ``f .. f+L-1`` is faded on each of
them with its own gain and its in-band emission leakage onto another subchannel ``k`` with the
gain of its own subchannel ``f + ((k - f) mod L)`` (:func:`own_subchannel`; an approximation
that keeps each leakage term's Exp(1) law, see the medium's module doc).

The floating-point operations are done in the order the earlier numpy formulation did them
(products ``(F (p G)) E``; slot totals ``x_0 + (x_1 + ... + x_n)``; sums over a TB's
subchannels in ascending order): only the loop order differs, each element's expression is the
same, so results are bit-identical to it (no ``fastmath``: LLVM neither reassociates nor
contracts into FMA; ``tests/unit/test_physics.py`` checks every output bit for bit against a
plain-Python evaluation). The two dB conversions per (TB, column), the PSSCH-RSRP in dBm
and the SINR in dB, are :func:`~sgcp_des.radio.fastmath.lin_to_db` (``10 log10`` in pure
arithmetic, < 1.5 ulp of the exact value, the same bits compiled and as plain Python): it
inlines, so :func:`_tb_outcomes` converts every column of a TB in a vectorised loop instead
of calling the C library's scalar ``log10`` once per pair. EESM's ``exp`` / ``ln`` still
call the C library: with Intel's SVML installed (``icc_rt``, ``numba.config.USING_SVML``)
their loops could call vector versions that differ in the last bit; the bit-for-bit test
above would then fail and say so.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from . import fading
from .fastmath import lin_to_db
from .link_kernels import ewma_mw
from .types import CAUSES

OK, HALF_DUPLEX, OUT_OF_RANGE, PROPAGATION, COLLISION, SCI = (
    CAUSES.index(c) for c in ("ok", "half_duplex", "out_of_range", "propagation", "collision",
                              "sci"))

#: ``dst`` code of a broadcast TB in :func:`resolve_block`
DST_BROADCAST = -2
#: columns from which a column range takes :func:`_bcast_outcomes` (measured in highway runs:
#: 1000 columns about 0.92x the kernel time, 100 slower, 200 even)
RUN_MIN_COLUMNS = 256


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


@njit(cache=True, error_model="numpy")
def effective_sinr_lin(term_sum: float, count: int, beta: float, eesm: bool) -> float:
    """Effective SINR (linear) from the sum of :func:`esm_term` over ``count >= 1``
    subchannels: the mean, or ``-beta ln(mean)`` (EESM). ``error_model="numpy"`` (no
    zero-divisor test, so calling loops vectorise): ``count = 0`` is outside the domain
    (compiled: inf / nan; plain Python: ZeroDivisionError)."""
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


@njit(cache=True, error_model="numpy")
def pssch_rsrp_mw(signal_sum_mw: float, n_re: int) -> float:
    """PSSCH-RSRP (TS 38.215: mean power per resource element), mW, from the received power
    summed over the TB's subchannels and its number of resource elements per symbol
    ``n_re >= 1`` (``error_model="numpy"``: ``n_re = 0`` is outside the domain, compiled
    inf / nan, plain Python ZeroDivisionError)."""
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


#: Columns of the medium's per-TB rows (``rows[i]``, int64; :func:`resolve_rows`): the first
#: seven are the sensing log's fields in the order of
#: :data:`~sgcp_des.radio.sensing_kernels.TB_FIELDS`, so the rows are its ``fields`` as they
#: are; then MCS, destination (radio, :data:`DST_BROADCAST` or -1), msg_id, bytes, HARQ
#: retransmission index and the msg_type codes of the transmissions and receptions tables
#: (-1: not coded yet, or no table)
N_ROW = 14
(ROW_TX, ROW_FIRST, ROW_COUNT, ROW_PRIO, ROW_SLOT, ROW_RRI, ROW_RESERVED, ROW_MCS, ROW_DST,
 ROW_MSG, ROW_BYTES, ROW_RETX, ROW_TX_TYPE, ROW_RX_TYPE) = range(N_ROW)


@njit(cache=True)
def _tb_rows(tb0, tx, rows, pid_lut, fad_row, si, pid):
    """Per TB of a block (``rows``: :data:`ROW_TX` ...; ``tx`` their transmitters): the row
    of its transmitter among the distinct transmitters of its slot into ``fad_row`` (the TBs
    of one radio in a slot share its channel, so they share a row of fading gains: in the
    order the TBs come when they all differ, else in ascending radio order), its slot's
    position b into ``si`` and its profile id ``pid_lut[first, count, mcs]`` into ``pid``
    (-1: not yet known); returns the number of unknown profiles."""
    n = rows.shape[0]
    unknown = 0
    for i in range(n):
        pid[i] = pid_lut[rows[i, ROW_FIRST], rows[i, ROW_COUNT], rows[i, ROW_MCS]]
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
                fad_row[i] = i - a
            continue
        u = np.unique(tx[a:z])
        for i in range(a, z):
            fad_row[i] = np.searchsorted(u, tx[i])
    return unknown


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


@njit(cache=True, error_model="numpy")
def _columns(c0, c1, tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist, alive,
             col_of, is_tx_b, listening, lcum, off, dst, p_sub, emis, first, count, beta, thr,
             eesm, sens_mw, cull_mw, noise_mw, sci_on, sci_thr, re_per_subch, keep_total, total,
             rssi, rsrp, sci_loc, pint, pflt, pcode, link_sinr, link_inn, link_cap, link_weight):
    """Every slot of the block at columns ``c0 .. c1-1``: received powers, slot totals
    (:func:`slot_power_mw`), S-RSSI, sensing values, the outcome of each evaluated pair and
    its link estimates.
    Writes only these columns of the outputs (and their pairs), so column ranges can run in
    parallel with the same results.

    Slots are the outer loop (the scratch holds one slot); within a slot each step is a loop
    over the columns of the range, innermost and contiguous in the scratch layouts (TB or
    row, subchannel, column), so the compiler turns the powers, totals and SINR sums into
    SIMD code (but the S-RSSI, written column by column, its K values contiguous in the
    output): the fading gains of the slot's transmitters (:func:`_slot_fading`), each TB's
    mean gains and received powers (:func:`_tb_powers`), the slot totals and S-RSSI
    (:func:`_slot_totals`), each TB's sums over its subchannels (:func:`_tb_sums`) and its
    outcomes per column (:func:`_tb_outcomes`). Every element is computed by the expression
    of the named equation functions, in their order, so only the loop order differs from a
    per-pair evaluation (bit-identical)."""
    K = emis.shape[1]
    W = c1 - c0
    nt_max = 1
    for b in range(tb0.size - 1):
        nt_max = max(nt_max, tb0[b + 1] - tb0[b])
    culling = cull_mw > 0.0
    fad = np.ones((nt_max if fast_fading else 0, K, W))
    g = np.empty((nt_max, W))
    pg = np.empty(W)  # a TB's p_sub G per column (_tb_powers' scratch)
    keep = np.ones((nt_max, W), dtype=np.bool_)
    prx = np.empty((nt_max, K, W))
    tot = np.empty((K, W))
    tot_c = np.empty((K, W)) if culling else tot
    acc = np.empty((8, W))  # rows 0-5: _tb_sums' sums; 6, 7: _tb_outcomes' dB scratch
    cz = np.empty(W, dtype=np.int64)  # _bcast_outcomes' causes
    rx = alive[c0:c1].copy()
    rx_nodes = np.empty(W, dtype=np.int64)
    for w in range(W):
        rx_nodes[w] = node[rx[w]]
    C2, C3, O, rej = fading.lane_scratch(W, K)
    need = np.zeros((nt_max if fast_fading else 0, K), dtype=np.bool_)  # _slot_fading's
    noise32 = np.float32(noise_mw)
    hi = -1
    for b in range(tb0.size - 1):
        a = tb0[b]
        nt = tb0[b + 1] - a
        if fast_fading:
            if slots[b] >> 32 != hi:
                hi = slots[b] >> 32
                fading.lane_counters(rx_nodes, slots[b], K, C2, C3)
            _slot_fading(a, nt, tx, pid, fad_row, first, count, node, fkey, slots[b], rx_nodes,
                         fad, need, C2, C3, O, rej)
        for j in range(nt):
            _tb_powers(j, tx[a + j], pid[a + j], fad_row[a + j], fast_fading, culling, cull_mw,
                       gain, rx, p_sub, emis, first, count, fad, g, pg, keep, prx)
        hd = is_tx_b[b, c0:c1]
        _slot_totals(nt, prx, keep, culling, keep_total, noise32, hd, b, c0, total, rssi, tot,
                     tot_c, acc)
        for j in range(nt):
            i = a + j
            p = pid[i]
            _tb_sums(prx[j], keep[j], tot_c, first[p], count[p], noise_mw, beta[p], eesm,
                     sci_on, sci_thr, acc)
            _tb_outcomes(i, j, c0, tx[i], dst[i], p_sub[p], count[p], beta[p], thr[p], eesm,
                         sens_mw, re_per_subch, keep_total, hd, rx, g[j], acc, cz, dist,
                         col_of, listening, lcum, off, rsrp[i], sci_loc[i], pint, pflt, pcode,
                         link_sinr, link_inn, link_cap, link_weight)


@njit(cache=True)
def _slot_fading(a, nt, tx, pid, fad_row, first, count, node, fkey, slot, rx_nodes, fad, need,
                 C2, C3, O, rej):
    """Fading power gains of the slot's transmitters (TBs ``a .. a+nt-1``, one row per
    distinct transmitter, ``fad_row``) at the receivers ``rx_nodes`` into ``fad[row]``
    ((subchannels, receivers); :func:`~sgcp_des.radio.fading.exp_gains_to`: a function of
    the run's key, the slot and the two node ids), on the union of the subchannels of the
    row's TBs (profiles ``pid``: ``first .. first+count-1``; marked in ``need[row]``,
    scratch) only: :func:`_tb_powers` reads no other (leakage takes the gain of one of the
    TB's own subchannels, :func:`own_subchannel`)."""
    have = np.zeros(nt, dtype=np.bool_)
    for j in range(nt):
        fr = fad_row[a + j]
        nr = need[fr]
        if not have[fr]:
            have[fr] = True
            nr[:] = False
        p = pid[a + j]
        nr[first[p]:first[p] + count[p]] = True
    for j in range(nt):
        fr = fad_row[a + j]
        if have[fr]:
            have[fr] = False
            fading.exp_gains_to(fkey[0], fkey[1], slot, node[tx[a + j]], rx_nodes, fad[fr],
                                C2, C3, O, rej, need[fr])


@njit(cache=True, error_model="numpy")
def _tb_powers(j, tx_i, p, fr, fast_fading, culling, cull_mw, gain, rx, p_sub, emis, first,
               count, fad, g, pg, keep, prx):
    """TB ``j`` of the slot (transmitter radio ``tx_i``, profile ``p``, fading row ``fr``) at
    the receiver radios ``rx``: mean gains into ``g[j]`` (linear), whether it counts in the
    culled totals (``p_sub G >= cull``) into ``keep[j]``, and its received power per
    subchannel and column into ``prx[j]`` (:func:`received_power_mw`, mW): with the fading
    gain ``F`` of each of the TB's own subchannels ``first[p] .. first[p]+count[p]-1`` there,
    and on another subchannel (the in-band emission leakage: an approximation, see the
    medium's module doc) the gain of the own subchannel :func:`own_subchannel` gives; ``F = 1``
    without fast fading (``1 x = x`` exactly);
    ``pg`` scratch of ``rx.size`` (``p_sub G``)."""
    W = rx.size
    K = emis.shape[1]
    ps = p_sub[p]
    grow = gain[tx_i]
    gj = g[j]
    for w in range(W):
        gj[w] = grow[rx[w]]
    for w in range(W):
        pg[w] = ps * gj[w]
    if culling:
        kj = keep[j]
        for w in range(W):
            kj[w] = pg[w] >= cull_mw
    f0 = first[p]
    L = count[p]
    for k in range(K):
        e = emis[p, k]
        out = prx[j, k]
        if fast_fading:
            f = fad[fr, own_subchannel(k, f0, L)]
            for w in range(W):
                out[w] = f[w] * pg[w] * e  # received_power_mw
        else:
            for w in range(W):
                out[w] = pg[w] * e


@njit(cache=True, inline="always")
def own_subchannel(k, f0, L):
    """The subchannel of a TB on ``f0 .. f0+L-1`` whose fading its power on subchannel ``k``
    is received with: ``k`` itself in-band, ``f0 + ((k - f0) mod L)`` for its in-band emission
    leakage (the mod taken into ``[0, L)`` also for ``k < f0``, where ``k - f0`` is negative)."""
    d = (k - f0) % L
    if d < 0:  # numba follows Python's floored modulo; this keeps it so under any semantics
        d += L
    return f0 + d


@njit(cache=True, error_model="numpy")
def _slot_totals(nt, prx, keep, culling, keep_total, noise32, hd, b, c0, total, rssi, tot, tot_c,
                 acc):
    """Per subchannel and column the power of every TB of the slot into ``tot`` and of the
    kept ones into ``tot_c`` (:func:`slot_power_mw`'s order ``x_0 + (x_1 + ... )``, mW), the
    totals into ``total[b, c0 + w]`` (``keep_total``) and the S-RSSI ``float32(total) + N``
    into ``rssi[b, c0 + w]`` (NaN where the column transmits, ``hd``)."""
    K, W = tot.shape
    s = acc[0]
    sc = acc[1]
    for k in range(K):
        t = tot[k]
        tc = tot_c[k]
        if nt == 1:
            _first_term(prx[0, k], keep[0], culling, t, tc)
        else:
            _sum_from_second(nt, prx, keep, culling, k, s, sc)
            x0 = prx[0, k]
            for w in range(W):
                t[w] = x0[w] + s[w]
            if culling:
                k0 = keep[0]
                for w in range(W):
                    tc[w] = (x0[w] if k0[w] else 0.0) + sc[w]
        if keep_total:
            for w in range(W):
                total[b, c0 + w, k] = t[w]
    # S-RSSI column by column: its K values are contiguous in the output
    for w in range(W):
        out = rssi[b, c0 + w]
        if hd[w]:
            for k in range(K):
                out[k] = np.nan
        else:
            for k in range(K):
                out[k] = np.float32(tot[k, w]) + noise32


@njit(cache=True, inline="always", error_model="numpy")
def _sum_from_second(nt, prx, keep, culling, k, s, sc):
    """``x_1 + ... + x_{nt-1}`` on subchannel ``k`` per column into ``s`` (every TB) and
    ``sc`` (the kept ones; with ``culling``), left to right."""
    W = s.size
    _first_term(prx[1, k], keep[1], culling, s, sc)
    for j in range(2, nt):
        xj = prx[j, k]
        for w in range(W):
            s[w] += xj[w]
        if culling:
            kj = keep[j]
            for w in range(W):
                sc[w] += xj[w] if kj[w] else 0.0


@njit(cache=True, inline="always")
def _first_term(x, kept, culling, s, sc):
    """Start the sums of :func:`_slot_totals` per column with ``x``: into ``s`` and, with
    ``culling``, into ``sc`` where ``kept`` (else 0)."""
    for w in range(x.size):
        s[w] = x[w]
    if culling:
        for w in range(x.size):
            sc[w] = x[w] if kept[w] else 0.0


@njit(cache=True, error_model="numpy")
def _tb_sums(prx_j, kept, tot_c, f0, L, noise_mw, beta, eesm, sci_on, sci_thr, acc):
    """Sums over a TB's subchannels ``f0 .. f0+L-1`` at each column, ascending: received
    power ``acc[0]``, :func:`esm_term` under the slot's interference ``acc[1]`` and alone
    (noise only) ``acc[2]``, interference plus noise ``acc[3]``; and whether its SCI (first
    subchannel) passes under interference ``acc[4]`` and alone ``acc[5]`` (1.0 / 0.0).
    ``prx_j`` the TB's received power (subchannels, columns; mW), ``tot_c`` the slot total
    (culled interferers left out), ``kept`` whether the TB itself counts in that total. The
    interference term is :func:`sinr_subchannel`'s (``S / (max(P_total - S, 0) + N)``)."""
    W = kept.size
    s_sum, t_sum, t_alone, i_sum, sci_ok, sci_alone = acc[0], acc[1], acc[2], acc[3], acc[4], \
        acc[5]
    for w in range(W):
        s_sum[w] = 0.0
        t_sum[w] = 0.0
        t_alone[w] = 0.0
        i_sum[w] = 0.0
    for k in range(f0, f0 + L):
        sk = prx_j[k]
        tk = tot_c[k]
        if eesm:
            for w in range(W):
                s = sk[w]
                interf = _interference(tk[w], s, kept[w], noise_mw)
                s_sum[w] += s
                t_sum[w] += esm_term(s / interf, beta, True)
                t_alone[w] += esm_term(s / noise_mw, beta, True)
                i_sum[w] += interf
        else:
            for w in range(W):
                s = sk[w]
                interf = _interference(tk[w], s, kept[w], noise_mw)
                s_sum[w] += s
                t_sum[w] += s / interf
                t_alone[w] += s / noise_mw
                i_sum[w] += interf
    if sci_on:
        sk = prx_j[f0]
        tk = tot_c[f0]
        for w in range(W):
            s = sk[w]
            interf = _interference(tk[w], s, kept[w], noise_mw)
            sci_ok[w] = 1.0 if s / interf >= sci_thr else 0.0
            sci_alone[w] = 1.0 if s / noise_mw >= sci_thr else 0.0
    else:
        for w in range(W):
            sci_ok[w] = 1.0
            sci_alone[w] = 1.0


@njit(cache=True, inline="always", error_model="numpy")
def _interference(total_mw, s, kept, noise_mw):
    """Interference plus noise of a wanted signal ``s`` within the slot total (mW; ``kept``:
    ``s`` is part of the total): :func:`sinr_subchannel`'s denominator."""
    interf = total_mw - (s if kept else 0.0)
    if interf < 0.0:
        interf = 0.0
    return interf + noise_mw


@njit(cache=True, error_model="numpy")
def _tb_outcomes(i, j, c0, tx_i, dst_i, p_sub_p, L, beta_p, thr_p, eesm, sens_mw, re_per_subch,
                 keep_total, hd, rx, g_j, acc, cz, dist, col_of, listening, lcum, off,
                 rsrp_i, sci_loc_i, pint, pflt, pcode, link_sinr, link_inn, link_cap,
                 link_weight):
    """TB ``i`` (``j`` within its slot) at each column ``c0 + w``: decoded-SCI flag and
    PSSCH-RSRP (dBm) for sensing, and for its evaluated pairs the effective SINR, cause and
    the pair's entries (:func:`effective_sinr_lin`, :func:`loss_cause`, from the sums of
    :func:`_tb_sums` in ``acc[0:6]``; ``acc[6]``, ``acc[7]`` scratch for the columns'
    PSSCH-RSRP in dBm and, broadcast without EESM, SINR in dB; ``g_j`` the TB's mean gains
    at the columns), and the link estimates of the pair's link
    (:func:`~sgcp_des.radio.link_kernels.update_links`' update, skipping the half-duplex
    pairs, applied here: the columns run slot by slot and TB by TB, so every link (one
    column) takes its pairs in pair order, also with column ranges on several threads)."""
    s_sum, t_sum, t_alone, i_sum, sci_ok, sci_alone = acc[0], acc[1], acc[2], acc[3], acc[4], \
        acc[5]
    p_all = p_sub_p * L
    n_re = L * re_per_subch
    bcast = dst_i == DST_BROADCAST
    # the dB values of every column first, in branch-free loops the compiler vectorises
    # (lin_to_db is arithmetic and inlines; converting the columns nobody reads costs less
    # than a scalar C-library log10 per pair); the same function either way, the same bits
    rsrp_db, sinr_db_w = acc[6], acc[7]
    for w in range(rx.size):
        rsrp_db[w] = lin_to_db(pssch_rsrp_mw(s_sum[w], n_re))
    sinr_pre = bcast and not eesm  # EESM's effective SINR takes a C-library log: scalar
    if sinr_pre:
        for w in range(rx.size):
            sinr_db_w[w] = lin_to_db(effective_sinr_lin(t_sum[w], L, beta_p, False))
        W = rx.size
        # every column of the range listens; in narrower ranges the per-TB set-up of its
        # ~30 short loops costs what they save (highway 100 in a run: slower)
        if W >= RUN_MIN_COLUMNS and lcum[c0 + W] - lcum[c0] == W:
            _bcast_outcomes(i, j, c0, tx_i, p_all, L, thr_p, sens_mw, keep_total, hd, rx, g_j,
                            acc, cz, dist, col_of, listening, lcum, off, rsrp_i, sci_loc_i,
                            pint, pflt, pcode, link_sinr, link_inn, link_cap, link_weight)
            return
    # the pair's position among the evaluated pairs (its rank among the TB's evaluated columns
    # needs no counter, so column ranges can run on different threads); written out here with
    # its per-TB terms hoisted: a call passing arrays per pair costs reference counting
    ct = col_of[tx_i]
    q0 = off[i]
    for w in range(rx.size):
        c = c0 + w
        r = rx[w]
        h = hd[w]
        in_range = p_all * g_j[w] >= sens_mw
        decoded_sci = in_range and not h and sci_ok[w] != 0.0
        sci_loc_i[c] = decoded_sci
        # the sensing database reads the RSRP of decoded SCIs only (keep_total: a per-slot
        # recorder, which gets every one)
        rsrp_i[c] = rsrp_db[w] if decoded_sci or (keep_total and not h) else np.nan
        if bcast:
            if not listening[c] or r == tx_i:
                continue
            q = q0 + lcum[c] - (1 if 0 <= ct < c and listening[ct] else 0)
        elif r == dst_i:
            q = q0
        else:
            continue
        eff = effective_sinr_lin(t_sum[w], L, beta_p, eesm)
        eff0 = effective_sinr_lin(t_alone[w], L, beta_p, eesm)
        cause = loss_cause(h, in_range, sci_ok[w] != 0.0, eff >= thr_p, sci_alone[w] != 0.0,
                           eff0 >= thr_p)
        sinr_db = sinr_db_w[w] if sinr_pre else lin_to_db(eff)
        inn = i_sum[w] / L
        pint[0, q] = i
        pint[1, q] = j
        pint[2, q] = c
        pint[3, q] = r
        pflt[0, q] = sinr_db
        pflt[1, q] = inn
        pflt[2, q] = dist[tx_i, r]
        pcode[0, q] = cause
        pcode[1, q] = cause == OK
        if cause != HALF_DUPLEX:
            li = tx_i * link_cap + r
            link_sinr[li] = sinr_db
            link_inn[li] = ewma_mw(link_inn[li], inn, link_weight)


@njit(cache=True, error_model="numpy")
def _bcast_outcomes(i, j, c0, tx_i, p_all, L, thr_p, sens_mw, keep_total, hd, rx, g_j, acc, cz,
                    dist, col_of, listening, lcum, off, rsrp_i, sci_loc_i, pint, pflt, pcode,
                    link_sinr, link_inn, link_cap, link_weight):
    """:func:`_tb_outcomes` of a broadcast TB without EESM when every column of the range
    listens (``acc[7]`` holds the SINR in dB already): the same expressions per column, split
    into short loops of one or two outputs each that the compiler turns into SIMD code (one
    loop with every store would stay scalar). The pairs are then two contiguous runs, the
    columns before and after the sender's (:func:`_pair_run`)."""
    t_sum, t_alone, sci_ok, sci_alone = acc[1], acc[2], acc[4], acc[5]
    rsrp_db = acc[6]
    W = rx.size
    for w in range(W):
        in_range = p_all * g_j[w] >= sens_mw
        cz[w] = loss_cause(hd[w], in_range, sci_ok[w] != 0.0,
                           effective_sinr_lin(t_sum[w], L, 0.0, False) >= thr_p,
                           sci_alone[w] != 0.0,
                           effective_sinr_lin(t_alone[w], L, 0.0, False) >= thr_p)
    sl = sci_loc_i[c0:c0 + W]
    for w in range(W):
        sl[w] = p_all * g_j[w] >= sens_mw and not hd[w] and sci_ok[w] != 0.0
    rr = rsrp_i[c0:c0 + W]
    for w in range(W):
        rr[w] = rsrp_db[w] if sl[w] or (keep_total and not hd[w]) else np.nan
    # pair q of column c: off[i] + lcum[c], less one after the sender's listening column
    ct = col_of[tx_i]
    wt = ct - c0 if c0 <= ct < c0 + W else W  # the sender's column in the range (W: none)
    qb = off[i] + lcum[c0] - (1 if 0 <= ct < c0 and listening[ct] else 0)
    drow = dist[tx_i]
    li0 = tx_i * link_cap
    _pair_run(0, wt, qb, i, j, c0, L, rx, acc, cz, drow, pint, pflt, pcode, link_sinr,
              link_inn, li0, link_weight)
    _pair_run(wt + 1, W, qb + wt, i, j, c0, L, rx, acc, cz, drow, pint, pflt, pcode,
              link_sinr, link_inn, li0, link_weight)


@njit(cache=True, inline="always", error_model="numpy")
def _pair_run(wa, wb, q, i, j, c0, L, rx, acc, cz, drow, pint, pflt, pcode, link_sinr,
              link_inn, li0, link_weight):
    """The pairs of :func:`_bcast_outcomes`' columns ``c0 + wa .. c0 + wb - 1``, entries
    ``q, q + 1, ...``: each entry a loop over a slice (``drow`` the sender's distances, causes
    in ``cz``), then their link estimates (at ``li0 + radio``) in a scalar loop (the indices
    are scattered), from the entries just written."""
    if wb <= wa:
        return
    n = wb - wa
    p0, p1, p2, p3 = pint[0, q:q + n], pint[1, q:q + n], pint[2, q:q + n], pint[3, q:q + n]
    f0, f1, f2 = pflt[0, q:q + n], pflt[1, q:q + n], pflt[2, q:q + n]
    k0, k1 = pcode[0, q:q + n], pcode[1, q:q + n]
    rs = rx[wa:wb]
    for k in range(n):
        p0[k] = i
    for k in range(n):
        p1[k] = j
    for k in range(n):
        p2[k] = c0 + wa + k
    for k in range(n):
        p3[k] = rs[k]
    sd = acc[7, wa:wb]
    for k in range(n):
        f0[k] = sd[k]
    isum = acc[3, wa:wb]
    for k in range(n):
        f1[k] = isum[k] / L
    for k in range(n):
        f2[k] = drow[rs[k]]
    cs = cz[wa:wb]
    for k in range(n):
        k0[k] = cs[k]
    for k in range(n):
        k1[k] = cs[k] == OK
    for k in range(n):
        if cs[k] != HALF_DUPLEX:
            li = li0 + rs[k]
            link_sinr[li] = f0[k]
            link_inn[li] = ewma_mw(link_inn[li], f1[k], link_weight)


@njit(cache=True, parallel=True)
def _columns_parallel(parts, tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist,
                      alive, col_of, is_tx_b, listening, lcum, off, dst, p_sub, emis, first, count,
                      beta, thr, eesm, sens_mw, cull_mw, noise_mw, sci_on, sci_thr,
                      re_per_subch, keep_total, total, rssi, rsrp, sci_loc, pint, pflt, pcode,
                      link_sinr, link_inn, link_cap, link_weight):
    """:func:`_columns` over every column in ``parts`` contiguous ranges spread over numba's
    threads (no shared accumulator: the results do not depend on the number of threads; a
    link's estimates are written by the thread of its receiver's column only)."""
    m = alive.size
    for part in prange(parts):
        _columns(part * m // parts, (part + 1) * m // parts, tb0, tx, pid, fad_row,
                 fast_fading, fkey, slots, node, gain, dist, alive, col_of, is_tx_b, listening,
                 lcum, off, dst, p_sub, emis, first, count, beta, thr, eesm, sens_mw, cull_mw,
                 noise_mw, sci_on, sci_thr, re_per_subch, keep_total, total, rssi, rsrp, sci_loc,
                 pint, pflt, pcode, link_sinr, link_inn, link_cap, link_weight)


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
    of its transmitter among its slot's distinct ones ``fad_row`` (made by :func:`resolve_rows`),
    destination radio ``dst`` (``DST_BROADCAST`` for broadcast, -1 for an
    absent one). Per radio: ``alive`` (m,) radio indices of the columns, ``col_of`` (cap,)
    their column (-1 absent), ``listening`` (m,), ``node`` (cap,) the node id of each radio
    index. Per slot b its index ``slots[b]``. With ``fast_fading`` the received power on a
    TB's own subchannels has a Rayleigh fading gain (its leakage onto another subchannel
    ``k`` that of its own subchannel ``first + ((k - first) mod count)``),
    a function of ``fkey`` (two 32-bit words as uint64: the run's key),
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
    delivered; ``bounds`` (B+1,) each slot's first pair. The link estimates (``link_sinr``,
    ``link_inn``: flat ``link_cap``-square views) take every pair, in pair order, as it is
    evaluated (the update of :func:`~sgcp_des.radio.link_kernels.update_links`, without a
    second pass over the pairs).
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
                          rssi, rsrp, sci_loc, pint, pflt, pcode, link_sinr, link_inn,
                          link_cap, link_weight)
    else:
        _columns(0, m, tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist, alive,
                 col_of, is_tx_b, listening, lcum, off, dst, p_sub, emis, first, count, beta, thr,
                 eesm, sens_mw, cull_mw, noise_mw, sci_on, sci_thr, re_per_subch, keep_total,
                 total, rssi, rsrp, sci_loc, pint, pflt, pcode, link_sinr, link_inn, link_cap,
                 link_weight)
    q = off[tx.size]
    dmax = -np.inf
    for j in range(q):
        dmax = max(dmax, pflt[2, j])
    return q, dmax


@njit(cache=True)
def resolve_rows(tb0, rows, pid_lut, tbx, fast_fading, fkey, slots, node, gain, dist, alive,
                 col_of, listening, p_sub, emis, first, count, beta, thr, eesm, sens_mw,
                 cull_mw, noise_mw, sci_on, sci_thr, re_per_subch, keep_total, total, rssi,
                 rsrp, sci_loc, pint, pflt, pcode, bounds, link_sinr, link_inn, link_cap,
                 link_weight, parallel, threads):
    """:func:`resolve_block` of a block given as the medium's per-TB ``rows`` (n, N_ROW)
    (:data:`ROW_TX` ...), in one compiled call: first each TB's fading row, slot position
    and profile id into ``tbx`` (3, n) (:func:`_tb_rows`), then the slot physics with the
    rows' transmitters and destinations. Returns ``(n_pairs, max_distance_m, flags)``:
    ``n_pairs`` -1 when a TB's profile is not in ``pid_lut`` yet (returned before any output
    or link estimate is touched, only ``tbx`` is: make the profiles and call again);
    ``flags`` bit 0: some TB's transmissions msg_type code is unknown (< 0), bit 1: its
    receptions code. Other arguments and outputs as in :func:`resolve_block`. The link
    estimates are written during the pass, as each pair is evaluated (not after it): with
    ``NUMBA_DISABLE_JIT=1`` an exception part-way through leaves them partly updated."""
    n = rows.shape[0]
    tx = np.empty(n, dtype=np.int64)
    dst = np.empty(n, dtype=np.int64)
    flags = 0
    for i in range(n):
        tx[i] = rows[i, ROW_TX]
        dst[i] = rows[i, ROW_DST]
        if rows[i, ROW_TX_TYPE] < 0:
            flags |= 1
        if rows[i, ROW_RX_TYPE] < 0:
            flags |= 2
    fad_row, si, pid = tbx[0], tbx[1], tbx[2]
    if _tb_rows(tb0, tx, rows, pid_lut, fad_row, si, pid):
        return -1, 0.0, flags
    q, dmax = resolve_block(tb0, tx, pid, fad_row, fast_fading, fkey, slots, node, gain, dist,
                            alive, col_of, listening, dst, p_sub, emis, first, count, beta, thr,
                            eesm, sens_mw, cull_mw, noise_mw, sci_on, sci_thr, re_per_subch,
                            keep_total, total, rssi, rsrp, sci_loc, pint, pflt, pcode, bounds,
                            link_sinr, link_inn, link_cap, link_weight, parallel, threads)
    return q, dmax, flags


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
    """Load (or compile, the first time) :func:`resolve_rows` for the medium's argument types
    with a one-TB, one-radio block, so that the first busy slot of a run costs what the others
    do."""
    i1 = np.zeros(1, dtype=np.int64)
    f1 = np.ones(1)
    g = np.ones((1, 1))
    rows = np.zeros((1, N_ROW), dtype=np.int64)
    rows[0, ROW_COUNT] = 1
    rows[0, ROW_DST] = DST_BROADCAST
    lut = np.zeros((1, 2, 1), dtype=np.int64)
    for parallel in (False, True):
        resolve_rows(np.array([0, 1], dtype=np.int64), rows, lut,
                     np.zeros((3, 1), dtype=np.int64), True, np.zeros(2, dtype=np.uint64), i1,
                     i1, g, g, i1, i1, np.ones(1, dtype=np.bool_), f1, np.ones((1, n_subch)),
                     i1, np.ones(1, dtype=np.int64), f1, f1, False, 0.0, 0.0, 1.0, True, 1.0,
                     1, False, *block_outputs(1, 1, 1, n_subch, False), np.full(1, np.nan),
                     np.full(1, np.nan), 1, 0.5, parallel, 2)
