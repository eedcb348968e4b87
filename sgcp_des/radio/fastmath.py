# Ported from FreeBSD msun src/e_log10.c + src/k_log.h, via musl libc src/math/log10.c.
# Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
# Developed at SunSoft, a Sun Microsystems, Inc. business.
# Permission to use, copy, modify, and distribute this
# software is freely granted, provided that this notice
# is preserved.
# musl changes: Copyright (c) 2005-2020 Rich Felker, et al.; MIT licence (musl COPYRIGHT).
# (The reduction ``hx += 0x3ff00000 - 0x3fe6a09e`` is musl's form. The branch-free
# rewrite, the selects for special values and the bit-cast helpers are this project's.)
"""``log10`` as pure double-precision arithmetic (numba), for hot loops.

The slot kernel (:mod:`~sgcp_des.radio.physics`) converts two values per (TB, radio) pair
to dB (the PSSCH-RSRP in dBm, the SINR in dB). As a C-library call, ``log10`` is opaque to
LLVM: a scalar call (about 14 ns here) that also keeps the surrounding loop scalar. Written
here as bit casts, integer and floating-point arithmetic without jumps (special values
chosen by selects at the end), the function inlines and a loop of it vectorises (AVX2:
about 4 ns per value for :func:`log10`, measured with a loop like the test's ``_map_log10``
over 1e6 values). Scalar, it is no faster than glibc's: use it where the loop can vectorise.

Method (a port of FreeBSD's / musl's ``e_log10.c``; licence notice above):
``x = 2^k m``, ``m`` in ``[sqrt(2)/2, sqrt(2))`` by a bit cast (the switch is at the high
word ``0x3FF6A09E``, low word 0, a little below ``sqrt(2)``), then
``log(1 + f) = f - f^2/2 + s (f^2/2 + R(s^2))``, ``s = f / (2 + f)``, ``R`` a degree-14
(even) minimax polynomial; the sum is carried as ``hi + lo`` (``hi`` with its low 32 bits
cleared) through the products with ``1/ln 10`` and ``log10 2`` split in two.
:func:`lin_to_db` is ``10 log10(x)``, the product the callers used around the C library.

Error bounds (``tests/unit/test_fastmath.py`` measures them against a 40-digit decimal
reference over random and adversarial inputs, the reduction's switch points included):
:func:`log10` < 1 ulp of the exact value (observed maxima 0.60 ulp on the test's inputs,
0.56 at the switch point +-10 doubles in all 2046 binades; glibc's ``log10`` reaches 1.6 ulp
near 1), :func:`lin_to_db` < 1.5 ulp of the exact ``10 log10 x`` (observed 1.19 ulp); both
within 2 ulp of the C library's result. Both are monotonic (non-decreasing;
tested on dense runs of consecutive doubles), as threshold comparisons on their results
assume. The bounds are measured, not proved: FreeBSD's error analysis covers its own
branching code, not this rewrite.

Special values: ``log10(+0) = log10(-0) = -inf``, ``log10(x < 0) = nan``, ``log10(inf) =
inf``, ``log10(nan) = nan``, ``log10(1) = 0`` exactly, subnormals are scaled by ``2^54``
first.

Determinism: the functions compile without ``fastmath`` (LLVM neither reassociates nor
contracts into FMA, so the compiled code rounds every operation as written) and run
unchanged as plain Python with ``NUMBA_DISABLE_JIT=1``, the bit casts then going through
:mod:`struct`: both give the same bits (tested). There is no float-to-int conversion (the
exponent comes from the bit cast), the integer arithmetic stays within int64 and shifts are
arithmetic in both. A calling loop vectorises only under ``error_model="numpy"`` (the
default inserts a zero-divisor test before each division).
"""

from __future__ import annotations

import struct

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.extending import intrinsic, overload

_INF = float("inf")
_NAN = float("nan")


def float_bits(x: float) -> int:
    """The IEEE-754 binary64 bits of ``x`` as a signed 64-bit integer (plain Python:
    :mod:`struct`; compiled: an LLVM bit cast, no memory round trip)."""
    return int(struct.unpack("<q", struct.pack("<d", float(x)))[0])


def bits_float(i: int) -> float:
    """The double whose IEEE-754 binary64 bits are the signed 64-bit integer ``i``."""
    return float(struct.unpack("<d", struct.pack("<q", int(i)))[0])


@intrinsic
def _bitcast_f64_i64(typingctx, x):
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def _bitcast_i64_f64(typingctx, i):
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@overload(float_bits, inline="always")
def _float_bits_nb(x):
    def impl(x):
        return _bitcast_f64_i64(float(x))
    return impl


@overload(bits_float, inline="always")
def _bits_float_nb(i):
    def impl(i):
        return _bitcast_i64_f64(np.int64(i))
    return impl


