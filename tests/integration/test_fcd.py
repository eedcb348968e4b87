"""FCD replay: the formats SUMO writes, interpolation, and equality with the live run."""

from __future__ import annotations

import gzip
import importlib.util
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sgcp_des.config import ScenarioError, scenario_from_dict
from sgcp_des.mobility import make_mobility
from sgcp_des.mobility.fcd import FcdMobility
from sgcp_des.mobility.netgen import IntersectionSpec, ensure_intersection, sumo_env
from sgcp_des.rng import RngStreams

#: these tests run SUMO (libsumo and the sumo binary): skipped when it is not installed
pytestmark = pytest.mark.skipif(importlib.util.find_spec("libsumo") is None,
                                reason="SUMO (eclipse-sumo / libsumo) not installed")

SMALL = IntersectionSpec(grid_number=3, period_s=1.0, demand_duration_s=120.0, seed=5)
WARMUP_S, SECONDS = 10.0, 20.0
AOI = {"aoi_center": [200.0, 200.0], "aoi_radius_m": 130.0}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One live libsumo run (snapshots) and SUMO's FCD of the same run in every format."""
    tmp = tmp_path_factory.mktemp("fcd")
    built = ensure_intersection(SMALL, tmp / "net")
    cfg = built.sumocfg
    sc = scenario_from_dict({"mobility": {"kind": "sumo", "sumocfg": str(cfg),
                                          "sumo_warmup_s": WARMUP_S,
                                          "sumo_state_cache": False, **AOI}})
    m = make_mobility(sc, RngStreams(1))
    try:
        snaps = [m.start()]
        for k in range(1, int(SECONDS * 10) + 1):
            snaps.append(m.advance(k * m.step_us))
        names = dict(m.names)
    finally:
        m.close()
    files = {}
    end = str(WARMUP_S + SECONDS + 1)
    for ext in ("xml", "csv", "parquet"):
        f = tmp / f"fcd.{ext}"
        subprocess.run([*m.command, "--fcd-output", str(f), "--precision", "6", "--end", end],
                       env=sumo_env(), check=True, capture_output=True)
        files[ext] = f
    gz = tmp / "fcd.xml.gz"
    with open(files["xml"], "rb") as src, gzip.open(gz, "wb") as dst:
        shutil.copyfileobj(src, dst)
    files["xml.gz"] = gz
    f2 = tmp / "fcd_p2.xml"  # SUMO's default output precision (cm)
    subprocess.run([*m.command, "--fcd-output", str(f2), "--end", end], env=sumo_env(),
                   check=True, capture_output=True)
    files["p2"] = f2
    return {"snaps": snaps, "names": names, "files": files, "cfg": cfg, "net": built.net}


def replay(path: Path, seed: int = 1, **mob) -> FcdMobility:
    sc = scenario_from_dict({"sim": {"seed": seed}, "mobility": {
        "kind": "fcd", "fcd_file": str(path), "sumo_warmup_s": WARMUP_S, **{**AOI, **mob}}},
        base_dir=str(path.parent))
    m = make_mobility(sc, RngStreams(seed))
    assert isinstance(m, FcdMobility)
    return m


@pytest.mark.parametrize("fmt,tol", [("xml", 2e-6), ("xml.gz", 2e-6), ("csv", 2e-6),
                                     ("parquet", 1e-4), ("p2", 1e-2)])
