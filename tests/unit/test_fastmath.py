"""The arithmetic ``log10`` / ``lin_to_db`` of :mod:`sgcp_des.radio.fastmath`: their error
against a 40-digit decimal reference (the bounds the module states), their distance to the C
library, the special values, monotonicity, the same bits compiled and as plain Python, and
the generated code (no C-library call, no FMA)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from decimal import Decimal, localcontext
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from sgcp_des.radio import fastmath as fm

ROOT = Path(__file__).resolve().parents[2]
JIT = os.environ.get("NUMBA_DISABLE_JIT", "0") != "1"

#: the module's stated bounds, ulp of the exact value
ULP_BOUND = {"log10": 1.0, "lin_to_db": 1.5}


def _mapped(f):
    """``f`` over an array in a compiled loop (the loop whose generated code is checked)."""
    @njit(error_model="numpy")
    def loop(x):
        out = np.empty_like(x)
        for i in range(x.size):
            out[i] = f(x[i])
        return out
    return loop


_map_log10 = _mapped(fm.log10)
_map_lin_to_db = _mapped(fm.lin_to_db)
#: the C library's ``log10`` in the same loop: the generated-code check must flag it
_map_libm_log10 = _mapped(njit(lambda v: np.log10(v)))


def _ref(name: str, v: float) -> Decimal:
    with localcontext() as ctx:
        ctx.prec = 40
        d = Decimal(v)
        if name == "log10":
            return d.log10()
        return 10 * d.log10()  # lin_to_db


def _ulp_errors(name: str, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``|y - f(x)| / ulp(f(x))`` with ``f(x)`` the 40-digit reference and the ulp that of
    the exact value's binade (``float(f(x))`` may round up to the next power of two, whose
    ulp is twice as large)."""
    out = np.empty(x.size)
    for k, (v, w) in enumerate(zip(x.tolist(), y.tolist(), strict=True)):
        r = _ref(name, v)
        fr = float(r)
        ulp = math.ulp(fr)
        if fr != 0.0 and abs(Decimal(fr)) > abs(r) and math.frexp(abs(fr))[0] == 0.5:
            ulp /= 2.0
        out[k] = float(abs(Decimal(w) - r) / Decimal(ulp))
    return out


def _ulp_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in ulp between doubles of the same sign (their ordered bit patterns)."""
    return np.abs(a.view(np.int64) - b.view(np.int64))


def _neighbours(points, n=3):
    """Every point and its ``n`` neighbouring doubles on each side."""
    out = []
    for p in points:
        up = dn = float(p)
        out.append(up)
        for _ in range(n):
            up = math.nextafter(up, math.inf)
            dn = math.nextafter(dn, -math.inf)
            out += [up, dn]
    return np.array(out)


#: bits of the reduction's switch point in ``[1, 2)``: high word ``0x3FF6A09E``, low word 0
#: (a little below sqrt(2)); ``m`` above it is halved and ``k`` incremented
_SWITCH_BITS = 0x3FF6A09E00000000


def _switch_points(step: int) -> list[float]:
    """The switch point times ``2^e`` for every ``step``-th normal binade, and a few in the
    subnormal range (there the input is scaled by ``2^54`` first)."""
    pts = [fm.bits_float(_SWITCH_BITS + ((e - 0x3FF) << 52)) for e in range(1, 2047, step)]
    return pts + [math.ldexp(fm.bits_float(_SWITCH_BITS), e) for e in (-1030, -1045, -1060)]


def _log10_inputs() -> np.ndarray:
    rng = np.random.default_rng(11)
    wide = 10.0 ** rng.uniform(-307, 308, 3000)
    near_one = rng.uniform(0.7, 1.42, 2000)
    sub = rng.uniform(0.0, 2.2250738585072014e-308, 500)
    sub = sub[sub > 0.0]
    # the reduction's edges: powers of two, sqrt(2) 2^k, 1, powers of ten, the extremes
    edges = _neighbours([2.0 ** k for k in range(-1074, 1024, 37)]
                        + [math.sqrt(2.0) * 2.0 ** k for k in range(-1000, 1000, 101)]
                        + [1.0, 10.0, 1e-3, 1e-10, 1e20, 5e-324, 2.2250738585072014e-308,
                           1.7976931348623157e308, math.sqrt(0.5), math.sqrt(2.0)])
    switch = _neighbours(_switch_points(11), n=10)
    edges = np.concatenate([edges, switch])
    edges = edges[(edges > 0.0) & np.isfinite(edges)]
    return np.concatenate([wide, near_one, sub, edges])


def _lin_to_db_inputs() -> np.ndarray:
    """The kernel's ranges (SINR 1e-2 .. 1e4, RSRP 1e-14 .. 1e-9 mW), near 0 dB, and
    log10's."""
    rng = np.random.default_rng(14)
    return np.concatenate([10.0 ** rng.uniform(-2, 4, 2000), 10.0 ** rng.uniform(-14, -9, 1000),
                           rng.uniform(0.9, 1.1, 1000), _log10_inputs()[::3]])


