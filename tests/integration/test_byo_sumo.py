"""Bring-your-own SUMO (issue 13 item 5): a user's sumocfg names a tripinfo output, a log, a
summary (by its synonym) and an e1 detector output in an additional file (named by its
synonym too); the run is started from another working directory with the map folder
read-only. Nothing may appear in the map
folder, every output must be in the run directory's ``sumo/``, parallel runs keep their own
files, and run.json records what was resolved (area of interest, vehicle and CAV counts)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest

from sgcp_des.mobility.netgen import sumo_binary, sumo_env
from sgcp_des.mobility.sumo import busiest_tls_junction
from sgcp_des.mobility.sumo_outputs import is_output_option, plan_outputs, sumo_options

ROUTES = """<routes>
  <vType id="car" length="4.5"/>
  <vType id="cav" length="4.5"/>
  <flow id="f" type="car" begin="0" end="200" period="2" from="A0A1" to="A1A2"/>
  <flow id="g" type="cav" begin="1" end="200" period="3" from="B2B1" to="B1A1"/>
</routes>
"""
# e1 in the map folder, edgeData into a sub-folder, a rerouter whose ``file`` is an input
ADDITIONAL = """<additional>
  <inductionLoop id="e1" lane="A0A1_0" pos="10" period="5" file="e1_output.xml"/>
  <inductionLoop id="e1b" lane="A0A1_0" pos="40" period="5" file="./e1_output.xml"/>
  <edgeData id="ed" period="10" file="out/edgedata.xml"/>
</additional>
"""
SUMOCFG = """<configuration>
  <input>
    <net-file value="grid.net.xml"/>
    <route-files value="r.rou.xml"/>
    <additional value="d.add.xml"/>
  </input>
  <output>
    <tripinfo-output value="tripinfos.xml"/>
    <summary value="out/summary.xml"/>
  </output>
  <report><log value="sumo_log.txt"/></report>
</configuration>
"""
SCENARIO = """name = "byo"
[sim]
method = "beacons"
duration_s = 1.0
warmup_s = 0.0
progress = false
trace_level = "messages"
[mobility]
kind = "sumo"
sumocfg = "{cfg}"
sumo_warmup_s = 20.0
cav_vtypes = ["cav"]
"""


def _tree(folder: Path) -> dict[str, tuple[int, int, int]]:
    """Every entry under ``folder``: relative path -> (mode, size, mtime_ns)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = p.lstat()
        out[p.relative_to(folder).as_posix()] = (st.st_mode, st.st_size, st.st_mtime_ns)
    st = folder.lstat()
    out["."] = (st.st_mode, st.st_size, st.st_mtime_ns)
    return out


@pytest.fixture(scope="module")
def user_map(tmp_path_factory) -> Path:
    """A read-only map folder with the user's sumocfg, routes and additional file."""
    d = tmp_path_factory.mktemp("user") / "map"
    (d / "out").mkdir(parents=True)
    subprocess.run([str(sumo_binary("netgenerate")), "--grid", "--grid.number", "3",
                    "--grid.length", "100", "--tls.guess", "true",
                    "-o", str(d / "grid.net.xml")],
                   env=sumo_env(), check=True, capture_output=True, timeout=120)
    (d / "r.rou.xml").write_text(ROUTES)
    (d / "d.add.xml").write_text(ADDITIONAL)
    (d / "u.sumocfg").write_text(SUMOCFG)
    for p in [*d.rglob("*"), d]:
        ro = stat.S_IMODE(p.stat().st_mode) & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
        p.chmod(ro)
    yield d
    for p in [d, *d.rglob("*")]:
        p.chmod(stat.S_IMODE(p.stat().st_mode) | stat.S_IWUSR)


