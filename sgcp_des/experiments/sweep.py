"""Sweeps: many runs over methods x parameters x seeds, locally or on a Dask cluster.

``sgcp-des sweep SWEEP.toml [--out DIR] [--workers N] [--scheduler ADDRESS]`` calls
:func:`run_sweep`. Each run is one ``python -m sgcp_des run ...`` in a fresh subprocess
(libsumo is a process-wide singleton, so runs never share a process), stored under
``DIR/runs/<run id>`` where the run id is a content hash of the resolved scenario, the method
and the seed (:func:`sgcp_des.experiments.store.content_hash`). ``DIR`` must be new, empty or a
sweep directory of this tool (:mod:`sgcp_des.experiments.outdir`); anything else is refused
untouched.

A killed sweep, run again, skips every finished run and never loses one: the runner writes a
run directory under a temporary name and renames it when complete; whoever executes a run
holds its lock ``DIR/runs/.<run id>.lock`` (an ``flock`` that the run's process holds too, so
it is free exactly when nobody computes the run), so a restarted sweep never computes a run
that is still being computed (it waits for it, then reuses it) and removes what dead attempts
left. Run processes die with the sweep, whatever kills it (:mod:`sgcp_des.experiments.procs`).
``DIR/results.parquet`` is rewritten (atomically) after every finished run.

Sweep file
----------
The format is :data:`sgcp_des.experiments.sweep_format.FILE_FORMAT` (shown by ``sgcp-des sweep
--help`` and in the README). :func:`plan` lists the runs without running anything
(``--dry-run``).

Outputs: ``DIR/sweep.json`` (the spec, the parameter axes and factor groups with their base
values, the run list), ``DIR/runs/<run id>/`` (run directories; ``runs/.<run id>.lock`` while
a run is executing),
``DIR/failures/<run id>.json`` (command, exit status and stderr tail of failed runs; retried
on the next invocation) and
``DIR/results.parquet``: one row per run with ``run_id, case, method, seed, status, error``,
one column per swept key (its resolved value), ``wall_s, sim_s`` and the flattened metrics.

What the run id covers: every resolved scenario value, the method, the seed and the code
version (the package version plus a hash of the package's source files,
:mod:`sgcp_des.experiments.codeversion`, recorded in every run's ``run.json`` and in
``sweep.json``); not the contents of files the scenario names (SUMO network, FCD trace). A
sweep resumed after the simulator changed therefore reuses none of the old code's runs: it
computes new ones into new run ids beside them, says how many runs of other code versions it
keeps (``kept K runs of other code versions in runs/, not reused``), and never deletes them;
``results.parquet`` holds the runs of the current code only. After changing the files a
scenario names, sweep into a new folder to recompute.

Execution: by default ``workers`` (default: all cores) runs at a time on this machine, each
driven by a thread of the sweep process (the work is in the run's own process, so no Dask
scheduler is needed locally: no port is opened, no scratch folder written); ``workers=0`` runs
them one after the other. Local runs share the cores: with N workers each run's compiled
kernels get ``cores // N`` threads (``NUMBA_NUM_THREADS``, unless the caller's environment sets
it), so parallel runs do not oversubscribe the machine; results do not depend on it.
``scheduler`` submits the runs to an existing Dask cluster instead (there each run gets the
cores of its worker's host over the threads of all the cluster's workers on that host, the
same sharing):
its workers need this package installed and ``DIR`` on a shared file system whose locks work
across hosts. A worker that dies mid-run takes its run process with it and Dask reschedules
the run on another worker. The cluster must be trusted: it executes what it is sent and the
sweep unpickles what it returns.

Console: a ``resuming: N of M done`` line (or ``sweep NAME: M runs``) at the start, the
results path and ``8 ok, 1 failed, 3 reused`` (``, K not run`` when interrupted) at the end.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd

from ..config import ScenarioError, load_scenario, read_toml, scenario_to_dict
from . import procs, store
from .codeversion import code_version
from .outdir import check_out_dir, claim_dir

#: a run function executes one run and leaves a finished run directory at ``task.out_dir``;
#: its second argument is the :class:`Claim` of the run (lock descriptor, children table)
RunFn = Callable[["RunTask", "Claim"], None]
#: most runs one sweep may expand to: each run's scenario is resolved and checked before
#: anything starts (~10 ms each: under two minutes for the largest sweep) and each run is at
#: least a process start; far above the studies of this simulator (reproduce: 25 runs)
MAX_RUNS = 10_000
#: seconds between two attempts to take a run's lock that someone else holds
LOCK_POLL_S = 0.5
#: seconds to wait for ``--scheduler`` to answer
SCHEDULER_TIMEOUT_S = 30.0

#: lines of a failed run's stderr kept in its failure record
STDERR_TAIL_LINES = 30

_SWEEP_KEYS = {"name", "description", "scenario", "methods", "seeds", "duration_s",
               "timeout_s", "paper"}
#: values of ``[sweep] paper``: which of the paper's results the sweep reproduces
PAPER_FLAGS = ("table_ii",)
_TOP_KEYS = {"sweep", "set", "grid", "zip", "vary", "case"}
_CASE_KEYS = {"name", "scenario", "methods", "set"}
#: the columns every results row has before the swept keys and the metrics
BASE_COLUMNS = ("run_id", "case", "method", "seed", "status", "error")


class SweepError(ValueError):
    """Bad sweep input or a sweep that cannot start. ``str(err)`` is one line naming the
    file or key."""


class RunFailed(RuntimeError):
    """A run's subprocess exited with an error; carries its exit status and stderr tail."""

    def __init__(self, returncode: int, stderr_tail: str, command: list[str]) -> None:
        lines = [ln for ln in stderr_tail.splitlines() if ln.strip()]
        super().__init__(lines[-1] if lines else f"exit status {returncode}")
        self.returncode = returncode
        self.stderr_tail = stderr_tail
        self.command = command


