"""Statistical equivalence of two versions of the simulator on the Mode 2 validation cases.

A change that alters random-number use or summation order cannot keep the output tables
bit-identical; what it must keep is the model's statistics. This tool runs every case for
every seed with the code of two source trees (``--old``, ``--new``; one ``sgcp-des run``
subprocess per run with ``PYTHONPATH=<tree>``), reads the runs' tables with the project's
own analysis code (:mod:`analysis.tables` for PRR vs distance and CBR,
:mod:`analysis.causes` for the loss causes) and compares, per case and metric:

* ``prr``: PRR of the beacons per distance bin ``[k w, (k+1) w)`` (w = 10 m, the report's
  bins, up to the case's ``sim.report_range_m``);
* ``share.<cause>``: the share of the beacon receptions lost to ``collision``,
  ``half_duplex``, ``propagation`` and ``sci`` per 50 m bin (the cause table's bins) and over
  every distance (bin ``all``);
* ``cbr``: the run's mean channel busy ratio (TS 38.215, bin ``all``).

Statistics
----------
Seeds are the unit of replication: each run gives one value per (metric, bin), and the
values of the runs of one tree are independent replicates. Per (case, metric, bin) the tool
reports the mean per tree, the difference new - old and its 95 % confidence interval:

* ``welch``: the Welch t interval (unequal variances; Welch 1947, Satterthwaite 1946):
  ``d +/- t_{1-a/2, nu} sqrt(s_o^2/n_o + s_n^2/n_n)`` with the Welch-Satterthwaite
  ``nu = (s_o^2/n_o + s_n^2/n_n)^2 / ((s_o^2/n_o)^2/(n_o-1) + (s_n^2/n_n)^2/(n_n-1))``;
  always valid, the only choice when the two trees ran different seeds;
* ``paired``: the Student t interval of the per-seed differences (same seed on both sides:
  the same mobility and the same traffic start times, which the two trees draw from streams a
  fading change does not touch, so the per-seed values are positively correlated and the
  paired interval is the narrower one; pairing is valid whatever that correlation is, since
  the differences of different seeds are still independent).

``--test auto`` (default) pairs when both trees ran the same seeds, Welch otherwise.

Verdict (equivalence test, TOST in its confidence-interval form, Schuirmann 1987): with a
stated margin delta per metric, ``equivalent`` when the 95 % interval of the difference lies
inside ``(-delta, +delta)`` (two one-sided tests at 2.5 % each, i.e. conservative against the
usual 90 % interval of TOST at 5 %); ``different`` when the interval excludes 0 and is not
inside the margin; ``inconclusive`` when it contains 0 but reaches beyond the margin (too few
seeds to tell). The plain difference test (does the interval contain 0?) is reported beside
it (``zero_in_ci``): at 95 %, about 1 in 20 metrics excludes 0 when nothing changed.

Margins (``--margin-prr``, ``--margin-share``, ``--margin-cbr``): 0.01 for each, in the
metric's own unit (a fraction of the receptions, or of the channel). PRR and the cause shares
are both fractions of the (packet, receiver) pairs of a bin, and the four loss shares split
the PRR loss, so one margin keeps them on one scale: the README reports PRR to 3 decimals with
pooled Wilson intervals of +/- 0.009 and compares peers whose curves differ by 0.02 and more;
a change below 0.01 is below what any validation statement of the README could resolve. 0.01
of CBR is the same resolution on the channel load.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import math
import os
import re
import shlex
import subprocess
import sys
import threading
import typing
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from sgcp_des.config import ScenarioError, check_input_file, show
from sgcp_des.experiments import outdir, store

from . import causes, tables

#: validation cases run by default: the two with fast fading (highway_tr37885, nr_40mhz; CBR
#: 0.60 and 0.26) and three without it (as their peers run them), the controls that a
#: change of the fading draw must leave untouched (README "Statistical equivalence")
DEFAULT_CASES = ("highway_tr37885", "nr_40mhz", "lte_10mhz", "umh_lte_mode4", "lena_highway")
#: loss causes compared as shares of the receptions (analysis.causes)
LOSS_CAUSES = ("collision", "half_duplex", "propagation", "sci")
#: equivalence margins, in the metric's unit (module doc)
DEFAULT_MARGINS = {"prr": 0.01, "share": 0.01, "cbr": 0.01}
#: a run's value in a bin counts only over at least this many (packet, receiver) pairs
MIN_PAIRS = 50
#: file names this tool writes into --out (besides runs/ and the PNGs prr_<case>.png)
MANIFEST = "equivalence.json"
OWN_FILES = ("equivalence.json", "equivalence.csv", "equivalence.md")
CSV_COLUMNS = ["case", "metric", "bin", "mean_old", "mean_new", "diff", "ci_low", "ci_high",
               "n_seeds", "verdict", "margin", "zero_in_ci", "test", "n_old", "n_new",
               "sd_old", "sd_new", "bin_lo_m", "bin_hi_m", "identical"]
VERDICTS = ("equivalent", "inconclusive", "different")


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class Interval:
    """Difference new - old with its confidence interval and the degrees of freedom of the
    t quantile (NaN: no spread, the interval is the point; or too few values)."""

    diff: float
    lo: float
    hi: float
    dof: float


def _clean(values: Iterable[float]) -> np.ndarray:
    x = np.asarray(list(values), dtype=float)
    return x[np.isfinite(x)]


def welch_interval(old: Iterable[float], new: Iterable[float],
                   confidence: float = 0.95) -> Interval:
    """Welch t interval of mean(new) - mean(old) (module doc). Both samples need >= 2
    values (else NaN bounds); with zero spread in both the interval is the point."""
    a, b = _clean(old), _clean(new)
    if a.size == 0 or b.size == 0:
        return Interval(math.nan, math.nan, math.nan, math.nan)
    d = float(b.mean() - a.mean())
    if a.size < 2 or b.size < 2:
        return Interval(d, math.nan, math.nan, math.nan)
    va, vb = float(a.var(ddof=1)) / a.size, float(b.var(ddof=1)) / b.size
    se2 = va + vb
    if se2 == 0.0:
        return Interval(d, d, d, math.nan)
    dof = se2 * se2 / (va * va / (a.size - 1) + vb * vb / (b.size - 1))
    half = float(stats.t.ppf(1.0 - (1.0 - confidence) / 2.0, dof)) * math.sqrt(se2)
    return Interval(d, d - half, d + half, dof)


def paired_interval(old: Mapping[int, float], new: Mapping[int, float],
                    confidence: float = 0.95) -> Interval:
    """Student t interval of the mean per-seed difference new[s] - old[s] over the seeds
    both have (:func:`analysis.tables.student_t_ci`)."""
    seeds = sorted(set(old) & set(new))
    d = _clean(new[s] - old[s] for s in seeds)
    mean, half, n = tables.student_t_ci(d, confidence)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, math.nan)
    if not math.isfinite(half):
        return Interval(mean, math.nan, math.nan, math.nan)
    return Interval(mean, mean - half, mean + half, float(n - 1) if half > 0 else math.nan)


def verdict(lo: float, hi: float, margin: float) -> str:
    """TOST verdict of an interval [lo, hi] of a difference against the margin (module doc):
    ``equivalent`` inside (-margin, margin), ``different`` excluding 0 but not inside,
    ``inconclusive`` otherwise (also without an interval)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "inconclusive"
    if -margin < lo and hi < margin:
        return "equivalent"
    if lo > 0.0 or hi < 0.0:
        return "different"
    return "inconclusive"


