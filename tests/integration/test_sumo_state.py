"""The SUMO warm-up state cache (mobility/sumo_state.py): a run from the cached state gives
the snapshots of a run with a fresh warm-up; stale keys are never looked up; a corrupt entry
is never used (the warm-up runs afresh and replaces it)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sgcp_des.config import scenario_from_dict
from sgcp_des.mobility import sumo_state
from sgcp_des.mobility.netgen import IntersectionSpec, ensure_intersection
from sgcp_des.mobility.sumo import SumoMobility
from sgcp_des.rng import RngStreams

ROOT = Path(__file__).resolve().parents[2]
needs_sumo = pytest.mark.skipif(importlib.util.find_spec("libsumo") is None,
                                reason="SUMO (eclipse-sumo / libsumo) not installed")

#: a small grid with 2 minutes of demand; 40 s of warm-up leave vehicles on every street
SMALL = IntersectionSpec(grid_number=3, period_s=0.8, demand_duration_s=120.0, seed=7)
WARMUP_S = 40.0
STEPS = 60


@pytest.fixture(scope="module")
def small_cfg(tmp_path_factory) -> Path:
    return ensure_intersection(SMALL, tmp_path_factory.mktemp("net")).sumocfg


def _scenario(cfg: Path, cache: bool | str = True, seed: int = 3):
    return scenario_from_dict({"sim": {"seed": seed}, "mobility": {
        "kind": "sumo", "sumocfg": str(cfg), "sumo_warmup_s": WARMUP_S,
        "aoi_center": [200.0, 200.0], "aoi_radius_m": 150.0, "sumo_state_cache": cache}})


def _run(cfg: Path, root: Path, cache: bool | str = True) -> tuple[str, int, list]:
    """:func:`_run_here` in a process of its own, as a command-line run or a sweep's run is
    (libsumo sessions of one process are not fully independent, mobility/sumo.py)."""
    code = ("import json, sys; from pathlib import Path; "
            "from tests.integration.test_sumo_state import _run_here; "
            "print('ROWS ' + json.dumps(_run_here(Path(sys.argv[1]), Path(sys.argv[2]), "
            "json.loads(sys.argv[3]))))")
    proc = subprocess.run([sys.executable, "-c", code, str(cfg), str(root), json.dumps(cache)],
                          cwd=ROOT, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("ROWS ")][-1]
    source, teleports, rows = json.loads(line[5:])
    return source, teleports, rows


def _run_here(cfg: Path, root: Path, cache: bool | str = True) -> tuple[str, int, list[tuple]]:
    """(warm-up source, teleports, snapshots as plain tuples) of STEPS steps after t = 0."""
    sc = _scenario(cfg, cache)
    m = SumoMobility(sc, RngStreams(sc.sim.seed), state_root=root)
    try:
        snaps = [m.start()]
        for k in range(1, STEPS + 1):
            snaps.append(m.advance(k * m.step_us))
        source, teleports = m.warmup_source, m.teleports
        rows = [(s.t_us, [m.names[int(i)] for i in s.ids], s.ids.tolist(), s.x.tolist(),
                 s.y.tolist(), s.speed.tolist(), s.heading.tolist(), s.length.tolist(),
                 s.vtype.tolist(), s.is_cav.tolist()) for s in snaps]
    finally:
        m.close()
        m.release_outputs(None)
    return source, teleports, rows


def _entries(root: Path) -> list[Path]:
    return [p for p in root.iterdir() if not p.name.startswith(".")]


@needs_sumo
def test_cached_state_gives_the_snapshots_of_a_fresh_warmup(small_cfg: Path,
                                                             tmp_path: Path) -> None:
    root = tmp_path / "cache"
    src1, tel1, fresh = _run(small_cfg, root)
    assert src1 == "fresh"
    (entry,) = _entries(root)
    assert not [p for p in root.iterdir() if p.name.startswith(".")]  # no temporaries left
    src2, tel2, cached = _run(small_cfg, root)
    assert src2 == "cache"
    assert cached == fresh and tel2 == tel1
    assert sum(len(r[1]) for r in fresh) > 100  # vehicles were compared
    assert len({r[3][0] for r in fresh if r[3]}) > 1  # and they moved
    # without the cache the warm-up's own SUMO continues: the same vehicles at t = 0, within
    # the one step (0.1 s) that the state path simulates after loading
    src3, _, memory = _run(small_cfg, root, cache=False)
    assert src3 == "memory"
    assert memory[0][1] == fresh[0][1]
    np.testing.assert_allclose(memory[0][3], fresh[0][3], atol=2.0)
    assert _entries(root) == [entry]


@needs_sumo
@pytest.mark.parametrize("damage", ["state_bytes", "meta_truncated", "meta_key", "no_state",
                                    "state_garbage_rehashed"])
def test_corrupt_entry_is_never_used(small_cfg: Path, tmp_path: Path, damage: str) -> None:
    root = tmp_path / "cache"
    _, _, fresh = _run(small_cfg, root)
    (entry,) = _entries(root)
    state, meta = entry / sumo_state.STATE_FILE, entry / sumo_state.META_FILE
    if damage == "state_bytes":
        data = bytearray(state.read_bytes())
        data[len(data) // 2] ^= 0xFF
        state.write_bytes(bytes(data))
    elif damage == "meta_truncated":
        meta.write_text(meta.read_text()[:20])
    elif damage == "meta_key":
        m = json.loads(meta.read_text())
        m["key"] = "0" * 64
        meta.write_text(json.dumps(m))
    elif damage == "no_state":
        state.unlink()
    else:  # a broken state whose hash matches: SUMO refuses it, the warm-up runs afresh
        state.write_bytes(b"<snapshot time='1.0'><vehicle id='x'")
        m = json.loads(meta.read_text())
        m["sha256"] = sumo_state._file_digest(state)
        meta.write_text(json.dumps(m))
        assert sumo_state.read_entry(root, entry.name) is not None
    source, _, again = _run(small_cfg, root)
    assert source == "fresh"
    assert again == fresh
    assert sumo_state.read_entry(root, entry.name) is not None  # replaced by a good one


def test_state_key_covers_every_input(tmp_path: Path) -> None:
    a, b = tmp_path / "a.net.xml", tmp_path / "b.rou.xml"
    a.write_text("<net/>")
    b.write_text("<routes/>")
    cmd = ["sumo", "-c", "x.sumocfg", "--seed", "1", "--step-length", "0.1"]
    k = sumo_state.state_key(cmd, [a, b], 300, version="1.28.0")
    assert k == sumo_state.state_key(cmd, [b, a, a], 300, version="1.28.0")  # a set of files
    assert k != sumo_state.state_key(cmd, [a, b], 301, version="1.28.0")  # warm-up length
    assert k != sumo_state.state_key(cmd, [a, b], 300, version="1.29.0")  # SUMO version
    assert k != sumo_state.state_key(cmd[:-1] + ["0.2"], [a, b], 300, version="1.28.0")
    assert k != sumo_state.state_key(cmd[:4] + ["2"] + cmd[5:], [a, b], 300,
                                     version="1.28.0")  # seed
    assert k != sumo_state.state_key(cmd, [a], 300, version="1.28.0")
    b.write_text("<routes> </routes>")  # a file's contents
    assert k != sumo_state.state_key(cmd, [a, b], 300, version="1.28.0")


def test_sumocfg_input_files_are_the_input_section(tmp_path: Path) -> None:
    for name in ("n.net.xml", "r1.rou.xml", "r2.rou.xml", "w.xml", "out.xml"):
        (tmp_path / name).write_text("<x/>")
    cfg = tmp_path / "c.sumocfg"
    cfg.write_text('<configuration><input><net-file value="n.net.xml"/>'
                   '<route-files value="r1.rou.xml, r2.rou.xml"/>'
                   '<weight-files value="w.xml"/><additional-files value="gone.xml"/></input>'
                   '<output><tripinfo-output value="out.xml"/></output></configuration>')
    got = sumo_state.sumocfg_input_files(cfg)
    assert [p.name for p in got] == ["n.net.xml", "r1.rou.xml", "r2.rou.xml", "w.xml"]


def test_publish_keeps_an_intact_entry_and_leaves_no_temporaries(tmp_path: Path) -> None:
    root = tmp_path / "cache"
    for text in ("first", "second"):
        tmp = sumo_state.new_entry_dir(root)
        (tmp / sumo_state.STATE_FILE).write_text(text)
        sumo_state.publish(root, "k", tmp, 1.5, 2)
    e = sumo_state.read_entry(root, "k")
    assert e is not None and e.state.read_text() == "first"
    assert (e.time_s, e.teleports) == (1.5, 2)
    assert sorted(p.name for p in root.iterdir()) == ["k"]
    assert sumo_state.read_entry(root, "other") is None


@needs_sumo
def test_an_unwritable_cache_folder_only_costs_the_caching(small_cfg: Path,
                                                           tmp_path: Path) -> None:
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("a file where the cache folder would be")
    source, _, rows = _run(small_cfg, blocked)
    assert source == "fresh" and blocked.read_text().startswith("a file")
    _, _, again = _run(small_cfg, tmp_path / "cache")
    assert rows == again


@needs_sumo
def test_a_cached_start_does_not_see_the_previous_session(tmp_path: Path) -> None:
    """Several runs in one process (the API, this suite): a run started from a saved state
    right after a run of another seed gives what it gives alone (libsumo keeps a context
    subscription's results across sessions; the step after subscribing replaces them)."""
    from sgcp_des.config import load_scenario

    out = []
    for seed in (3, 1, 3):
        sc = load_scenario(ROOT / "scenarios" / "intersection.toml", {
            "mobility.sumo_warmup_s": 60.0, "mobility.sumo_state_cache": True,
            "sim.seed": seed})
        m = SumoMobility(sc, RngStreams(seed), state_root=tmp_path)
        try:
            snaps = [m.start()] + [m.advance(k * m.step_us) for k in range(1, 4)]
            out.append([([m.names[int(i)] for i in s.ids], s.x.tolist()) for s in snaps])
        finally:
            m.close()
    assert out[0] == out[2] and out[0] != out[1]