# --------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class Case:
    """A named case of a sweep: a scenario file, its own overrides and methods."""

    name: str
    scenario: Path
    overrides: Mapping[str, Any]
    methods: tuple[str, ...]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (see the module docstring for the format)."""

    path: Path
    name: str
    cases: tuple[Case, ...]
    seeds: tuple[int, ...]
    duration_s: float | None
    timeout_s: float | None
    fixed: Mapping[str, Any]
    grid: Mapping[str, list]
    zipped: Mapping[str, list]
    vary: Mapping[str, Mapping[str, list]]
    raw: Mapping[str, Any] = field(repr=False)

    @property
    def param_keys(self) -> list[str]:
        """Every swept scenario key, in file order (grid, zip, vary)."""
        keys = list(self.grid) + list(self.zipped)
        for group in self.vary.values():
            keys += [k for k in group if k not in keys]
        return keys

    @property
    def n_runs(self) -> int:
        """Runs before deduplication: points x methods x seeds summed over the cases
        (computed without building the points)."""
        n_points = math.prod(len(v) for v in self.grid.values())
        n_points *= len(next(iter(self.zipped.values()))) if self.zipped else 1
        n_points *= 1 + sum(len(next(iter(g.values()))) for g in self.vary.values())
        return n_points * len(self.seeds) * sum(len(c.methods) for c in self.cases)

    def points(self) -> list[dict[str, Any]]:
        """The design points: grid product x zip rows x vary points (dicts of overrides)."""
        grid_pts = [dict(zip(self.grid, combo, strict=True))
                    for combo in itertools.product(*self.grid.values())]
        n_zip = len(next(iter(self.zipped.values()))) if self.zipped else 0
        zip_pts = [{k: v[i] for k, v in self.zipped.items()} for i in range(n_zip)] or [{}]
        vary_pts: list[dict[str, Any]] = [{}]
        for group in self.vary.values():
            n = len(next(iter(group.values())))
            vary_pts += [{k: v[i] for k, v in group.items()} for i in range(n)]
        return [{**g, **z, **v} for g in grid_pts for z in zip_pts for v in vary_pts]


def _values_list(where: str, value: Any) -> list:
    if not isinstance(value, list) or not value:
        raise SweepError(f"{where}: expected a non-empty list of values, got {value!r}")
    return value


def _override_key(where: str, key: str) -> str:
    if key.count(".") != 1:
        raise SweepError(f"{where}.{key}: expected a scenario key 'section.key'")
    return key


def _methods(where: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(m, str) for m in value):
        raise SweepError(f"{where}: expected a non-empty list of method names, got {value!r}")
    return tuple(value)


def _head(path: Path, data: Mapping[str, Any]) -> dict[str, Any]:
    """The ``[sweep]`` table, its keys checked."""
    for key in data:
        if key not in _TOP_KEYS:
            raise SweepError(f"{path}: {key}: unknown table (expected one of "
                             f"{', '.join(sorted(_TOP_KEYS))})")
    head = data.get("sweep", {})
    if not isinstance(head, dict):
        raise SweepError(f"{path}: [sweep] must be a table")
    for key in head:
        if key not in _SWEEP_KEYS:
            raise SweepError(f"{path}: sweep.{key}: unknown key")
    paper = head.get("paper")
    if paper is not None and paper not in PAPER_FLAGS:
        raise SweepError(f"{path}: sweep.paper: expected one of {', '.join(PAPER_FLAGS)}, "
                         f"got {paper!r}")
    return head


def _seeds(path: Path, seeds_raw: Any) -> tuple[int, ...]:
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool) and seeds_raw >= 1:
        if seeds_raw > MAX_RUNS:
            raise SweepError(f"{path}: sweep.seeds: {seeds_raw} seeds exceed the limit of "
                             f"{MAX_RUNS} runs per sweep")
        return tuple(range(1, seeds_raw + 1))
    if (isinstance(seeds_raw, list) and seeds_raw
            and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                    for s in seeds_raw)):
        return tuple(dict.fromkeys(seeds_raw))
    raise SweepError(f"{path}: sweep.seeds: expected a list of seeds >= 0 or a count")


def _positive(path: Path, head: Mapping[str, Any], key: str) -> float | None:
    val = head.get(key)
    if val is not None and (isinstance(val, bool) or not isinstance(val, int | float)
                            or not val > 0):
        raise SweepError(f"{path}: sweep.{key}: expected a positive number, got {val!r}")
    return float(val) if val is not None else None


def _table(path: Path, data: Mapping[str, Any], name: str) -> dict[str, Any]:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise SweepError(f"{path}: [{name}] must be a table")
    return table


def _value_lists(path: Path, data: Mapping[str, Any], name: str) -> dict[str, list]:
    """``[grid]`` / ``[zip]``: scenario keys to non-empty value lists."""
    return {_override_key(f"{path}: {name}", k): _values_list(f"{path}: {name}.{k}", v)
            for k, v in _table(path, data, name).items()}


def _vary(path: Path, data: Mapping[str, Any]) -> dict[str, dict[str, list]]:
    vary: dict[str, dict[str, list]] = {}
    for key, val in _table(path, data, "vary").items():
        if isinstance(val, dict):
            group = {_override_key(f"{path}: vary.{key}", k):
                     _values_list(f"{path}: vary.{key}.{k}", v) for k, v in val.items()}
            if not group:
                raise SweepError(f"{path}: vary.{key}: empty group")
            if len({len(v) for v in group.values()}) > 1:
                raise SweepError(f"{path}: vary.{key}: all lists must have the same length")
            vary[key] = group
        else:
            vary[key] = {_override_key(f"{path}: vary", key):
                         _values_list(f"{path}: vary.{key}", val)}
    return vary


def _check_swept_once(path: Path, grid: Mapping[str, list], zipped: Mapping[str, list],
                      vary: Mapping[str, Mapping[str, list]]) -> None:
    seen: dict[str, str] = {}
    for section, keys in (("grid", list(grid)), ("zip", list(zipped)),
                          ("vary", [k for g in vary.values() for k in g])):
        for k in keys:
            if k in seen and not (section == seen[k] == "vary"):
                raise SweepError(f"{path}: {section}.{k}: also swept in [{seen[k]}]")
            seen[k] = section


def _case(path: Path, base: Path, i: int, c: Any, head: Mapping[str, Any],
          default_methods: tuple[str, ...]) -> Case:
    where = f"{path}: case[{i}]"
    if not isinstance(c, dict):
        raise SweepError(f"{where}: expected a table")
    for key in c:
        if key not in _CASE_KEYS:
            raise SweepError(f"{where}.{key}: unknown key")
    scen = c.get("scenario", head.get("scenario"))
    if not isinstance(scen, str):
        raise SweepError(f"{where}.scenario: missing (and no sweep.scenario)")
    sets = c.get("set", {})
    if not isinstance(sets, dict):
        raise SweepError(f"{where}.set: expected a table")
    sets = {_override_key(f"{where}.set", k): v for k, v in sets.items()}
    name = c.get("name", Path(scen).stem)
    if not isinstance(name, str) or not name:
        raise SweepError(f"{where}.name: expected a non-empty string")
    methods = (_methods(f"{where}.methods", c["methods"]) if "methods" in c
               else default_methods)
    return Case(name, base / scen, sets, methods)


def _cases(path: Path, data: Mapping[str, Any], head: Mapping[str, Any],
           default_methods: tuple[str, ...]) -> list[Case]:
    base = path.resolve().parent
    cases_raw = data.get("case")
    if cases_raw is None:
        if "scenario" not in head:
            raise SweepError(f"{path}: sweep.scenario: missing (or give [[case]] tables)")
        return [Case(Path(head["scenario"]).stem, base / head["scenario"], {},
                     default_methods)]
    if not isinstance(cases_raw, list) or not cases_raw:
        raise SweepError(f"{path}: case: expected [[case]] tables")
    cases = [_case(path, base, i, c, head, default_methods) for i, c in enumerate(cases_raw)]
    names = [c.name for c in cases]
    if len(set(names)) != len(names):
        raise SweepError(f"{path}: case: names must be unique ({', '.join(names)})")
    return cases


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Parse and check a sweep TOML file (structure only; the runs' scenarios are validated
    by :func:`expand_tasks`). Raises :class:`SweepError` / ``ScenarioError``."""
    path = Path(path)
    data = read_toml(path)
    head = _head(path, data)
    seeds = _seeds(path, head.get("seeds", [1]))
    duration = _positive(path, head, "duration_s")
    timeout = _positive(path, head, "timeout_s")
    default_methods = _methods(f"{path}: sweep.methods", head.get("methods", ["sgcp"]))
    fixed = {_override_key(f"{path}: set", k): v for k, v in _table(path, data, "set").items()}
    grid = _value_lists(path, data, "grid")
    zipped = _value_lists(path, data, "zip")
    if len({len(v) for v in zipped.values()}) > 1:
        raise SweepError(f"{path}: zip: all lists must have the same length")
    vary = _vary(path, data)
    _check_swept_once(path, grid, zipped, vary)
    cases = _cases(path, data, head, default_methods)
    name = head.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise SweepError(f"{path}: sweep.name: expected a non-empty string")
    spec = SweepSpec(path=path, name=name, cases=tuple(cases), seeds=seeds,
                     duration_s=duration, timeout_s=timeout,
                     fixed=fixed, grid=grid, zipped=zipped, vary=vary, raw=data)
    if spec.n_runs > MAX_RUNS:
        raise SweepError(f"{path}: {spec.n_runs} runs (cases x points x methods x seeds) "
                         f"exceed the limit of {MAX_RUNS} per sweep")
    return spec


