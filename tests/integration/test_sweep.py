"""Sweeps: content hashing, expansion of the sweep file, resume after an interruption,
failure records, the Dask path on a loopback LocalCluster, and (when the CLI and the highway
scenario exist) a real end-to-end sweep + report."""

from __future__ import annotations

import copy
import fcntl
import json
import multiprocessing
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import (
    ScenarioError,
    describe,
    load_scenario,
    parse_override,
    scenario_to_dict,
)
from sgcp_des.experiments import outdir, store, sweep

REPO = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- helpers


def fake_run(task: sweep.RunTask, claim: sweep.Claim | None = None) -> None:
    """Stands in for ``sgcp-des run``: writes a run directory the way the runner does
    (temporary sibling, renamed when complete) with metrics derived from the parameters."""
    out = Path(task.out_dir)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    tmp.mkdir(parents=True)
    n_max = task.params.get("protocol.n_max", 4) or 4
    (tmp / "run.json").write_text(json.dumps({
        "scenario": {"sim": {"method": task.method, "seed": task.seed}}, "method": task.method,
        "seed": task.seed, "version": "test", "wall_s": 0.01, "sim_s": 1.0, "pid": os.getpid(),
        "overrides": [f"{k}={v}" for k, v in task.overrides.items()]}))
    (tmp / "metrics.json").write_text(json.dumps({
        "map_05": 0.1 * n_max + 0.01 * task.seed, "overhead_mbps": {
            "total": 2.0 * n_max, "by_type": {"beacon": 0.5, "upload": 2.0 * n_max - 0.5}},
        "prr": {"50": 0.9}}))
    os.replace(tmp, out)


class Counter:
    """A run function that counts its calls and raises ``exc`` once ``limit`` runs are done
    (KeyboardInterrupt simulates killing the sweep)."""

    def __init__(self, limit: int | None = None, exc: type[BaseException] = KeyboardInterrupt,
                 fail_seed: int | None = None) -> None:
        self.calls: list[str] = []
        self.limit = limit
        self.exc = exc
        self.fail_seed = fail_seed

    def __call__(self, task: sweep.RunTask, claim: sweep.Claim | None = None) -> None:
        if self.limit is not None and len(self.calls) >= self.limit:
            raise self.exc()
        self.calls.append(task.run_id)
        if task.seed == self.fail_seed:
            raise RuntimeError(f"synthetic failure of seed {task.seed}\nsecond line")
        fake_run(task)


def write_sweep(tmp: Path, body: str, scenario: str = 'name = "tiny"\n') -> Path:
    (tmp / "tiny.toml").write_text(scenario)
    p = tmp / "sweep.toml"
    p.write_text(body)
    return p


GRID = """
[sweep]
scenario = "tiny.toml"
methods = ["nc", "sgcp"]
seeds = [1, 2, 3]
duration_s = 1.0
[set]
"sim.trace_level" = "summary"
[grid]
"protocol.n_max" = [2, 4]
"""


# --------------------------------------------------------------------------- hashing


def _perturb(v):
    if isinstance(v, bool):
        return not v
    if isinstance(v, int):
        return v + 1
    if isinstance(v, float):
        return v * 1.5 + 1.0
    if isinstance(v, str):
        return v + "x"
    if isinstance(v, list):
        return [*v, 0]
    raise AssertionError(type(v))