# log10 (e_log10.c)
_IVLN10HI = 4.34294481878168880939e-01  # 0x3fdbcb7b15200000
_IVLN10LO = 2.50829467116452752298e-11  # 0x3dbb9438ca9aadd5
_LOG10_2HI = 3.01029995663611771306e-01  # 0x3FD34413509F6000
_LOG10_2LO = 3.69423907715893078616e-13  # 0x3D59FEF311F12B36
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_TWO54 = 18014398509481984.0  # 2^54
_HI32 = -4294967296  # ~0xffffffff: clears the low 32 bits
_TWO52_BITS = 0x4330000000000000  # bits of 2^52
_TWO52_1023 = 4503599627371519.0  # 2^52 + 1023


@njit(cache=True, inline="always")
def log10(x: float) -> float:
    """``log10(x)`` of a double, < 1 ulp (method, domain and special values: module doc)."""
    # one branch-free path for every input (selects, no jumps: a loop of calls vectorises);
    # subnormals scaled by 2^54 first, the special values chosen at the end
    bits = float_bits(x)
    sub = bits < 0x0010000000000000  # zero, subnormal, negative or negative nan
    xs = x * _TWO54 if sub else x
    bits = float_bits(xs)
    hx = (bits >> 32) & 0x7FFFFFFF
    # m in [sqrt(2)/2, sqrt(2)): the offset carries a mantissa above sqrt(2) into the exponent
    hx += 0x3FF00000 - 0x3FE6A09E
    kb = hx >> 20  # k + 1023
    hx = (hx & 0x000FFFFF) + 0x3FE6A09E
    m = bits_float((hx << 32) | (bits & 0xFFFFFFFF))
    # k as a double without an int64 -> double conversion (none in AVX2): 2^52 + kb exactly
    dk = bits_float(_TWO52_BITS | kb) - _TWO52_1023
    dk = dk - 54.0 if sub else dk
    f = m - 1.0
    hfsq = 0.5 * f * f
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hi = bits_float(float_bits(f - hfsq) & _HI32)
    lo = f - hi - hfsq + s * (hfsq + r)
    val_hi = hi * _IVLN10HI
    y = dk * _LOG10_2HI
    val_lo = dk * _LOG10_2LO + (lo + hi) * _IVLN10LO + lo * _IVLN10HI
    w = y + val_hi
    val_lo += (y - w) + val_hi
    res = val_lo + w
    res = 0.0 if bits == 0x3FF0000000000000 else res
    res = x + x if not x < _INF else res  # inf, nan
    res = _NAN if x < 0.0 else res
    return -_INF if x == 0.0 else res


@njit(cache=True, inline="always")
def lin_to_db(x: float) -> float:
    """``10 log10(x)``: a power ratio or power (linear, mW) in dB (dBm); ``0 -> -inf``,
    negative or nan ``-> nan``. < 1.5 ulp of the exact ``10 log10 x`` (:func:`log10`'s error
    plus the product's rounding; observed 1.19 ulp), within 2 ulp of ``10 * np.log10(x)``."""
    return 10.0 * log10(x)


# ---------------------------------------------------------------------------------------------
# exp, exp10 and db_to_lin (the mean-gain refresh, :mod:`~sgcp_des.radio.gain_kernels`):
# ports of FreeBSD's / musl's ``e_exp.c`` (licence notice above), branch-free as log10.
#
# * :func:`exp` -- ``x = k ln2 + r``, ``|r| <= ln2 / 2`` (``k`` rounded by the shifter
#   ``1.5 2^52``, whose low bits are then ``k``: no float -> int64 conversion, none in AVX2),
#   ``ln2`` split in two (``k ln2_hi`` exact), ``exp(r) = 1 + r + r c / (2 - c)``,
#   ``c = r - r^2 P(r^2)`` (degree-10 minimax), then ``2^k`` as two normal powers of two built
#   in the exponent field (a subnormal result is rounded once).
# * :func:`exp10` -- ``x = k log10(2) + r`` (``log10(2)`` split in two, ``k log10_2_hi``
#   exact), ``y = r ln 10`` as an exact double-double product (Dekker's split, no FMA), then
#   the core of :func:`exp` on ``y`` and ``2^k``.
# * :func:`db_to_lin` -- ``exp10(x / 10)``: the quotient rounded first, as ``10.0 ** (x /
#   10.0)`` did with the C library.
#
# Error bounds (tests/unit/test_fastmath.py, the 40-digit reference as for log10): exp and
# exp10 < 1 ulp of the exact value (observed maxima about 0.81 ulp), within 2 ulp of the C
# library's ``exp`` / ``pow(10, x)``; both monotonic (non-decreasing; tested). Special values:
# ``exp(-inf) = 0``, ``exp(inf) = inf``, ``exp(nan) = nan``, ``inf`` above 709.78 (overflow),
# subnormal results for ``-745.13 < x < -708.39`` (rounded once), ``0`` below; ``exp10``
# likewise (``inf`` above 308.25, ``0`` below -323.6). Compiled and plain-Python bits agree
# (tested), as for log10.