# --------------------------------------------------------------------------- tasks


@dataclass(frozen=True)
class RunTask:
    """One run of a sweep: everything a worker needs to execute it.

    ``overrides`` are the ``section.key`` values passed as ``--set`` (fixed, case and design
    point overrides and ``sim.duration_s``); ``params`` the resolved value of every swept key
    (the results columns); ``out_dir`` the final run directory ``DIR/runs/<run_id>``.
    """

    run_id: str
    case: str
    scenario_path: str
    method: str
    seed: int
    overrides: Mapping[str, Any]
    params: Mapping[str, Any]
    out_dir: str
    timeout_s: float | None = None
    #: threads of the run's compiled kernels (``NUMBA_NUM_THREADS`` of its process); None:
    #: numba's default (every core)
    threads: int | None = None

    def command(self, python: str = sys.executable) -> list[str]:
        """The ``sgcp-des run`` command line of this run (progress bar off)."""
        cmd = [python, "-m", "sgcp_des", "run", self.scenario_path, "--method", self.method,
               "--seed", str(self.seed), "--out", self.out_dir]
        for key, value in self.overrides.items():
            cmd += ["--set", f"{key}={toml_literal(value)}"]
        return cmd + ["--set", "sim.progress=false"]


def toml_literal(value: Any) -> str:
    """``value`` in TOML syntax, as ``--set section.key=VALUE`` parses it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        # TOML basic string: escape quote, backslash and the control characters
        return '"' + "".join(_toml_char(ch) for ch in value) + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    raise SweepError(f"cannot pass {value!r} as a scenario override")


def _toml_char(ch: str) -> str:
    if ch in '"\\':
        return "\\" + ch
    if ord(ch) < 0x20 or ord(ch) == 0x7F:
        return f"\\u{ord(ch):04x}"
    return ch


def _resolve(case: Case, overrides: Mapping[str, Any]) -> dict[str, Any]:
    try:
        return scenario_to_dict(load_scenario(case.scenario, dict(overrides)))
    except ScenarioError as exc:
        raise ScenarioError(f"case {case.name}: {exc}") from None


def expand_tasks(spec: SweepSpec, out_dir: str | Path) -> list[RunTask]:
    """Every run of the sweep (deduplicated by run id; ids of this code version), each scenario
    resolved and validated by :func:`sgcp_des.config.load_scenario` (a bad key or value fails
    here, before any run starts)."""
    runs_dir = Path(out_dir).resolve() / "runs"
    code = code_version()
    tasks: dict[str, RunTask] = {}
    for case in spec.cases:
        for point in spec.points():
            ov: dict[str, Any] = {**spec.fixed, **case.overrides, **point}
            if spec.duration_s is not None:
                ov["sim.duration_s"] = spec.duration_s
            for method in case.methods:
                for seed in spec.seeds:
                    resolved = _resolve(case, {**ov, "sim.method": method, "sim.seed": seed})
                    rid = store.content_hash(resolved, method, seed, code)
                    if rid in tasks:
                        continue
                    params = {k: store.nested_get(resolved, k) for k in spec.param_keys}
                    tasks[rid] = RunTask(run_id=rid, case=case.name,
                                         scenario_path=str(case.scenario.resolve()),
                                         method=method, seed=seed, overrides=ov, params=params,
                                         out_dir=str(runs_dir / rid), timeout_s=spec.timeout_s)
    return list(tasks.values())


def param_axes(spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """For every swept key: its values and its base value (the first case's scenario with
    the fixed and case overrides, before the design point). Analysis uses the base values
    to draw one-factor-at-a-time curves."""
    if not spec.param_keys:
        return {}
    case = spec.cases[0]
    base = _resolve(case, {**spec.fixed, **case.overrides})
    axes: dict[str, dict[str, Any]] = {}
    for key in spec.param_keys:
        values: list[Any] = []
        for src in (spec.grid, spec.zipped, *spec.vary.values()):
            values += [v for v in src.get(key, []) if v not in values]
        baseline = store.nested_get(base, key)
        kind = ("grid" if key in spec.grid else "zip" if key in spec.zipped else "vary")
        axes[key] = {"values": sorted(values + ([baseline] if kind == "vary"
                                                and baseline not in values else []),
                                      key=_sort_key),
                     "baseline": baseline, "kind": kind}
    return axes


def param_groups(spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """The sweep's factors as groups of keys varied together: each ``[grid]`` key alone, the
    ``[zip]`` keys together, each ``[vary]`` key or sub-table. Per group: ``keys``, ``points``
    (value lists in key order), ``base`` (the base values of the keys) and ``kind``. Analysis
    draws one curve per group with every other group at its base."""
    if not spec.param_keys:
        return {}
    case = spec.cases[0]
    base = _resolve(case, {**spec.fixed, **case.overrides})
    groups: dict[str, dict[str, Any]] = {}

    def add(name: str, kind: str, table: Mapping[str, list]) -> None:
        keys = list(table)
        pts = [list(row) for row in zip(*table.values(), strict=True)]
        groups[name] = {"keys": keys, "points": pts, "kind": kind,
                        "base": [store.nested_get(base, k) for k in keys]}

    for key, values in spec.grid.items():
        add(key, "grid", {key: values})
    if spec.zipped:
        add("zip", "zip", spec.zipped)
    for name, table in spec.vary.items():
        add(name if name not in groups else f"vary.{name}", "vary", table)
    return groups


def plan(sweep_path: str | Path, out_dir: str | Path | None = None) -> pd.DataFrame:
    """The runs a sweep would do, without running or writing anything (``--dry-run``): one
    row per run with ``point`` (design point number, from 1), ``case, method, seed, run_id``,
    the swept keys and ``status``: ``done`` (a finished run directory in ``out_dir``),
    ``failed`` (a failure record there; retried), ``to run``."""
    spec = load_sweep_spec(sweep_path)
    out = Path(out_dir) if out_dir is not None else Path("results") / spec.name
    tasks = expand_tasks(spec, out)
    index: dict[tuple, int] = {}
    rows = []
    for t in tasks:
        key = tuple((k, repr(t.params.get(k))) for k in spec.param_keys)
        point = index.setdefault(key, len(index) + 1)
        if store.is_run_dir(t.out_dir):
            status = "done"
        elif (out / "failures" / f"{t.run_id}.json").is_file():
            status = "failed"
        else:
            status = "to run"
        rows.append({"point": point, "case": t.case, "method": t.method, "seed": t.seed,
                     "run_id": t.run_id, **dict(t.params), "status": status})
    return pd.DataFrame(rows, columns=["point", "case", "method", "seed", "run_id",
                                       *spec.param_keys, "status"])


def plan_lines(df: pd.DataFrame, param_keys: list[str]) -> list[str]:
    """``--dry-run`` text: one line per design point (its swept values, runs, done), then the
    total."""
    def plain(v: Any) -> Any:
        return v.item() if hasattr(v, "item") else v

    lines = []
    base: dict[str, Any] = {}
    for point, g in df.groupby("point", sort=True):
        first = {k: plain(g.iloc[0][k]) for k in param_keys}
        if not base:  # the first point: every swept key; later ones: what differs from it
            base = first
            shown = first
        else:
            shown = {k: v for k, v in first.items() if v != base[k]}
        values = ", ".join(f"{k}={v!r}" for k, v in shown.items()) or "(base scenario)"
        cases = ", ".join(dict.fromkeys(g["case"].astype(str)))
        methods = ", ".join(dict.fromkeys(g["method"].astype(str)))
        done = int((g["status"] == "done").sum())
        lines.append(f"point {point}: {values}; cases {cases}; methods {methods}; "
                     f"{len(g)} runs, {done} done")
    n_done = int((df["status"] == "done").sum())
    lines.append(f"{df['point'].nunique() if len(df) else 0} design points, {len(df)} runs: "
                 f"{n_done} done, {len(df) - n_done} to run")
    return lines


def _sort_key(v: Any) -> tuple:
    return (0, float(v), "") if isinstance(v, int | float) else (1, 0.0, str(v))


# --------------------------------------------------------------------------- execution


@dataclass(frozen=True)
class Claim:
    """What a run function gets besides its task: the descriptor of the run's held lock
    (pass it to every process that writes the run, so the claim lives as long as they do) and
    the sweep's table of children to register them in (None on a remote Dask worker)."""

    lock_fd: int
    children: procs.Children | None = None