def test_content_hash_stable_and_sensitive_to_every_parameter() -> None:
    sc = scenario_to_dict(load_scenario(None))
    h = store.content_hash(sc, "sgcp", 1)
    assert store.is_run_id(h)
    # key order and a second computation do not matter
    reordered = {k: (dict(reversed(list(v.items()))) if isinstance(v, dict) else v)
                 for k, v in reversed(list(sc.items()))}
    assert store.content_hash(reordered, "sgcp", 1) == h
    # nor where the file lives or whether a progress bar is shown
    moved = copy.deepcopy(sc)
    moved["base_dir"] = "/somewhere/else"
    moved["sim"]["progress"] = not moved["sim"]["progress"]
    assert store.content_hash(moved, "sgcp", 1) == h
    # another process (another PYTHONHASHSEED) computes the same id
    code = ("import sys, json; from sgcp_des.config import load_scenario, scenario_to_dict; "
            "from sgcp_des.experiments.store import content_hash; "
            "print(content_hash(scenario_to_dict(load_scenario(None)), 'sgcp', 1))")
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip()
    assert out == h
    # every parameter, the method and the seed change the id
    assert store.content_hash(sc, "nc", 1) != h
    assert store.content_hash(sc, "sgcp", 2) != h
    seen = {h}
    for key, _default, _help in describe():
        if key in store.HASH_EXCLUDE:
            continue
        d = copy.deepcopy(sc)
        node = d
        parts = key.split(".")
        for p in parts[:-1]:
            node = node[p]
        node[parts[-1]] = _perturb(node[parts[-1]])
        hk = store.content_hash(d, "sgcp", 1)
        assert hk not in seen, key
        seen.add(hk)


@settings(max_examples=80, deadline=None)
@given(st.one_of(st.booleans(), st.integers(-10**12, 10**12),
                 st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=20),
                 st.lists(st.integers(-100, 100), max_size=4),
                 st.lists(st.lists(st.floats(-1e3, 1e3, allow_nan=False), max_size=3),
                          max_size=3)))
def test_toml_literal_round_trips_through_set(value) -> None:
    key, parsed = parse_override(f"mobility.positions={sweep.toml_literal(value)}")
    assert key == "mobility.positions"
    assert parsed == value and type(parsed) is type(value)


def test_atomic_writes_keep_the_old_file_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "results.parquet"
    good = pd.DataFrame({"a": [1, 2]})
    store.atomic_write_parquet(target, good)
    with pytest.raises(Exception):  # noqa: B017 - pyarrow's error type is not the point
        store.atomic_write_parquet(target, pd.DataFrame({"a": [object(), object()]}))
    pd.testing.assert_frame_equal(pd.read_parquet(target), good)
    assert sorted(os.listdir(tmp_path)) == ["results.parquet"]  # no temporary left
    store.atomic_write_json(tmp_path / "x.json", {"v": float("inf"), "n": {"k": 1}})
    assert json.loads((tmp_path / "x.json").read_text()) == {"v": "inf", "n": {"k": 1}}
    assert store.flatten({"a": {"b": 1, "c": {"d": 2}}, "e": 3}) == {"a.b": 1, "a.c.d": 2,
                                                                     "e": 3}


# --------------------------------------------------------------------------- expansion


def test_expand_grid_zip_vary_and_dedupe(tmp_path: Path) -> None:
    spec = sweep.load_sweep_spec(write_sweep(tmp_path, GRID))
    tasks = sweep.expand_tasks(spec, tmp_path / "out")
    assert len(tasks) == 2 * 2 * 3 == len({t.run_id for t in tasks}) == spec.n_runs
    assert {(t.method, t.seed, t.params["protocol.n_max"]) for t in tasks} == {
        (m, s, n) for m in ("nc", "sgcp") for s in (1, 2, 3) for n in (2, 4)}
    assert all(t.overrides["sim.duration_s"] == 1.0 for t in tasks)
    body = """
[sweep]
scenario = "tiny.toml"
methods = ["sgcp"]
seeds = 2
[zip]
"phy.bandwidth_mhz" = [20.0, 40.0]
"phy.subchannels" = [5, 10]
[vary]
"protocol.n_max" = [2, 4]      # 4 is the default: the base point, run once
"""
    spec = sweep.load_sweep_spec(write_sweep(tmp_path, body))
    pts = spec.points()
    assert len(pts) == 2 * 3 and spec.n_runs == 2 * 3 * 2  # before the duplicate is removed
    tasks = sweep.expand_tasks(spec, tmp_path / "out")
    # (zip row) x (base, n_max=2, n_max=4 == base) x 2 seeds, the duplicate removed
    assert len(tasks) == 2 * 2 * 2
    groups = sweep.param_groups(spec)
    assert groups["zip"]["keys"] == ["phy.bandwidth_mhz", "phy.subchannels"]
    assert groups["zip"]["points"] == [[20.0, 5], [40.0, 10]]
    assert groups["protocol.n_max"]["base"] == [4]


