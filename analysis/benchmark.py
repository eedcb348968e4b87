"""``make bench``: whole-scenario performance of SGCP-DES on this machine.

Every case runs in its own process, so that its peak memory is that run's own ``ru_maxrss``.
The real-time factor (RTF) is simulated seconds over the **CPU seconds** of ``sim.run()``
(user + system CPU of the process and its finished children, :func:`_cpu`; the machine may be
shared, and CPU time is what a run costs whatever else runs beside it); wall seconds are
reported beside it. Setup (building the world) and the SUMO warm-up are timed separately and
left out of the RTF (steady state).

Cases:

* ``highway-N``: the peer-alike highway (``scenarios/highway.toml``), N vehicles on a 2 km ring
  road (density N/2 per km), every vehicle broadcasting 300 B every 100 ms with SB-SPS;
  trace level ``messages`` (every table but the per-receiver receptions) unless ``summary``;
* ``sgcp``: the default SUMO scene with the full SGCP stack (``scenarios/intersection.toml``);
* ``sumocfg``: a SUMO scenario given by ``--sumocfg FILE`` (e.g. the Bologna acosta
  ``run.sumocfg``) with the SGCP stack, its area of interest the scenario's default;
* ``mobility``: libsumo cost per simulated second on the default scene; ``lidar``: one
  perception frame (20 CAVs among 100 vehicles);
* ``warmup`` (and ``warmup-sumocfg`` with ``--sumocfg``): the SUMO warm-up in memory (no
  state cache), fresh (warm-up in a child process, state saved and reloaded) and from the
  state cache (``mobility.sumo_state_cache``, ``sgcp_des/mobility/sumo_state.py``).

Printed and written to ``results/bench/`` (``bench.md``, ``bench.json``): the target table
(issue 15), a scaling table of the highway over N with the fitted exponent of the cost per
simulated second, and the cost per TB and per (TB, radio) pair from the least-squares fit
``CPU = a TBs + b pairs`` over the scaling runs (on one thread: the waiting threads' spin
would count as cost), and the one-core / all-core table. The target cases run on numba's
threads as the caller's environment gives them (all cores unless ``NUMBA_NUM_THREADS`` is
set): their wall RTF is the one to hold against the targets, their CPU RTF counts every
thread. Timings are measured, never asserted.

    python -m analysis.benchmark [--duration 20] [--scale 50,100,200,400,700,1000]
                                 [--scale-duration 5] [--scale-level messages]
                                 [--memory-duration 20] [--sumocfg FILE] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: issue 15 targets (RTF, or GiB for the memory row)
TARGETS = {"highway-100": 20.0, "highway-200": 10.0, "highway-400": 3.0,
           "highway-1000-summary": 1.0, "sgcp": 5.0, "sumocfg": 2.0}


def _cpu() -> float:
    """CPU seconds of this process plus its finished children (the SUMO warm-up of a run
    without a cached state runs in a child process)."""
    import resource

    own, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _highway_sets(n: int, duration: float, level: str) -> dict:
    return {"mobility.road_length_m": 2000.0, "mobility.density_per_km": n / 2.0,
            "sim.duration_s": duration, "sim.warmup_s": 1.0, "sim.trace_level": level}


def _simulate(path: Path, sets: dict) -> dict:
    """Build and run one scenario; CPU and wall seconds of setup, SUMO warm-up and run."""
    from sgcp_des.config import load_scenario
    from sgcp_des.sim import Simulation

    sets = dict(sets)
    sets.setdefault("sim.trace_level", "messages")
    sets["sim.progress"] = False
    sc = load_scenario(path, sets)
    c0, w0 = time.process_time(), time.perf_counter()
    sim = Simulation(sc)
    setup_cpu, setup_wall = time.process_time() - c0, time.perf_counter() - w0
    warm = [0.0, 0.0]
    start = sim.mobility.start

    def timed_start():  # SUMO's warm-up happens in the mobility start, inside sim.run()
        c, w = _cpu(), time.perf_counter()
        try:
            return start()
        finally:
            warm[0] += _cpu() - c
            warm[1] += time.perf_counter() - w

    setattr(sim.mobility, "start", timed_start)  # noqa: B010 (timing wrapper)
    env = sim.env
    count = [0]
    step = env.step

    def counting_step():
        count[0] += 1
        step()

    setattr(env, "step", counting_step)  # noqa: B010 (event counter)
    c1, w1 = _cpu(), time.perf_counter()
    res = sim.run()
    cpu = _cpu() - c1 - warm[0]
    wall = time.perf_counter() - w1 - warm[1]
    source = getattr(sim.mobility, "warmup_source", None)
    med = sim.sidelink.medium.counters()
    sim.close()
    sim.release_outputs(None)  # SUMO's own files (acosta: tripinfo, detectors) are not kept
    m = res.metrics
    return {"cpu_s": cpu, "wall_s": wall, "setup_cpu_s": setup_cpu, "setup_wall_s": setup_wall,
            "warmup_cpu_s": warm[0], "warmup_wall_s": warm[1], "warmup_source": source,
            "sim_s": res.sim_s,
            "rtf": res.sim_s / cpu, "rtf_wall": res.sim_s / wall,
            "tbs": med["tbs_total"], "pairs": med["pairs_evaluated"],
            "busy_slots": med["busy_slots"], "events": count[0],
            "vehicles": m.get("counters", {}).get("vehicles_entered", 0),
            "map_05": m.get("map_05")}


def _case_mobility(seconds: float) -> dict:
    from sgcp_des.config import load_scenario
    from sgcp_des.mobility import make_mobility
    from sgcp_des.rng import RngStreams

    sc = load_scenario(ROOT / "scenarios" / "intersection.toml")
    mob = make_mobility(sc, RngStreams(1))
    t0 = _cpu()
    mob.start()
    t_warm = _cpu() - t0
    steps = int(round(seconds / sc.mobility.step_s))
    counts = []
    t1 = time.process_time()
    for k in range(1, steps + 1):
        counts.append(len(mob.advance(k * mob.step_us)))
    cpu = time.process_time() - t1
    mob.close()
    return {"cpu_s": cpu, "warmup_cpu_s": t_warm, "sim_s": seconds,
            "ms_per_sim_s": 1000.0 * cpu / seconds, "vehicles_mean": sum(counts) / len(counts)}


def _case_warmup(sumocfg: str | None) -> dict:
    """CPU (this process and its children) and wall seconds of the SUMO warm-up of the
    default scene (or of ``sumocfg``) three ways: without the state cache (the warm-up's SUMO
    continues), with an empty cache (warm-up in a child process, state saved and loaded) and
    from the cache filled so."""
    import tempfile

    from sgcp_des.config import load_scenario
    from sgcp_des.mobility.sumo import SumoMobility
    from sgcp_des.rng import RngStreams

    sets = {"mobility.kind": "sumo", "mobility.sumocfg": sumocfg} if sumocfg else {}
    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="sgcp-bench-state-") as root:
        # true, not "auto": a sumocfg that names outputs (acosta: tripinfo) would turn it off
        for label, cache in (("memory", False), ("fresh", True), ("cached", True)):
            sc = load_scenario(ROOT / "scenarios" / "intersection.toml",
                               {**sets, "mobility.sumo_state_cache": cache})
            mob = SumoMobility(sc, RngStreams(1), state_root=Path(root))
            c, w = _cpu(), time.perf_counter()
            snap = mob.start()
            out[f"{label}_cpu_s"] = _cpu() - c
            out[f"{label}_wall_s"] = time.perf_counter() - w
            out[f"{label}_source"] = mob.warmup_source
            out["vehicles_at_t0"] = len(snap)
            mob.close()
            mob.release_outputs(None)
        out["warmup_s"] = sc.mobility.sumo_warmup_s
    return out


def _child(case: str, arg: str) -> dict:
    spec = json.loads(arg)
    if case == "highway":
        return _simulate(ROOT / "scenarios" / "highway.toml",
                         _highway_sets(spec["n"], spec["duration"], spec["level"]))
    if case == "sgcp":
        return _simulate(ROOT / "scenarios" / "intersection.toml",
                         {"sim.duration_s": spec["duration"]})
    if case == "sumocfg":
        return _simulate(ROOT / "scenarios" / "intersection.toml",
                         {"sim.duration_s": spec["duration"], "mobility.kind": "sumo",
                          "mobility.sumocfg": spec["path"],
                          "mobility.sumo_state_cache": spec.get("state_cache", True)})
    if case == "mobility":
        return _case_mobility(spec["duration"])
    if case == "warmup":
        return _case_warmup(spec.get("path"))
    if case == "lidar":
        from sgcp_des.perception.lidar import bench_lidar

        return dict(bench_lidar(n_vehicles=100, n_cav=20, repeats=20))
    raise SystemExit(f"unknown case {case}")


def _run_case(case: str, spec: dict) -> dict:
    """Run one case in a child process; add its peak resident memory (MiB). ``spec`` may
    hold ``threads``: numba's thread count for the child (``NUMBA_NUM_THREADS``)."""
    env = dict(os.environ)
    if spec.get("threads"):
        env["NUMBA_NUM_THREADS"] = str(spec["threads"])
    proc = subprocess.Popen([sys.executable, "-m", "analysis.benchmark", "--child", case,
                             json.dumps(spec)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT, text=True, env=env)
    out, err = proc.communicate()
    line = [ln for ln in out.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not line:
        tail = err.strip().splitlines()[-1:] if err else []
        return {"error": f"exit {proc.returncode}: {' '.join(tail)}"}
    res = json.loads(line[-1][len("RESULT "):])
    res["peak_mib"] = float(res.pop("_maxrss_kib", 0.0)) / 1024.0
    return res


def fit_exponent(n: np.ndarray, cost: np.ndarray) -> float:
    """Least-squares slope of log(cost) over log(n)."""
    return float(np.polyfit(np.log(n), np.log(cost), 1)[0])


def fit_tb_pair_cost(cpu: np.ndarray, tbs: np.ndarray, pairs: np.ndarray) -> tuple[float, float]:
    """``(a, b)`` of the non-negative least-squares fit ``cpu = a tbs + b pairs`` (s)."""
    from scipy.optimize import nnls

    a, b = nnls(np.column_stack([tbs, pairs]).astype(float), cpu.astype(float))[0]
    return float(a), float(b)


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def _target_row(label: str, r: dict, target: str) -> str:
    return (f"| {label} | {r['sim_s']:.1f} | {r['cpu_s']:.1f} | {r['wall_s']:.1f} | "
            f"{r['rtf']:.2f} | {r['rtf_wall']:.2f} | {target} | {r['tbs'] / r['sim_s']:.0f} | "
            f"{r['peak_mib']:.0f} |")


#: cases run twice, on one core (NUMBA_NUM_THREADS=1) and on all (``<case>-1core`` beside)
THREAD_CASES = ("highway-400", "highway-1000-summary")


def _threads_lines(results: dict) -> list[str]:
    """The 1-core / all-core table: the slot kernel's large blocks on numba's threads
    (:data:`sgcp_des.radio.medium.PARALLEL_MIN_PAIRS`). Wall time is what the threads save;
    CPU time adds the threads up."""
    rows = []
    for case in THREAD_CASES:
        one, alln = results.get(f"{case}-1core"), results.get(case)
        if not (one and alln) or "error" in one or "error" in alln:
            continue
        rows.append(f"| {case} | {one['wall_s']:.1f} | {alln['wall_s']:.1f} | "
                    f"{one['rtf_wall']:.2f} | {alln['rtf_wall']:.2f} | {one['cpu_s']:.1f} | "
                    f"{alln['cpu_s']:.1f} |")
    if not rows:
        return []
    return ["", f"One core vs all {os.cpu_count()} (numba threads; the machine may be "
            "shared, so wall times carry the neighbours' load):", "",
            "| case | wall s, 1 core | wall s, all cores | RTF (wall), 1 core | "
            "RTF (wall), all cores | CPU s, 1 core | CPU s, all cores |",
            "| --- | --- | --- | --- | --- | --- | --- |"] + rows


def _warmup_lines(results: dict) -> list[str]:
    """The SUMO warm-up three ways (:func:`_case_warmup`): in memory, fresh (warm-up in a
    child process, state saved and reloaded) and from the state cache."""
    rows = []
    for case, label in (("warmup", "default scene"), ("warmup-sumocfg", "sumocfg")):
        r = results.get(case)
        if not r or "error" in r:
            continue
        rows.append(f"| {label} | {r['warmup_s']:g} | {r['vehicles_at_t0']} | "
                    f"{r['memory_cpu_s']:.2f} | {r['fresh_cpu_s']:.2f} | "
                    f"{r['fresh_wall_s']:.2f} | {r['cached_cpu_s']:.2f} | "
                    f"{r['cached_wall_s']:.2f} |")
    if not rows:
        return []
    return ["", "SUMO warm-up (mobility.sumo_state_cache; CPU of the process and its children, "
            "the fresh warm-up running in a child process):", "",
            "| scene | warm-up s | vehicles at t = 0 | in memory, CPU s | fresh, CPU s | "
            "fresh, wall s | from the cache, CPU s | from the cache, wall s |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"] + rows


def report(results: dict, scale: list[int], scale_duration: float,
           scale_level: str = "messages") -> str:
    """The Markdown tables of a benchmark run."""
    lines = [f"Machine: {os.cpu_count()} logical cores (possibly shared); RTF = simulated s / "
             "CPU s of sim.run() (setup and SUMO warm-up excluded).", "",
             "| case | simulated s | CPU s | wall s | RTF (CPU) | RTF (wall) | target RTF | "
             "TBs / sim s | peak MiB |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for case in ("highway-100", "highway-200", "highway-400", "highway-1000-summary", "sgcp",
                 "sumocfg"):
        r = results.get(case)
        if r is None:
            continue
        if "error" in r:
            lines.append(f"| {case} | failed: {r['error']} | | | | | | | |")
            continue
        lines.append(_target_row(case, r, f">= {TARGETS[case]:g}"))
    mem = results.get("highway-1000-messages")
    if mem and "error" not in mem:
        lines.append(_target_row("highway-1000, trace messages (peak memory)", mem,
                                 "<= 2 GiB"))
    for case in ("sgcp", "sumocfg"):
        r = results.get(case)
        if r and "error" not in r:
            lines.append(f"\n{case}: setup {r['setup_cpu_s']:.1f} CPU s, SUMO warm-up "
                         f"{r['warmup_cpu_s']:.1f} CPU s ({r['warmup_wall_s']:.1f} wall s), "
                         f"{r['vehicles']} vehicles entered.")
    found = [(n, results.get(f"scale-{n}")) for n in scale]
    rows: list[tuple[int, dict]] = [(n, r) for n, r in found if r and "error" not in r]
    if rows:
        lines += ["", f"Scaling (highway, trace {scale_level}, {scale_duration:g} s + 1 s "
                  "warm-up):",
                  "", "| vehicles | CPU ms / sim s | RTF (CPU) | TBs / sim s | pairs / sim s | "
                  "us / TB | us / pair | local exponent | peak MiB |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        n = np.array([x for x, _ in rows], dtype=float)
        cost = np.array([r["cpu_s"] / r["sim_s"] for _, r in rows])
        for k, (nv, r) in enumerate(rows):
            loc = (math.log(cost[k] / cost[k - 1]) / math.log(n[k] / n[k - 1])) if k else None
            lines.append(f"| {nv} | {1e3 * cost[k]:.0f} | {r['rtf']:.2f} | "
                         f"{r['tbs'] / r['sim_s']:.0f} | {r['pairs'] / r['sim_s']:.0f} | "
                         f"{1e6 * r['cpu_s'] / max(r['tbs'], 1):.1f} | "
                         f"{1e6 * r['cpu_s'] / max(r['pairs'], 1):.3f} | {_fmt(loc)} | "
                         f"{r['peak_mib']:.0f} |")
        if len(rows) >= 2:
            a, b = fit_tb_pair_cost(np.array([r["cpu_s"] for _, r in rows]),
                                    np.array([r["tbs"] for _, r in rows]),
                                    np.array([r["pairs"] for _, r in rows]))
            results["fit"] = {"exponent": fit_exponent(n, cost), "us_per_tb": 1e6 * a,
                              "us_per_pair": 1e6 * b}
            lines.append(f"\nFitted exponent of the cost per simulated second over N: "
                         f"{results['fit']['exponent']:.2f}; least-squares CPU = "
                         f"{1e6 * a:.1f} us x TBs + {1e6 * b:.3f} us x (TB, radio) pairs.")
    lines += _threads_lines(results)
    mob = results.get("mobility")
    if mob and "error" not in mob:
        lines.append(f"\nMobility (libsumo, default scene, {mob['vehicles_mean']:.0f} vehicles "
                     f"in the area): {mob['ms_per_sim_s']:.1f} CPU ms per simulated second "
                     f"(SUMO warm-up: {mob['warmup_cpu_s']:.1f} CPU s).")
    lid = results.get("lidar")
    if lid and "error" not in lid:
        keys = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                         for k, v in lid.items() if k != "peak_mib")
        lines.append(f"LiDAR frame (20 CAVs among 100 vehicles): {keys}.")
    lines += _warmup_lines(results)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=20.0,
                   help="simulated seconds (after the 1 s warm-up) of the target-table cases")
    p.add_argument("--scale", default="50,100,200,400,700,1000",
                   help="vehicle counts of the scaling table")
    p.add_argument("--scale-duration", type=float, default=5.0,
                   help="simulated seconds (after the warm-up) of each scaling run")
    p.add_argument("--scale-level", default="messages", choices=("messages", "summary"),
                   help="trace level of the scaling runs")
    p.add_argument("--memory-duration", type=float, default=20.0,
                   help="simulated seconds of the highway-1000 memory case (trace messages; "
                        "0 skips it)")
    p.add_argument("--sumocfg", type=Path, default=None,
                   help="also run this SUMO scenario (e.g. the Bologna acosta run.sumocfg)")
    p.add_argument("--no-extras", action="store_true",
                   help="skip the mobility and LiDAR cases")
    p.add_argument("--quick", action="store_true",
                   help="short runs (5 s target cases, scaling to 400 vehicles)")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    p.add_argument("--child", nargs=2, metavar=("CASE", "SPEC"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        import resource

        out = _child(a.child[0], a.child[1])
        out["_maxrss_kib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print("RESULT " + json.dumps(out))
        return 0
    from tqdm import tqdm

    if a.quick:
        a.duration, a.scale = 5.0, "50,100,200,400"
    scale = [int(x) for x in a.scale.split(",") if x.strip()]
    d = a.duration
    cases: list[tuple[str, str, dict]] = []
    for n in (100, 200, 400):
        cases.append((f"highway-{n}", "highway", {"n": n, "duration": d, "level": "messages"}))
    # the 1000-vehicle summary case is the scaling run of 1000 when that one runs the same
    # (on a machine of one core: the scaling runs take one thread)
    share_1000 = (1000 in scale and a.scale_level == "summary" and a.scale_duration == d
                  and (os.cpu_count() or 1) == 1)
    if not share_1000:
        cases.append(("highway-1000-summary", "highway",
                      {"n": 1000, "duration": d, "level": "summary"}))
    if not a.quick and a.memory_duration > 0:
        cases.append(("highway-1000-messages", "highway",
                      {"n": 1000, "duration": a.memory_duration, "level": "messages"}))
    cases.append(("sgcp", "sgcp", {"duration": d}))
    if a.sumocfg is not None:
        cases.append(("sumocfg", "sumocfg", {"duration": d, "path": str(a.sumocfg.resolve())}))
    for name, kind, spec in list(cases):
        if name in THREAD_CASES:
            cases.append((f"{name}-1core", kind, dict(spec, threads=1)))
    # one thread: the fit splits CPU time into per-TB and per-pair costs, and the threads'
    # spinning while they wait would count as cost
    for n in scale:
        cases.append((f"scale-{n}", "highway",
                      {"n": n, "duration": a.scale_duration, "level": a.scale_level,
                       "threads": 1}))
    if not a.no_extras:
        cases += [("mobility", "mobility", {"duration": 60.0}), ("lidar", "lidar", {}),
                  ("warmup", "warmup", {})]
        if a.sumocfg is not None:
            cases.append(("warmup-sumocfg", "warmup", {"path": str(a.sumocfg.resolve())}))
    results: dict = {}
    for name, kind, spec in tqdm(cases, desc="bench", unit="case"):
        results[name] = _run_case(kind, spec)
    if share_1000:
        results["highway-1000-summary"] = results["scale-1000"]
    text = report(results, scale, a.scale_duration, a.scale_level)
    print(text)
    a.out.mkdir(parents=True, exist_ok=True)
    for fname, body in (("bench.md", text + "\n"),
                        ("bench.json", json.dumps(results, indent=2) + "\n")):
        tmp = a.out / (fname + ".tmp")
        tmp.write_text(body)
        os.replace(tmp, a.out / fname)
    return 0


if __name__ == "__main__":
    sys.exit(main())
