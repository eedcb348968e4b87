"""Analysis layer: PRR binning and intervals against hand-computed values and independent
references, Table II assembly, and the report on synthetic run and sweep directories."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import optimize, stats

from analysis import tables
from analysis.report import report

Z95 = stats.norm.ppf(0.975)


# --------------------------------------------------------------------------- intervals


def test_wilson_hand_values() -> None:
    # 1/2 and 2/3 at 95 %: Wilson (1927) intervals as tabulated by Brown, Cai & DasGupta
    lo, hi = tables.wilson_interval([1, 2, 0, 5], [2, 3, 4, 5])
    np.testing.assert_allclose(lo[:2], [0.0945, 0.2077], atol=5e-4)
    np.testing.assert_allclose(hi[:2], [0.9055, 0.9385], atol=5e-4)
    # k = 0: lower bound 0, upper z^2 / (n + z^2); k = n: mirrored
    assert lo[2] == 0.0
    assert hi[2] == pytest.approx(Z95**2 / (4 + Z95**2), rel=1e-9)
    assert hi[3] == 1.0
    assert lo[3] == pytest.approx(5 / (5 + Z95**2), rel=1e-9)
    lo0, hi0 = tables.wilson_interval([0], [0])
    assert np.isnan(lo0[0]) and np.isnan(hi0[0])


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 400), frac=st.floats(0.0, 1.0),
       conf=st.sampled_from([0.8, 0.9, 0.95, 0.99]))
def test_wilson_inverts_the_score_test(n: int, frac: float, conf: float) -> None:
    """The Wilson bounds are the p where the score statistic |k - n p| / sqrt(n p (1-p))
    equals z: found here by root bracketing, independently of the closed form."""
    k = round(frac * n)
    z = stats.norm.ppf(1 - (1 - conf) / 2)
    lo, hi = tables.wilson_interval(k, n, conf)

    def score(p: float) -> float:
        return (k - n * p) ** 2 - z * z * n * p * (1 - p)

    p_hat = k / n
    # score(p_hat) < 0 except at p_hat = 0 or 1, where the bracket stops just short of it
    ref_lo = 0.0 if k == 0 else optimize.brentq(score, 1e-15, min(p_hat, 1 - 1e-12),
                                                xtol=1e-14)
    ref_hi = 1.0 if k == n else optimize.brentq(score, max(p_hat, 1e-12), 1 - 1e-15,
                                                xtol=1e-14)
    assert float(lo) == pytest.approx(ref_lo, abs=1e-9)
    assert float(hi) == pytest.approx(ref_hi, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=2, max_size=30),
       st.sampled_from([0.9, 0.95, 0.99]))
def test_student_t_matches_scipy(xs: list[float], conf: float) -> None:
    mean, half, n = tables.student_t_ci(xs, conf)
    a = np.asarray(xs)
    assert n == len(xs)
    assert mean == pytest.approx(a.mean(), rel=1e-12, abs=1e-9)
    sem = stats.sem(a)
    if sem > 0:
        lo, hi = stats.t.interval(conf, len(a) - 1, loc=a.mean(), scale=sem)
        assert mean - half == pytest.approx(lo, rel=1e-9, abs=1e-9)
        assert mean + half == pytest.approx(hi, rel=1e-9, abs=1e-9)
    else:
        assert half == pytest.approx(0.0, abs=1e-9)


def test_student_t_degenerate() -> None:
    assert tables.student_t_ci([]) == (pytest.approx(math.nan, nan_ok=True),
                                       pytest.approx(math.nan, nan_ok=True), 0)
    m, h, n = tables.student_t_ci([0.4, float("nan")])
    assert (m, n) == (0.4, 1) and math.isnan(h)


# --------------------------------------------------------------------------- PRR


def _receptions(rows: list[tuple]) -> pd.DataFrame:
    """rows: (t_us, tx, rx, msg_id, msg_type, distance_m, delivered)."""
    df = pd.DataFrame(rows, columns=["t_us", "tx", "rx", "msg_id", "msg_type", "distance_m",
                                     "delivered"])
    df["slot"] = df["t_us"] // 500
    df["sinr_db"] = np.where(df["delivered"], 10.0, -5.0)
    df["cause"] = np.where(df["delivered"], "ok", "sinr")
    return df


def test_prr_binning_hand_counts() -> None:
    # broadcast msg 1 at distances 3, 7 (bin 0), 12, 15, 18 (bin 1), 25 (bin 2);
    # unicast msg 2 must be ignored
    rec = _receptions([
        (0, 0, 1, 1, "beacon", 3.0, True), (0, 0, 2, 1, "beacon", 7.0, False),
        (0, 0, 3, 1, "beacon", 12.0, True), (0, 0, 4, 1, "beacon", 15.0, True),
        (0, 0, 5, 1, "beacon", 18.0, False), (0, 0, 6, 1, "beacon", 25.0, True),
        (500, 1, 0, 2, "upload", 5.0, False)])
    msgs = pd.DataFrame({"msg_id": [1, 2], "dst": [-1, 0]})
    curve = tables.prr_vs_distance(rec, msgs, bin_m=10.0)
    assert curve["bin_lo_m"].tolist() == [0.0, 10.0, 20.0]
    assert curve["distance_m"].tolist() == [5.0, 15.0, 25.0]
    assert curve["n"].tolist() == [2, 3, 1]
    assert curve["delivered"].tolist() == [1, 2, 1]
    np.testing.assert_allclose(curve["prr"], [0.5, 2 / 3, 1.0])
    np.testing.assert_allclose(curve["ci_lo"][:2], [0.0945, 0.2077], atol=5e-4)
    # bin width 5 m: 3 | 7 | 12 | 15, 18 | 25
    c5 = tables.prr_vs_distance(rec, msgs, bin_m=5.0)
    assert c5["bin_lo_m"].tolist() == [0.0, 5.0, 10.0, 15.0, 25.0]
    assert c5["n"].tolist() == [1, 1, 1, 2, 1]
    # messages in the per-receiver shape (one row per destination, no BROADCAST id)
    per_rx = pd.DataFrame({"msg_id": [1] * 6 + [2], "msg_type": ["beacon"] * 6 + ["upload"],
                           "dst": [1, 2, 3, 4, 5, 6, 0]})
    assert tables.broadcast_types(per_rx) == ["beacon"]
    pd.testing.assert_frame_equal(tables.prr_vs_distance(rec, per_rx, bin_m=10.0), curve)
    pairs = tables.broadcast_pairs(rec, msgs)
    at = tables.prr_at(pairs, distances_m=(15.0, 50.0), bin_m=10.0)
    assert at["n"].tolist() == [3, 0]
    assert at["prr"].iloc[0] == pytest.approx(2 / 3)
    assert math.isnan(at["prr"].iloc[1])


def test_packet_level_delivery_with_segments_and_retransmissions() -> None:
    # msg 10: two segments, rx 1 decodes both, rx 2 only one -> rx 2 lost
    # msg 11: one segment + one blind retransmission; rx 1 loses the first copy, decodes
    # the retransmission -> delivered; rx 2 loses both -> lost
    rec = _receptions([
        (0, 0, 1, 10, "detection", 20.0, True), (500, 0, 1, 10, "detection", 20.0, True),
        (0, 0, 2, 10, "detection", 40.0, True), (500, 0, 2, 10, "detection", 40.0, False),
        (1000, 0, 1, 11, "detection", 20.0, False), (1500, 0, 1, 11, "detection", 20.0, True),
        (1000, 0, 2, 11, "detection", 40.0, False),
        (1500, 0, 2, 11, "detection", 40.0, False)])
    tx = pd.DataFrame({"msg_id": [10, 10, 11, 11], "retx": [0, 0, 0, 1]})
    pairs = tables.broadcast_pairs(rec, None, tx).set_index(["msg_id", "rx"])["delivered"]
    assert pairs.to_dict() == {(10, 1): True, (10, 2): False, (11, 1): True, (11, 2): False}


def test_prr_counts_sum_across_runs() -> None:
    rng = np.random.default_rng(7)
    d = rng.uniform(0, 300, 2000)
    ok = rng.random(2000) < np.exp(-d / 150)
    pairs = pd.DataFrame({"distance_m": d, "delivered": ok})
    whole = tables.prr_from_counts(tables.prr_counts(pairs, 20.0))
    halves = tables.prr_from_counts(pd.concat([tables.prr_counts(pairs.iloc[:700], 20.0),
                                               tables.prr_counts(pairs.iloc[700:], 20.0)]))
    pd.testing.assert_frame_equal(whole, halves)
    assert whole["n"].sum() == 2000


def test_read_compare_csv_variants(tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("distance_m,prr\n0,1.0\n100,0.8\n200,0.4\n")
    b = tmp_path / "b.csv"
    b.write_text("# WiLabV2Xsim export, PRR in percent\n50;95\n150;60\n")
    ca = tables.read_compare_csv(a)
    cb = tables.read_compare_csv(b)
    assert ca["prr"].tolist() == [1.0, 0.8, 0.4]
    assert cb["distance_m"].tolist() == [50.0, 150.0]
    assert cb["prr"].tolist() == pytest.approx([0.95, 0.60])
    np.testing.assert_allclose(tables.interpolate_prr(ca, [50, 150, 300]), [0.9, 0.6, np.nan])
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\na,b\n")
    with pytest.raises(ValueError, match="bad.csv"):
        tables.read_compare_csv(bad)


# --------------------------------------------------------------------------- Table II


def _results(rows: list[dict]) -> pd.DataFrame:
    return pd.DataFrame(rows).assign(status="ok")


def test_table_ii_means_cis_and_paper_values() -> None:
    rows = []
    for seed, (a, b) in enumerate([(0.8, 20.0), (0.9, 24.0), (0.85, 22.0)], start=1):
        rows.append({"method": "sgcp", "seed": seed, "map_03": a, "map_05": a - 0.1,
                     "map_07": a - 0.2, "overhead_split_mbps.v2v_data": b})
        rows.append({"method": "nc", "seed": seed, "map_03": 0.1, "map_05": 0.1,
                     "map_07": 0.1, "overhead_split_mbps.v2v_data": 0.0})
    t2 = tables.table_ii(_results(rows)).set_index("method")
    assert list(t2.index) == ["nc", "sgcp"]
    m, h, n = tables.student_t_ci([0.8, 0.9, 0.85])
    assert t2.loc["sgcp", "map_03"] == pytest.approx(m)
    assert t2.loc["sgcp", "map_03_ci"] == pytest.approx(h)
    assert t2.loc["sgcp", "n"] == n == 3
    assert t2.loc["sgcp", "paper_map_05"] == 0.84
    assert t2.loc["nc", "paper_overhead_split_mbps.v2v_data"] == 0.0
    assert t2.loc["nc", "map_03_ci"] == pytest.approx(0.0)


def test_one_factor_rows_hold_others_at_base() -> None:
    res = _results([{"method": "sgcp", "seed": 1, "a": a, "b": b, "map_05": 0.5}
                    for a, b in [(1, 10), (2, 10), (3, 10), (2, 20), (2, 30)]])
    axes = {"a": {"values": [1, 2, 3], "baseline": 2}, "b": {"values": [10, 20, 30],
                                                             "baseline": 10}}
    assert tables.one_factor_rows(res, "a", axes)["a"].tolist() == [1, 2, 3]
    assert tables.one_factor_rows(res, "b", axes)["b"].tolist() == [10, 20, 30]


def test_group_rows_one_factor_at_a_time_with_a_shared_key() -> None:
    """``phy.subchannels`` varied alone and together with the bandwidth (sweep.json groups):
    each curve gets the base point and its own points only."""
    groups = {
        "phy.subchannels": {"keys": ["phy.subchannels"], "points": [[4], [7]], "base": [10],
                            "kind": "vary"},
        "bandwidth": {"keys": ["phy.bandwidth_mhz", "phy.subchannels"],
                      "points": [[20.0, 5], [80.0, 20]], "base": [40.0, 10], "kind": "vary"},
        "protocol.n_max": {"keys": ["protocol.n_max"], "points": [[2]], "base": [4],
                           "kind": "vary"}}
    pts = [(40.0, 10, 4), (40.0, 4, 4), (40.0, 7, 4), (20.0, 5, 4), (80.0, 20, 4),
           (40.0, 10, 2)]
    res = _results([{"method": "sgcp", "seed": 1, "phy.bandwidth_mhz": b, "phy.subchannels": k,
                     "protocol.n_max": n} for b, k, n in pts])

    def sel(name: str) -> list[tuple]:
        r = tables.group_rows(res, name, groups)
        return list(zip(r["phy.bandwidth_mhz"], r["phy.subchannels"], r["protocol.n_max"],
                        strict=True))

    assert sel("phy.subchannels") == [pts[0], pts[1], pts[2]]
    assert sel("bandwidth") == [pts[0], pts[3], pts[4]]
    assert sel("protocol.n_max") == [pts[0], pts[5]]


# --------------------------------------------------------------------------- report


def make_run_dir(path: Path, method: str = "sgcp", seed: int = 1, with_tables: bool = True,
                 with_map: bool = True, n_rx: int = 40) -> Path:
    """A synthetic run directory in the shape of the README's "Outputs"."""
    path.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    scenario = {"name": "synthetic", "sim": {"method": method, "seed": seed,
                                             "duration_s": 2.0},
                "phy": {"subchannels": 10}}
    (path / "run.json").write_text(json.dumps({"scenario": scenario, "method": method,
                                               "seed": seed, "version": "0.1.0",
                                               "wall_s": 1.0, "sim_s": 2.0,
                                               "overrides": []}))
    metrics: dict = {"prr": {"50": 0.97, "100": 0.9, "200": 0.6, "300": 0.3},
                     "cbr_mean": 0.21, "deadline_miss_ratio": 0.05,
                     "overhead_mbps": {"total": 1.5,
                                       "by_type": {"beacon": 0.5, "upload": 1.0}},
                     "latency_ms": {"beacon": {"p50": 2.0, "p90": 5.0, "p99": 9.0}}}
    if with_map:
        metrics.update(map_03=0.8, map_05=0.7, map_07=0.5,
                       formation_iterations={"mean": 2.0}, pdpg_iterations={"mean": 3.0})
    (path / "metrics.json").write_text(json.dumps(metrics))
    if not with_tables:
        return path
    n_msg = 50
    d = rng.uniform(0, 300, (n_msg, n_rx))
    ok = rng.random((n_msg, n_rx)) < np.clip(1.1 - d / 300, 0, 1)
    rec = pd.DataFrame({
        "t_us": np.repeat(np.arange(n_msg) * 1000, n_rx), "slot": np.repeat(
            np.arange(n_msg) * 2, n_rx), "tx": 0, "rx": np.tile(np.arange(1, n_rx + 1), n_msg),
        "msg_id": np.repeat(np.arange(n_msg), n_rx), "msg_type": "beacon",
        "distance_m": d.ravel(), "sinr_db": 0.0, "delivered": ok.ravel(),
        "cause": np.where(ok.ravel(), "ok", "sinr")})
    rec.to_parquet(path / "receptions.parquet", index=False)
    msgs = pd.DataFrame({"msg_id": np.arange(n_msg), "msg_type": "beacon", "src": 0,
                         "dst": -1, "bytes": 300, "t_created_us": np.arange(n_msg) * 1000,
                         "t_delivered_us": np.arange(n_msg) * 1000 + 1500.0,
                         "cycle": np.arange(n_msg) // 10, "late": False})
    msgs.to_parquet(path / "messages.parquet", index=False)
    tx = pd.DataFrame({"t_us": np.arange(n_msg) * 1000, "slot": np.arange(n_msg) * 2,
                       "tx": 0, "msg_id": np.arange(n_msg), "msg_type": "beacon",
                       "subch_first": 0, "subch_count": 2, "tb_bytes": 300, "mcs": 11,
                       "retx": 0})
    tx.to_parquet(path / "transmissions.parquet", index=False)
    pd.DataFrame({"cycle": [0, 0, 0, 1, 1, 1], "vehicle": [1, 2, 3, 1, 2, 3],
                  "cluster": [1, 1, 3, 1, 1, 1], "leader": [1, 1, 3, 1, 1, 1],
                  "role": ["leader", "member", "leader", "leader", "member", "member"]}
                 ).to_parquet(path / "clusters.parquet", index=False)
    return path


def test_report_run_writes_figures_and_text(tmp_path: Path) -> None:
    run = make_run_dir(tmp_path / "run")
    cmp = tmp_path / "peer.csv"
    cmp.write_text("distance,prr\n0,1\n300,0.2\n")
    out = tmp_path / "rep"
    before = sorted(p.name for p in run.iterdir())
    text = report([run], compare=[cmp], out=out)
    # nothing is written into the run directory
    assert sorted(p.name for p in run.iterdir()) == before
    for fig in ("prr_vs_distance.png", "overhead_by_type.png", "latency_cdf.png"):
        f = out / fig
        assert f.is_file() and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "report.txt").read_text() == text
    assert "PRR of beacon broadcasts" in text
    for dist in ("50 m", "100 m", "200 m", "300 m"):
        assert dist in text
    assert "CBR mean 0.210" in text
    # 50 TBs x 2 subchannels over slots 0..98 (99 slots) x 10 subchannels
    assert f"slot x subchannel utilisation {100 / 990:.3f}" in text
    assert "mAP@0.5 0.700" in text
    assert "peer (CSV, interpolated)" in text
    # store.cluster_sizes by hand: cycle 0 leaders 1 (+2) and 3 -> 2, 1; cycle 1: 1 (+2, 3) -> 3
    assert "Clusters: mean size 2.00 CAVs, 1.50 clusters per cycle over 2 cycles" in text
    # overhead from transmissions: 50 TBs x 300 B x 8 / 2 s
    assert f"{50 * 300 * 8 / 2.0 / 1e6:.3f}" in text


def test_report_beacons_only_run_without_tables(tmp_path: Path) -> None:
    run = make_run_dir(tmp_path / "b", method="beacons", with_tables=False, with_map=False)
    text = report([run], out=tmp_path / "figs")
    assert "PRR (metrics.json)" in text and "Perception" not in text
    assert (tmp_path / "figs" / "prr_vs_distance.png").is_file()
    assert (tmp_path / "figs" / "overhead_by_type.png").is_file()


def _comparison_rows(text: str) -> dict[str, list[str]]:
    """The side-by-side table of a text report: metric -> cells (split on 2+ spaces)."""
    import re

    lines = text.split("\n\n")[0].splitlines()[1:]
    return {re.split(r"\s{2,}", ln.strip())[0]: re.split(r"\s{2,}", ln.strip())[1:]
            for ln in lines if ln.startswith("  ")}


def test_report_several_runs_side_by_side(tmp_path: Path) -> None:
    a = make_run_dir(tmp_path / "a", seed=1)
    b = make_run_dir(tmp_path / "b", method="nc", seed=2)
    meta = json.loads((b / "metrics.json").read_text())
    meta["map_05"] = 0.25
    meta["latency_ms"]["beacon"] = {"p50": 4.0, "p90": 6.0, "p99": 11.0}
    (b / "metrics.json").write_text(json.dumps(meta))
    out = tmp_path / "cmp"
    text = report([a, b], out=out)
    rows = _comparison_rows(text)
    assert rows["metric"] == ["a", "b"]
    assert rows["method"] == ["SGCP", "NC"]
    assert rows["n (seeds)"] == ["1", "1"]
    assert rows["mAP@0.5"] == ["0.700", "0.250"]
    assert rows["latency p99 (ms) [beacon]"] == ["9.00", "11.00"]
    assert "Run " + str(a) in text and "Run " + str(b) in text
    # combined figures per message type at the top, each input's own in its sub-folder
    assert (out / "latency_cdf_beacon.png").is_file()
    assert (out / "prr_vs_distance_beacon.png").is_file()
    assert (out / "a" / "prr_vs_distance.png").is_file()
    assert (out / "b" / "latency_cdf.png").is_file()
    assert not (a / "figures").exists() and not (b / "figures").exists()


@pytest.mark.parametrize("fmt", ["md", "csv", "json", "html"])
def test_report_formats(tmp_path: Path, fmt: str) -> None:
    from analysis.report import EXTENSIONS, build_report

    a = make_run_dir(tmp_path / "a", seed=1)
    b = make_run_dir(tmp_path / "b", method="nc", seed=2)
    rep = build_report([a, b], out=tmp_path / "r", fmt=fmt)
    body = (tmp_path / "r" / f"report.{EXTENSIONS[fmt]}").read_text()
    assert body == rep.render(fmt)
    if fmt == "csv":
        df = pd.read_csv(tmp_path / "r" / "report.csv")
        pd.testing.assert_frame_equal(df[["column", "metric", "mean", "n"]],
                                      rep.comparison[["column", "metric", "mean", "n"]],
                                      check_dtype=False)
        assert set(df["column"]) == {"a", "b"}
        row = df[(df["column"] == "a") & (df["metric"] == "map_05")].iloc[0]
        assert row["mean"] == pytest.approx(0.7) and row["n"] == 1
    elif fmt == "json":
        doc = json.loads(body)
        assert {r["metric"] for r in doc["comparison"]} >= {"map_05", "cbr_mean"}
        assert "latency_cdf_beacon.png" in doc["figures"]
    elif fmt == "md":
        assert "| metric | a | b |" in body and "![latency_cdf_beacon.png]" in body
    else:
        assert body.startswith("<!DOCTYPE html>") and "<table>" in body
        assert "src='latency_cdf_beacon.png'" in body


def test_report_out_rules(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from analysis.report import default_out
    from sgcp_des.config import ScenarioError

    run = make_run_dir(tmp_path / "run")
    # never into an input directory
    for inside in (run, run / "figures"):
        with pytest.raises(ScenarioError, match="inside the input directory"):
            report([run], out=inside)
    assert not (run / "figures").exists()
    # default: a new folder reports/<name>, then reports/<name>-2
    monkeypatch.chdir(tmp_path)
    report([run])
    report([run])
    assert (tmp_path / "reports" / "run" / "report.txt").is_file()
    assert (tmp_path / "reports" / "run-2" / "report.txt").is_file()
    assert default_out([run]) == Path("reports") / "run-3"
    # a foreign folder is refused untouched
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("x")
    with pytest.raises(ScenarioError, match="--out"):
        report([run], out=foreign)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]


def _synthetic_sweep(root: Path, seeds: tuple[int, ...] = (1, 2, 3),
                     paper: bool = True) -> Path:
    sweep = root / "sw"
    rows = []
    for method in ("nc", "sgcp"):
        for seed in seeds:
            for n_max in (2, 4):
                rid = f"{method}{seed}{n_max}".ljust(20, "0")[:20]
                make_run_dir(sweep / "runs" / rid, method, seed, with_tables=(n_max == 4),
                             n_rx=10)
                rows.append({"run_id": rid, "case": "x", "method": method, "seed": seed,
                             "status": "ok", "error": "", "protocol.n_max": n_max,
                             "map_03": 0.1 * seed + (0.5 if method == "sgcp" else 0),
                             "map_05": 0.3, "map_07": 0.2,
                             "overhead_mbps.total": 2.0 * n_max,
                             "overhead_split_mbps.v2v_data": 0.5 * seed * n_max,
                             "overhead_mbps.by_type.beacon": 0.5, "prr.50": 0.9,
                             "prr.100": 0.8, "cbr_mean": 0.2})
    pd.DataFrame(rows).to_parquet(sweep / "results.parquet", index=False)
    spec = {"sweep": {"name": "demo", **({"paper": "table_ii"} if paper else {})}}
    (sweep / "sweep.json").write_text(json.dumps({"name": "demo", "spec": spec, "params": {
        "protocol.n_max": {"values": [2, 4], "baseline": 4, "kind": "grid"}}}))
    return sweep


def test_report_sweep_directory(tmp_path: Path) -> None:
    sweep = _synthetic_sweep(tmp_path)
    figs = tmp_path / "rep"
    text = report([sweep], out=figs)
    for fig in ("table_ii.png", "vs_protocol_n_max.png", "prr_vs_distance.png",
                "overhead_by_type.png", "latency_cdf_sgcp.png", "latency_cdf_beacon.png"):
        assert (figs / fig).is_file(), fig
    assert not (sweep / "figures").exists()
    assert "Table II" in text and "[0.85]" in text and "SGCP" in text
    assert "vs protocol.n_max" in text
    m, h, _ = tables.student_t_ci([0.6, 0.7, 0.8])
    assert f"{m:.3f} [{m - h:.3f}, {m + h:.3f}]" in text
    # the side-by-side table has one column per method, 3 seeds each
    rows = _comparison_rows(text)
    assert rows["metric"] == ["NC", "SGCP"] and rows["n (seeds)"] == ["3", "3"]


def test_report_custom_sweep_no_paper_and_clipped_intervals(tmp_path: Path) -> None:
    sweep = _synthetic_sweep(tmp_path, seeds=(1, 2), paper=False)
    out = tmp_path / "rep"
    with pytest.warns(UserWarning, match="2 seeds"):
        text = report([sweep], out=out)
    # not the reproduction sweep: no paper values, no Table II, no paper bars
    assert "Table II" not in text and "[0.85]" not in text and "paper" not in text
    assert not (out / "table_ii.png").exists()
    assert "warning: NC: 2 seeds" in text
    # V2V data over seeds 1, 2 at n_max 4: 2.0 and 4.0 -> Student t with 1 dof reaches
    # 3 -+ 12.71: the lower end is clipped at 0 (a rate), the mAP ends at [0, 1]
    m, h, n = tables.student_t_ci([2.0, 4.0])
    assert n == 2 and m - h < 0
    assert f"{m:.2f} [0.00, {m + h:.2f}]" in text
    m3, h3, _ = tables.student_t_ci([0.6, 0.7])
    assert f"{m3:.3f} [{max(0, m3 - h3):.3f}, {min(1, m3 + h3):.3f}]" in text


def test_clipped_interval_bounds() -> None:
    assert tables.clipped_interval("map_05", 0.9, 0.3) == (pytest.approx(0.6), 1.0)
    assert tables.clipped_interval("prr.50", 0.1, 0.3) == (0.0, pytest.approx(0.4))
    assert tables.clipped_interval("delivery_ratio.beacon", 0.5, 0.6) == (0.0, 1.0)
    assert tables.clipped_interval("overhead_mbps.total", 3.0, 43.0) == (0.0, 46.0)
    assert tables.clipped_interval("latency_ms.grant.p99", 5.0, 2.0) == (3.0, 7.0)
    lo, hi = tables.clipped_interval("map_05", 0.5, math.nan)
    assert math.isnan(lo) and math.isnan(hi)


@pytest.mark.parametrize("make", ["missing", "empty"])
def test_report_bad_path_is_one_line_value_error(tmp_path: Path, make: str) -> None:
    p = tmp_path / "nothing"
    if make == "empty":
        p.mkdir()
    with pytest.raises(ValueError) as exc:
        report([p])
    assert str(p) in str(exc.value) and "\n" not in str(exc.value)


def test_paired_differences_by_hand() -> None:
    # same seeds for both methods: the paired differences are 0.1, 0.2, 0.3
    rows = [{"method": "sgcp", "seed": s, "map_05": 0.5 + 0.1 * s} for s in (1, 2, 3)]
    rows += [{"method": "mug", "seed": s, "map_05": 0.5 + 0.1 * s - 0.1 * s} for s in (1, 2, 3)]
    rows += [{"method": "mug", "seed": 4, "map_05": 0.9}]  # no SGCP run on seed 4: unpaired
    d = tables.paired_differences(_results(rows), ("map_05",)).set_index("method")
    m, h, n = tables.student_t_ci([-0.1, -0.2, -0.3])
    assert n == 3 and d.loc["mug", "n"] == 3
    assert d.loc["mug", "mean"] == pytest.approx(-0.2) == pytest.approx(m)
    # t_{0.975, 2} = 4.303, s = 0.1: half-width 0.2484
    assert d.loc["mug", "ci"] == pytest.approx(4.302653 * 0.1 / 3 ** 0.5, rel=1e-5)
    assert d.loc["mug", "ci"] == pytest.approx(h)
    # by case (ablations)
    rows2 = [{"method": "sgcp", "case": c, "seed": s, "map_05": v + s}
             for s in (1, 2) for c, v in (("full", 0.0), ("no_pps", -0.5))]
    d2 = tables.paired_differences(_results(rows2), ("map_05",), "full", column="case")
    assert d2["case"].tolist() == ["no_pps"] and d2["mean"].item() == pytest.approx(-0.5)
    assert d2["ci"].item() == pytest.approx(0.0)


def test_overhead_split_by_hand() -> None:
    from sgcp_des.metrics import overhead_split
    tb = np.array([1000, 500, 250, 125, 125])
    ty = np.array(["point_cloud", "detections", "beacon", "blind_spot_request",
                   "upload_assignment"])
    out = overhead_split(tb, ty, 2.0)  # bytes x 8 / 2 s / 1e6
    assert out["point_cloud"] == pytest.approx(0.004) and out["detections"] == 0.002
    assert out["v2v_data"] == pytest.approx(0.006)
    assert out["control"] == pytest.approx(0.001) and out["v2i"] == pytest.approx(0.001)


def test_report_numbers_that_round_to_zero_print_unsigned():
    """A value that rounds to zero at the printed precision has no minus sign (a paired
    difference of -0.0001 reads 0.000, not -0.000); other negatives keep theirs."""
    from analysis.report import _fmt, _pm

    assert _fmt(-0.0001) == "0.000"
    assert _fmt(-0.0) == "0.000"
    assert _fmt(-0.0006) == "-0.001"
    assert _fmt(0.25, 2) == "0.25"
    assert _pm(-0.0004, 0.01) == "0.000 ± 0.010"
    assert _pm(-0.02, float("nan")) == "-0.020"


# --------------------------------------------------------------------------- loss causes


def _cause_counts_by_strings(receptions: pd.DataFrame, bin_m: float, max_m: float | None,
                             msg_types: list[str] | None) -> pd.DataFrame:
    """The reference formulation: every column through ``astype(str)`` and a groupby (the
    implementation before the counts worked on categorical codes), missing values dropped
    explicitly (pandas 3 keeps them missing in ``astype(str)``, pandas 2 makes them "nan")."""
    rec = receptions
    if msg_types is not None and "msg_type" in rec.columns:
        t = rec["msg_type"]
        rec = rec[t.notna() & t.astype(str).isin(list(msg_types))]
    d = rec["distance_m"].to_numpy(dtype=float)
    keep = np.isfinite(d) & (d >= 0) & rec["cause"].notna().to_numpy()
    if max_m is not None:
        keep &= d < max_m
    k = np.floor(d[keep] / bin_m).astype(np.int64)
    df = pd.DataFrame({"k": k, "cause": rec["cause"].astype(str).to_numpy()[keep]})
    g = df.groupby(["k", "cause"], observed=True).size().reset_index(name="n")
    return pd.DataFrame({"bin_lo_m": g["k"].to_numpy() * bin_m,
                         "bin_hi_m": (g["k"].to_numpy() + 1) * bin_m,
                         "cause": g["cause"].to_numpy(), "n": g["n"].to_numpy(np.int64)})


_NAMES = ["ok", "collision", "sci", "half_duplex", "nan", "Zeta", "sinr"]


@settings(max_examples=80, deadline=None)
@given(rows=st.lists(st.tuples(st.sampled_from(["beacon", "cpm", "nan"]),
                               # far distances: sparse (bin, cause) keys
                               st.one_of(st.floats(-10.0, 900.0), st.floats(0.0, 1e7),
                                         st.just(float("nan")),
                                         st.just(float("inf"))),
                               st.one_of(st.sampled_from(_NAMES), st.none())),
                     min_size=1, max_size=60),
       categorical=st.booleans(), extra_cats=st.booleans(),
       bin_m=st.sampled_from([50.0, 7.5, 100]), max_m=st.sampled_from([None, 300.0]),
       msg_types=st.sampled_from([None, ["beacon"], ["beacon", "cpm"], ["x"]]))
def test_cause_counts_equal_the_string_formulation(rows, categorical, extra_cats, bin_m,
                                                   max_m, msg_types) -> None:
    from analysis import causes

    rec = pd.DataFrame(rows, columns=["msg_type", "distance_m", "cause"])
    rec.loc[rec["msg_type"] == "nan", "msg_type"] = None    # a missing message type
    if categorical:
        # parquet's categoricals, with unused categories, a "nan" category beside missing
        # values, and categories not in sorted order
        cats = sorted(set(_NAMES) - ({"sinr"} if not extra_cats else set()), reverse=True)
        cats = [c for c in cats if c in set(rec["cause"].dropna()) or extra_cats] or ["ok"]
        rec["cause"] = pd.Categorical(rec["cause"].where(rec["cause"].isin(cats)),
                                      categories=cats)
        rec["msg_type"] = rec["msg_type"].astype("category")
    got = causes.cause_counts(rec, bin_m, max_m, msg_types)
    want = _cause_counts_by_strings(rec, bin_m, max_m, msg_types)
    if want.empty:
        assert got.empty and list(got.columns) == ["bin_lo_m", "bin_hi_m", "cause", "n"]
        return
    pd.testing.assert_frame_equal(got, want)