@pytest.mark.parametrize("body, match", [
    (GRID.replace('"protocol.n_max"', '"protocol.no_such_key"'), "protocol.no_such_key"),
    (GRID.replace("[2, 4]", "[2, 100]"), "protocol.n_max"),
    (GRID.replace("seeds = [1, 2, 3]", "seeds = []"), "sweep.seeds"),
    (GRID + '[zip]\n"phy.subchannels" = [1, 2]\n"phy.numerology" = [1]\n', "same length"),
    (GRID.replace("duration_s", "durration_s"), "sweep.durration_s"),
    (GRID.replace('"tiny.toml"', '"missing.toml"'), "missing.toml"),
    (GRID.replace("seeds = [1, 2, 3]", "seeds = 1000000000"), "sweep.seeds: 1000000000 seeds"),
    (GRID.replace("seeds = [1, 2, 3]", f"seeds = {list(range(2501))}"),
     r"10004 runs \(cases x points x methods x seeds\) exceed the limit of 10000"),
])
def test_bad_sweep_files_are_one_line_errors(tmp_path: Path, body: str, match: str) -> None:
    p = write_sweep(tmp_path, body)
    with pytest.raises((sweep.SweepError, ScenarioError), match=match) as exc:
        sweep.run_sweep(p, tmp_path / "out", workers=0, run_fn=fake_run, progress=False)
    assert "\n" not in str(exc.value)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- resume


def test_interrupted_sweep_resumes_without_redoing_or_losing_runs(tmp_path: Path) -> None:
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    first = Counter(limit=5)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(p, out, workers=0, run_fn=first, progress=False)
    assert len(first.calls) == 5
    partial = pd.read_parquet(out / "results.parquet")
    assert len(partial) == 12
    assert (partial["status"] == "ok").sum() == 5
    assert set(partial.loc[partial["status"] == "ok", "run_id"]) == set(first.calls)
    done = {rid: (out / "runs" / rid / "metrics.json").stat().st_mtime_ns
            for rid in first.calls}
    # leftovers of a killed run: a temporary dir and a dir without metrics.json
    (out / "runs" / ".abcdef.tmp-999").mkdir()
    half = out / "runs" / ("0" * store.RUN_ID_DIGITS)
    half.mkdir()
    (half / "run.json").write_text("{}")

    second = Counter()
    res = sweep.run_sweep(p, out, workers=0, run_fn=second, progress=False)
    assert len(second.calls) == 12 - 5
    assert not set(second.calls) & set(first.calls)
    for rid, mtime in done.items():
        assert (out / "runs" / rid / "metrics.json").stat().st_mtime_ns == mtime
    assert sorted(os.listdir(out / "runs")) == sorted(res["run_id"])
    assert (res["status"] == "ok").all() and len(res) == 12
    on_disk = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(on_disk, res)
    # the table carries identity, swept keys and flattened metrics
    for col in ("run_id", "case", "method", "seed", "protocol.n_max", "map_05",
                "overhead_mbps.total", "overhead_mbps.by_type.upload", "prr.50", "wall_s"):
        assert col in res.columns
    row = res[(res["method"] == "sgcp") & (res["seed"] == 2) & (res["protocol.n_max"] == 4)]
    assert row["map_05"].item() == pytest.approx(0.42)
    meta = json.loads((out / "sweep.json").read_text())
    assert len(meta["runs"]) == 12 and meta["params"]["protocol.n_max"]["values"] == [2, 4]
    # a third invocation has nothing to do
    third = Counter()
    sweep.run_sweep(p, out, workers=0, run_fn=third, progress=False)
    assert third.calls == []
    # and the report reads the finished sweep
    from analysis.report import report

    text = report([out], out=tmp_path / "rep")
    # not the reproduction sweep ([sweep] paper): no paper values
    assert "vs protocol.n_max" in text and "mAP and V2V data overhead per method" in text
    assert "Table II" not in text
    assert (tmp_path / "rep" / "vs_protocol_n_max.png").is_file()
    assert not (out / "figures").exists()


