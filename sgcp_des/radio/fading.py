"""Counter-based Rayleigh fading: Exp(1) power gains as a pure function of the link and slot.

The fast-fading power gain ``F`` of the wanted signal from node ``tx`` at node ``rx`` on
subchannel ``k`` in slot ``s`` (Rayleigh amplitude, so ``F ~ Exp(1)``, independent across
links, subchannels and slots) is not drawn from a stream but *computed*:

    F(s, tx, rx, k) = Exp1(Philox4x32-10(key, counter(s, tx, rx, g)) word k mod 4)

with ``key`` the run's 64-bit fading key (from the ``"fading"`` stream of
:class:`~sgcp_des.rng.RngStreams`, so different seeds differ and a seed repeats) and the counter
``(s mod 2^32, tx, rx, g + 2^16 (s div 2^32))``, ``g = k div 4`` the group of four subchannels
(node ids modulo 2^32, not radio indices: an index is reused by a later vehicle and a column
moves with the set of present radios). Philox4x32-10 is the counter-based generator of Salmon,
Moraes, Dror and Shaw, "Parallel random numbers: as easy as 1, 2, 3" (SC'11), a bijection of
the 128-bit counter for each key that passes TestU01's BigCrush; :func:`philox4x32` reproduces the
published known-answer vectors of its Random123 library (``tests/unit/test_fading.py``).

Because a value depends on nothing but its coordinates, the fading of a slot does not depend on
how slots are grouped into blocks, on when they are flushed, on which other radios are present,
or on how many threads evaluate them, nor on which other values are computed; and it is only
computed where it is used (inside the compiled slot kernel, per evaluated (TB, radio) column, on
the subchannels the transmitter's TBs of the slot occupy: their in-band emission leakage onto
the other subchannels is received with the gains of the TB's own subchannels,
:mod:`~sgcp_des.radio.physics`). The TBs
of one radio in one slot share its channel (same coordinates, same values).

The 32-bit word ``w`` becomes an Exp(1) variate by the ziggurat method of Marsaglia and Tsang,
"The ziggurat method for generating random variables", J. Stat. Softw. 5(8), 2000 (their
``REXP``, 256 boxes): box ``w mod 256``, abscissa ``(w div 256) x_i / 2^24``, accepted at once
unless it falls in the box's wedge (~2.2 % of words, from the tables) or in the base strip's
tail. Index and abscissa come from disjoint bits (Doornik, "An improved ziggurat method to generate
normal random samples", 2005, shows the defect of sharing them). A rejected word is redrawn from
Philox words of a further counter (``g = 256 (attempt + 1) + k``), which never collides with
the first draws (``g < 256``). The resolution of the abscissa is 2^-24 of its box: the
variate is exact up to that rounding, a distribution test checks it (mean, Kolmogorov-Smirnov).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_MASK = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_PH_M0 = np.uint64(0xD2511F53)
_PH_M1 = np.uint64(0xCD9E8D57)
_PH_W0 = np.uint64(0x9E3779B9)
_PH_W1 = np.uint64(0xBB67AE85)


@njit(cache=True, inline="always")
def philox4x32(c0, c1, c2, c3, k0, k1):
    """Philox4x32-10 (Salmon et al. 2011) of the counter ``(c0, c1, c2, c3)`` under the key
    ``(k0, k1)``: four 32-bit words. Every argument and result is a ``uint64`` holding a
    32-bit value (the 32 x 32 -> 64-bit products are exact in ``uint64``)."""
    for _ in range(10):
        p0 = _PH_M0 * c0
        p1 = _PH_M1 * c2
        c0, c1, c2, c3 = ((p1 >> _S32) ^ c1 ^ k0, p1 & _MASK, (p0 >> _S32) ^ c3 ^ k1,
                          p0 & _MASK)
        k0 = (k0 + _PH_W0) & _MASK
        k1 = (k1 + _PH_W1) & _MASK
    return c0, c1, c2, c3


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ke, we, fe)`` of Marsaglia and Tsang's exponential ziggurat (256 boxes, their
    ``zigset``) for a 24-bit abscissa: acceptance bounds, abscissa scales, densities."""
    m = 2.0 ** 24
    de = 7.697117470131487  # right edge of the base strip
    ve = 3.949659822581572e-3  # area of each box
    ke = np.zeros(256)
    we = np.zeros(256)
    fe = np.zeros(256)
    q = ve / math.exp(-de)
    ke[0] = (de / q) * m
    we[0] = q / m
    we[255] = de / m
    fe[0] = 1.0
    fe[255] = math.exp(-de)
    te = de
    for i in range(254, 0, -1):
        de = -math.log(ve / de + math.exp(-de))
        ke[i + 1] = (de / te) * m
        te = de
        fe[i] = math.exp(-de)
        we[i] = de / m
    return ke, we, fe


