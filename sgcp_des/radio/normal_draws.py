"""Standard normal draws of a numpy ``Generator`` on PCG64, compiled (numba, ``cache=True``):
the values, their order and the generator's state afterwards are exactly those of
``gen.standard_normal(n)``, at about a third of its cost.

numpy draws a normal with its ziggurat (``random_standard_normal`` in numpy's
``distributions.c``) from ``next_uint64`` of the bit generator, a call through a function
pointer per draw, and negates half of them behind a branch that cannot be predicted. Here the
PCG64 step (XSL-RR 128/64: ``s <- s * M + inc`` mod 2^128, output ``rotr(hi ^ lo, s >> 122)``)
and the ziggurat's fast path are inlined in one loop, the sign applied by a multiplication with
+-1.0 (exact: the same bits as ``-x``, also for 0). The ziggurat's rare rejection paths
(~0.7 % of draws) follow numpy's code step by step, with the C library's ``log1p``/``exp`` as
numpy. The ziggurat tables are numpy's (numba carries a copy for its own ``Generator``
support, whose draws also equal numpy's).

With ``NUMBA_DISABLE_JIT=1``, a bit generator other than PCG64, an ``out`` other than a
contiguous 1-D float64 array, or without numba's tables (a private module,
``numba.np.random._constants``, that a numba release may move), numpy draws them."""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.extending import intrinsic

try:  # numba's private copy of numpy's ziggurat tables: numpy's own draws if it is gone
    from numba.np.random import _constants as _zig

    _TABLES = all(len(getattr(_zig, t)) == 256 for t in ("ki_double", "wi_double", "fi_double"))
except (ImportError, AttributeError):
    _zig = None  # type: ignore[assignment]
    _TABLES = False

#: PCG64's 128-bit LCG multiplier (numpy's ``PCG_DEFAULT_MULTIPLIER_HIGH`` / ``_LOW``)
_MUL_HI = np.uint64(2549297995355413924)
_MUL_LO = np.uint64(4865540595714422341)
#: numpy's ziggurat tables for doubles (256 layers); ``ki`` as int64 (all below 2^52), so
#: the 52-bit sample converts to a double in one instruction (without numba's tables,
#: placeholders: the kernels are then never called)
if _TABLES:
    _KI = np.asarray(_zig.ki_double, dtype=np.uint64).astype(np.int64)
    _WI = np.asarray(_zig.wi_double, dtype=np.float64)
    _FI = np.asarray(_zig.fi_double, dtype=np.float64)
    _NOR_R = float(_zig.ziggurat_nor_r)
    _NOR_INV_R = float(_zig.ziggurat_nor_inv_r)
else:
    _KI, _WI, _FI = np.zeros(256, dtype=np.int64), np.zeros(256), np.zeros(256)
    _NOR_R = _NOR_INV_R = 0.0
#: 2^-53: numpy's ``next_double`` is ``(next_uint64 >> 11) * 2^-53``
_TWO_M53 = 1.0 / 9007199254740992.0
_MASK64 = (1 << 64) - 1