def test_runs_of_another_code_version_are_kept_and_not_reused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    monkeypatch.setattr(sweep, "code_version", lambda: "0.1.0+aaaaaaaaaaaa")
    old = Counter(limit=4)
    with pytest.raises(KeyboardInterrupt):  # a sweep of the old code, killed half-way
        sweep.run_sweep(p, out, workers=0, run_fn=old, progress=False)
    old_dirs = {rid: (out / "runs" / rid / "metrics.json").read_bytes() for rid in old.calls}
    # the code changes; the sweep is resumed
    monkeypatch.setattr(sweep, "code_version", lambda: "0.1.0+bbbbbbbbbbbb")
    lines: list[str] = []
    new = Counter(limit=3)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(p, out, workers=0, run_fn=new, progress=False, echo=lines.append)
    assert lines[0] == "sweep sweep: 12 runs"  # nothing reused from the old code
    assert lines[1] == ("kept 4 runs of other code versions in runs/, not reused "
                        "(this code: 0.1.0+bbbbbbbbbbbb)")
    assert not set(new.calls) & set(old.calls)  # new ids
    # killed again and resumed with the same code: its own runs are reused, none redone
    lines.clear()
    rest = Counter()
    res = sweep.run_sweep(p, out, workers=0, run_fn=rest, progress=False, echo=lines.append)
    assert lines[0] == "resuming: 3 of 12 done"
    assert len(rest.calls) == 9 and not set(rest.calls) & set(new.calls + old.calls)
    assert set(res["run_id"]) == set(new.calls + rest.calls)  # the current code's runs only
    assert (res["status"] == "ok").all()
    # the old code's runs are all still there, untouched
    for rid, data in old_dirs.items():
        assert (out / "runs" / rid / "metrics.json").read_bytes() == data
    assert json.loads((out / "sweep.json").read_text())["code_version"] == "0.1.0+bbbbbbbbbbbb"
    # the same sweep at the old code's version again: reuses exactly the old runs
    monkeypatch.setattr(sweep, "code_version", lambda: "0.1.0+aaaaaaaaaaaa")
    back = Counter()
    sweep.run_sweep(p, out, workers=0, run_fn=back, progress=False)
    assert len(back.calls) == 12 - 4


def test_code_version_hashes_every_source_file(tmp_path: Path) -> None:
    from sgcp_des._version import __version__
    from sgcp_des.experiments import codeversion

    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    h = codeversion.source_hash(pkg)
    (pkg / "sub" / "__pycache__" / "b.cpython-311.pyc").write_bytes(b"junk")
    (pkg / "notes.txt").write_text("not source")
    assert codeversion.source_hash(pkg) == h  # caches and non-sources do not count
    (pkg / "sub" / "b.py").write_text("y = 2  # a comment\n")
    assert codeversion.source_hash(pkg) != h  # any edit is a new version
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    assert codeversion.source_hash(pkg) == h
    (pkg / "sub" / "b.py").rename(pkg / "b.py")
    assert codeversion.source_hash(pkg) != h  # so is a moved file
    v = codeversion.code_version()
    assert v.startswith(__version__ + "+") and len(v.split("+")[1]) == codeversion.SOURCE_DIGITS
    assert v.split("+")[1] == codeversion.source_hash()[:codeversion.SOURCE_DIGITS]


