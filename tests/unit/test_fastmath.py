"""The arithmetic ``log10`` / ``lin_to_db`` / ``exp`` / ``exp10`` / ``db_to_lin`` of
:mod:`sgcp_des.radio.fastmath`: their error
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
ULP_BOUND = {"log10": 1.0, "lin_to_db": 1.5, "exp": 1.0, "exp10": 1.0}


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
_map_exp = _mapped(fm.exp)
_map_exp10 = _mapped(fm.exp10)
_map_db_to_lin = _mapped(fm.db_to_lin)
#: the C library's ``log10`` in the same loop: the generated-code check must flag it
_map_libm_log10 = _mapped(njit(lambda v: np.log10(v)))


def _ref(name: str, v: float) -> Decimal:
    with localcontext() as ctx:
        ctx.prec = 40
        d = Decimal(v)
        if name == "log10":
            return d.log10()
        if name == "exp":
            return d.exp()
        if name == "exp10":
            return Decimal(10) ** d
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
        if (abs(fr) > 2.2250738585072014e-308 and abs(Decimal(fr)) > abs(r)
                and math.frexp(abs(fr))[0] == 0.5):  # (subnormals: one ulp throughout)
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


def _exp_inputs() -> np.ndarray:
    """The whole range, the refresh's (``-d / d_corr``: -3 .. 0), the reduction's edges
    (multiples of ``ln 2`` and their midpoints), the overflow and subnormal edges."""
    rng = np.random.default_rng(12)
    ln2 = math.log(2.0)
    edges = _neighbours([0.0, 2.0 ** -28, -(2.0 ** -28), ln2 / 2, -ln2 / 2, 1.5 * ln2,
                         -1.5 * ln2, 1.0, -1.0, 709.78, 709.782712893383973096,
                         -708.39641853226410622, -745.13321910194110842 + 1e-12, -745.0]
                        + [k * ln2 for k in range(-1070, 1023, 53)]
                        + [(k + 0.5) * ln2 for k in range(-1070, 1023, 53)])
    edges = edges[(edges > -745.13) & (edges < 709.78)]
    return np.concatenate([rng.uniform(-745.0, 709.0, 3000), rng.uniform(-3.0, 0.0, 2000),
                           edges])


def _exp10_inputs() -> np.ndarray:
    """The whole range, the refresh's (mean gains -200 .. 10 dB over 10), the reduction's
    edges (multiples of ``log10 2`` and their midpoints), the overflow and subnormal edges."""
    rng = np.random.default_rng(13)
    l2 = math.log10(2.0)
    edges = _neighbours([0.0, 1e-20, -1e-20, 1.0, -1.0, 2.0, -12.0, 308.25, -307.0,
                         -323.3, -310.0]
                        + [k * l2 for k in range(-1070, 1023, 53)]
                        + [(k + 0.5) * l2 for k in range(-1070, 1023, 53)])
    edges = edges[(edges > -323.6) & (edges < 308.25)]
    return np.concatenate([rng.uniform(-323.0, 308.0, 3000), rng.uniform(-20.0, 1.0, 2000),
                           edges])


CASES = {"log10": (_map_log10, _log10_inputs, np.log10),
         "lin_to_db": (_map_lin_to_db, _lin_to_db_inputs, lambda v: 10.0 * np.log10(v)),
         "exp": (_map_exp, _exp_inputs, np.exp),
         "exp10": (_map_exp10, _exp10_inputs, lambda v: np.power(10.0, v))}


@pytest.mark.parametrize("name", sorted(CASES))
def test_error_within_the_stated_bound(name: str) -> None:
    """Below the stated bound (log10, exp, exp10 1 ulp, lin_to_db 1.5 ulp) of the exact value
    over random and adversarial inputs (observed on this machine: log10 0.60, lin_to_db 1.19,
    exp and exp10 about 0.81), and within 2 ulp of the C library's value."""
    fn, inputs, lib = CASES[name]
    x = inputs()
    y = fn(x)
    err = _ulp_errors(name, x, y)
    assert err.max() < ULP_BOUND[name], (name, x[np.argmax(err)], err.max())
    with np.errstate(all="ignore"):
        want = lib(x)
    normal = np.abs(want) >= 2.2250738585072014e-308
    assert _ulp_distance(y[normal], want[normal]).max() <= 2