def _start(cwd: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sgcp_des", "run", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sumocfg_outputs_go_into_the_run_directory(user_map: Path, tmp_path: Path) -> None:
    before = _tree(user_map)
    scen = tmp_path / "scen"
    scen.mkdir()
    # the scenario names no sumocfg: --set gives it relative to the working directory
    (scen / "s.toml").write_text(SCENARIO.format(cfg="not-here.sumocfg"))
    rel_cfg = os.path.relpath(user_map / "u.sumocfg", tmp_path)
    procs = [_start(tmp_path, "scen/s.toml", "--seed", str(seed), "--out", f"run{seed}",
                    "--set", f"mobility.sumocfg={rel_cfg}") for seed in (1, 2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    assert _tree(user_map) == before  # nothing written, touched or created in the map folder

    commands = []
    for seed, (out, err) in zip((1, 2), outs, strict=True):
        run = tmp_path / f"run{seed}"
        sumo = run / "sumo"
        assert sorted(p.name for p in sumo.iterdir()) == [
            "e1_output.xml", "edgedata.xml", "summary.xml", "sumo_log.txt", "tripinfos.xml"]
        # complete outputs of this run's SUMO (closed XML, detector intervals written)
        # both loops write into the one file they name, as SUMO does
        loops = {iv.get("id") for iv in ET.parse(sumo / "e1_output.xml").getroot()
                 .findall("interval")}
        assert loops == {"e1", "e1b"}
        assert ET.parse(sumo / "tripinfos.xml").getroot().findall("tripinfo")
        assert ET.parse(sumo / "summary.xml").getroot().findall("step")
        info = json.loads((run / "run.json").read_text())
        assert info["sumo_outputs"] == [f"sumo/{n}" for n in sorted(
            p.name for p in sumo.iterdir())]
        res = info["resolved"]
        _, jx, jy = busiest_tls_junction(user_map / "grid.net.xml")
        assert res["aoi_center_m"] == [jx, jy]
        veh = pd.read_parquet(run / "vehicles.parquet")
        assert res["vehicles"] == len(veh) > 0 and res["cavs"] == int(veh["is_cav"].sum()) > 0
        assert (veh["is_cav"] == (veh["vtype"] == "cav")).all()
        assert veh["sumo_id"].str.match(r"^[fg]\.\d+$").all()
        assert (veh["first_seen_us"] <= veh["last_seen_us"]).all()
        msgs = pd.read_parquet(run / "messages.parquet")
        assert set(msgs["src"]) <= set(veh.loc[veh["is_cav"], "id"])
        # printed, and the missing buildings are a one-line warning
        assert f"vehicles seen {res['vehicles']} (CAVs {res['cavs']})" in out
        assert f"area of interest centre ({jx:.1f}, {jy:.1f}) m" in out
        warn = [ln for ln in err.splitlines() if ln.startswith("sgcp-des: warning:")]
        assert len(warn) == 1 and "mobility.buildings" in warn[0]
        commands.append(res["sumo_command"])
    # each run had its own private output folder
    tri = [c[c.index("--tripinfo-output") + 1] for c in commands]
    assert tri[0] != tri[1] and all(not t.startswith(str(user_map)) for t in tri)
    assert all(not Path(t).parent.exists() for t in tri)  # staging folders removed


def test_no_output_no_staging_and_no_warning_without_buildings(user_map: Path,
                                                                tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(SCENARIO.format(cfg=user_map / "u.sumocfg"))
    p = subprocess.run([sys.executable, "-m", "sgcp_des", "run", "s.toml", "--out", "r",
                        "--set", "mobility.buildings=false", "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert p.stdout == ""  # --quiet
    assert "warning" not in p.stderr


def test_output_options_come_from_sumo_itself() -> None:
    opts = {o.name: o for o in sumo_options(str(sumo_binary("sumo")))}
    outputs = {n for n, o in opts.items() if is_output_option(o)}
    assert {"tripinfo-output", "summary-output", "fcd-output", "log", "error-log",
            "device.ssm.file", "statistic-output"} <= outputs
    assert not {"net-file", "route-files", "additional-files", "load-state",
                "fcd-output.filter-edges.input-file", "configuration-file"} & outputs
    assert "summary" in opts["summary-output"].synonyms


def test_additional_rewrite_keeps_inputs(tmp_path: Path) -> None:
    (tmp_path / "a.add.xml").write_text(
        '<additional><rerouter id="r" edges="e" file="defs.xml"/>'
        '<include href="more.add.xml"/>'
        '<calibrator id="c" lane="l" pos="1" output="cal.xml"/>'
        '<laneAreaDetector id="d" lane="l" pos="0" length="5" file="sub/e2.xml"/>'
        '<laneAreaDetector id="d2" lane="l" pos="9" length="5" file="e2.xml"/>'
        '<e1Detector id="x" lane="l" pos="1" file="nul"/></additional>')
    (tmp_path / "plain.add.xml").write_text('<additional><poly id="p" shape="0,0 1,1"/>'
                                            '</additional>')
    plan = plan_outputs(str(sumo_binary("sumo")), None,
                        [tmp_path / "a.add.xml", tmp_path / "plain.add.xml"])
    try:
        assert plan.folder is not None and plan.args[0] == "--additional-files"
        copy, plain = plan.args[1].split(",")
        assert plain == str(tmp_path / "plain.add.xml")  # no output: used as it is
        root = ET.parse(copy).getroot()
        assert root.find("rerouter").get("file") == "defs.xml"  # an input, untouched
        assert root.find("include").get("href") == str(tmp_path / "more.add.xml")
        assert root.find("calibrator").get("output") == str(plan.folder / "cal.xml")
        e2 = [el.get("file") for el in root.findall("laneAreaDetector")]
        # two different files of one name stay two files
        assert e2 == [str(plan.folder / "e2.xml"), str(plan.folder / "e2-2.xml")]
        assert root.find("e1Detector").get("file") == "nul"  # switched off by the user
    finally:
        import shutil

        shutil.rmtree(plan.folder)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.add.xml", "plain.add.xml"]


def test_plain_configuration_needs_no_redirection(tmp_path: Path) -> None:
    (tmp_path / "c.sumocfg").write_text(
        '<configuration><input><net-file value="n.net.xml"/></input>'
        '<processing><time-to-teleport value="60"/></processing></configuration>')
    plan = plan_outputs(str(sumo_binary("sumo")), tmp_path / "c.sumocfg", [])
    assert plan.folder is None and plan.args == [] and plan.redirected == {}
    (tmp_path / "d.sumocfg").write_text(
        '<configuration><input><net-file value="n.net.xml"/></input>'
        '<output><tripinfo value="t.xml"/><summary-output value="nul"/></output>'
        '</configuration>')
    plan = plan_outputs(str(sumo_binary("sumo")), tmp_path / "d.sumocfg", [])
    try:
        assert plan.args == ["--tripinfo-output", str(plan.folder / "t.xml")]
        assert plan.redirected == {str(tmp_path / "t.xml"): "t.xml"}
    finally:
        import shutil

        shutil.rmtree(plan.folder)


def test_unreleased_output_folder_goes_with_its_plan(tmp_path: Path) -> None:
    """A plan whose folder nobody takes (a Simulation closed and dropped without
    release_outputs) removes the folder when it is collected; a taken folder is the
    taker's and stays."""
    import gc
    import shutil

    (tmp_path / "c.sumocfg").write_text(
        '<configuration><input><net-file value="n.net.xml"/></input>'
        '<output><tripinfo value="t.xml"/></output></configuration>')
    plan = plan_outputs(str(sumo_binary("sumo")), tmp_path / "c.sumocfg", [])
    dropped = plan.folder
    assert dropped is not None and dropped.is_dir()
    (dropped / "t.xml").write_text("<tripinfos/>")  # as SUMO would have written it
    del plan
    gc.collect()
    assert not dropped.exists()
    plan = plan_outputs(str(sumo_binary("sumo")), tmp_path / "c.sumocfg", [])
    taken = plan.take_folder()
    assert taken is not None and plan.folder is None and plan.take_folder() is None
    del plan
    gc.collect()
    try:
        assert taken.is_dir()
    finally:
        shutil.rmtree(taken)


def test_saved_states_without_prefix_stay_private(tmp_path: Path) -> None:
    (tmp_path / "c.sumocfg").write_text(
        '<configuration><input><net-file value="n.net.xml"/></input>'
        '<save-state.times value="10"/></configuration>')
    plan = plan_outputs(str(sumo_binary("sumo")), tmp_path / "c.sumocfg", [])
    try:
        assert plan.args == ["--save-state.prefix", str(plan.folder / "state")]
    finally:
        import shutil

        shutil.rmtree(plan.folder)
