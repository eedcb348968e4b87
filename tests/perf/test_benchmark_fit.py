"""The benchmark's fits against closed forms (no timing is measured here)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.benchmark import fit_exponent, fit_tb_pair_cost, report


def test_exponent_of_a_power_law() -> None:
    n = np.array([50.0, 100, 200, 400, 1000])
    assert fit_exponent(n, 3e-4 * n ** 1.7) == pytest.approx(1.7)


def test_tb_and_pair_costs_recovered() -> None:
    tbs = np.array([1e3, 2e3, 4e3, 1e4])
    pairs = tbs * np.array([50.0, 100, 200, 500])
    cpu = 80e-6 * tbs + 0.7e-6 * pairs
    a, b = fit_tb_pair_cost(cpu, tbs, pairs)
    assert a == pytest.approx(80e-6, rel=1e-6) and b == pytest.approx(0.7e-6, rel=1e-6)


def test_report_lists_cases_and_the_fit() -> None:
    res = {}
    for n in (100, 200):
        res[f"scale-{n}"] = {"cpu_s": 1e-3 * n ** 2 / 100, "sim_s": 5.0, "rtf": 1.0,
                             "tbs": 50 * n, "pairs": 50 * n * n, "peak_mib": 300.0}
    res["highway-100"] = dict(res["scale-100"], wall_s=2.0, rtf_wall=0.5)
    text = report(res, [100, 200], 4.0, "summary")
    assert "| highway-100 |" in text and ">= 20" in text
    assert "local exponent" in text and "| 200 |" in text
    assert res["fit"]["exponent"] == pytest.approx(2.0)


def test_report_shows_the_warmup_three_ways() -> None:
    w = {"warmup_s": 300.0, "vehicles_at_t0": 90, "memory_cpu_s": 9.0, "fresh_cpu_s": 9.5,
         "fresh_wall_s": 10.0, "cached_cpu_s": 0.25, "cached_wall_s": 0.3}
    text = report({"warmup-sumocfg": w, "warmup": {"error": "exit 1"}}, [], 4.0)
    assert "| sumocfg | 300 | 90 | 9.00 | 9.50 | 10.00 | 0.25 | 0.30 |" in text
    assert "default scene" not in text