_LN2HI = 6.93147180369123816490e-01  # 0x3fe62e42fee00000
_LN2LO = 1.90821492927058770002e-10  # 0x3dea39ef35793c76
_INVLN2 = 1.44269504088896338700e+00
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08
_EXP_OVER = 709.782712893383973096
_EXP_UNDER = -745.13321910194110842
_LOG2_10 = 3.32192809488736218171e+00
_LN10 = 2.30258509299404590109e+00  # 0x40026bb1bbb55516
_LN10LO = -2.17075622338224935e-16  # ln 10 - _LN10
_SPLIT = 134217729.0  # 2^27 + 1 (Veltkamp)
_LN10_C1 = 2.3025850653648376  # _LN10's upper 26 bits (Veltkamp split)
_LN10_C2 = _LN10 - _LN10_C1  # its lower bits, exact
_SHIFTER = 6755399441055744.0  # 1.5 2^52: x + it rounds x to an integer in the low bits
_EXP10_OVER = 308.25471555991674
_EXP10_UNDER = -323.60724533877976


@njit(cache=True, inline="always")
def _exp_reduced(hi: float, lo: float, k: int) -> float:
    """``2^k exp(hi - lo)`` for ``|hi - lo| <= ln2 / 2`` (about; ``lo`` the small correction
    of the reduction) and ``-1077 < k < 1025``: ``2^k`` as two normal factors
    ``2^(k >> 1) 2^(k - (k >> 1))``, the first product exact, so a subnormal result is
    rounded once."""
    r = hi - lo
    rr = r * r
    c = r - rr * (_P1 + rr * (_P2 + rr * (_P3 + rr * (_P4 + rr * _P5))))
    y = 1.0 + (r * c / (2.0 - c) - lo + hi)
    k1 = k >> 1
    return (y * bits_float((0x3FF + k1) << 52)) * bits_float((0x3FF + k - k1) << 52)


@njit(cache=True, inline="always")
def exp(x: float) -> float:
    """``e^x`` of a double, < 1 ulp (method, domain and special values: the comment above
    the constants)."""
    # k = round(x / ln2) by the shifter 1.5 2^52: its low bits are k (no float -> int64
    # conversion, none in AVX2); one branch-free path, the special values chosen at the end
    xc = -746.0 if x < -746.0 else x  # keeps k in the exponent range; nan stays nan
    xc = 710.0 if xc > 710.0 else xc
    t = _INVLN2 * xc + _SHIFTER
    k = ((float_bits(t) & 0xFFFFFFFF) ^ 0x80000000) - 0x80000000  # low 32 bits, signed
    dk = t - _SHIFTER
    res = _exp_reduced(xc - dk * _LN2HI, dk * _LN2LO, k)
    res = _INF if x > _EXP_OVER else res
    res = 0.0 if x < _EXP_UNDER else res
    return x if x != x else res


@njit(cache=True, inline="always")
def exp10(x: float) -> float:
    """``10^x`` of a double, < 1 ulp (method, domain and special values: the comment above
    the constants)."""
    xc = -324.0 if x < -324.0 else x
    xc = 309.0 if xc > 309.0 else xc
    t = _LOG2_10 * xc + _SHIFTER
    k = ((float_bits(t) & 0xFFFFFFFF) ^ 0x80000000) - 0x80000000
    dk = t - _SHIFTER
    # xc - k log10_2_hi is exact (Sterbenz; k log10_2_hi exact, |k| < 2^13)
    r_hi = xc - dk * _LOG10_2HI
    r_lo = dk * _LOG10_2LO
    r = r_hi - r_lo
    r_err = (r_hi - r) - r_lo  # r + r_err = x - k log10(2) to ~2^-106 relative
    # y_hi + y_lo = r ln 10 exactly (Dekker's product of two split doubles)
    y_hi = r * _LN10
    t = _SPLIT * r
    r1 = t - (t - r)
    r2 = r - r1
    y_lo = ((r1 * _LN10_C1 - y_hi) + r1 * _LN10_C2 + r2 * _LN10_C1) + r2 * _LN10_C2
    y_lo += r_err * _LN10 + r * _LN10LO
    # exp(y_hi + y_lo): the reduced core takes hi - lo
    res = _exp_reduced(y_hi, -y_lo, k)
    res = _INF if x > _EXP10_OVER else res
    res = 0.0 if x < _EXP10_UNDER else res
    return x if x != x else res


@njit(cache=True, inline="always")
def db_to_lin(x_db: float) -> float:
    """``10 ** (x / 10)``: dB (dBm) to linear (mW); ``-inf -> 0``, ``nan -> nan``. The
    quotient by 10 is rounded first, as ``10.0 ** (x / 10.0)`` did with the C library."""
    return exp10(x_db / 10.0)