def _stderr_tail(text: str | bytes | None) -> str:
    if isinstance(text, bytes):
        text = text.decode(errors="replace")
    return "\n".join((text or "").splitlines()[-STDERR_TAIL_LINES:])


def child_env(threads: int | None) -> dict[str, str] | None:
    """The environment of a run process that may use ``threads`` numba threads: this
    process's own with ``NUMBA_NUM_THREADS`` set, or None (inherit it as it is) when
    ``threads`` is None or the caller has set ``NUMBA_NUM_THREADS`` itself."""
    if threads is None or "NUMBA_NUM_THREADS" in os.environ:
        return None
    return {**os.environ, "NUMBA_NUM_THREADS": str(max(1, int(threads)))}


def run_subprocess(task: RunTask, claim: Claim | None = None) -> None:
    """Execute one run as ``python -m sgcp_des run ...`` in a fresh process that leads its own
    process group, dies with the calling thread (:mod:`sgcp_des.experiments.procs`) and holds
    the run's lock; raise :class:`RunFailed` (stderr tail) on a non-zero exit or a timeout."""
    cmd = task.command()
    fds = (claim.lock_fd,) if claim is not None else ()
    children = claim.children if claim is not None else None
    # in the scenario's folder: `run --set` resolves file paths against the working
    # directory, and the sweep's values are relative to the scenario like its own keys
    proc = subprocess.Popen(procs.launch_command(cmd), stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True, pass_fds=fds,
                            cwd=Path(task.scenario_path).parent, env=child_env(task.threads))
    if children is not None:
        children.add(proc)
    try:
        try:
            _, err = proc.communicate(timeout=task.timeout_s)
        except subprocess.TimeoutExpired:
            procs.stop_group(proc, grace_s=0.0)
            _, err = proc.communicate()
            raise RunFailed(-9, f"{_stderr_tail(err)}\ntimeout after {task.timeout_s} s",
                            cmd) from None
        except BaseException:  # interrupted: never leave the child running
            procs.stop_group(proc)
            raise
    finally:
        if children is not None:
            children.discard(proc)
    if proc.returncode != 0:
        raise RunFailed(proc.returncode, _stderr_tail(err), cmd)