_KE, _WE, _FE = _ziggurat_tables()
#: the acceptance bounds as integers: ``j < ke`` for an integer ``j`` iff ``j < ceil(ke)``
_KEI = np.ceil(_KE).astype(np.int64)
#: right edge of the ziggurat's base strip (its tail beyond is a shifted Exp(1))
_ZIG_R = 7.697117470131487
_U32 = 2.0 ** -32


@njit(cache=True, inline="always")
def _attempt(w, r0, r1):
    """One round of the ziggurat's rare path for the rejected word ``w`` with the fresh words
    ``r0`` (the uniform of the tail or wedge test) and ``r1`` (the next candidate): ``(x,
    True, w)`` with the variate, else ``(0, False, r1)``."""
    u = (float(r0) + 0.5) * _U32  # uniform on (0, 1)
    iz = int(w & np.uint64(255))
    if iz == 0:
        return _ZIG_R - math.log(u), True, w
    x = float(w >> np.uint64(8)) * _WE[iz]
    if _FE[iz] + u * (_FE[iz - 1] - _FE[iz]) < math.exp(-x):
        return x, True, w
    iz = int(r1 & np.uint64(255))
    j = float(r1 >> np.uint64(8))
    if j < _KE[iz]:
        return j * _WE[iz], True, r1
    return 0.0, False, r1


@njit(inline="always")
def _redraw_counter(hi, a, k):
    """Last counter word of attempt ``a`` (1, 2, ...) of subchannel ``k``'s rare path."""
    return hi | (a << np.uint64(8)) | np.uint64(k)


@njit(cache=True)
def _exp_slow(w, k, c0, c1, c2, hi, k0, k1, a0):
    """The ziggurat's rare path for a word ``w`` of subchannel ``k`` rejected ``a0`` times
    (0: the first word): the tail of the base strip, the wedge test, and redraws from the
    counters ``g = 256 a + k`` of the attempts ``a = a0 + 1, ...``."""
    a = np.uint64(a0)
    while True:
        a += np.uint64(1)
        r0, r1, _, _ = philox4x32(c0, c1, c2, _redraw_counter(hi, a, k), k0, k1)
        x, ok, w = _attempt(w, r0, r1)
        if ok:
            return x


@njit(cache=True, inline="always")
def _exp1(w, k, c0, c1, c2, hi, k0, k1):
    """Exp(1) variate of the 32-bit word ``w`` (ziggurat fast path, else :func:`_exp_slow`)."""
    wi = np.int64(w)  # < 2^32: int64 arithmetic and conversion are the cheap ones
    iz = wi & 255
    j = wi >> 8
    if j < _KEI[iz]:
        return j * _WE[iz]
    return _exp_slow(w, k, c0, c1, c2, hi, k0, k1, 0)


