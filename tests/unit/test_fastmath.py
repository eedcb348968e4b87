"""The arithmetic elementary functions of :mod:`sgcp_des.radio.fastmath`: their error against
a 40-digit decimal reference (the bound the module states), their distance to the C library,
the special values, monotonicity, and the same bits compiled and as plain Python."""

from __future__ import annotations

import json
import math
import os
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

#: the module's stated bound, ulp of the correctly rounded value
ULP_BOUND = 1.0


@njit(error_model="numpy")
def _map_log10(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = fm.log10(x[i])
    return out


@njit(error_model="numpy")
def _map_exp(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = fm.exp(x[i])
    return out


@njit(error_model="numpy")
def _map_exp10(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = fm.exp10(x[i])
    return out


def _ref(name: str, v: float) -> Decimal:
    with localcontext() as ctx:
        ctx.prec = 40
        d = Decimal(v)
        if name == "log10":
            return d.log10()
        if name == "exp":
            return d.exp()
        return Decimal(10) ** d


def _ulp_errors(name: str, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``|y - f(x)| / ulp(f(x))`` with ``f(x)`` the 40-digit reference."""
    out = np.empty(x.size)
    for k, (v, w) in enumerate(zip(x.tolist(), y.tolist(), strict=True)):
        r = _ref(name, v)
        out[k] = float(abs(Decimal(w) - r) / Decimal(math.ulp(float(r))))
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
    edges = edges[(edges > 0.0) & np.isfinite(edges)]
    return np.concatenate([wide, near_one, sub, edges])


def _exp_inputs() -> np.ndarray:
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
         "exp": (_map_exp, _exp_inputs, np.exp),
         "exp10": (_map_exp10, _exp10_inputs, lambda v: np.power(10.0, v))}


@pytest.mark.parametrize("name", sorted(CASES))
def test_error_within_the_stated_bound(name: str) -> None:
    """Below 1 ulp of the exact value over random and adversarial inputs (measured on this
    machine: log10 0.63, exp 0.81, exp10 0.81), and within 2 ulp of the C library's value."""
    fn, inputs, lib = CASES[name]
    x = inputs()
    y = fn(x)
    err = _ulp_errors(name, x, y)
    assert err.max() < ULP_BOUND, (name, x[np.argmax(err)], err.max())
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
    assert fm.db_to_lin(-inf) == 0.0 and fm.lin_to_db(0.0) == -inf
    assert fm.lin_to_db(1e-3) == -30.0 and math.isnan(fm.lin_to_db(-1.0))


@pytest.mark.parametrize("name", sorted(CASES))
def test_monotonic(name: str) -> None:
    """Non-decreasing over sorted inputs, dense runs of consecutive doubles included (the
    callers compare the results with thresholds)."""
    fn, inputs, _ = CASES[name]
    runs = []
    for c in inputs()[::97]:
        run = [float(c)]
        for _ in range(40):
            run.append(math.nextafter(run[-1], math.inf))
        runs += run
    x = np.unique(np.concatenate([inputs(), np.array(runs)]))
    y = fn(x)
    assert np.all(np.diff(y) >= 0.0)


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=5e-324, max_value=1.7976931348623157e308))
def test_log10_property(v: float) -> None:
    y = fm.log10(v)
    assert _ulp_errors("log10", np.array([v]), np.array([y]))[0] < ULP_BOUND


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-745.0, max_value=709.0))
def test_exp_and_exp10_property(v: float) -> None:
    assert _ulp_errors("exp", np.array([v]), np.array([fm.exp(v)]))[0] < ULP_BOUND
    w = v / 2.31
    assert _ulp_errors("exp10", np.array([w]), np.array([fm.exp10(w)]))[0] < ULP_BOUND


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
    sample = {"log10": _log10_inputs()[::7], "exp": _exp_inputs()[::7],
              "exp10": _exp10_inputs()[::7]}
    extra = [0.0, -0.0, -1.0, math.inf, -math.inf]
    payload = {k: v.tolist() + extra for k, v in sample.items()}
    payload["lin_to_db"] = (10.0 ** np.random.default_rng(5).uniform(-16, 2, 300)).tolist()
    payload["db_to_lin"] = np.random.default_rng(6).uniform(-250.0, 40.0, 300).tolist()
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _SCRIPT], input=json.dumps(payload),
                         capture_output=True, text=True, check=True, env=env, cwd=ROOT)
    got = json.loads(out.stdout)
    for k, xs in payload.items():
        compiled = [float(getattr(fm, k)(v)).hex() for v in xs]
        assert got[k] == compiled, k


@pytest.mark.skipif(not JIT, reason="inspects the generated code")
def test_loop_vectorises_without_calls_or_fma() -> None:
    """A loop of each function compiles to AVX code without a call to the C library and
    without fused multiply-adds (which would change the bits)."""
    for fn in (_map_log10, _map_exp, _map_exp10):
        fn(np.ones(4))
        asm = "\n".join(fn.inspect_asm().values())
        assert "vfmadd" not in asm and "vfmsub" not in asm and "vfnmadd" not in asm
        for name in ("log10", "exp", "pow"):
            assert f"@{name}" not in asm and f"{name}@PLT" not in asm
        if "avx2" in Path("/proc/cpuinfo").read_text():
            assert "vdivpd" in asm  # the division of the core, on packed doubles