def execute_task(task: RunTask, run_fn: RunFn | None = None,
                 children: procs.Children | None = None) -> dict[str, Any]:
    """Run one task (on a worker) under its lock and report ``{run_id, status, error,
    stderr_tail, returncode, wall_s}``; never raises for a failed run.

    Status ``ok`` (run here), ``failed``, ``reused`` (already finished, possibly by whoever
    held the lock while this waited) or ``stopped`` (the sweep was interrupted while this
    waited for the lock). Leftovers of killed attempts are removed under the lock first."""
    fn = run_fn or run_subprocess
    out: dict[str, Any] = {"run_id": task.run_id, "status": "ok", "error": "",
                           "stderr_tail": "", "returncode": 0, "wall_s": 0.0}
    lock = store.FileLock(store.run_lock_path(task.out_dir))
    while not lock.try_acquire():
        if children is not None and children.stopping:
            out["status"] = "stopped"
            return out
        time.sleep(LOCK_POLL_S)
    try:
        store.remove_leftovers(task.out_dir)
        if store.is_run_dir(task.out_dir):
            out["status"] = "reused"
            return out
        t0 = time.monotonic()
        try:
            assert lock.fd is not None, "the lock is held"
            fn(task, Claim(lock.fd, children))
            if not store.is_run_dir(task.out_dir):
                raise RuntimeError(f"run finished without {task.out_dir}/{store.RUN_MARKER}")
        except RunFailed as exc:
            out.update(status="failed", error=str(exc), stderr_tail=exc.stderr_tail,
                       returncode=exc.returncode)
        except Exception as exc:  # a failed run must not stop the sweep
            out.update(status="failed", error=f"{type(exc).__name__}: {exc}".splitlines()[0],
                       stderr_tail=repr(exc), returncode=-1)
        out["wall_s"] = time.monotonic() - t0
    finally:
        lock.release()
    return out