def zero_in_ci(lo: float, hi: float) -> bool | None:
    """Whether the interval contains 0 (the plain two-sided difference test at its level);
    None without an interval."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return None
    return bool(lo <= 0.0 <= hi)


def margin_of(metric: str, margins: Mapping[str, float]) -> float:
    """The margin of a metric name (``prr``, ``share.<cause>``, ``cbr``)."""
    return float(margins[metric.split(".", 1)[0]])


# --------------------------------------------------------------------------- per run


def _bin_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}"


def _prr_rows(rec: pd.DataFrame, tx: pd.DataFrame | None,
              max_m: float | None) -> list[dict[str, Any]]:
    """PRR per 10 m bin of the (beacon) receptions ``rec`` (tables.broadcast_pairs)."""
    pairs = tables.broadcast_pairs(rec, None, tx, msg_types=None)
    counts = tables.prr_counts(pairs, tables.PRR_BIN_M, max_m)
    return [{"metric": "prr", "bin": _bin_label(r.bin_lo_m, r.bin_hi_m),
             "bin_lo_m": float(r.bin_lo_m), "bin_hi_m": float(r.bin_hi_m),
             "value": r.delivered / r.n, "n": int(r.n)}
            for r in counts.itertuples() if r.n >= MIN_PAIRS]


def _share_rows(rec: pd.DataFrame, max_m: float | None) -> list[dict[str, Any]]:
    """Loss-cause shares of the (beacon) receptions ``rec`` per 50 m bin and over all
    distances (the bins' counts summed; causes.cause_counts are summable)."""
    if "cause" not in rec.columns or rec.empty:
        return []
    counts = causes.cause_counts(rec, causes.CAUSE_BIN_M, max_m, msg_types=None)
    whole = counts.groupby("cause", as_index=False, observed=True)["n"].sum().assign(
        bin_lo_m=float(counts["bin_lo_m"].min()) if len(counts) else 0.0,
        bin_hi_m=float(counts["bin_hi_m"].max()) if len(counts) else 0.0)
    rows = []
    for shares, label in ((causes.cause_shares(counts), None),
                          (causes.cause_shares(whole), "all")):
        for r in shares.to_dict("records"):
            if r["n"] < MIN_PAIRS:
                continue
            for c in LOSS_CAUSES:
                rows.append({"metric": f"share.{c}",
                             "bin": label or _bin_label(r["bin_lo_m"], r["bin_hi_m"]),
                             "bin_lo_m": float(r["bin_lo_m"]),
                             "bin_hi_m": float(r["bin_hi_m"]),
                             "value": float(r.get(c, 0.0)), "n": int(r["n"])})
    return rows


def run_values(run_dir: str | Path) -> pd.DataFrame:
    """One run's values: ``metric, bin, bin_lo_m, bin_hi_m, value, n`` (n: the pairs or
    receptions behind the value), for the PRR bins, the loss-cause shares and the CBR."""
    rd = store.RunDir(run_dir)
    top = store.nested_get(rd.scenario, "sim.report_range_m")
    max_m = float(top) if isinstance(top, int | float) and top > 0 else None
    rec = rd.table("receptions", columns=["t_us", "rx", "msg_id", "msg_type", "distance_m",
                                          "delivered", "cause"])
    if rec is None:
        raise ValueError(f"{rd.path}: no receptions table (runs need sim.trace_level "
                         f"\"full\")")
    rec = rec[rec["msg_type"] == causes.BEACON_TYPE]  # the validation traffic
    tx = rd.table("transmissions", columns=["msg_id", "retx"])
    rows = _prr_rows(rec, tx, max_m) + _share_rows(rec, max_m)
    cbr = tables.channel_load(rd).get("cbr_mean")
    if cbr is not None and math.isfinite(cbr):
        rows.append({"metric": "cbr", "bin": "all", "bin_lo_m": math.nan,
                     "bin_hi_m": math.nan, "value": float(cbr), "n": 1})
    return pd.DataFrame(rows, columns=["metric", "bin", "bin_lo_m", "bin_hi_m", "value", "n"])


# --------------------------------------------------------------------------- comparison


def _metric_order(metric: str) -> int:
    head = metric.split(".", 1)
    if head[0] == "prr":
        return 0
    if head[0] == "share":
        return 1 + (LOSS_CAUSES.index(head[1]) if head[1] in LOSS_CAUSES else len(LOSS_CAUSES))
    return 10


def _choose_test(test: str, old_seeds: Sequence[int], new_seeds: Sequence[int]) -> str:
    if test != "auto":
        return test
    return "paired" if sorted(old_seeds) == sorted(new_seeds) else "welch"


def _compare_group(g: pd.DataFrame, test: str, margin: float,
                   confidence: float) -> dict[str, Any]:
    old = g[g["side"] == "old"].set_index("seed")["value"].astype(float)
    new = g[g["side"] == "new"].set_index("seed")["value"].astype(float)
    n_old, n_new = len(old), len(new)
    identical = False
    if test == "paired":
        iv = paired_interval(old.to_dict(), new.to_dict(), confidence)
        both = sorted(set(old.index) & set(new.index))
        n_seeds = len(both)
        # the means and spreads of the seeds the difference is taken over, so that
        # diff == mean_new - mean_old even where a bin lacks pairs in one side's run
        old, new = old.loc[both], new.loc[both]
        identical = bool(n_seeds) and bool((old == new).all())
    else:
        iv = welch_interval(old.to_numpy(), new.to_numpy(), confidence)
        n_seeds = min(len(old), len(new))
    return {"mean_old": float(old.mean()) if len(old) else math.nan,
            "mean_new": float(new.mean()) if len(new) else math.nan,
            "diff": iv.diff, "ci_low": iv.lo, "ci_high": iv.hi, "n_seeds": n_seeds,
            "verdict": verdict(iv.lo, iv.hi, margin), "margin": margin,
            "zero_in_ci": zero_in_ci(iv.lo, iv.hi), "test": test,
            "n_old": n_old, "n_new": n_new,
            "sd_old": float(old.std(ddof=1)) if len(old) > 1 else math.nan,
            "sd_new": float(new.std(ddof=1)) if len(new) > 1 else math.nan,
            "identical": identical}


def compare(values: pd.DataFrame, test: str = "welch",
            margins: Mapping[str, float] | None = None,
            confidence: float = 0.95) -> pd.DataFrame:
    """The equivalence table (:data:`CSV_COLUMNS`) from per-run values: ``case, side``
    (``old``/``new``), ``seed, metric, bin, bin_lo_m, bin_hi_m, value``. ``test`` is
    ``welch`` or ``paired`` (module doc); one row per (case, metric, bin) in case, metric
    (PRR, the shares, CBR) and distance order."""
    if test not in ("welch", "paired"):
        raise ValueError(f"test {test!r}: must be welch or paired")
    m = dict(DEFAULT_MARGINS if margins is None else margins)
    rows = []
    for (case, metric, label), g in values.groupby(["case", "metric", "bin"], sort=False):
        row = {"case": case, "metric": metric, "bin": label,
               "bin_lo_m": float(g["bin_lo_m"].iloc[0]),
               "bin_hi_m": float(g["bin_hi_m"].iloc[0])}
        row.update(_compare_group(g, test, margin_of(str(metric), m), confidence))
        rows.append(row)
    out = pd.DataFrame(rows, columns=CSV_COLUMNS)
    if out.empty:
        return out
    key = pd.DataFrame({"c": out["case"].astype(str),
                        "m": out["metric"].map(_metric_order),
                        "mn": out["metric"].astype(str),
                        "all": (out["bin"] == "all").astype(int),
                        "lo": out["bin_lo_m"].fillna(-1.0)})
    order = key.sort_values(["c", "m", "mn", "all", "lo"], kind="stable").index
    return out.loc[order].reset_index(drop=True)


def prr_curves(values: pd.DataFrame, case: str,
               confidence: float = 0.95) -> dict[str, pd.DataFrame]:
    """Per side, the PRR curve of one case over seeds: ``distance_m`` (bin centre), ``prr``
    (mean over seeds), ``ci_lo, ci_hi`` (Student t interval over seeds, clipped to [0, 1])."""
    out = {}
    v = values[(values["case"] == case) & (values["metric"] == "prr")]
    for side in ("old", "new"):
        rows = []
        for lo_m, g in v[v["side"] == side].groupby("bin_lo_m", sort=True):
            mean, half, _n = tables.student_t_ci(g["value"], confidence)
            lo, hi = tables.clipped_interval("prr", mean, half)
            hi_m = float(g["bin_hi_m"].iloc[0])
            rows.append({"distance_m": 0.5 * (float(lo_m) + hi_m), "prr": mean,
                         "ci_lo": lo, "ci_hi": hi})
        out[side] = pd.DataFrame(rows, columns=["distance_m", "prr", "ci_lo", "ci_hi"])
    return out


# --------------------------------------------------------------------------- runs


@dataclass
class Side:
    """One source tree and how its runs are made."""

    label: str  # "old" or "new"
    tree: Path
    seeds: tuple[int, ...]
    sets: tuple[str, ...] = ()
    python: str = sys.executable
    code_version: str = ""
    commit: str = ""

    def env(self) -> dict[str, str]:
        """The child's environment: this tree first on the path, one numba thread (the
        runs themselves are the parallelism)."""
        env = dict(os.environ)
        env["PYTHONPATH"] = str(self.tree)
        env["NUMBA_NUM_THREADS"] = "1"
        env.pop("PYTHONHOME", None)
        return env


@dataclass(frozen=True)
class RunSpec:
    """One run: a case of one side for one seed, written to ``path``."""

    side: str
    case: str
    scenario: Path
    seed: int
    path: Path
    command: tuple[str, ...]
    cwd: Path
    code_version: str
    env: Mapping[str, str] = field(repr=False, compare=False, hash=False,
                                   default_factory=dict)


_SEED_PART = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_seeds(text: str, option: str = "--seeds") -> tuple[int, ...]:
    """``"1-8"``, ``"1,3,5-7"`` -> the seeds in the order given (duplicates removed); at
    least two (an interval needs them)."""
    out: list[int] = []
    for part in str(text).split(","):
        m = _SEED_PART.match(part.strip())
        if m is None or (m.group(2) is not None and int(m.group(2)) < int(m.group(1))):
            raise ScenarioError(f"{option} {show(text)}: expected seeds like 1-8 or 1,3,5-7")
        hi = int(m.group(2)) if m.group(2) is not None else int(m.group(1))
        out.extend(range(int(m.group(1)), hi + 1))
    seeds = tuple(dict.fromkeys(out))
    if len(seeds) < 2:
        raise ScenarioError(f"{option} {show(text)}: at least 2 seeds are needed for an "
                            f"interval")
    return seeds


_PROBE = ("import json, sgcp_des; from sgcp_des.experiments.codeversion import code_version;"
          "print(json.dumps({'file': sgcp_des.__file__, 'code_version': code_version()}))")


def check_tree(side: Side) -> None:
    """``side.tree`` must be a source tree: a folder with ``sgcp_des/__init__.py``."""
    if not (side.tree / "sgcp_des" / "__init__.py").is_file():
        raise ScenarioError(f"--{side.label} {show(side.tree)}: not a source tree (no "
                            f"sgcp_des/__init__.py in it)")


def probe_tree(side: Side) -> None:
    """Check that ``side.tree`` holds an importable ``sgcp_des`` that its interpreter picks
    up from the tree (not an installed copy); fill in its code version and git commit."""
    where = f"--{side.label} {show(side.tree)}"
    check_tree(side)
    try:
        res = subprocess.run([side.python, "-c", _PROBE], cwd=side.tree, env=side.env(),
                             capture_output=True, text=True, timeout=300, check=False)
    except OSError as exc:
        raise ScenarioError(f"--python {show(side.python)}: cannot run it "
                            f"({exc.strerror})") from None
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["failed"])[-1]
        raise ScenarioError(f"{where}: cannot import sgcp_des from it ({show(last)})")
    info = json.loads(res.stdout.strip().splitlines()[-1])
    got = Path(info["file"]).resolve()
    if side.tree.resolve() not in got.parents:
        raise ScenarioError(f"{where}: the interpreter imports sgcp_des from {show(got)}, "
                            f"not from the tree")
    side.code_version = str(info["code_version"])
    git = subprocess.run(["git", "-C", str(side.tree), "rev-parse", "HEAD"],
                         capture_output=True, text=True, check=False)
    side.commit = git.stdout.strip() if git.returncode == 0 else ""
    if side.commit:
        dirty = subprocess.run(["git", "-C", str(side.tree), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=False)
        if dirty.stdout.strip():
            side.commit += " (with uncommitted changes)"


def resolve_case(case: str, tree: Path) -> Path:
    """A case given as a TOML path (used as is by both sides) or as the name of a file of
    ``<tree>/scenarios/validation/`` (each side its own tree's file)."""
    p = Path(case)
    if p.suffix == ".toml" or os.sep in case:
        return check_input_file(p.resolve(), "case file")
    return check_input_file(tree / "scenarios" / "validation" / f"{case}.toml", "case file")


def case_name(case: str) -> str:
    """The label of a case: its file stem."""
    return Path(case).stem


def _run_key(side: Side, scenario: Path, duration: float) -> str:
    """Folder name of a tree's runs of one case: a hash of what makes them (code version,
    case file bytes, settings, duration), so runs are reused only when all agree, whichever
    side (old or new) asks for them."""
    h = hashlib.sha256()
    h.update(side.code_version.encode())
    h.update(scenario.read_bytes())
    h.update(json.dumps([list(side.sets), duration]).encode())
    return h.hexdigest()[:12]


def plan_runs(sides: Sequence[Side], cases: Sequence[str], duration: float,
              out: Path) -> list[RunSpec]:
    """Every run of the comparison, the command of each and where it goes."""
    specs = []
    for side in sides:
        for case in cases:
            scen = resolve_case(case, side.tree)
            folder = out / "runs" / case_name(case) / _run_key(side, scen, duration)
            sets = [a for s in side.sets for a in ("--set", s)]
            for seed in side.seeds:
                path = folder / f"s{seed}"
                cmd = (side.python, "-m", "sgcp_des", "run", str(scen), "--seed", str(seed),
                       "--duration", repr(float(duration)), "--set", 'sim.trace_level="full"',
                       "--set", "sim.progress=false", *sets, "--quiet", "--out", str(path))
                specs.append(RunSpec(side.label, case_name(case), scen, seed, path, cmd,
                                     side.tree, side.code_version, side.env()))
    return specs


def is_done(spec: RunSpec) -> bool:
    """Whether the run directory exists, is complete and was made by the side's code."""
    if not store.is_run_dir(spec.path):
        return False
    try:
        info = store.read_json(spec.path / "run.json")
    except (OSError, ValueError):
        return False
    return bool(info.get("code_version") == spec.code_version
                and info.get("seed") == spec.seed)


class RunFailed(Exception):
    """A run's process failed: its message and exit status."""

    def __init__(self, spec: RunSpec, status: int, message: str) -> None:
        super().__init__(f"{spec.side} tree, case {spec.case}, seed {spec.seed}: {message}")
        self.status = status


class _Procs:
    """The child processes running now, to end them when the tool is interrupted."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen[str]] = set()
        self.stopping = False

    def run(self, spec: RunSpec) -> None:
        with self._lock:
            if self.stopping:
                raise RunFailed(spec, 1, "not started (the tool is stopping)")
            proc = subprocess.Popen(list(spec.command), cwd=spec.cwd, env=dict(spec.env),
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    text=True)
            self._procs.add(proc)
        try:
            _out, err = proc.communicate()
        finally:
            with self._lock:
                self._procs.discard(proc)
        if proc.returncode != 0:
            lines = [ln for ln in err.strip().splitlines() if ln.strip()]
            msg = next((ln for ln in reversed(lines) if ln.startswith("sgcp-des: error:")),
                       lines[-1] if lines else f"exit status {proc.returncode}")
            raise RunFailed(spec, 2 if proc.returncode == 2 else 1,
                            msg.removeprefix("sgcp-des: error: "))
        if not is_done(spec):
            raise RunFailed(spec, 1, f"{spec.path}: no complete run directory of code "
                                     f"{spec.code_version} after the run")

    def stop(self) -> None:
        with self._lock:
            self.stopping = True
            for p in list(self._procs):
                with contextlib.suppress(OSError):
                    p.terminate()


def execute(specs: Sequence[RunSpec], jobs: int = 2, progress: bool = True) -> int:
    """Run every spec not already done (each run directory once), ``jobs`` at a time, with a
    progress bar; return the number of runs reused. Raises :class:`RunFailed` for the first
    failed run (the others still running are ended)."""
    unique = list({s.path: s for s in specs}.values())  # one tree on both sides: once
    todo = [s for s in unique if not is_done(s)]
    reused = len(unique) - len(todo)
    if not todo:
        return reused
    from tqdm import tqdm

    procs = _Procs()
    bar = tqdm(total=len(todo), desc="runs", unit="run", disable=not progress,
               file=sys.stderr)
    try:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            futures = [pool.submit(procs.run, s) for s in todo]
            try:
                for f in as_completed(futures):
                    f.result()
                    bar.update(1)
            except BaseException:
                procs.stop()
                for f in futures:
                    f.cancel()
                raise
    finally:
        bar.close()
    return reused


def collect(specs: Sequence[RunSpec], jobs: int = 1) -> pd.DataFrame:
    """Per-run values of every run (:func:`run_values`, ``jobs`` processes at a time) with
    ``case, side, seed``."""
    paths = [s.path for s in specs]
    if jobs > 1 and len(paths) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            frames = list(pool.map(run_values, paths))
    else:
        frames = [run_values(p) for p in paths]
    parts = [v.assign(case=s.case, side=s.side, seed=s.seed)
             for s, v in zip(specs, frames, strict=True)]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


# --------------------------------------------------------------------------- output dir


def _own_name(name: str) -> bool:
    return (name in OWN_FILES or name == "runs" or name == outdir.MARKER
            or (name.startswith("prr_") and name.endswith(".png"))
            or (name.startswith(".") and ".tmp" in name))


def is_own_out(path: Path) -> bool:
    """Whether ``path`` is a directory this tool wrote: its manifest names the tool and
    every entry is one of the tool's names (``runs/`` is the tool's own tree)."""
    try:
        if not path.is_dir() or path.is_symlink():
            return False
        names = os.listdir(path)
        manifest = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if not isinstance(manifest, dict) or manifest.get("kind") != "equivalence":
        return False
    return all(_own_name(n) for n in names)


def check_out(path: str | Path) -> Path:
    """Validate ``--out`` without creating anything: a new path, an empty directory or an
    earlier output of this tool; everything else is refused with a one-line error (the
    rules of :func:`sgcp_des.experiments.outdir.check_out_dir`)."""
    p = Path(path)
    with contextlib.suppress(OSError):
        if p.is_dir() and not p.is_symlink() and os.listdir(p):
            if is_own_out(p):
                if not os.access(p, os.W_OK | os.X_OK):
                    raise ScenarioError(f"--out {show(p)}: is a read-only directory")
                return p
            raise ScenarioError(f"--out {show(p)}: is a non-empty directory that sgcp-des "
                                f"did not write as an equivalence directory; refusing to "
                                f"write into it (choose a new path)")
    # missing path, empty directory, file, symlink, device ...: the tool's common rules
    return outdir.check_out_dir(p, "report")


def claim_out(path: Path, manifest: Mapping[str, Any]) -> list[Path]:
    """Create ``--out`` (and its missing parents) and write the manifest; return the
    created parents (for :func:`sgcp_des.experiments.outdir.remove_created`)."""
    created = outdir.make_parents(path)
    try:
        path.mkdir(exist_ok=True)
        store.atomic_write_text(path / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    except OSError as exc:
        outdir.remove_created(created)
        raise ScenarioError(f"--out {show(path)}: cannot create it ({exc.strerror})") \
            from None
    return created


# --------------------------------------------------------------------------- outputs


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.{digits}f}"


def _md_table(rows: pd.DataFrame) -> list[str]:
    head = ["metric", "bin", "old", "new", "diff", "95 % CI", "n", "verdict", "0 in CI"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows.itertuples():
        zero = "n/a" if r.zero_in_ci is None or pd.isna(r.zero_in_ci) else (
            "yes" if r.zero_in_ci else "**no**")
        v = r.verdict if r.verdict == "equivalent" else f"**{r.verdict}**"
        lines.append(f"| {r.metric} | {r.bin} | {_fmt(r.mean_old)} | {_fmt(r.mean_new)} | "
                     f"{_fmt(r.diff, 5)} | [{_fmt(r.ci_low, 5)}, {_fmt(r.ci_high, 5)}] | "
                     f"{r.n_seeds} | {v} | {zero} |")
    return lines


def summary_counts(table: pd.DataFrame) -> pd.DataFrame:
    """Per case: metrics compared, per verdict, and how many intervals exclude 0."""
    rows = []
    for case, g in table.groupby("case", sort=True):
        z = g["zero_in_ci"]
        row: dict[str, Any] = {"case": case, "metrics": len(g)}
        for v in VERDICTS:
            row[v] = int((g["verdict"] == v).sum())
        row["ci_excludes_0"] = int((z == False).sum())  # noqa: E712 (object column)
        row["identical"] = int(g["identical"].astype(bool).sum())
        rows.append(row)
    return pd.DataFrame(rows)


def render_md(table: pd.DataFrame, meta: Mapping[str, Any]) -> str:
    """``equivalence.md``: what was compared, the verdict counts and every row."""
    lines = ["# Statistical equivalence: old vs new", "",
             f"Command: `{meta['command']}`", ""]
    for side in ("old", "new"):
        s = meta["sides"][side]
        lines.append(f"* {side}: `{s['tree']}`, commit {s['commit'] or 'n/a'}, code version "
                     f"{s['code_version']}, seeds {s['seeds_text']}"
                     + (f", settings {' '.join(s['sets'])}" if s["sets"] else ""))
    lines += [f"* cases {', '.join(meta['cases'])}; {meta['duration_s']:g} s measured "
              f"after each case's warm-up; test {meta['test']} ({meta['confidence']:.0%} "
              f"intervals of new - old); margins "
              + ", ".join(f"{k} {v:g}" for k, v in meta["margins"].items()), "",
              "Verdict: equivalent = the interval lies inside +/- margin (TOST); different = "
              "it excludes 0 and is not inside; inconclusive = it contains 0 but reaches "
              "beyond the margin. `0 in CI` is the plain difference test: about 5 % of the "
              "metrics exclude 0 by chance when nothing changed (neighbouring bins are "
              "correlated, so the count varies more than a binomial one). `identical`: rows "
              "where the paired runs gave the very same value on every seed.", "",
              "## Summary", ""]
    counts = summary_counts(table)
    cols = list(counts.columns)
    lines += ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for r in counts.to_dict("records"):
        lines.append("| " + " | ".join(str(r[c]) for c in cols) + " |")
    for case, g in table.groupby("case", sort=True):
        lines += ["", f"## {case}", "", f"![PRR vs distance](prr_{case}.png)", ""]
        lines += _md_table(g)
    return "\n".join(lines) + "\n"


def plot_case(curves: Mapping[str, pd.DataFrame], rows: pd.DataFrame, path: Path,
              case: str, meta: Mapping[str, Any]) -> Path:
    """Two panels: PRR vs distance of old and new (mean over seeds, t 95 % band), and the
    difference new - old per bin with its interval and the +/- margin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plots

    fig, (ax, axd) = plt.subplots(2, 1, figsize=(7.0, 6.0), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})
    for side, colour in (("old", "tab:blue"), ("new", "tab:orange")):
        c = curves.get(side)
        if c is None or c.empty:
            continue
        s = meta["sides"][side]
        ax.plot(c["distance_m"], c["prr"], lw=1.5, color=colour,
                label=f"{side} ({(s['commit'] or s['code_version'])[:10]}, "
                      f"{len(s['seeds'])} seeds)")
        ax.fill_between(c["distance_m"], c["ci_lo"], c["ci_hi"], color=colour, alpha=0.25,
                        lw=0)
    ax.set_ylabel("packet reception ratio")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(f"{case}: PRR vs distance, mean over seeds (95 % t band)", fontsize=10)
    prr = rows[rows["metric"] == "prr"]
    x = 0.5 * (prr["bin_lo_m"] + prr["bin_hi_m"])
    axd.axhline(0.0, color="k", lw=0.8)
    if len(prr):
        m = float(prr["margin"].iloc[0])
        axd.axhspan(-m, m, color="tab:green", alpha=0.12, lw=0, label=f"margin +/- {m:g}")
        axd.errorbar(x, prr["diff"], yerr=plots._yerr(prr["diff"], prr["ci_low"],
                                                      prr["ci_high"]),
                     fmt="o", ms=3, lw=1.0, color="tab:red",
                     label=f"new - old, 95 % {meta['test']} interval")
        axd.legend(fontsize=8, loc="lower left")
    axd.set_xlabel("Tx-Rx distance (m)")
    axd.set_ylabel("PRR difference")
    axd.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=plots.DPI)
    plt.close(fig)
    store.atomic_write_bytes(path, buf.getvalue())
    return path


