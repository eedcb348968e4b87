"""One run: build the simulation from a scenario, run it, write the run directory atomically.

The run directory (its files are listed in the README's "Outputs" section: ``run.json``,
``metrics.json``, the parquet tables, SUMO's own outputs under ``sumo/``) is first written
under a temporary sibling name (``.DIR.tmp-<pid>-<random>``) and renamed into place only when
every file is complete, so a killed run never leaves a half-written directory that a sweep
could mistake for a finished one. What ``--out`` may be is decided by
:mod:`sgcp_des.experiments.outdir`.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..config import Scenario, scenario_to_dict
from ..sim import Results, Simulation
from .codeversion import code_version
from .outdir import atomic_replace_dir, check_out_dir, make_parents, remove_created, temp_sibling


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return None if not np.isfinite(obj) else float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def _clean(obj: Any) -> Any:
    """NaN/inf -> None so that metrics.json stays strict JSON."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented strict JSON."""
    path.write_text(json.dumps(_clean(data), indent=2, default=_json_default) + "\n")


def run(scenario: Scenario, out_dir: str | Path, overrides: list[str] | None = None,
        progress: bool | None = None) -> Path:
    """Simulate ``scenario`` and write its run directory ``out_dir``; return the path.

    ``out_dir`` must be missing, an empty directory or a complete run directory of this tool
    (:func:`~sgcp_des.experiments.outdir.check_out_dir`, checked before the simulation is
    built); anything else raises a one-line ScenarioError and is left untouched. Nothing is
    created on disk until the simulation has finished: then the parents, a temporary sibling
    holding every file, and the rename into place (an existing run directory is replaced only
    once the new one is complete). On failure, folders this call created are removed.
    Outputs SUMO writes itself (those a user's sumocfg or additional files name) are staged in
    a private temporary folder during the run and end up in the run directory's ``sumo/``
    (deleted on failure): nothing is written beside the user's files.
    """
    out = check_out_dir(out_dir, "run")
    t0 = time.perf_counter()
    sim = Simulation(scenario, progress=scenario.sim.progress if progress is None else progress)
    try:
        try:
            result = sim.run()
        finally:
            sim.close()
        wall = time.perf_counter() - t0
        check_out_dir(out, "run")
        return _write(sim, result, scenario, out, wall, overrides)
    finally:
        sim.release_outputs(None)  # after a failure: SUMO's staged outputs go too


def _write(sim: Simulation, result: Results, scenario: Scenario, out: Path, wall: float,
           overrides: list[str] | None) -> Path:
    created = make_parents(out)
    tmp = temp_sibling(out)
    try:
        tmp.mkdir()
        sumo_files = sim.release_outputs(tmp / "sumo")
        result.metrics["wall_s"] = wall
        result.metrics["rtf"] = result.sim_s / wall if wall > 0 else float("inf")
        resolved = scenario_to_dict(scenario)
        resolved.pop("base_dir", None)
        meta = {
            "scenario": resolved,
            "method": scenario.sim.method,
            "seed": scenario.sim.seed,
            "version": __version__,
            "code_version": code_version(),
            "wall_s": wall,
            "sim_s": result.sim_s,
            "overrides": list(overrides or []),
            "resolved": sim.resolved(),
            "sumo_outputs": [f"sumo/{n}" for n in sumo_files],
            "warnings": list(sim.warnings),
            "evaluation": result.metrics.get("evaluation"),
        }
        write_json(tmp / "run.json", meta)
        write_json(tmp / "metrics.json", result.metrics)
        sim.sinks.write(tmp)
        if sim.sinks.level != "summary":
            sim.vehicles_frame().to_parquet(tmp / "vehicles.parquet", index=False)
        atomic_replace_dir(tmp, out, "run")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        remove_created(created)
        raise
    return out