class Interrupted(KeyboardInterrupt):
    """The sweep received SIGTERM or SIGHUP (SIGINT stays a plain KeyboardInterrupt)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def _signals_interrupt() -> Iterator[None]:
    """Turn SIGTERM/SIGHUP into :class:`Interrupted` while the sweep runs, so that they end
    the runs and write the results like Ctrl-C does (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise Interrupted(signum)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


@contextlib.contextmanager
def _sweep_lock(out_dir: Path) -> Iterator[None]:
    """One sweep at a time per output folder (runs are claimed one by one anyway, but two
    sweeps would race on ``sweep.json`` and ``results.parquet``)."""
    lock = store.FileLock(out_dir / ".sweep.lock")
    if not lock.try_acquire():
        who = lock.holder()
        raise SweepError(f"{out_dir}: another sweep{f' ({who})' if who else ''} is writing "
                         "here")
    try:
        yield
    finally:
        lock.release()


#: receives the reports of runs that have just ended, in batches (one results write each)
OnDone = Callable[[list[dict[str, Any]]], None]


def _run_serial(todo: list[RunTask], run_fn: RunFn | None, on_done: OnDone) -> None:
    for task in todo:
        on_done([execute_task(task, run_fn)])


def _run_local(todo: list[RunTask], run_fn: RunFn | None, workers: int,
               on_done: OnDone) -> None:
    """``workers`` runs at a time, each driven by a thread of this process (the work is in the
    run's own process): no Dask scheduler, so no listening port and no scratch folder."""
    children = procs.Children()
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="sweep-run")
    try:
        pending = {pool.submit(execute_task, t, run_fn, children) for t in todo}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            on_done([f.result() for f in done])
    finally:
        children.stop_all()
        pool.shutdown(wait=True, cancel_futures=True)


def _connect(scheduler: str) -> Any:
    """A Dask client of the (trusted) scheduler at ``scheduler``; one-line error otherwise."""
    from distributed import Client
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port
    from distributed.comm.registry import backends

    # a malformed address is refused before a Client exists (a half-built one hangs in __del__)
    try:
        scheme, loc = parse_address(scheduler)
        if scheme not in backends:
            raise ValueError(f"unknown protocol {scheme!r} (one of {', '.join(backends)})")
        if scheme != "inproc":
            parse_host_port(loc)
    except ValueError as exc:
        raise SweepError(f"--scheduler: {scheduler!r}: {exc}") from None
    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SweepError(f"--scheduler: cannot connect to {scheduler}: {text}") from None