def write_outputs(out: Path, table: pd.DataFrame, values: pd.DataFrame,
                  meta: Mapping[str, Any]) -> list[Path]:
    """``equivalence.csv``, ``equivalence.md`` and ``prr_<case>.png`` into ``out``."""
    files = [store.atomic_write_text(out / "equivalence.csv",
                                     table.to_csv(index=False, float_format="%.6g")),
             store.atomic_write_text(out / "equivalence.md", render_md(table, meta))]
    for case, rows in table.groupby("case", sort=True):
        files.append(plot_case(prr_curves(values, str(case)), rows,
                               out / f"prr_{case}.png", str(case), meta))
    return files


# --------------------------------------------------------------------------- CLI


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as the tool's one line (exit 2)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"sgcp-des: error: {show(' '.join(message.split()))} "
                     f"(see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m analysis.equivalence",
                description=__doc__.split("\n\n")[0] if __doc__ else None,
                epilog="Runs are kept under OUT/runs/ and reused by a later invocation with "
                       "the same --out when code version, case file, settings, duration and "
                       "seed agree. Exit status: 0 done, 1 a run failed, 2 bad input.")
    p.add_argument("--old", type=Path, required=True, help="source tree of the old code")
    p.add_argument("--new", type=Path, required=True, help="source tree of the new code")
    p.add_argument("--cases", default=",".join(DEFAULT_CASES),
                   help="comma list of case names of scenarios/validation/ (each tree's own "
                        "file) or TOML paths (both trees run that file); default %(default)s")
    p.add_argument("--seeds", default="1-10",
                   help="seeds of both trees (default %(default)s)")
    p.add_argument("--new-seeds", default=None,
                   help="other seeds for the new tree (e.g. old vs old on disjoint seeds)")
    p.add_argument("--duration", type=float, default=4.0, metavar="S",
                   help="measured seconds after each case's warm-up (default %(default)s)")
    for side in ("old", "new"):
        p.add_argument(f"--{side}-set", action="append", default=[], metavar="KEY=VALUE",
                       help=f"scenario override for the {side} tree's runs (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   dest="both_set", help="scenario override for both trees (repeatable; "
                                         "the runs start in their tree: give file paths "
                                         "absolute)")
    p.add_argument("--test", choices=("auto", "welch", "paired"), default="auto",
                   help="interval of the difference: paired by seed or Welch; auto pairs "
                        "when both trees ran the same seeds (default)")
    for kind, what in (("prr", "PRR"), ("share", "loss-cause shares"), ("cbr", "CBR")):
        p.add_argument(f"--margin-{kind}", type=float, default=DEFAULT_MARGINS[kind],
                       metavar="DELTA", help=f"equivalence margin of the {what} "
                                             f"(default %(default)s)")
    p.add_argument("--python", default=sys.executable,
                   help="interpreter of the runs (default: this one)")
    p.add_argument("--jobs", type=int, default=2, help="runs at a time (default %(default)s)")
    p.add_argument("--out", required=True, type=Path, help="output folder: a new path, an "
                   "empty directory or an earlier output of this tool")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no table")
    return p


def _check_args(a: argparse.Namespace) -> dict[str, float]:
    if not (math.isfinite(a.duration) and a.duration > 0):
        raise ScenarioError(f"--duration {a.duration!r}: must be > 0 seconds")
    if a.jobs < 1:
        raise ScenarioError(f"--jobs {a.jobs}: must be >= 1")
    margins = {"prr": a.margin_prr, "share": a.margin_share, "cbr": a.margin_cbr}
    for k, v in margins.items():
        if not (math.isfinite(v) and v > 0):
            raise ScenarioError(f"--margin-{k} {v!r}: must be > 0")
    for t in (a.old, a.new):
        if not t.is_dir():
            raise ScenarioError(f"{show(t)}: no such directory")
    for s in (*a.both_set, *a.old_set, *a.new_set):
        if "=" not in s:
            raise ScenarioError(f"--set {show(s)}: expected KEY=VALUE")
    return margins


def _sides(a: argparse.Namespace) -> tuple[Side, Side]:
    seeds = parse_seeds(a.seeds)
    new_seeds = parse_seeds(a.new_seeds, "--new-seeds") if a.new_seeds is not None else seeds
    old = Side("old", a.old.resolve(), seeds, (*a.both_set, *a.old_set), a.python)
    new = Side("new", a.new.resolve(), new_seeds, (*a.both_set, *a.new_set), a.python)
    return old, new


def _meta(a: argparse.Namespace, sides: Sequence[Side], cases: Sequence[str], test: str,
          margins: Mapping[str, float], argv: Sequence[str]) -> dict[str, Any]:
    return {"tool": "sgcp-des", "kind": "equivalence",
            "command": "python -m analysis.equivalence " + shlex.join(argv),
            "sides": {s.label: {"tree": str(s.tree), "commit": s.commit,
                                "code_version": s.code_version, "seeds": list(s.seeds),
                                "seeds_text": a.seeds if s.label == "old" or a.new_seeds is None
                                else a.new_seeds, "sets": list(s.sets)} for s in sides},
            "cases": [case_name(c) for c in cases], "duration_s": a.duration, "test": test,
            "confidence": 0.95, "margins": dict(margins)}


def _take_back(out: Path, existed: bool, created: Sequence[Path]) -> None:
    """After a failure before any run finished: remove what :func:`claim_out` made (the
    folder only when this invocation created it; nothing of an earlier output)."""
    with contextlib.suppress(OSError):
        if set(os.listdir(out)) - {MANIFEST, "runs"}:
            return
        runs = out / "runs"
        if runs.exists() and any(p.is_file() for p in runs.rglob("*")):
            return
        if not existed:
            for d in sorted((p for p in runs.rglob("*") if p.is_dir()), reverse=True):
                d.rmdir()
            if runs.exists():
                runs.rmdir()
            (out / MANIFEST).unlink()
            out.rmdir()
            outdir.remove_created(created)


def run(argv: Sequence[str]) -> int:
    """The command (errors raise; :func:`main` turns them into the one line)."""
    a = _parser().parse_args(list(argv))
    margins = _check_args(a)
    old, new = _sides(a)
    cases = [c.strip() for c in a.cases.split(",") if c.strip()]
    if not cases:
        raise ScenarioError("--cases: no case given")
    if len({case_name(c) for c in cases}) != len(cases):
        raise ScenarioError(f"--cases {show(a.cases)}: two cases with one name")
    out = check_out(a.out)
    for side in (old, new):
        check_tree(side)
        for c in cases:
            resolve_case(c, side.tree)
    probe_tree(old)
    if (new.tree, new.python) == (old.tree, old.python):
        new.code_version, new.commit = old.code_version, old.commit
    else:
        probe_tree(new)
    specs = plan_runs((old, new), cases, a.duration, out.resolve())
    test = _choose_test(a.test, old.seeds, new.seeds)
    meta = _meta(a, (old, new), cases, test, margins, argv)
    existed = out.exists()
    created = claim_out(out, meta)
    try:
        reused = execute(specs, a.jobs, progress=not a.quiet)
    except BaseException:
        _take_back(out, existed, created)
        raise
    values = collect(specs, a.jobs)
    table = compare(values, test, margins)
    write_outputs(out, table, values, meta)
    if not a.quiet:
        print(summary_counts(table).to_string(index=False))
        made = len({s.path for s in specs}) - reused
        print(f"{made} runs made, {reused} reused; written: "
              f"{out / 'equivalence.csv'}, {out / 'equivalence.md'}, "
              f"{out}/prr_<case>.png")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: bad input is one ``sgcp-des: error: ...`` line and status 2; a failed
    run is one line and status 1 (2 when the run itself reported bad input)."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    except ScenarioError as exc:
        print(f"sgcp-des: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except RunFailed as exc:
        print(f"sgcp-des: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return exc.status
    except KeyboardInterrupt:
        print("sgcp-des: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