@intrinsic
def _mulhi(typingctx, a, b):
    """High 64 bits of the 128-bit product of two uint64 (one ``mul`` instruction)."""
    sig = types.uint64(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
        return builder.trunc(builder.lshr(p, ir.Constant(i128, 64)), ir.IntType(64))

    return sig, codegen


@njit(cache=True, inline="always")
def _step(hi, lo, inc_hi, inc_lo):
    """PCG64's state ``(hi, lo)`` after one step ``s * M + inc`` (mod 2^128)."""
    m_lo = lo * _MUL_LO
    m_hi = hi * _MUL_LO + lo * _MUL_HI + _mulhi(lo, _MUL_LO)
    n_lo = m_lo + inc_lo
    carry = np.uint64(1) if n_lo < m_lo else np.uint64(0)
    return m_hi + inc_hi + carry, n_lo


@njit(cache=True, inline="always")
def _output(hi, lo):
    """PCG64's 64-bit output of state ``(hi, lo)``: ``rotr(hi ^ lo, hi >> 58)``."""
    x = hi ^ lo
    rot = hi >> np.uint64(58)
    return (x >> rot) | (x << ((np.uint64(64) - rot) & np.uint64(63)))


@njit(cache=True, inline="always")
def _double(r):
    """numpy's ``next_double`` of the raw draw ``r``: a uniform in [0, 1)."""
    return np.int64(r >> np.uint64(11)) * _TWO_M53


@njit(cache=True)
def _rejected(hi, lo, inc_hi, inc_lo, r):
    """numpy's ziggurat continued from the raw draw ``r`` that missed the fast path: returns
    the normal and the state after the draws it took (the same as numpy's)."""
    while True:
        idx = np.intp(r & np.uint64(0xFF))
        rabs = np.int64((r >> np.uint64(9)) & np.uint64(0x000FFFFFFFFFFFFF))
        x = rabs * _WI[idx]
        if (r >> np.uint64(8)) & np.uint64(1):
            x = -x
        if rabs < _KI[idx]:
            return x, hi, lo
        if idx == 0:  # the base layer's tail beyond r (Marsaglia's method)
            while True:
                hi, lo = _step(hi, lo, inc_hi, inc_lo)
                xx = -_NOR_INV_R * np.log1p(-_double(_output(hi, lo)))
                hi, lo = _step(hi, lo, inc_hi, inc_lo)
                yy = -np.log1p(-_double(_output(hi, lo)))
                if yy + yy > xx * xx:
                    break
            if (rabs >> 8) & 1:
                return -(_NOR_R + xx), hi, lo
            return _NOR_R + xx, hi, lo
        hi, lo = _step(hi, lo, inc_hi, inc_lo)
        u = _double(_output(hi, lo))
        if (_FI[idx - 1] - _FI[idx]) * u + _FI[idx] < np.exp(-0.5 * x * x):
            return x, hi, lo
        hi, lo = _step(hi, lo, inc_hi, inc_lo)
        r = _output(hi, lo)


@njit(cache=True)
def _fill(state, out):
    """``out[:]`` standard normals from PCG64 state ``state = (hi, lo, inc_hi, inc_lo)``
    (uint64), whose ``hi, lo`` become the state after the last draw."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    for k in range(out.size):
        hi, lo = _step(hi, lo, inc_hi, inc_lo)
        r = _output(hi, lo)
        idx = np.intp(r & np.uint64(0xFF))
        rabs = np.int64((r >> np.uint64(9)) & np.uint64(0x000FFFFFFFFFFFFF))
        # the sign bit as +-1.0: numpy's branch on it is mispredicted every other draw
        sign = 1.0 - 2.0 * np.float64(np.int64((r >> np.uint64(8)) & np.uint64(1)))
        x = rabs * _WI[idx] * sign
        if rabs >= _KI[idx]:
            x, hi, lo = _rejected(hi, lo, inc_hi, inc_lo, r)
        out[k] = x
    state[0] = hi
    state[1] = lo


def _compiled() -> bool:
    """Whether the compiled draws are available: numba compiles (not ``NUMBA_DISABLE_JIT=1``)
    and its ziggurat tables were found."""
    return _TABLES and not getattr(numba.config, "DISABLE_JIT", False)


def standard_normal_into(gen: np.random.Generator, out: np.ndarray) -> None:
    """Fill ``out`` (1-D float64, contiguous) with ``gen.standard_normal(out.size)``'s values,
    advancing ``gen`` as that call would (compiled for PCG64, numpy's call otherwise)."""
    bitgen = gen.bit_generator
    if (not _compiled() or type(bitgen) is not np.random.PCG64 or out.size == 0
            or out.dtype != np.float64 or out.ndim != 1 or not out.flags.c_contiguous):
        gen.standard_normal(out=out)
        return
    st = bitgen.state
    s, inc = st["state"]["state"], st["state"]["inc"]
    state = np.array([s >> 64, s & _MASK64, inc >> 64, inc & _MASK64], dtype=np.uint64)
    _fill(state, out)
    # has_uint32 / uinteger (next32's buffered half) are kept: next64 does not touch them
    st["state"]["state"] = (int(state[0]) << 64) | int(state[1])
    bitgen.state = st


def warm_up() -> None:
    """Load (or compile) the kernel."""
    if _compiled():
        _fill(np.array([0, 0, 0, 1], dtype=np.uint64), np.zeros(1))