def _run_dask(todo: list[RunTask], run_fn: RunFn | None, client: Any,
              on_done: OnDone) -> None:
    """Submit every run to the cluster of ``client``. A worker that dies mid-run has its run
    rescheduled by Dask (its child dies with it and frees the lock)."""
    from distributed import as_completed as dask_completed

    slots = host_slots(client.scheduler_info().get("workers", {}))
    futures = {client.submit(_execute_on_worker, t, run_fn, slots, key=f"sgcp-run-{t.run_id}",
                             pure=False): t for t in todo}
    try:
        for batch in dask_completed(list(futures), loop=client.loop).batches():
            reports = []
            for fut in batch:
                try:
                    reports.append(fut.result())
                except Exception as exc:  # e.g. KilledWorker: record, continue
                    reports.append({"run_id": futures[fut].run_id, "status": "failed",
                                    "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
                                    "stderr_tail": repr(exc), "returncode": -1})
            on_done(reports)
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)


def host_slots(workers: Mapping[str, Mapping[str, Any]]) -> dict[str, int]:
    """Runs a Dask cluster executes at once per host: the ``nthreads`` of the host's workers
    summed (``workers``: ``Client.scheduler_info()["workers"]``, keyed by worker address)."""
    from distributed.comm import get_address_host

    slots: dict[str, int] = {}
    for address, info in workers.items():
        host = get_address_host(address)
        slots[host] = slots.get(host, 0) + max(1, int(info.get("nthreads", 1)))
    return slots


