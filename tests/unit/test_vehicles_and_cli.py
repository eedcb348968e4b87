"""vehicles.parquet, run.json ``resolved``, and the command-line conventions (issue 13 items
2 and 6): --version, --quiet/--verbose on every subcommand, --set paths against the working
directory, warnings as one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sgcp_des as sd
from sgcp_des import cli
from sgcp_des.protocol.methods.common import RSU_ID

POSITIONS = [[0.0, 0.0], [15.0, 3.5], [30.0, 0.0], [300.0, 0.0]]
COLUMNS = ["id", "sumo_id", "vtype", "is_cav", "is_rsu", "first_seen_us", "last_seen_us"]


def test_vehicles_table_of_a_static_scene():
    res = sd.run(sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.45))
    veh = res.tables["vehicles"]
    assert list(veh.columns) == COLUMNS
    assert veh["id"].tolist() == [0, 1, 2, 3]
    assert veh["sumo_id"].tolist() == ["v0", "v1", "v2", "v3"]
    assert veh["is_cav"].all() and not veh["is_rsu"].any()
    # snapshots every 0.1 s from t = 0 while t < 0.45 s: the last one at 0.4 s
    assert (veh["first_seen_us"] == 0).all() and (veh["last_seen_us"] == 400_000).all()
    assert res.info["resolved"]["vehicles"] == 4 and res.info["resolved"]["cavs"] == 4
    assert res.info["resolved"]["aoi_center_m"] is None  # static scenes have no AOI


def test_rsu_row_with_fullperception():
    res = sd.run(sd.tiny_scene(POSITIONS, method="fullperception", duration_s=0.3))
    veh = res.tables["vehicles"]
    rsu = veh[veh["is_rsu"]]
    assert rsu["id"].tolist() == [RSU_ID] and rsu["sumo_id"].tolist() == ["rsu"]
    assert not rsu["is_cav"].any()
    msgs = res.tables["messages"]
    # every node a message names is a row of the vehicles table
    assert set(msgs["src"]) | set(msgs["dst"]) <= set(veh["id"])


def test_vehicles_cover_ground_truth_on_a_moving_scene(tmp_path):
    res = sd.run("scenarios/highway.toml", method="sgcp", duration_s=0.5,
                 set={"sim.warmup_s": 0.0, "mobility.road_length_m": 400.0,
                      "mobility.density_per_km": 20.0}, out=tmp_path / "r")
    veh = res.tables["vehicles"].set_index("id")
    gt = res.tables["ground_truth"]
    cycle_us = int(round(res.scenario["sim"]["cycle_ms"] * 1000))
    span = gt.groupby("vehicle")["cycle"].agg(["min", "max"])
    assert set(span.index) <= set(veh.index)
    v = veh.loc[span.index]
    # a vehicle in a cycle's ground truth was in the snapshot at that cycle's start
    assert (v["first_seen_us"].to_numpy() <= span["min"].to_numpy() * cycle_us).all()
    assert (v["last_seen_us"].to_numpy() >= span["max"].to_numpy() * cycle_us).all()
    cav_gt = gt.groupby("vehicle")["is_cav"].first()
    assert (v["is_cav"].to_numpy() == cav_gt.to_numpy()).all()
    info = json.loads((tmp_path / "r" / "run.json").read_text())
    assert info["resolved"]["vehicles"] == len(veh)
    assert info["resolved"]["cavs"] == int(veh["is_cav"].sum())
    assert (tmp_path / "r" / "vehicles.parquet").is_file()


def test_same_seed_same_vehicles_table():
    sc = sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.3)
    pd.testing.assert_frame_equal(sd.run(sc).tables["vehicles"], sd.run(sc).tables["vehicles"])


def test_cwd_paths_resolve_against_the_working_directory(tmp_path):
    out = cli.cwd_paths(["mobility.sumocfg=maps/a.sumocfg", "mobility.routes=a.rou.xml, /x/b.xml",
                         "mobility.net=/abs/n.net.xml", "protocol.n_max=3",
                         'mobility.fcd_file="t.xml"'], cwd=tmp_path)
    assert out[0] == f'mobility.sumocfg="{tmp_path / "maps" / "a.sumocfg"}"'
    assert out[1] == f'mobility.routes="{tmp_path / "a.rou.xml"},/x/b.xml"'
    assert out[2] == 'mobility.net="/abs/n.net.xml"'
    assert out[3] == "protocol.n_max=3"
    assert out[4] == f'mobility.fcd_file="{tmp_path / "t.xml"}"'


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sgcp_des", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_version():
    p = _cli("--version")
    assert p.returncode == 0 and p.stdout.strip() == f"sgcp-des {sd.__version__}"


@pytest.mark.parametrize("cmd", ["run", "sweep", "report", "calibrate", "params"])
def test_quiet_and_verbose_on_every_subcommand(cmd):
    h = _cli(cmd, "--help")
    assert h.returncode == 0 and "--quiet" in h.stdout and "--verbose" in h.stdout
    both = _cli(cmd, "--quiet", "--verbose", *(["x"] if cmd not in ("params",
                                                                  "calibrate") else []))
    assert both.returncode == 2 and both.stderr.count("\n") == 1
    assert "not allowed with argument" in both.stderr


def test_params_quiet_is_one_line_per_key():
    loud, quiet = _cli("params"), _cli("params", "-q")
    keys = [ln for ln in loud.stdout.splitlines() if not ln.startswith(" ")]
    assert quiet.stdout.splitlines() == keys and len(keys) > 50


def test_run_quiet_prints_nothing_verbose_lists_files(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('[sim]\nmethod = "beacons"\nduration_s = 0.2\nwarmup_s = 0.0\n'
                    '[mobility]\nkind = "static"\npositions = [[0.0, 0.0], [20.0, 0.0]]\n')
    q = _cli("run", str(toml), "--out", str(tmp_path / "q"), "--quiet")
    assert q.returncode == 0 and q.stdout == "" and q.stderr == ""
    v = _cli("run", str(toml), "--out", str(tmp_path / "v"), "--verbose")
    assert v.returncode == 0
    assert f"written: {tmp_path / 'v' / 'vehicles.parquet'}" in v.stdout
    assert "vehicles seen 2 (CAVs 2)" in v.stdout


def test_warnings_are_one_line(tmp_path, monkeypatch, capsys):
    import warnings

    def fake(a):
        warnings.warn("mobility.buildings: something\nspread over lines", UserWarning,
                      stacklevel=1)
        return 0

    monkeypatch.setitem(cli.__dict__, "cmd_params", fake)
    assert cli.main(["params"]) == 0
    err = capsys.readouterr().err
    assert err == "sgcp-des: warning: mobility.buildings: something spread over lines\n"
    assert warnings.showwarning is not cli._show_warning  # restored after main()


def test_vehicle_ids_are_int64_and_sorted():
    veh = sd.run(sd.tiny_scene(POSITIONS, method="nc", duration_s=0.2)).tables["vehicles"]
    assert veh["id"].dtype == np.int64 and veh["id"].is_monotonic_increasing


def test_cluster_size_has_one_definition():
    from sgcp_des.experiments.store import cluster_sizes

    # hand-made table: cycle 0 has a 3-CAV cluster and a single; cycle 1 a 2-CAV cluster
    c = pd.DataFrame({"cycle": [0, 0, 0, 0, 1, 1], "vehicle": [1, 2, 3, 4, 1, 2],
                      "cluster": [1, 1, 1, 4, 2, 2], "leader": [1, 1, 1, 4, 2, 2],
                      "role": ["leader", "member", "member", "single", "member", "leader"]})
    sizes = cluster_sizes(c)
    assert sizes.to_dict() == {(0, 1): 3, (1, 2): 2}
    # and it is the metric the run summary prints
    res = sd.run("scenarios/highway.toml", method="sgcp", duration_s=1.0,
                 set={"mobility.road_length_m": 600.0})
    got = cluster_sizes(res.tables["clusters"]).mean()
    assert got == pytest.approx(res.metrics["cluster"]["size_mean"])


def test_did_you_mean_for_subcommands_and_choices():
    p = _cli("rn", "x")
    assert p.returncode == 2 and "(did you mean run?)" in p.stderr
    assert p.stderr.count("\n") == 1
    p = _cli("run", "x.toml", "--method", "sgpc")
    assert p.returncode == 2 and "(did you mean sgcp?)" in p.stderr
    assert "did you mean" not in _cli("run", "x.toml", "--method", "zzzz").stderr


def test_run_directory_with_sumo_outputs_is_the_tools_own(tmp_path):
    from sgcp_des.experiments.outdir import is_own_dir

    run = tmp_path / "r"
    (run / "sumo").mkdir(parents=True)
    for name in ("run.json", "metrics.json", "vehicles.parquet", "sumo/tripinfos.xml",
                 "sumo/e1_output.xml"):
        (run / name).write_text("{}")
    assert is_own_dir(run, "run")  # written before the marker existed: recognised by files
    (run / "sumo" / "notes").mkdir()  # a folder inside sumo/ is not SUMO's
    assert not is_own_dir(run, "run")


def test_report_command_side_by_side_csv_of_two_real_runs(tmp_path, capsys):
    from analysis.report import FORMATS

    assert cli.REPORT_FORMATS == FORMATS
    a = sd.run(sd.tiny_scene(POSITIONS, method="sgcp", duration_s=0.5), out=tmp_path / "a")
    b = sd.run(sd.tiny_scene(POSITIONS, method="nc", duration_s=0.5), out=tmp_path / "b")
    capsys.readouterr()
    rep = tmp_path / "rep"
    assert cli.main(["report", str(a.path), str(b.path), "--format", "csv",
                     "--out", str(rep)]) == 0
    out = capsys.readouterr().out
    assert out == (rep / "report.csv").read_text()
    df = pd.read_csv(rep / "report.csv")
    # the table holds what metrics.json says, one column per run
    for res, col in ((a, "a"), (b, "b")):
        row = df[(df["column"] == col) & (df["metric"] == "map_05")]
        assert row["mean"].item() == pytest.approx(res.metrics["map_05"])
        assert row["n"].item() == 1 and np.isnan(row["ci_lo"].item())
    lat = df[(df["column"] == "a") & (df["metric"] == "latency_ms.beacon.p99")]
    assert lat["mean"].item() == pytest.approx(a.metrics["latency_ms"]["beacon"]["p99"])
    assert lat["msg_type"].item() == "beacon" and lat["unit"].item() == "ms"
    # the runs are untouched; the combined figures name the message type
    assert not (a.path / "figures").exists()
    assert (rep / "latency_cdf_beacon.png").is_file()


class _NoMethod:
    """A method that ignores every snapshot (the driver's bookkeeping alone is tested)."""

    def vehicles_left(self, left):
        pass

    def vehicles_entered(self, entered, snap):
        pass

    def positions_updated(self, snap):
        pass


@settings(max_examples=30, deadline=None)
@given(st.lists(st.sets(st.integers(0, 7), max_size=8), min_size=1, max_size=12))
def test_first_and_last_seen_against_every_snapshot(present):
    """first_seen_us / last_seen_us (kept from the vehicles that enter and leave) equal the
    first and last snapshot that reported each vehicle, found by scanning every snapshot;
    vehicles leave and re-enter in any pattern."""
    from sgcp_des.mobility.base import Snapshot, empty_snapshot, sorted_snapshot
    from sgcp_des.sim import Simulation

    sim = Simulation(sd.tiny_scene(POSITIONS, method="beacons", duration_s=0.1))
    sim.method = _NoMethod()
    prev: Snapshot | None = None
    brute: dict[int, list] = {}
    for k, ids in enumerate(present):
        t = 100_000 * k
        ids_a = np.array(sorted(ids), dtype=np.int64)
        n = len(ids_a)
        snap = empty_snapshot(t) if not n else sorted_snapshot(
            t, ids_a, x=np.zeros(n), y=np.zeros(n), speed=np.zeros(n), heading=np.zeros(n),
            length=np.ones(n), width=np.ones(n), height=np.ones(n),
            vtype=np.array([f"type{i % 3}" for i in ids_a], dtype=object),
            is_cav=ids_a % 2 == 0)
        sim._apply_snapshot(snap, prev)
        prev = snap
        for vid in ids_a.tolist():
            brute.setdefault(vid, [t, t, f"type{vid % 3}", vid % 2 == 0])[1] = t
    veh = sim.vehicles_frame()
    assert veh["id"].tolist() == sorted(brute)
    assert veh["first_seen_us"].tolist() == [brute[v][0] for v in sorted(brute)]
    assert veh["last_seen_us"].tolist() == [brute[v][1] for v in sorted(brute)]
    assert veh["vtype"].tolist() == [brute[v][2] for v in sorted(brute)]
    assert veh["is_cav"].tolist() == [brute[v][3] for v in sorted(brute)]
    assert sim.resolved()["vehicles"] == len(brute)