@njit(cache=True)
def exp_gains(k0, k1, slot, tx_node, rx_node, out):
    """The fading power gains (Exp(1)) of the link ``tx_node -> rx_node`` in ``slot`` on
    subchannels ``0 .. out.size-1`` into ``out`` (module doc); ``(k0, k1)`` the run's key,
    32-bit words as ``uint64``."""
    s = np.uint64(slot)
    c0 = s & _MASK
    hi = (s >> _S32) << np.uint64(16)
    c1 = np.uint64(tx_node) & _MASK
    c2 = np.uint64(rx_node) & _MASK
    K = out.size
    for g in range((K + 3) // 4):
        r0, r1, r2, r3 = philox4x32(c0, c1, c2, hi | np.uint64(g), k0, k1)
        k = 4 * g
        out[k] = _exp1(r0, k, c0, c1, c2, hi, k0, k1)
        if k + 1 < K:
            out[k + 1] = _exp1(r1, k + 1, c0, c1, c2, hi, k0, k1)
        if k + 2 < K:
            out[k + 2] = _exp1(r2, k + 2, c0, c1, c2, hi, k0, k1)
        if k + 3 < K:
            out[k + 3] = _exp1(r3, k + 3, c0, c1, c2, hi, k0, k1)


@njit(cache=True)
def _philox_lanes(c0, c1, C2, C3, k0, k1, O, q0, q1):
    """:func:`philox4x32` of the counters ``(c0, c1, C2[q], C3[q])`` for the lanes
    ``q0 <= q < q1`` into ``O[:, q]`` (uint32 arrays; the other lanes untouched). One loop over
    independent lanes with no branch, which the compiler turns into SIMD code (several times
    faster than one call per counter). The rounds are :func:`philox4x32`'s written out: calling
    it here measured 10-40 % slower (tests/unit/test_fading.py checks both against the
    reference). The lane index is unsigned: with a signed one starting at ``q0`` numba's
    negative-index wrap-around test stays in the loop and keeps it scalar (5x slower)."""
    for qq in range(q1 - q0):
        q = np.uint64(q0 + qq)
        x0 = c0
        x1 = c1
        x2 = np.uint64(C2[q])
        x3 = np.uint64(C3[q])
        a0 = k0
        a1 = k1
        for _ in range(10):
            p0 = _PH_M0 * x0
            p1 = _PH_M1 * x2
            x0, x1, x2, x3 = ((p1 >> _S32) ^ x1 ^ a0, p1 & _MASK, (p0 >> _S32) ^ x3 ^ a1,
                              p0 & _MASK)
            a0 = (a0 + _PH_W0) & _MASK
            a1 = (a1 + _PH_W1) & _MASK
        O[0, q] = np.uint32(x0)
        O[1, q] = np.uint32(x1)
        O[2, q] = np.uint32(x2)
        O[3, q] = np.uint32(x3)


@njit(cache=True)
def lane_scratch(n_rx, n_subch):
    """Scratch arrays ``(C2, C3, O, rej)`` of :func:`exp_gains_to` for up to ``n_rx``
    receivers."""
    lanes = ((n_subch + 3) // 4) * n_rx
    return (np.empty(lanes, dtype=np.uint32), np.empty(lanes, dtype=np.uint32),
            np.empty((4, lanes), dtype=np.uint32), np.empty(n_rx * n_subch, dtype=np.int64))


@njit(cache=True)
def lane_counters(rx_nodes, slot, n_subch, C2, C3):
    """Fill the counter words of :func:`exp_gains_to` that depend on the receivers and on
    ``slot div 2^32`` only (so a block of slots fills them once)."""
    n = rx_nodes.size
    hi = (np.uint64(slot) >> _S32) << np.uint64(16)
    for g in range((n_subch + 3) // 4):
        for c in range(n):
            C2[g * n + c] = np.uint32(np.uint64(rx_nodes[c]) & _MASK)
            C3[g * n + c] = np.uint32(hi | np.uint64(g))


@njit(cache=True)
def exp_gains_to(k0, k1, slot, tx_node, rx_nodes, out, C2, C3, O, rej, need):
    """:func:`exp_gains` of the links ``tx_node -> rx_nodes[c]`` for every c into
    ``out[:, c]`` (``out`` (subchannels, receivers): the layout of the slot kernel, whose
    inner loops run over the receivers; same values), on the subchannels ``k`` with
    ``need[k]`` only (the other rows of ``out`` are left as they are): the Philox words of the
    groups of four subchannels that hold a needed one, for all receivers in one SIMD pass per
    run of consecutive groups (:func:`_philox_lanes`), and the ziggurat of the needed
    subchannels' words. A value is a function of its coordinates only, so the mask changes
    which values are computed, not any value. ``C2``, ``C3``: from :func:`lane_counters` for
    these receivers and slot; ``O``, ``rej`` scratch (:func:`lane_scratch`)."""
    n = rx_nodes.size
    K = out.shape[0]
    G = (K + 3) // 4
    s = np.uint64(slot)
    c0 = s & _MASK
    c1 = np.uint64(tx_node) & _MASK
    g = 0
    while g < G:
        if not _group_needed(need, g, K):
            g += 1
            continue
        g1 = g + 1
        while g1 < G and _group_needed(need, g1, K):
            g1 += 1
        _philox_lanes(c0, c1, C2, C3, k0, k1, O, g * n, g1 * n)
        g = g1
    slow = 0
    for k in range(K):
        if not need[k]:
            continue
        row = O[k & 3, (k >> 2) * n:(k >> 2) * n + n]
        dst = out[k]
        for c in range(n):
            wi = np.int64(row[c])
            iz = wi & 255
            j = wi >> 8
            if j < _KEI[iz]:
                dst[c] = j * _WE[iz]
            else:
                rej[slow] = k * n + c
                slow += 1
    if slow:  # the rare path apart, so that the common loop stays free of calls
        _rare_paths(k0, k1, c0, c1, (s >> _S32) << np.uint64(16), rx_nodes, out, O, rej,
                    slow)


@njit(cache=True, inline="always")
def _group_needed(need, g, K):
    """Whether one of the subchannels ``4 g .. 4 g + 3`` (those below ``K``) is needed."""
    for k in range(4 * g, min(4 * g + 4, K)):
        if need[k]:
            return True
    return False


@njit(cache=True)
def _rare_paths(k0, k1, c0, c1, hi, rx_nodes, out, O, rej, slow):
    """The ``slow`` rejected words of :func:`exp_gains_to` (``rej``: their flat indices
    ``k n + c`` into ``out``) through the ziggurat's rare path: their first redraws in one
    lane pass, the few still rejected one by one (:func:`_exp_slow`); the values
    :func:`exp_gains` gives."""
    n = rx_nodes.size
    cs = np.empty(slow, dtype=np.int64)
    ks = np.empty(slow, dtype=np.int64)
    C2 = np.empty(slow, dtype=np.uint32)
    C3 = np.empty(slow, dtype=np.uint32)
    R = np.empty((4, slow), dtype=np.uint32)
    for e in range(slow):
        k, c = divmod(rej[e], n)
        cs[e] = c
        ks[e] = k
        C2[e] = np.uint32(np.uint64(rx_nodes[c]) & _MASK)
        C3[e] = np.uint32(_redraw_counter(hi, np.uint64(1), k))
    _philox_lanes(c0, c1, C2, C3, k0, k1, R, 0, slow)
    for e in range(slow):
        c, k = cs[e], ks[e]
        w = np.uint64(O[k & 3, (k >> 2) * n + c])
        x, ok, w = _attempt(w, np.uint64(R[0, e]), np.uint64(R[1, e]))
        out[k, c] = x if ok else _exp_slow(w, k, c0, c1, np.uint64(C2[e]), hi, k0, k1, 1)


def run_key(seed_sequence: np.random.SeedSequence) -> tuple[np.uint64, np.uint64]:
    """The 64-bit Philox key (two 32-bit words as ``uint64``) of a run's fading, from the
    SeedSequence of its ``"fading"`` stream."""
    w = seed_sequence.generate_state(2, dtype=np.uint32)
    return np.uint64(w[0]), np.uint64(w[1])