def threads_per_run(cores: int, slots: int) -> int:
    """Numba threads for each of ``slots`` runs sharing ``cores`` cores (at least one)."""
    return max(1, cores // max(1, slots))


def _execute_on_worker(task: RunTask, run_fn: RunFn | None,
                       slots: Mapping[str, int]) -> dict[str, Any]:
    """:func:`execute_task` on a Dask worker, the run's kernels on its share of the host's
    cores: as local workers share them, the host's cores over the runs its workers execute at
    once (:func:`host_slots`; a worker that joined later counts its own threads)."""
    if task.threads is None:
        from distributed import get_worker
        from distributed.comm import get_address_host

        worker = get_worker()
        n = slots.get(get_address_host(worker.address), worker.state.nthreads)
        task = replace(task, threads=threads_per_run(os.cpu_count() or 1, n))
    return execute_task(task, run_fn)


def _write_failure(out_dir: Path, task: RunTask, res: Mapping[str, Any]) -> None:
    record = {"run_id": task.run_id, "case": task.case, "method": task.method,
              "seed": task.seed, "params": dict(task.params), "error": res.get("error", ""),
              "returncode": res.get("returncode"), "stderr_tail": res.get("stderr_tail", ""),
              "command": task.command()}
    store.atomic_write_json(out_dir / "failures" / f"{task.run_id}.json", record)


def _result_row(out_dir: Path, task: RunTask, keys: list[str]) -> dict[str, Any]:
    """The results row of ``task`` as the disk shows it now."""
    row: dict[str, Any] = {"run_id": task.run_id, "case": task.case, "method": task.method,
                           "seed": task.seed, "status": "missing", "error": ""}
    row.update({k: task.params.get(k) for k in keys})
    if store.is_run_dir(task.out_dir):
        rd = store.RunDir(task.out_dir)
        row["status"] = "ok"
        row["wall_s"] = rd.info.get("wall_s")
        row["sim_s"] = rd.info.get("sim_s")
        for k, v in rd.flat_metrics.items():
            if isinstance(v, list | dict):
                continue
            row[f"metrics.{k}" if k in row else k] = v
    else:
        fail = out_dir / "failures" / f"{task.run_id}.json"
        if fail.is_file():
            row["status"] = "failed"
            with contextlib.suppress(ValueError):
                row["error"] = str(store.read_json(fail).get("error", ""))
    return row


def _results_frame(rows: list[dict[str, Any]], keys: list[str]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    if df.empty:
        df = pd.DataFrame(columns=list(BASE_COLUMNS) + keys)
    return df


def collect_results(out_dir: str | Path, tasks: list[RunTask],
                    param_keys: list[str] | None = None) -> pd.DataFrame:
    """One row per task: identity, status (``ok`` / ``failed`` / ``missing``), swept keys,
    ``wall_s``, ``sim_s`` and the flattened metrics of finished runs."""
    keys = param_keys if param_keys is not None else (list(tasks[0].params) if tasks else [])
    return _results_frame([_result_row(Path(out_dir), t, keys) for t in tasks], keys)


def other_version_runs(out_dir: Path, current: Mapping[str, Any]) -> list[Path]:
    """Finished run directories under ``out_dir/runs`` that are not runs of this sweep at
    this code version (``current``: its run ids) and whose ``run.json`` names another code
    version (or none: made before code versions were recorded). Kept, never reused."""
    code = code_version()
    found = []
    for p in store.iter_run_dirs(out_dir):
        if p.name in current:
            continue
        with contextlib.suppress(ValueError, OSError):
            if store.read_json(p / "run.json").get("code_version") != code:
                found.append(p)
    return found


@dataclass
class Tally:
    """Outcome counts of one sweep invocation (:meth:`line` is its final line)."""

    total: int
    reused: int = 0
    ok: int = 0
    failed: int = 0

    @property
    def not_run(self) -> int:
        return self.total - self.reused - self.ok - self.failed

    def line(self) -> str:
        text = f"{self.ok} ok, {self.failed} failed, {self.reused} reused"
        return text + (f", {self.not_run} not run" if self.not_run else "")


def _order(todo: list[RunTask]) -> list[RunTask]:
    """Runs whose lock someone else holds (still executing elsewhere) go last."""
    def busy(t: RunTask) -> bool:
        lock = store.FileLock(store.run_lock_path(t.out_dir))
        if lock.try_acquire():
            lock.release()
            return False
        return True

    return sorted(todo, key=busy)


def run_sweep(sweep_path: str | Path, out_dir: str | Path | None = None,
              workers: int | None = None, scheduler: str | None = None,
              progress: bool = True, run_fn: RunFn | None = None,
              echo: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Run (or resume) the sweep of ``sweep_path`` into ``out_dir`` (default
    ``results/<sweep name>``) and return the combined results table, also kept current in
    ``out_dir/results.parquet`` (rewritten atomically after every finished run).

    ``workers``: runs executed at once on this machine (default ``os.cpu_count()``; 0 = one
    after the other in this thread); ``scheduler``: address of an existing, trusted Dask
    scheduler (``workers`` is then ignored); ``run_fn(task, claim)``: how one run is executed
    (default :func:`run_subprocess`; must be picklable for Dask); ``echo``: receives the
    ``resuming: N of M done`` line at the start and the ``8 ok, 1 failed, 3 reused`` line at
    the end (also when interrupted). SIGTERM/SIGHUP raise :class:`Interrupted` after the
    runs in flight are stopped and the results written, as Ctrl-C raises KeyboardInterrupt.
    """
    spec = load_sweep_spec(sweep_path)
    # refused unless new, empty or a sweep directory of this tool; nothing is written yet
    out = check_out_dir(out_dir if out_dir is not None else Path("results") / spec.name,
                        "sweep")
    if workers is not None and workers < 0:
        raise SweepError(f"--workers: {workers} must be >= 0")
    tasks = expand_tasks(spec, out)
    say = echo or (lambda _line: None)
    with contextlib.ExitStack() as stack:
        client = stack.enter_context(_connect(scheduler)) if scheduler is not None else None
        claim_dir(out, "sweep")
        stack.enter_context(_sweep_lock(out))
        stack.enter_context(_signals_interrupt())
        runs_dir = out / "runs"
        runs_dir.mkdir(exist_ok=True)
        by_id = {t.run_id: t for t in tasks}
        store.clean_stale(runs_dir)
        from .._version import __version__

        store.atomic_write_json(out / "sweep.json", {
            "name": spec.name, "source": str(spec.path.resolve()), "version": __version__,
            "code_version": code_version(),
            "spec": spec.raw, "params": param_axes(spec), "groups": param_groups(spec),
            "runs": [{"run_id": t.run_id, "case": t.case, "method": t.method, "seed": t.seed,
                      "params": dict(t.params)} for t in tasks]})
        keys = spec.param_keys
        rows = {t.run_id: _result_row(out, t, keys) for t in tasks}
        todo = _order([t for t in tasks if rows[t.run_id]["status"] != "ok"])
        tally = Tally(total=len(tasks), reused=len(tasks) - len(todo))

        def write_results() -> pd.DataFrame:
            df = _results_frame(list(rows.values()), keys)
            store.atomic_write_parquet(out / "results.parquet", df)
            return df

        write_results()
        say(f"resuming: {tally.reused} of {tally.total} done" if tally.reused
            else f"sweep {spec.name}: {tally.total} runs")
        others = other_version_runs(out, by_id)
        if others:
            say(f"kept {len(others)} runs of other code versions in runs/, not reused "
                f"(this code: {code_version()})")
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), initial=tally.reused, unit="run",
                   desc=f"sweep {spec.name}", dynamic_ncols=True,
                   disable=None if progress else True)  # None: only on a terminal

        def on_done(reports: list[dict[str, Any]]) -> None:
            for res in reports:
                task = by_id[res["run_id"]]
                status = res["status"]
                if status == "stopped":
                    continue
                if status == "failed":
                    tally.failed += 1
                    _write_failure(out, task, res)
                    bar.set_postfix(failed=tally.failed)
                else:
                    (out / "failures" / f"{task.run_id}.json").unlink(missing_ok=True)
                    if status == "reused":
                        tally.reused += 1
                    else:
                        tally.ok += 1
                rows[task.run_id] = _result_row(out, task, keys)
                if status == "failed":
                    # a run process that failed after writing its directory is still a
                    # failure of this invocation: the table agrees with the final count line
                    rows[task.run_id].update(status="failed", error=res.get("error", ""))
                bar.update(1)
            # runs that end while the table is being written come in the next batch
            write_results()

        try:
            if not todo:
                pass
            elif client is not None:
                _run_dask(todo, run_fn, client, on_done)
            elif workers == 0:
                _run_serial(todo, run_fn, on_done)
            else:
                cores = os.cpu_count() or 1
                n = max(1, min(workers or cores, len(todo)))
                # each run's kernels on its share of the cores (parallel runs, not threads,
                # are what a sweep spreads over the machine)
                todo = [replace(t, threads=threads_per_run(cores, n)) for t in todo]
                _run_local(todo, run_fn, n, on_done)
        finally:
            bar.close()
            results = write_results()
            say(f"results: {out / 'results.parquet'}")
            say(tally.line())
    return results
