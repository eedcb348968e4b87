"""Same seed -> the same tables, bit for bit, across performance work (issue 15).

Each case runs a small scenario with a fixed seed and hashes every enabled output table
(row order included) and the JSON metrics. The reference hashes in ``reference_hashes.json``
were taken on the code *before* the change that a failure points at; a change that keeps the
arithmetic must keep them. A change that deliberately alters random-number use or summation
order must show statistical equivalence (README, performance section) and then refresh them:

    SGCP_UPDATE_HASHES=1 .venv/bin/python -m pytest -q -p no:cacheprovider tests/perf

Changes of the protocol or perception layers change the SGCP case too: refresh it with them.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sgcp_des.config import load_scenario
from sgcp_des.sim import Simulation

ROOT = Path(__file__).resolve().parents[2]
REF = Path(__file__).with_name("reference_hashes.json")

CASES = {
    # radio only: 60 vehicles on a 600 m ring, SB-SPS beacons, every table incl. receptions
    "highway-60": (ROOT / "scenarios" / "highway.toml",
                   {"mobility.road_length_m": 600.0, "mobility.density_per_km": 100.0,
                    "sim.duration_s": 1.0, "sim.warmup_s": 0.5, "sim.trace_level": "full"}),
    # the same with the in-band emission, EESM and fewer subchannels (more collisions)
    "highway-eesm-inband": (ROOT / "scenarios" / "highway.toml",
                            {"mobility.road_length_m": 600.0, "mobility.density_per_km": 150.0,
                             "phy.subchannels": 5, "phy.esm": "eesm",
                             "channel.inband_emission": True, "sim.duration_s": 0.6,
                             "sim.warmup_s": 0.3, "sim.trace_level": "full"}),
    # low power and culling: far interferers skipped, out-of-range losses
    "highway-cull": (ROOT / "scenarios" / "highway.toml",
                     {"mobility.road_length_m": 1200.0, "mobility.density_per_km": 50.0,
                      "channel.tx_power_dbm": -15.0, "channel.cull_below_noise_db": 3.0,
                      "sim.duration_s": 0.6, "sim.warmup_s": 0.3, "sim.trace_level": "full"}),
    # the full SGCP stack on the default SUMO scene (unicast HARQ, urgent slots)
    "sgcp-intersection": (ROOT / "scenarios" / "intersection.toml",
                          {"sim.duration_s": 0.4, "sim.warmup_s": 0.2,
                           "mobility.sumo_warmup_s": 120.0, "sim.trace_level": "full"}),
}


def table_hash(df: pd.DataFrame) -> str:
    """Hash of a table's column names, dtypes-as-text and values, in row order."""
    h = hashlib.sha256()
    h.update(",".join(map(str, df.columns)).encode())
    for c in df.columns:
        col = df[c]
        if isinstance(col.dtype, pd.CategoricalDtype):
            col = col.astype(str)
        vals = np.asarray(pd.util.hash_pandas_object(col, index=False).to_numpy())
        h.update(vals.tobytes())
    return h.hexdigest()[:16]


def run_hashes(path: Path, sets: dict) -> dict[str, str]:
    """Hashes of every enabled table and of the metrics of one run."""
    sets = dict(sets)
    sets.update({"sim.progress": False, "sim.seed": 7})
    sim = Simulation(load_scenario(path, sets))
    try:
        res = sim.run()
        out = {name: table_hash(df) for name, df in sim.sinks.frames().items()}
    finally:
        sim.close()
    metrics = json.dumps(res.metrics, sort_keys=True, default=str)
    out["metrics"] = hashlib.sha256(metrics.encode()).hexdigest()[:16]
    return out


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
def test_reference_hashes(case: str) -> None:
    got = run_hashes(*CASES[case])
    ref = json.loads(REF.read_text()) if REF.exists() else {}
    if os.environ.get("SGCP_UPDATE_HASHES") == "1":
        ref[case] = got
        REF.write_text(json.dumps(ref, indent=1, sort_keys=True) + "\n")
        return
    assert case in ref, f"no reference for {case}: run with SGCP_UPDATE_HASHES=1"
    diff = {k: (ref[case].get(k), v) for k, v in got.items() if ref[case].get(k) != v}
    assert not diff, f"{case}: tables changed (reference, now): {diff}"


def test_each_kernel_compiles_once_at_setup() -> None:
    """The kernels are loaded for the argument types of a run while the world is built, so
    no compilation (or cache load) lands inside ``sim.run()``."""
    from sgcp_des.radio import gain_kernels, normal_draws, physics, sensing_kernels

    kernels = (physics.resolve_rows, sensing_kernels.log_tbs, sensing_kernels.record_block,
               sensing_kernels.select_mask, sensing_kernels.busy_rows,
               sensing_kernels.reservation_block, sensing_kernels.candidate_mask,
               sensing_kernels.unmonitored_rows, sensing_kernels.pick_row,
               gain_kernels.evolve_shadowing)
    if normal_draws._compiled():  # the shadowing's normals (numpy's own without the tables)
        kernels += (normal_draws._fill,)
    path, sets = CASES["highway-eesm-inband"]
    sim = Simulation(load_scenario(path, dict(sets, **{"sim.progress": False})))
    if not hasattr(physics.resolve_rows, "signatures"):
        pytest.skip("NUMBA_DISABLE_JIT=1: nothing is compiled")
    before = [len(k.signatures) for k in kernels]
    sim.run()
    sim.close()
    assert min(before) >= 1  # loaded while building
    assert [len(k.signatures) for k in kernels] == before  # nothing new inside the run