def test_replay_reproduces_live_run(recorded, fmt: str, tol: float) -> None:
    m = replay(recorded["files"][fmt])
    live_names = recorded["names"]
    seen = 0
    for k, s in enumerate(recorded["snaps"]):
        r = m.start() if k == 0 else m.advance(k * m.step_us)
        assert r.t_us == s.t_us
        if fmt != "p2":
            # same ids (first-appearance numbering), same vehicles, same CAV roles
            np.testing.assert_array_equal(r.ids, s.ids)
            assert [m.names[int(i)] for i in r.ids] == [live_names[int(i)] for i in s.ids]
            np.testing.assert_array_equal(r.is_cav, s.is_cav)
            np.testing.assert_array_equal(r.vtype, s.vtype)
        else:  # rounding to cm can move a vehicle across the AOI border: compare the common
            common = sorted({m.names[int(i)] for i in r.ids}
                            & {live_names[int(i)] for i in s.ids})
            assert len(common) >= len(s) - 2
            rid = {m.names[int(i)]: j for j, i in enumerate(r.ids)}
            sid = {live_names[int(i)]: j for j, i in enumerate(s.ids)}
            ri = np.array([rid[n] for n in common], dtype=int)
            si = np.array([sid[n] for n in common], dtype=int)
            r = type(r)(**{f: (getattr(r, f)[ri] if f != "t_us" else r.t_us)
                           for f in r.__dataclass_fields__})
            s = type(s)(**{f: (getattr(s, f)[si] if f != "t_us" else s.t_us)
                           for f in s.__dataclass_fields__})
        np.testing.assert_allclose(r.x, s.x, atol=tol)
        np.testing.assert_allclose(r.y, s.y, atol=tol)
        np.testing.assert_allclose(r.speed, s.speed, atol=tol)
        np.testing.assert_allclose(np.cos(r.heading - s.heading), 1.0, atol=1e-6)
        np.testing.assert_allclose(r.length, s.length)
        seen += len(s)
    assert seen > 1000


def test_interpolation_between_timesteps(recorded) -> None:
    """With a 50 ms step the replay's odd snapshots are the midpoints of their neighbours."""
    m = replay(recorded["files"]["xml"], step_s=0.05)
    snaps = [m.start()] + [m.advance(k * m.step_us) for k in range(1, 41)]
    checked = 0
    for k in range(1, 40, 2):
        a, mid, b = snaps[k - 1], snaps[k], snaps[k + 1]
        for vid in mid.ids:
            if vid in a.ids and vid in b.ids:
                i, j, n = a.index_of(int(vid)), mid.index_of(int(vid)), b.index_of(int(vid))
                assert mid.x[j] == pytest.approx((a.x[i] + b.x[n]) / 2, abs=1e-9)
                assert mid.y[j] == pytest.approx((a.y[i] + b.y[n]) / 2, abs=1e-9)
                assert mid.speed[j] == pytest.approx((a.speed[i] + b.speed[n]) / 2, abs=1e-9)
                checked += 1
    assert checked > 50


def write_fcd(path: Path, steps: list[tuple[float, list[dict]]]) -> None:
    with open(path, "w") as fh:
        fh.write("<fcd-export>\n")
        for t, vehs in steps:
            fh.write(f'  <timestep time="{t:.2f}">\n')
            for v in vehs:
                attrs = " ".join(f'{k}="{val}"' for k, val in v.items())
                fh.write(f"    <vehicle {attrs}/>\n")
            fh.write("  </timestep>\n")
        fh.write("</fcd-export>\n")


def test_heading_interpolated_on_the_circle(tmp_path: Path) -> None:
    # compass 265 -> 275 deg: math heading -175 -> +175 deg; halfway is 180 deg (west)
    f = tmp_path / "h.xml"
    v = {"id": "a", "x": "0", "y": "0", "type": "DEFAULT_VEHTYPE", "speed": "0"}
    write_fcd(f, [(0.0, [{**v, "angle": "265"}]), (1.0, [{**v, "angle": "275"}])])
    m = replay(f, sumo_warmup_s=0.0, step_s=0.5, aoi_center=[0, 0], aoi_radius_m=100.0)
    m.start()
    s = m.advance(500_000)
    assert abs(abs(s.heading[0]) - math.pi) < 1e-9
    # centres are converted per timestep (2.5 m behind the bumper at headings -+175 deg) and
    # interpolated: x = 2.5 cos 5 deg, y = 0
    assert s.x[0] == pytest.approx(2.5 * math.cos(math.radians(5.0)), abs=1e-6)
    assert s.y[0] == pytest.approx(0.0, abs=1e-6)


