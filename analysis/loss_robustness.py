"""SGCP under injected message loss (``protocol.loss_injection``): how long cluster views stay
out of step.

For each loss probability p (every received protocol message of any type is discarded with
probability p at its receiver, on top of the radio's own losses) one run of the scenario; an
observer samples every CAV's cluster view once per cycle, just after the beacon
reconciliation, and calls a CAV *out of step* when its view disagrees with the other side's
(a member whose leader does not list it or is no longer a leader; a leader listing a CAV that
does not name it as leader). Reported per p: vehicle-cycles sampled, the share out of step,
the lengths of the spells (consecutive cycles one CAV stays out of step: mean, p99, max),
mAP@0.5, mean cluster size and the fusions per second.

    python -m analysis.loss_robustness [--scenario scenarios/intersection.toml]
        [--duration 10] [--seeds 1] [--loss 0 0.1 0.3 0.5] [--out results/loss.md]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sgcp_des.config import load_scenario
from sgcp_des.sim import Simulation
from sgcp_des.units import ms_to_us

ROOT = Path(__file__).resolve().parents[1]


def out_of_step(agents: dict) -> set[int]:
    """CAVs whose cluster view disagrees with the other side's (observer's view of all)."""
    bad = set()
    for v, a in agents.items():
        if a.leader != v:
            ld = agents.get(a.leader)
            if ld is None or ld.leader != a.leader or v not in ld.members:
                bad.add(v)
        for m in a.members:
            ms = agents.get(m)
            if ms is None or ms.leader != v:
                bad.add(v)
    return bad


def spells(samples: list[set[int]]) -> list[int]:
    """Lengths of the runs of consecutive samples in which one vehicle is out of step."""
    runs: dict[int, int] = {}
    out: list[int] = []
    for bad in samples:
        for v in [v for v in runs if v not in bad]:
            out.append(runs.pop(v))
        for v in bad:
            runs[v] = runs.get(v, 0) + 1
    return out + list(runs.values())


def measure(scenario: Path, duration: float, seed: int, p_loss: float) -> dict:
    """One run at loss probability ``p_loss``; the view statistics of the measured part."""
    sc = load_scenario(scenario, {"sim.duration_s": duration, "sim.seed": seed,
                                  "sim.method": "sgcp", "sim.progress": False,
                                  "sim.trace_level": "summary",
                                  "protocol.loss_injection": p_loss})
    sim = Simulation(sc)
    samples: list[set[int]] = []
    sizes: list[int] = []

    def observer():
        yield sim.env.timeout(ms_to_us(sc.protocol.t_beacon_ms) + 1)
        while True:
            if sim.measuring():
                agents = sim.method.cavs
                samples.append(out_of_step(agents))
                sizes.append(len(agents))
            yield sim.env.timeout(sim.cycle_us)

    sim.env.process(observer())
    res = sim.run()
    sim.close()
    sim.release_outputs(None)
    sp = np.array(spells(samples) or [0])
    n = int(sum(sizes))
    return {"p": p_loss, "seed": seed, "vehicle_cycles": n,
            "out_of_step": sum(len(b) for b in samples) / max(1, n),
            "spells": int((sp > 0).sum()), "spell_mean": float(sp.mean()),
            "spell_p99": float(np.percentile(sp, 99)), "spell_max": int(sp.max()),
            "map_05": res.metrics.get("map_05", float("nan")),
            "cluster_size": res.metrics["cluster"]["size_mean"],
            "fusions_per_s": res.metrics["protocol"]["fusions"] / duration}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "intersection.toml")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = [measure(args.scenario, args.duration, s, p)
            for p in args.loss for s in range(1, args.seeds + 1)]
    lines = ["| loss p | seed | vehicle-cycles | out of step | spells | spell mean | "
             "spell p99 | spell max | mAP@0.5 | cluster size | fusions/s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['p']:.1f} | {r['seed']} | {r['vehicle_cycles']} | "
                     f"{100 * r['out_of_step']:.1f} % | {r['spells']} | "
                     f"{r['spell_mean']:.2f} | {r['spell_p99']:.0f} | {r['spell_max']} | "
                     f"{r['map_05']:.3f} | {r['cluster_size']:.2f} | "
                     f"{r['fusions_per_s']:.1f} |")
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