def test_failed_runs_are_recorded_and_retried(tmp_path: Path) -> None:
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    res = sweep.run_sweep(p, out, workers=0, run_fn=Counter(fail_seed=2), progress=False)
    failed = res[res["status"] == "failed"]
    assert len(failed) == 4 and set(failed["seed"]) == {2}
    assert (res.loc[res["seed"] != 2, "status"] == "ok").all()
    rec = json.loads((out / "failures" / f"{failed['run_id'].iloc[0]}.json").read_text())
    assert rec["error"].startswith("RuntimeError: synthetic failure of seed 2")
    assert rec["command"][1:4] == ["-m", "sgcp_des", "run"]
    assert "\n" not in failed["error"].iloc[0]
    retry = Counter()
    res2 = sweep.run_sweep(p, out, workers=0, run_fn=retry, progress=False)
    assert len(retry.calls) == 4 and (res2["status"] == "ok").all()
    assert not list((out / "failures").iterdir())


def _killed_holder(path: Path) -> None:
    """A process takes the lock at ``path`` and is SIGKILLed while holding it."""
    code = ("import sys, time; from sgcp_des.experiments.store import FileLock; "
            "assert FileLock(sys.argv[1]).try_acquire(); print('held', flush=True); "
            "time.sleep(600)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
    finally:
        holder.kill()
        holder.wait()
    assert path.is_file()  # what a killed holder leaves behind


def test_sweep_lock_refuses_a_live_sweep_and_frees_a_dead_ones(tmp_path: Path) -> None:
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    first = Counter(limit=2)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(p, out, workers=0, run_fn=first, progress=False)
    before = {f: (out / f).stat().st_mtime_ns for f in ("sweep.json", "results.parquet")}
    held = store.FileLock(out / ".sweep.lock")
    assert held.try_acquire()
    try:
        with pytest.raises(sweep.SweepError,
                           match=rf"another sweep \(pid {os.getpid()} on .+\) is writing"):
            sweep.run_sweep(p, out, workers=0, run_fn=fake_run, progress=False)
    finally:
        held.release()
    assert before == {f: (out / f).stat().st_mtime_ns for f in before}  # refused, untouched
    _killed_holder(out / ".sweep.lock")
    res = sweep.run_sweep(p, out, workers=0, run_fn=fake_run, progress=False)
    assert (res["status"] == "ok").all() and not (out / ".sweep.lock").exists()


def test_file_lock_excludes_other_open_files_and_survives_unlink_races(tmp_path: Path) -> None:
    path = tmp_path / "x.lock"
    a, b = store.FileLock(path), store.FileLock(path)
    assert a.try_acquire() and not b.try_acquire()
    assert a.holder() == f"pid {os.getpid()} on {socket.gethostname()}"
    stale = os.open(path, os.O_RDWR)  # opened before a's release, like a racing acquirer
    a.release()
    assert not path.exists()
    # flock on the unlinked file succeeds but is not the lock: the check of the inode
    # makes the next acquirer create a fresh file instead
    fcntl.flock(stale, fcntl.LOCK_EX | fcntl.LOCK_NB)
    assert b.try_acquire() and path.is_file()
    os.close(stale)
    assert not store.FileLock(path).try_acquire()
    b.release()


class Gated(Counter):
    """A Counter that checks ``results.parquet`` is current when each run starts and sets
    ``reached`` once ``n`` runs are done."""

    def __init__(self, out: Path, n: int, **kw) -> None:
        super().__init__(**kw)
        self.out = out
        self.n = n
        self.reached = threading.Event()
        self.seen_ok: list[int] = []

    def __call__(self, task: sweep.RunTask, claim: sweep.Claim | None = None) -> None:
        table = pd.read_parquet(self.out / "results.parquet")
        self.seen_ok.append(int((table["status"] == "ok").sum()))
        super().__call__(task, claim)
        if len(self.calls) == self.n:
            self.reached.set()


def test_results_table_is_current_after_every_run(tmp_path: Path) -> None:
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    runner = Gated(out, 12)
    lines: list[str] = []
    sweep.run_sweep(p, out, workers=0, run_fn=runner, progress=False, echo=lines.append)
    assert runner.seen_ok == list(range(12))
    assert lines == ["sweep sweep: 12 runs", f"results: {out / 'results.parquet'}",
                     "12 ok, 0 failed, 0 reused"]


def test_a_claimed_run_waits_for_its_holder_and_a_dead_holder_is_reclaimed(
        tmp_path: Path) -> None:
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    tasks = sweep.expand_tasks(sweep.load_sweep_spec(p), out)
    busy, dead = tasks[0], tasks[1]
    outdir.claim_dir(out, "sweep")  # as an earlier, killed invocation left it
    runs = out / "runs"
    runs.mkdir()
    # a live holder (another sweep's run, say) with its half-written temporary
    held = store.FileLock(store.run_lock_path(busy.out_dir))
    assert held.try_acquire()
    busy_tmp = runs / f".{busy.run_id}.tmp-424242"
    busy_tmp.mkdir()
    # a holder that was killed: its lock file and its temporary are left over
    _killed_holder(store.run_lock_path(dead.out_dir))
    (runs / f".{dead.run_id}.tmp-434343").mkdir()
    runner = Gated(out, 11)
    result: list[pd.DataFrame] = []
    lines: list[str] = []
    th = threading.Thread(target=lambda: result.append(sweep.run_sweep(
        p, out, workers=0, run_fn=runner, progress=False, echo=lines.append)))
    th.start()
    try:
        assert runner.reached.wait(120)
        assert busy.run_id not in runner.calls and dead.run_id in runner.calls
        assert busy_tmp.is_dir()  # the start-up clean-up spared the live holder's files
        assert th.is_alive()  # waiting for the holder, not running the run itself
        fake_run(busy)  # the holder finishes the run ...
    finally:
        held.release()  # ... and lets go
        th.join(120)
    assert not th.is_alive()
    res = result[0]
    assert (res["status"] == "ok").all() and len(runner.calls) == 11
    assert lines[-1] == "11 ok, 0 failed, 1 reused"
    assert sorted(os.listdir(runs)) == sorted(res["run_id"])  # leftovers gone, locks too


def test_final_line_counts_failures_interruptions_and_reuse(tmp_path: Path) -> None:
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    lines: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(p, out, workers=0, run_fn=Counter(limit=3), progress=False,
                        echo=lines.append)
    assert lines[0] == "sweep sweep: 12 runs"
    assert lines[-1] == "3 ok, 0 failed, 0 reused, 9 not run"
    lines.clear()
    res = sweep.run_sweep(p, out, workers=2, run_fn=Counter(fail_seed=2), progress=False,
                          echo=lines.append)
    assert lines[0] == "resuming: 3 of 12 done"
    n_failed = int((res["status"] == "failed").sum())
    assert n_failed == 3 == int((res["seed"] == 2).sum()) - 1  # one seed-2 run was done
    assert lines[-1] == "6 ok, 3 failed, 3 reused"


# --------------------------------------------------------------------------- Dask


def test_local_parallel_sweep(tmp_path: Path) -> None:
    """``workers=N`` locally: N runs at a time, driven by threads of the sweep process (no
    Dask scheduler, hence no port); nothing of it is left when the sweep returns."""
    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    res = sweep.run_sweep(p, out, workers=2, run_fn=fake_run, progress=False)
    assert len(res) == 12 and (res["status"] == "ok").all()
    assert len(list(store.iter_run_dirs(out))) == 12
    assert multiprocessing.active_children() == []
    assert not [t for t in threading.enumerate() if t.name.startswith("sweep-run")]
    assert sorted(os.listdir(out)) == [outdir.MARKER, "results.parquet", "runs", "sweep.json"]


def test_local_workers_share_the_cores(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With N local workers each run gets ``cores // N`` numba threads (at least 1), passed as
    ``NUMBA_NUM_THREADS`` unless the caller set it; serial runs keep numba's default."""
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    seen: dict[int, list[int | None]] = {}
    for workers in (0, 2, 3, 16):
        got: list[int | None] = []

        def record(task: sweep.RunTask, claim: sweep.Claim | None = None,
                   got: list[int | None] = got) -> None:
            got.append(task.threads)
            fake_run(task)

        sweep.run_sweep(write_sweep(tmp_path, GRID), tmp_path / f"out{workers}",
                        workers=workers, run_fn=record, progress=False)
        seen[workers] = got
    assert all(len(v) == 12 for v in seen.values())
    assert set(seen[0]) == {None}
    assert set(seen[2]) == {4} and set(seen[3]) == {2}
    assert set(seen[16]) == {1}  # 12 runs: 12 workers, 8 // 12 -> at least one thread
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    env = sweep.child_env(4)
    assert env is not None and env["NUMBA_NUM_THREADS"] == "4"
    assert {k: v for k, v in env.items() if k != "NUMBA_NUM_THREADS"} == dict(os.environ)
    assert sweep.child_env(None) is None
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    assert sweep.child_env(4) is None  # the caller's own setting wins


def test_dask_runs_share_each_hosts_cores() -> None:
    """On a cluster each run gets its host's cores over the runs the host's workers execute
    at once: the threads of every worker on the host, summed per host."""
    pytest.importorskip("distributed")
    workers = {"tcp://10.0.0.1:4001": {"nthreads": 2}, "tcp://10.0.0.1:4002": {"nthreads": 2},
               "tcp://10.0.0.2:4001": {"nthreads": 1}, "tls://10.0.0.3:5000": {}}
    assert sweep.host_slots(workers) == {"10.0.0.1": 4, "10.0.0.2": 1, "10.0.0.3": 1}
    assert sweep.host_slots({}) == {}
    assert [sweep.threads_per_run(8, n) for n in (1, 3, 4, 8, 16)] == [8, 2, 2, 1, 1]
    assert sweep.threads_per_run(1, 0) == 1


def _record_threads(task: sweep.RunTask, claim: sweep.Claim | None = None) -> None:
    fake_run(task)
    (Path(task.out_dir) / "threads.json").write_text(json.dumps(task.threads))


def test_existing_scheduler_finishes_a_partial_sweep(tmp_path: Path) -> None:
    """``--scheduler ADDRESS``: an existing cluster (here a loopback LocalCluster) runs what
    a serial, interrupted invocation left."""
    distributed = pytest.importorskip("distributed")
    import cloudpickle

    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    first = Counter(limit=7)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(p, out, workers=0, run_fn=first, progress=False)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        # the scheduler's HTTP server binds even without a dashboard: keep it on loopback
        with distributed.LocalCluster(
                n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                host="127.0.0.1", scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}
                ) as cluster:
            res = sweep.run_sweep(p, out, scheduler=cluster.scheduler_address,
                                  run_fn=_record_threads, progress=False)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert (res["status"] == "ok").all() and len(res) == 12
    pids = {rid: store.RunDir(out / "runs" / rid).info["pid"] for rid in res["run_id"]}
    here = {rid for rid, pid in pids.items() if pid == os.getpid()}
    assert here == set(first.calls)  # the cluster's worker did the other 5, and only them
    assert len({pid for rid, pid in pids.items() if rid not in here}) == 1
    # its one worker of one thread runs one run at a time: each gets every core of the host
    threads = {json.loads((out / "runs" / rid / "threads.json").read_text())
               for rid in pids if rid not in here}
    assert threads == {os.cpu_count() or 1}


# --------------------------------------------------------------------------- real CLI


def _cli_ready() -> bool:
    return ((REPO / "sgcp_des" / "cli.py").is_file()
            and (REPO / "sgcp_des" / "experiments" / "runner.py").is_file()
            and (REPO / "scenarios" / "highway.toml").is_file())


@pytest.mark.slow
@pytest.mark.skipif(not _cli_ready(), reason="sgcp_des.cli / runner / highway.toml absent")
def test_real_smoke_sweep_and_report(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from analysis.report import report
    from sgcp_des.cli import main

    out = tmp_path / "smoke"
    smoke = REPO / "scenarios" / "sweeps" / "smoke.toml"
    # the CLI entry, serial (each run still a fresh `python -m sgcp_des run` subprocess)
    assert main(["sweep", str(smoke), "--out", str(out), "--workers", "0"]) == 0
    res = pd.read_parquet(out / "results.parquet")
    assert len(res) == 4
    assert (res["status"] == "ok").all(), res.loc[res["status"] != "ok", "error"].tolist()
    assert set(res["traffic.beacon_bytes"]) == {190, 300}
    # overhead grows with the packet size (same vehicles, same beacon rate)
    by = res.groupby("traffic.beacon_bytes")["overhead_mbps.total"].mean()
    assert by[300] > by[190]
    for rd in store.iter_run_dirs(out):
        info = store.RunDir(rd).info
        assert info["scenario"]["mobility"]["road_length_m"] == 300.0
        # the runner's resolved scenario hashes to the directory's name
        assert store.content_hash(info["scenario"], info["method"], info["seed"],
                                  info["code_version"]) == rd.name
    # resume: nothing is rerun
    again = Counter()
    sweep.run_sweep(smoke, out, workers=0, run_fn=again, progress=False)
    assert again.calls == []
    with pytest.warns(UserWarning, match="beacons: 2 seeds"):  # smoke.toml has 2 seeds
        text = report([out], out=tmp_path / "rep")
    assert "Sweep smoke" in text and "vs traffic.beacon_bytes" in text
    assert (tmp_path / "rep" / "prr_vs_distance.png").is_file()
    assert (tmp_path / "rep" / "vs_traffic_beacon_bytes.png").is_file()
    capsys.readouterr()
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "nope" in capsys.readouterr().err


def test_sweep_out_refuses_what_is_not_its_own(tmp_path: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    from sgcp_des.cli import main

    p = write_sweep(tmp_path, GRID)
    foreign = tmp_path / "thesis"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("x")
    plain = tmp_path / "notes.txt"
    plain.write_text("y")
    link = tmp_path / "link"
    link.symlink_to(foreign)
    run_dir = tmp_path / "a_run"  # the tool's, but a run directory, not a sweep directory
    fake_run(sweep.expand_tasks(sweep.load_sweep_spec(p), tmp_path / "x")[0])
    os.replace(next((tmp_path / "x" / "runs").iterdir()), run_dir)
    for target in (foreign, plain, link, run_dir):
        before = sorted(os.listdir(target)) if target.is_dir() else target.read_text()
        capsys.readouterr()
        assert main(["sweep", str(p), "--out", str(target), "--workers", "0"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"sgcp-des: error: --out {target}: ") and err.count("\n") == 1
        after = sorted(os.listdir(target)) if target.is_dir() else target.read_text()
        assert after == before
    assert main(["sweep", str(p), "--out", "", "--workers", "0"]) == 2
    assert "--out: empty path" in capsys.readouterr().err


@pytest.mark.parametrize("address", ["foo bar", "xyz://a:1", "tcp://host", ""])
def test_bad_scheduler_address_is_one_line_and_leaves_nothing(
        tmp_path: Path, address: str, capsys: pytest.CaptureFixture) -> None:
    from sgcp_des.cli import main

    p = write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sgcp-des: error: --scheduler: ") and err.count("\n") == 1
    assert not out.exists()


def test_failed_real_run_gives_exit_status_1(tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    """A real ``sgcp-des run`` child killed by the sweep's ``timeout_s``: recorded failed,
    its process group gone, the final line counts it and the exit status is 1."""
    from sgcp_des.cli import main

    p = tmp_path / "slow.toml"
    p.write_text(f'[sweep]\nscenario = "{REPO / "scenarios" / "highway.toml"}"\n'
                 'methods = ["beacons"]\nseeds = [1, 2]\nduration_s = 30.0\n'
                 'timeout_s = 0.05\n')
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--workers", "2"]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "sweep slow: 2 runs" and lines[-1] == "0 ok, 2 failed, 0 reused"
    res = pd.read_parquet(out / "results.parquet")
    assert (res["status"] == "failed").all()
    assert res["error"].str.contains("timeout after 0.05 s").all()
    assert sorted(p.name for p in (out / "failures").iterdir()) == sorted(
        f"{rid}.json" for rid in res["run_id"])
    assert os.listdir(out / "runs") == []