@pytest.mark.parametrize("name", ["exp", "exp10"])
def test_overflow_and_underflow_edges(name: str) -> None:
    """200 doubles on each side of the overflow threshold, of the start of the subnormal
    results and of the last input that does not round to 0: ``inf`` and ``0`` exactly where
    the exact value rounds to them, every other result within the stated bound."""
    fn = CASES[name][0]
    edges = {"exp": [709.782712893383973096, -708.39641853226410622, -745.13321910194110842],
             "exp10": [308.25471555991675, -307.6526555685888, -323.60724533877976]}[name]
    x = np.unique(_neighbours(edges, n=200))
    with np.errstate(over="ignore"):  # plain Python (NUMBA_DISABLE_JIT=1): numpy scalars
        y = fn(x)
    rounded = np.array([float(_ref(name, v)) for v in x.tolist()])  # inf beyond DBL_MAX
    inner = np.isfinite(rounded) & (rounded != 0.0)
    assert inner.any() and not inner.all()
    np.testing.assert_array_equal(y == 0.0, rounded == 0.0)  # (0 for 2^-1074 is < 1 ulp)
    np.testing.assert_array_equal(y == math.inf, rounded == math.inf)
    assert _ulp_errors(name, x[inner], y[inner]).max() < ULP_BOUND[name]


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
    assert fm.exp(-inf) == 0.0 and fm.exp(inf) == inf and math.isnan(fm.exp(nan))
    assert fm.exp(0.0) == 1.0 and fm.exp(-0.0) == 1.0
    assert fm.exp(709.79) == inf and fm.exp(-745.14) == 0.0
    assert fm.exp(-745.1) == 5e-324 and fm.exp(-740.0) == math.exp(-740.0)  # subnormals
    assert fm.exp(709.78) == math.exp(709.78)
    assert fm.exp10(-inf) == 0.0 and fm.exp10(inf) == inf and math.isnan(fm.exp10(nan))
    assert fm.exp10(308.26) == inf and fm.exp10(-323.7) == 0.0
    assert fm.exp10(-323.3) == 5e-324
    for n in range(0, 23):  # exact powers of ten
        assert fm.exp10(float(n)) == 10.0 ** n
    assert fm.db_to_lin(0.0) == 1.0 and fm.db_to_lin(-30.0) == 1e-3
    assert fm.db_to_lin(-inf) == 0.0 and math.isnan(fm.db_to_lin(nan))


def test_db_to_lin_is_exp10_of_the_rounded_quotient() -> None:
    """``db_to_lin(x)`` is ``exp10(x / 10)`` bit for bit (the quotient rounded first, as the
    C-library formulation ``10.0 ** (x / 10.0)``), over the refresh's range of mean gains."""
    x = np.random.default_rng(7).uniform(-250.0, 40.0, 5000)
    np.testing.assert_array_equal(_map_db_to_lin(x), _map_exp10(x / 10.0))


@pytest.mark.parametrize("name", sorted(CASES))
def test_monotonic(name: str) -> None:
    """Non-decreasing over sorted inputs, dense runs of consecutive doubles included (the
    callers compare the results with thresholds): 40 after every 97th input, and (log10,
    lin_to_db) 60 on each side of the reduction's switch point in every normal binade."""
    fn, inputs, _ = CASES[name]
    runs = []
    for c in inputs()[::97]:
        run = [float(c)]
        for _ in range(40):
            run.append(math.nextafter(run[-1], math.inf))
        runs += run
    sw = np.array([fm.float_bits(v) for v in _switch_points(1)[:-3]], dtype=np.int64)
    switch = (sw[:, None] + np.arange(-60, 61, dtype=np.int64)[None, :]).ravel().view(np.float64)
    if name in ("exp", "exp10"):  # log10's switch points: exp and exp10 overflow there
        switch = switch[:0]
    x = np.unique(np.concatenate([inputs(), np.array(runs), switch]))
    y = fn(x)
    assert np.all(np.diff(y) >= 0.0)


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=5e-324, max_value=1.7976931348623157e308))
def test_log10_property(v: float) -> None:
    for name in ("log10", "lin_to_db"):
        y = getattr(fm, name)(v)
        assert _ulp_errors(name, np.array([v]), np.array([y]))[0] < ULP_BOUND[name]


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-745.0, max_value=709.0))
def test_exp_and_exp10_property(v: float) -> None:
    assert _ulp_errors("exp", np.array([v]), np.array([fm.exp(v)]))[0] < ULP_BOUND["exp"]
    w = v / 2.31
    assert _ulp_errors("exp10", np.array([w]), np.array([fm.exp10(w)]))[0] < ULP_BOUND["exp10"]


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
    sample = {"log10": _log10_inputs()[::7], "lin_to_db": _lin_to_db_inputs()[::7],
              "exp": _exp_inputs()[::7], "exp10": _exp10_inputs()[::7]}
    extra = [0.0, -0.0, -1.0, math.inf, -math.inf]
    payload = {k: v.tolist() + extra for k, v in sample.items()}
    payload["db_to_lin"] = np.random.default_rng(6).uniform(-250.0, 40.0, 300).tolist() + extra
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
    for fn in (_map_log10, _map_lin_to_db, _map_exp, _map_exp10, _map_db_to_lin):
        assert _libm_calls(fn) == []
        asm = "\n".join(fn.inspect_asm().values())
        assert "vfmadd" not in asm and "vfmsub" not in asm and "vfnmadd" not in asm
        if "avx2" in Path("/proc/cpuinfo").read_text():
            assert "vdivpd" in asm  # the division of the core, on packed doubles