def test_vtype_sizes_from_route_files(tmp_path: Path) -> None:
    (tmp_path / "t.rou.xml").write_text(
        '<routes><vType id="lorry" vClass="truck" length="10.0"/>'
        '<vType id="van" vClass="delivery"/></routes>')
    f = tmp_path / "s.xml"
    row = {"x": "100", "y": "50", "angle": "90", "speed": "3"}  # heading east
    write_fcd(f, [(0.0, [{"id": "a", "type": "lorry", **row}, {"id": "b", "type": "van", **row},
                         {"id": "c", "type": "mystery", **row}])])
    (tmp_path / "b.add.xml").write_text(
        '<additional><poly id="p" type="building.yes" shape="0,0 10,0 10,10 0,0"/>'
        '<poly id="q" type="water" shape="0,0 1,0 1,1"/></additional>')
    m = replay(f, sumo_warmup_s=0.0, routes="t.rou.xml", additional="b.add.xml",
               aoi_center=[100, 50], aoi_radius_m=50.0)
    assert len(m.buildings) == 1 and m.buildings[0].shape == (3, 2)  # closing point dropped
    s = m.start()
    got = {m.names[int(i)]: (x, L, w, h) for i, x, L, w, h in
           zip(s.ids, s.x, s.length, s.width, s.height, strict=True)}
    assert got["a"][:2] == pytest.approx((95.0, 10.0))  # explicit length, truck width
    assert got["a"][2] == pytest.approx(2.4)
    assert got["b"][1:] == pytest.approx((6.5, 2.16, 2.86))  # vClass default (delivery)
    assert got["c"][:2] == pytest.approx((97.5, 5.0))  # unknown type: passenger default


def test_cav_choice_deterministic_and_seed_dependent(recorded) -> None:
    def roles(seed: int) -> dict[str, bool]:
        m = replay(recorded["files"]["xml"], seed=seed, aoi_radius_m=1.0e5)
        out = {}
        for k in range(0, 200, 10):
            s = m.start() if k == 0 else m.advance(k * m.step_us)
            out.update({m.names[int(i)]: bool(c) for i, c in zip(s.ids, s.is_cav,
                                                                  strict=True)})
        return out

    a, b, c = roles(1), roles(1), roles(2)
    assert a == b
    assert len(a) >= 30 and a != c  # P(equal by chance) = 0.68^n <= 1e-5
    assert 0 < sum(a.values()) < len(a)


def test_after_end_of_trace_empty(recorded) -> None:
    m = replay(recorded["files"]["csv"])
    m.start()
    assert m.end_us == pytest.approx(SECONDS * 1e6 + 1e6, abs=1e5)
    assert len(m.advance(m.end_us + m.step_us)) == 0


@pytest.mark.parametrize("content,name", [
    (None, "missing.xml"),
    ("<fcd-export><timestep time='0'><vehicle id='a' x='1'", "broken.xml"),
    ("timestep_time;vehicle_id\n0.0;a\n", "cols.csv"),
    ("<fcd-export><timestep time='0'><vehicle id='a' lon='1' lat='2'/></timestep>"
     "</fcd-export>", "geo.xml"),
    ("x", "trace.txt"),
])
def test_bad_fcd_files_are_one_line_errors(tmp_path: Path, content, name: str) -> None:
    if content is not None:
        (tmp_path / name).write_text(content)
    with pytest.raises(ScenarioError) as ei:
        replay(tmp_path / name)
    assert name in str(ei.value) and "\n" not in str(ei.value)


def test_blocks_from_the_trace_network(recorded) -> None:
    """``buildings = "blocks"`` on a replay: the city blocks of the network named with the
    trace (the live run's footprints), and no replayed vehicle centre inside one."""
    from matplotlib.path import Path as MplPath

    from sgcp_des.mobility.blocks import network_blocks

    net = recorded["net"]
    m = replay(recorded["files"]["xml"], net=str(net), buildings="blocks")
    want = network_blocks(net)
    assert len(want) >= 4 and len(m.buildings) == len(want)
    for got, ref in zip(m.buildings, want, strict=True):
        assert np.array_equal(got, ref)
    paths = [MplPath(b) for b in m.buildings]
    seen = 0
    for s in [m.start(), *(m.advance(k * m.step_us) for k in range(1, 200, 20))]:
        xy = np.column_stack([s.x, s.y])
        seen += len(xy)
        for p in paths:
            assert not p.contains_points(xy).any()
    assert seen > 20


def test_blocks_without_a_network_is_a_one_line_error(recorded) -> None:
    with pytest.raises(ScenarioError) as ei:
        replay(recorded["files"]["csv"], buildings="blocks")
    assert "mobility.buildings" in str(ei.value) and "\n" not in str(ei.value)
