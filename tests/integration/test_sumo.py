"""libsumo mobility: equality with SUMO's own FCD output, guards, input errors, real maps.

libsumo is one simulation per process: every test that starts one closes it in ``finally``
(the ``live`` helper) and none runs two at once.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from sgcp_des.config import ScenarioError, load_scenario, scenario_from_dict
from sgcp_des.mobility import diff_ids, make_mobility
from sgcp_des.mobility.fcd import read_fcd
from sgcp_des.mobility.netgen import IntersectionSpec, ensure_intersection, sumo_env
from sgcp_des.mobility.sumo import SumoMobility, busiest_tls_junction
from sgcp_des.rng import RngStreams

#: these tests run SUMO (libsumo and the sumo binary): skipped when it is not installed
pytestmark = pytest.mark.skipif(importlib.util.find_spec("libsumo") is None,
                                reason="SUMO (eclipse-sumo / libsumo) not installed")

ROOT = Path(__file__).resolve().parents[2]
#: the project's own copy of the Town03 network and its scenario (demand file named there)
TOWN03_SCENARIO = ROOT / "scenarios" / "town03.toml"

#: A small grid (3 x 3 junctions, 100 m blocks) with 2 minutes of demand: fast to simulate.
SMALL = IntersectionSpec(grid_number=3, period_s=1.0, demand_duration_s=120.0, seed=5)


@pytest.fixture(scope="session")
def small_net(tmp_path_factory) -> Path:
    """sumocfg of the small grid (generated once per session)."""
    return ensure_intersection(SMALL, tmp_path_factory.mktemp("sumo")).sumocfg


def scenario(sumocfg: Path, seed: int = 1, **mob):
    m = {"kind": "sumo", "sumocfg": str(sumocfg), "sumo_warmup_s": 10.0,
         "aoi_center": [200.0, 200.0], "aoi_radius_m": 1.0e5, **mob}
    return scenario_from_dict({"sim": {"seed": seed}, "mobility": m})


@contextmanager
def live(sc) -> Iterator[SumoMobility]:
    m = make_mobility(sc, RngStreams(sc.sim.seed))
    assert isinstance(m, SumoMobility)
    try:
        yield m
    finally:
        m.close()


def run_live(sc, seconds: float):
    """Snapshots at every step over ``seconds`` after the warm-up (t = 0 included)."""
    with live(sc) as m:
        snaps = [m.start()]
        for k in range(1, int(round(seconds / sc.mobility.step_s)) + 1):
            snaps.append(m.advance(k * m.step_us))
        return snaps, dict(m.names), list(m.command)


def fcd_by_time(path: Path) -> dict[int, dict[str, tuple]]:
    """FCD rows keyed by time (us) then vehicle id: (x, y, angle, speed, type)."""
    df = read_fcd(path)
    out: dict[int, dict[str, tuple]] = {}
    for t, vid, x, y, a, v, ty in zip(df.time, df.id, df.x, df.y, df.angle, df.speed,
                                      df.type, strict=True):
        out.setdefault(int(round(t * 1e6)), {})[vid] = (x, y, a, v, ty)
    return out


def test_live_positions_equal_sumo_fcd_output(small_net: Path, tmp_path: Path) -> None:
    # the command reproduces the in-memory warm-up (the state cache continues from a
    # saved state instead, mobility/sumo_state.py)
    sc = scenario(small_net, sumo_state_cache=False)
    snaps, names, command = run_live(sc, 30.0)
    fcd = tmp_path / "fcd.xml"
    subprocess.run([*command, "--fcd-output", str(fcd), "--precision", "6", "--end", "41"],
                   env=sumo_env(), check=True, capture_output=True)
    rows = fcd_by_time(fcd)
    n_compared = 0
    for s in snaps:
        tau = 10_000_000 + s.t_us  # FCD time of the snapshot: warm-up + t
        ref = rows.get(tau, {})
        assert sorted(names[i] for i in s.ids) == sorted(ref)
        for i in range(len(s)):
            x, y, a, v, ty = ref[names[int(s.ids[i])]]
            h = math.radians(90.0 - a)
            # SUMO writes the front bumper: the centre is length/2 behind it
            assert s.x[i] == pytest.approx(x - s.length[i] / 2 * math.cos(h), abs=2e-6)
            assert s.y[i] == pytest.approx(y - s.length[i] / 2 * math.sin(h), abs=2e-6)
            assert s.speed[i] == pytest.approx(v, abs=2e-6)
            assert math.cos(s.heading[i] - h) == pytest.approx(1.0, abs=1e-9)
            assert s.vtype[i] == ty
            n_compared += 1
    assert n_compared > 500
    assert np.all(snaps[-1].length == 5.0)  # the built-in vType: SUMO's passenger size


def test_enter_leave_detected(small_net: Path) -> None:
    sc = scenario(small_net, aoi_center=[200.0, 200.0], aoi_radius_m=120.0)
    snaps, names, _ = run_live(sc, 20.0)
    entered = left = 0
    for prev, cur in zip(snaps, snaps[1:], strict=False):
        e, lft = diff_ids(prev, cur)
        assert set(e.tolist()) == set(cur.ids.tolist()) - set(prev.ids.tolist())
        assert set(lft.tolist()) == set(prev.ids.tolist()) - set(cur.ids.tolist())
        entered += len(e)
        left += len(lft)
        d = np.hypot(cur.x - 200.0, cur.y - 200.0)
        assert np.all(d <= 120.0)
    assert entered > 0 and left > 0
    assert len(names) == len({n for n in names.values()})  # one int id per SUMO id


def test_singleton_guard(small_net: Path) -> None:
    sc = scenario(small_net)
    with live(sc) as a:
        a.start()
        b = make_mobility(sc, RngStreams(1))
        with pytest.raises(RuntimeError, match="libsumo already runs"):
            b.start()
        b.close()  # never started: nothing to close, and a keeps running
        assert len(a.advance(a.step_us)) > 0
    # sequential use after close works
    with live(sc) as c:
        assert c.start().t_us == 0


def test_sumo_seed_from_run_seed(small_net: Path) -> None:
    a = make_mobility(scenario(small_net, seed=1), RngStreams(1))
    b = make_mobility(scenario(small_net, seed=1), RngStreams(1))
    c = make_mobility(scenario(small_net, seed=2), RngStreams(2))
    assert a.seed == b.seed == RngStreams(1).integer_seed("sumo") and a.seed != c.seed
    assert "--seed" in a.command and str(a.seed) in a.command


# --------------------------------------------------------------------------- bad input


def _one_line_error(sc, needle: str) -> str:
    with pytest.raises(ScenarioError) as ei:
        make_mobility(sc, RngStreams(1))
    msg = str(ei.value)
    assert "\n" not in msg and needle in msg
    return msg


def test_missing_net_file(tmp_path: Path) -> None:
    sc = scenario_from_dict({"mobility": {"kind": "sumo", "net": "nowhere.net.xml"}},
                            base_dir=str(tmp_path))
    msg = _one_line_error(sc, "nowhere.net.xml")
    assert str(tmp_path) in msg  # resolved against the scenario folder


def test_broken_net_xml(tmp_path: Path, small_net: Path) -> None:
    text = (small_net.parent / "net.net.xml").read_text()
    (tmp_path / "broken.net.xml").write_text(text[: len(text) // 2])
    sc = scenario_from_dict({"mobility": {"kind": "sumo", "net": "broken.net.xml"}},
                            base_dir=str(tmp_path))
    _one_line_error(sc, "broken.net.xml")


def test_sumocfg_with_missing_route_file(tmp_path: Path, small_net: Path) -> None:
    net = small_net.parent / "net.net.xml"
    (tmp_path / "x.sumocfg").write_text(
        f'<configuration><input><net-file value="{net}"/>'
        '<route-files value="absent.rou.xml"/></input></configuration>')
    sc = scenario_from_dict({"mobility": {"kind": "sumo", "sumocfg": "x.sumocfg"}},
                            base_dir=str(tmp_path))
    _one_line_error(sc, "absent.rou.xml")


def test_not_a_net_file(tmp_path: Path, small_net: Path) -> None:
    (tmp_path / "r.net.xml").write_text('<routes><vehicle id="a" depart="0"/></routes>')
    sc = scenario_from_dict({"mobility": {"kind": "sumo", "net": "r.net.xml"}},
                            base_dir=str(tmp_path))
    _one_line_error(sc, "r.net.xml")


# --------------------------------------------------------------------------- networks


def test_default_intersection_network() -> None:
    """The built-in network (cached in .cache/sumo): AOI at C2, cars within 0-60 km/h."""
    sc = scenario_from_dict({"mobility": {"kind": "sumo", "sumo_warmup_s": 60.0}})
    with live(sc) as m:
        assert m.aoi_xy == pytest.approx((300.0, 300.0))
        s = m.start()
        for k in range(1, 51):
            s = m.advance(k * m.step_us)
            assert np.all(np.hypot(s.x - 300.0, s.y - 300.0) <= 200.0)
            assert np.all(s.speed <= 16.67 + 1e-6) and np.all(s.speed >= 0.0)
        assert len(s) > 30
        assert set(s.vtype) == {"car"}
        assert np.all((s.length == 5.0) & (s.width == 1.8) & (s.height == 1.5))
        assert 0 < s.is_cav.sum() < len(s)
        # one building per inner block (4 x 4), and no vehicle centre inside a building
        assert len(m.buildings) == 16
        for b in m.buildings:
            lo, hi = b.min(axis=0), b.max(axis=0)
            inside = (s.x > lo[0]) & (s.x < hi[0]) & (s.y > lo[1]) & (s.y < hi[1])
            assert not inside.any()
    net = m.inputs.net
    assert busiest_tls_junction(net)[0] == "C2"


def test_town03_run() -> None:
    import libsumo

    town = load_scenario(TOWN03_SCENARIO)
    sc = scenario_from_dict({"mobility": {
        "kind": "sumo", "sumocfg": str(town.resolve_path(town.mobility.sumocfg)),
        "sumo_warmup_s": 30.0, "aoi_radius_m": 150.0}})
    with live(sc) as m:
        # the network's main signalized junction, 1221, at about (156.2, 335.3)
        assert m.aoi_xy == pytest.approx((156.2, 335.3), abs=1.0)
        prev = m.start()
        moved = 0
        for k in range(1, 31):
            cur = m.advance(k * m.step_us)
            both = np.intersect1d(prev.ids, cur.ids)
            for vid in both:
                i, j = prev.index_of(int(vid)), cur.index_of(int(vid))
                d = np.array([cur.x[j] - prev.x[i], cur.y[j] - prev.y[i]])
                step_m = max(prev.speed[i], cur.speed[j]) * 0.1
                # junction-internal lanes of this OpenDRIVE import fold back on themselves in
                # places (SUMO's angle and position disagree there): edges only
                on_edge = not libsumo.vehicle.getRoadID(m.names[int(vid)]).startswith(":")
                if on_edge and prev.speed[i] > 3.0 and cur.speed[j] > 3.0 and \
                        math.cos(cur.heading[j] - prev.heading[i]) > 0.99995 and \
                        np.linalg.norm(d) < 1.5 * step_m:  # not a (sudden) lane change
                    # the centre moves along its heading (conversion consistent)
                    u = np.array([math.cos(cur.heading[j]), math.sin(cur.heading[j])])
                    assert d @ u == pytest.approx(np.linalg.norm(d), rel=0.02, abs=0.01)
                    moved += 1
            prev = cur
        assert len(prev) > 5 and moved > 20


@pytest.mark.slow
def test_town03_demand_holds_about_100_vehicles() -> None:
    """The shipped demand: a closed population that neither drains (continuous rerouters: no
    arrivals) nor gridlocks, about 100 vehicles within 300 m of the main junction."""
    import libsumo

    sc = load_scenario(TOWN03_SCENARIO, {"mobility.sumo_warmup_s": 300.0})
    with live(sc) as m:
        snaps = [m.start()]
        total = [libsumo.vehicle.getIDCount()]
        for k in range(1, 601):
            snaps.append(m.advance(k * m.step_us))
            if k % 100 == 0:
                total.append(libsumo.vehicle.getIDCount())
    count = np.array([len(s) for s in snaps])
    speed_kmh = np.array([s.speed.mean() for s in snaps]) * 3.6
    assert min(total) >= 110  # 120 inserted in the first 120 s, (almost) none leaves
    assert 85.0 <= count.mean() <= 125.0
    assert speed_kmh.mean() > 8.0 and speed_kmh[-100:].mean() > 5.0
    assert 10 <= np.mean([s.is_cav.sum() for s in snaps]) <= 32