CASES = {"log10": (_map_log10, _log10_inputs, np.log10),
         "lin_to_db": (_map_lin_to_db, _lin_to_db_inputs, lambda v: 10.0 * np.log10(v))}


@pytest.mark.parametrize("name", sorted(CASES))
def test_error_within_the_stated_bound(name: str) -> None:
    """Below the stated bound (log10 1 ulp, lin_to_db 1.5 ulp) of the exact value over random
    and adversarial inputs (observed on this machine: log10 0.60, lin_to_db 1.19), and
    within 2 ulp of the C library's value."""
    fn, inputs, lib = CASES[name]
    x = inputs()
    y = fn(x)
    err = _ulp_errors(name, x, y)
    assert err.max() < ULP_BOUND[name], (name, x[np.argmax(err)], err.max())
    with np.errstate(all="ignore"):
        want = lib(x)
    normal = np.abs(want) >= 2.2250738585072014e-308
    assert _ulp_distance(y[normal], want[normal]).max() <= 2


def test_special_values() -> None:
    inf, nan = math.inf, math.nan
    assert fm.log10(0.0) == -inf and fm.log10(-0.0) == -inf
    assert math.isnan(fm.log10(-1.0)) and math.isnan(fm.log10(-inf))
    assert math.isnan(fm.log10(-5e-324)) and math.isnan(fm.log10(nan))
    assert math.isnan(fm.log10(-nan))
    assert fm.log10(inf) == inf
    assert fm.log10(1.0) == 0.0 and math.copysign(1.0, fm.log10(1.0)) == 1.0
    assert fm.log10(5e-324) == math.log10(5e-324)
    for n in range(-22, 23):  # exact powers of ten give their exponent exactly
        assert fm.log10(10.0 ** n) == n
    assert fm.lin_to_db(0.0) == -inf and fm.lin_to_db(inf) == inf
    assert fm.lin_to_db(1.0) == 0.0 and math.isnan(fm.lin_to_db(nan))
    assert fm.lin_to_db(1e-3) == -30.0 and math.isnan(fm.lin_to_db(-1.0))


@pytest.mark.parametrize("name", sorted(CASES))
def test_monotonic(name: str) -> None:
    """Non-decreasing over sorted inputs, dense runs of consecutive doubles included (the
    callers compare the results with thresholds): 40 after every 97th input, and 60 on each
    side of the reduction's switch point in every normal binade."""
    fn, inputs, _ = CASES[name]
    runs = []
    for c in inputs()[::97]:
        run = [float(c)]
        for _ in range(40):
            run.append(math.nextafter(run[-1], math.inf))
        runs += run
    sw = np.array([fm.float_bits(v) for v in _switch_points(1)[:-3]], dtype=np.int64)
    switch = (sw[:, None] + np.arange(-60, 61, dtype=np.int64)[None, :]).ravel().view(np.float64)
    x = np.unique(np.concatenate([inputs(), np.array(runs), switch]))
    y = fn(x)
    assert np.all(np.diff(y) >= 0.0)


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=5e-324, max_value=1.7976931348623157e308))
def test_log10_property(v: float) -> None:
    for name in ("log10", "lin_to_db"):
        y = getattr(fm, name)(v)
        assert _ulp_errors(name, np.array([v]), np.array([y]))[0] < ULP_BOUND[name]


