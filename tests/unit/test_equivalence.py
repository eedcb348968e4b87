"""analysis.equivalence: the interval statistics against hand-computed values and scipy, the
TOST verdicts at the margins, the output-folder rules, and the tool end to end on tiny runs
(the same tree against itself on other seeds is not refuted; a real model change is found)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis import equivalence as eq
from sgcp_des.config import ScenarioError

ROOT = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- statistics


def test_welch_interval_hand_computed():
    old, new = [1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0]
    # by hand: means 2.5 and 5; variances 5/3 and 20/3; s^2/n = 5/12 and 5/3;
    # se^2 = 25/12; Welch-Satterthwaite nu = (25/12)^2 / ((5/12)^2/3 + (5/3)^2/3) = 75/17
    iv = eq.welch_interval(old, new)
    assert iv.diff == pytest.approx(2.5)
    assert iv.dof == pytest.approx(75 / 17)
    half = stats.t.ppf(0.975, 75 / 17) * math.sqrt(25 / 12)
    assert (iv.lo, iv.hi) == pytest.approx((2.5 - half, 2.5 + half))
    # and the same as scipy's Welch test (independent implementation)
    ref = stats.ttest_ind(new, old, equal_var=False).confidence_interval(0.95)
    assert (iv.lo, iv.hi) == pytest.approx((ref.low, ref.high))


def test_welch_interval_degenerate_cases():
    iv = eq.welch_interval([0.5, 0.5, 0.5], [0.5, 0.5])
    assert (iv.diff, iv.lo, iv.hi) == (0.0, 0.0, 0.0)  # no spread: the point
    iv = eq.welch_interval([1.0], [1.0, 2.0])
    assert iv.diff == pytest.approx(0.5) and math.isnan(iv.lo)
    assert math.isnan(eq.welch_interval([], [1.0, 2.0]).diff)
    # NaN values are ignored
    assert eq.welch_interval([1.0, 2.0, math.nan], [2.0, 3.0]).diff == pytest.approx(1.0)


def test_paired_interval_hand_computed():
    old = {1: 1.0, 2: 2.0, 3: 3.0, 9: 7.0}  # seed 9 has no partner: left out
    new = {1: 1.5, 2: 2.1, 3: 3.7}
    # differences 0.5, 0.1, 0.7: mean 13/30, sd sqrt(0.28/3), half t_{.975,2} sd/sqrt(3)
    iv = eq.paired_interval(old, new)
    sd = math.sqrt(0.28 / 3)
    half = 4.302652729911275 * sd / math.sqrt(3)
    assert iv.diff == pytest.approx(13 / 30)
    assert (iv.lo, iv.hi) == pytest.approx((13 / 30 - half, 13 / 30 + half))
    ref = stats.ttest_rel([1.5, 2.1, 3.7], [1.0, 2.0, 3.0]).confidence_interval(0.95)
    assert (iv.lo, iv.hi) == pytest.approx((ref.low, ref.high))
    assert iv.dof == 2


@pytest.mark.parametrize(("lo", "hi", "expected"), [
    (-0.009, 0.009, "equivalent"),
    (0.001, 0.009, "equivalent"),       # excludes 0 but inside the margin: a trivial shift
    (-0.0099999, -0.0001, "equivalent"),
    (-0.01, 0.005, "inconclusive"),     # touching the margin is not inside it
    (-0.005, 0.01, "inconclusive"),
    (-0.02, 0.02, "inconclusive"),
    (0.0, 0.02, "inconclusive"),        # contains 0 (at its edge)
    (0.002, 0.02, "different"),
    (-0.03, -0.011, "different"),
    (0.02, 0.03, "different"),
    (math.nan, math.nan, "inconclusive"),
])
def test_verdict_at_the_margins(lo, hi, expected):
    assert eq.verdict(lo, hi, 0.01) == expected


def test_zero_in_ci():
    assert eq.zero_in_ci(-0.1, 0.1) is True
    assert eq.zero_in_ci(0.0, 0.1) is True
    assert eq.zero_in_ci(0.01, 0.1) is False
    assert eq.zero_in_ci(math.nan, 0.1) is None


def _values(old: dict[int, float], new: dict[int, float], metric: str = "prr",
            label: str = "0-10") -> pd.DataFrame:
    rows = [{"case": "c", "side": side, "seed": s, "metric": metric, "bin": label,
             "bin_lo_m": 0.0, "bin_hi_m": 10.0, "value": v}
            for side, d in (("old", old), ("new", new)) for s, v in d.items()]
    return pd.DataFrame(rows)


def test_compare_welch_and_paired_rows():
    old = {1: 0.90, 2: 0.92, 3: 0.91, 4: 0.93}
    new = {1: 0.905, 2: 0.925, 3: 0.915, 4: 0.935}  # +0.005 on every seed
    w = eq.compare(_values(old, new), "welch")
    p = eq.compare(_values(old, new), "paired")
    assert list(w.columns) == eq.CSV_COLUMNS
    assert w.loc[0, "diff"] == pytest.approx(0.005) == p.loc[0, "diff"]
    # the same shift on every seed: the paired interval is the point, Welch's is wide
    assert p.loc[0, "ci_low"] == pytest.approx(0.005) == p.loc[0, "ci_high"]
    assert p.loc[0, "verdict"] == "equivalent" and not p.loc[0, "zero_in_ci"]
    assert w.loc[0, "verdict"] == "inconclusive" and bool(w.loc[0, "zero_in_ci"])
    assert w.loc[0, "n_seeds"] == 4 and w.loc[0, "mean_old"] == pytest.approx(0.915)
    assert not p.loc[0, "identical"] and not w.loc[0, "identical"]
    same = eq.compare(_values(old, dict(old)), "paired")
    assert same.loc[0, "identical"] and same.loc[0, "verdict"] == "equivalent"
    assert same.loc[0, "ci_low"] == 0.0 == same.loc[0, "ci_high"]


def test_paired_means_are_over_the_common_seeds():
    """A bin missing from one side's run (too few pairs there) leaves that seed out of the
    paired means too, so the row's diff is mean_new - mean_old; the counts stay each side's."""
    old = {1: 0.90, 2: 0.92, 3: 0.50}
    new = {1: 0.91, 2: 0.93}
    p = eq.compare(_values(old, new), "paired")
    assert p.loc[0, "n_seeds"] == 2 and (p.loc[0, "n_old"], p.loc[0, "n_new"]) == (3, 2)
    assert p.loc[0, "mean_old"] == pytest.approx(0.91)
    assert p.loc[0, "diff"] == pytest.approx(p.loc[0, "mean_new"] - p.loc[0, "mean_old"])


def test_compare_orders_metrics_and_bins():
    parts = [_values({1: 0.1, 2: 0.2}, {1: 0.1, 2: 0.2}, m, b)
             for m, b in (("cbr", "all"), ("share.sci", "all"), ("prr", "10-20"),
                          ("share.collision", "0-50"), ("prr", "0-10"))]
    v = pd.concat(parts, ignore_index=True)
    v.loc[v["bin"] == "10-20", ["bin_lo_m", "bin_hi_m"]] = (10.0, 20.0)
    t = eq.compare(v, "welch")
    assert list(zip(t["metric"], t["bin"], strict=True)) == [
        ("prr", "0-10"), ("prr", "10-20"), ("share.collision", "0-50"),
        ("share.sci", "all"), ("cbr", "all")]
    with pytest.raises(ValueError):
        eq.compare(v, "bogus")


def test_parse_seeds():
    assert eq.parse_seeds("1-3,5") == (1, 2, 3, 5)
    assert eq.parse_seeds("4, 2,2") == (4, 2)
    for bad in ("3-1", "a", "1", "", "1,,2", "-1-3"):
        with pytest.raises(ScenarioError):
            eq.parse_seeds(bad)


# --------------------------------------------------------------------------- output folder


def test_check_out_refuses_foreign_and_accepts_own(tmp_path):
    assert eq.check_out(tmp_path / "new") == tmp_path / "new"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert eq.check_out(empty) == empty
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    with pytest.raises(ScenarioError, match="did not write as an equivalence"):
        eq.check_out(user)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ScenarioError, match="existing file"):
        eq.check_out(f)
    own = tmp_path / "own"
    eq.claim_out(own, {"kind": "equivalence"})
    (own / "equivalence.csv").write_text("a\n")
    assert eq.check_out(own) == own
    (own / "mine.txt").write_text("a user's file beside")
    with pytest.raises(ScenarioError):
        eq.check_out(own)


@pytest.mark.parametrize("args", [
    ["--seeds", "5-1"],
    ["--duration", "0"],
    ["--jobs", "0"],
    ["--margin-prr", "-1"],
    ["--cases", "no_such_case"],
    ["--test", "bogus"],
    ["--old-set", "nokey"],
])
def test_bad_input_is_one_line_and_leaves_nothing(tmp_path, capsys, args):
    out = tmp_path / "out"
    argv = ["--old", str(ROOT), "--new", str(ROOT), "--out", str(out), "-q", *args]
    assert eq.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sgcp-des: error: ")
    assert not out.exists()


def test_not_a_source_tree(tmp_path, capsys):
    assert eq.main(["--old", str(tmp_path), "--new", str(ROOT), "--out",
                    str(tmp_path / "o"), "-q"]) == 2
    assert "not a source tree" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- end to end

#: a tiny radio-only highway: 40 vehicles on a 1 km ring, 0.8 s measured after 0.3 s
#: (the CBR is sampled at every whole second: t = 1 s)
TINY = ["--cases", "highway_tr37885", "--duration", "0.8", "--set", "sim.warmup_s=0.3",
        "--set", "mobility.road_length_m=1000", "--set", "mobility.density_per_km=40",
        "--jobs", "2", "-q"]


def _excludes_zero(table: pd.DataFrame) -> float:
    """Share of the rows with an interval whose interval excludes 0."""
    z = table["zero_in_ci"].dropna().astype(str)
    return float((z == "False").mean())


@pytest.mark.slow
def test_tool_same_tree_not_refuted_and_model_change_found(tmp_path):
    out = tmp_path / "eq"
    base = ["--old", str(ROOT), "--new", str(ROOT), "--out", str(out), *TINY]
    # the same code on disjoint seeds: each 95 % interval excludes 0 with probability
    # 0.05, so the count of such rows is about Binomial(n, 0.05) (mean ~5 of 95 rows; the
    # bins are correlated, which widens it). Bounded by that law's 0.999 quantile, not by
    # its mean: a bound at the mean fails about half of all seed sets and model versions
    # (round 12's model change moved these seeds from 1 to 5 of 95 "different" rows)
    assert eq.main([*base, "--seeds", "1-3", "--new-seeds", "4-6"]) == 0
    same = pd.read_csv(out / "equivalence.csv")
    assert set(same["test"]) == {"welch"}
    n_rows = int(same["zero_in_ci"].notna().sum())
    chance = stats.binom.ppf(0.999, n_rows, 0.05) / n_rows
    assert (same["verdict"] == "different").mean() <= chance
    assert _excludes_zero(same) <= chance
    assert {"prr", "share.collision", "share.half_duplex", "share.propagation",
            "share.sci", "cbr"} <= set(same["metric"])
    for name in ("equivalence.md", "prr_highway_tr37885.png", "equivalence.json"):
        assert (out / name).is_file()
    # a real model change (no fast fading on the new side), paired by seed; the old
    # side's runs are reused from the first invocation
    assert eq.main([*base, "--seeds", "1-3", "--new-set", "channel.fast_fading=false"]) == 0
    diff = pd.read_csv(out / "equivalence.csv")
    assert set(diff["test"]) == {"paired"}
    # at <= 500 m the mean SNR of every pair is far above the threshold: without fast
    # fading no pair fails alone (no propagation loss at all), with it some do
    prop = diff[(diff["metric"] == "share.propagation") & (diff["bin"] == "all")].iloc[0]
    assert prop["mean_new"] == 0.0 < prop["mean_old"]
    assert prop["ci_high"] < 0.0 and not prop["zero_in_ci"]
    # and the channel load moves by more than the margin: the change is found
    cbr = diff[diff["metric"] == "cbr"].iloc[0]
    assert cbr["verdict"] == "different"
    assert (diff["verdict"] == "different").sum() >= 1
    assert _excludes_zero(diff) > _excludes_zero(same)
    # seeds are unit of replication: 3 per side in every row
    assert (diff["n_seeds"] == 3).all()
    runs = sorted(p.name for p in (out / "runs" / "highway_tr37885").iterdir())
    assert len(runs) == 2  # the unchanged model's seeds 1-6 share one folder
    assert np.isfinite(diff["ci_low"]).all()


def test_one_tree_on_both_sides_runs_each_directory_once(tmp_path, monkeypatch):
    sides = [eq.Side(label, ROOT, (1, 2), code_version="v") for label in ("old", "new")]
    specs = eq.plan_runs(sides, ["highway_tr37885"], 1.0, tmp_path)
    assert len(specs) == 4 and len({s.path for s in specs}) == 2
    made: list[Path] = []
    monkeypatch.setattr(eq._Procs, "run", lambda self, spec: made.append(spec.path))
    assert eq.execute(specs, jobs=2, progress=False) == 0
    assert sorted(made) == sorted({s.path for s in specs})
    # another setting is another folder: nothing shared
    sides[1].sets = ("channel.fast_fading=false",)
    specs = eq.plan_runs(sides, ["highway_tr37885"], 1.0, tmp_path)
    assert len({s.path for s in specs}) == 4