def test_bit_casts_round_trip() -> None:
    vals = [0.0, -0.0, 1.0, -2.5, 5e-324, math.inf, -math.inf, 1.7976931348623157e308]

    @njit
    def both(v):
        return fm.float_bits(v), fm.bits_float(fm.float_bits(v))

    for v in vals:
        bits = fm.float_bits(v)
        assert bits == int(np.array(v).view(np.int64))
        assert fm.bits_float(bits) == v or math.isnan(v)
        assert both(v) == (bits, fm.bits_float(bits))


_SCRIPT = """
import json, sys
import numpy as np
from sgcp_des.radio import fastmath as fm
x = json.loads(sys.stdin.read())
print(json.dumps({k: [float(getattr(fm, k)(v)).hex() for v in xs] for k, xs in x.items()}))
"""


@pytest.mark.skipif(not JIT, reason="compares the compiled functions with plain Python")
def test_plain_python_gives_the_compiled_bits() -> None:
    """With ``NUMBA_DISABLE_JIT=1`` (struct bit casts, Python floats) every function gives
    the compiled bits: no FMA contraction, no reassociation, the same integer steps."""
    sample = {"log10": _log10_inputs()[::7], "lin_to_db": _lin_to_db_inputs()[::7]}
    extra = [0.0, -0.0, -1.0, math.inf, -math.inf]
    payload = {k: v.tolist() + extra for k, v in sample.items()}
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _SCRIPT], input=json.dumps(payload),
                         capture_output=True, text=True, check=True, env=env, cwd=ROOT)
    got = json.loads(out.stdout)
    for k, xs in payload.items():
        compiled = [float(getattr(fm, k)(v)).hex() for v in xs]
        assert got[k] == compiled, k


#: C-library maths as the generated code names it: ``movabsq $log10, %r12`` / ``call
#: log10@PLT`` in the assembly, ``call double @llvm.log10.f64`` / ``@log10`` in the LLVM IR
_LIBM = r"(?:log10|log2|log1p|log|exp2|expm1|exp|pow)"
_LIBM_ASM = re.compile(rf"\$(?:{_LIBM})\b|\b(?:{_LIBM})@PLT\b|\bcall\w*\s+\*?(?:{_LIBM})\b")
_LIBM_IR = re.compile(rf"@(?:llvm\.)?(?:{_LIBM})(?:\.f64)?\(")


def _libm_calls(fn) -> list[str]:
    """Lines of ``fn``'s assembly and LLVM IR that call or load a C-library maths function."""
    fn(np.ones(4))
    lines = "\n".join(fn.inspect_asm().values()).splitlines()
    found = [ln.strip() for ln in lines if _LIBM_ASM.search(ln)]
    lines = "\n".join(fn.inspect_llvm().values()).splitlines()
    return found + [ln.strip() for ln in lines if _LIBM_IR.search(ln)]


@pytest.mark.skipif(not JIT, reason="inspects the generated code")
def test_libm_check_flags_a_c_library_call() -> None:
    """The check of the next test finds numba's ``np.log10`` (the C library's) in a loop."""
    found = _libm_calls(_map_libm_log10)
    assert any("$log10" in ln or "log10@PLT" in ln for ln in found)  # the assembly
    assert any("@llvm.log10.f64(" in ln or "@log10(" in ln for ln in found)  # the IR


@pytest.mark.skipif(not JIT, reason="inspects the generated code")
def test_loop_vectorises_without_calls_or_fma() -> None:
    """A loop of each function compiles to AVX code without a call to the C library and
    without fused multiply-adds (which would change the bits)."""
    for fn in (_map_log10, _map_lin_to_db):
        assert _libm_calls(fn) == []
        asm = "\n".join(fn.inspect_asm().values())
        assert "vfmadd" not in asm and "vfmsub" not in asm and "vfnmadd" not in asm
        if "avx2" in Path("/proc/cpuinfo").read_text():
            assert "vdivpd" in asm  # the division of the core, on packed doubles
