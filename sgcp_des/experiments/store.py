"""Run storage: content hashes, atomic writes, run-directory discovery and loading.

A *run directory* is what one ``sgcp-des run`` writes (the README's "Outputs" section lists
every file and column with its unit): ``run.json``, ``metrics.json``, the parquet tables
enabled by the trace level and, for SUMO runs whose configuration names outputs, SUMO's own
files under ``sumo/``. The runner writes it under
a temporary name and renames it when complete, so a directory holding ``metrics.json`` is a
finished run. A *sweep directory* holds ``sweep.json``, ``results.parquet`` and the runs under
``runs/<run id>/``, where the run id is a content hash of (resolved scenario, method, seed,
code version).

Claims: whoever executes run ``<id>`` holds an exclusive ``flock`` on ``runs/.<id>.lock``
(:class:`FileLock`), and a sweep holds one on ``.sweep.lock``. The kernel releases an ``flock``
when the last descriptor of its open file is closed, so the lock of a killed holder is free at
once, with no pid guessing, also across hosts on a shared file system whose client maps
``flock`` to network locks (Linux NFS does).

This module is the only part of the experiments layer the analysis scripts import: it reads
JSON and parquet, never the simulator's internals.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import shutil
import socket
import time
import uuid
from collections.abc import Iterator, Mapping
from functools import cached_property
from pathlib import Path
from typing import Any

import pandas as pd

#: files that make a directory a run directory / a sweep directory
RUN_MARKER = "metrics.json"
SWEEP_MARKERS = ("sweep.json", "results.parquet")
#: the run tables (each may be absent, by trace level; README "Outputs")
RUN_TABLES = ("transmissions", "receptions", "messages", "clusters", "detections",
              "ground_truth", "vehicles")
#: scenario keys that do not change a run's results and are left out of its content hash:
#: ``base_dir`` (where the file lives) and ``sim.progress`` (a progress bar on the console)
HASH_EXCLUDE = ("base_dir", "sim.progress")
#: hex digits of the SHA-256 kept in a run id (80 bits: collisions are not a concern for
#: sweeps of any practical size)
RUN_ID_DIGITS = 20


# --------------------------------------------------------------------------- hashing


def _canonical(obj: Any) -> Any:
    """JSON-able canonical form: dict keys sorted later by json.dumps, tuples as lists, floats
    that are whole numbers kept as floats (the scenario loader already coerced every field to
    its declared type, so ``4`` and ``4.0`` cannot both appear for one field)."""
    if isinstance(obj, Mapping):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_canonical(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    return obj


def hashable_scenario(scenario: Mapping[str, Any]) -> dict[str, Any]:
    """The resolved scenario dict without the keys in :data:`HASH_EXCLUDE`."""
    out = json.loads(json.dumps(_canonical(scenario)))
    for key in HASH_EXCLUDE:
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            node = node.get(p, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node.pop(parts[-1], None)
    return out


def content_hash(scenario: Mapping[str, Any], method: str, seed: int,
                 code_version: str | None = None) -> str:
    """Run id: SHA-256 (first :data:`RUN_ID_DIGITS` hex digits) of the canonical JSON of the
    resolved scenario (``scenario_to_dict`` output, :data:`HASH_EXCLUDE` removed), the method,
    the seed and, when given, the code version
    (:func:`sgcp_des.experiments.codeversion.code_version`; sweeps always give it). Stable
    across processes and Python versions (no ``hash()``)."""
    payload: dict[str, Any] = {"scenario": hashable_scenario(scenario), "method": str(method),
                               "seed": int(seed)}
    if code_version is not None:
        payload["code"] = str(code_version)
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()[:RUN_ID_DIGITS]


def is_run_id(name: str) -> bool:
    """Whether ``name`` has the shape of a run id."""
    return len(name) == RUN_ID_DIGITS and all(c in "0123456789abcdef" for c in name)


# --------------------------------------------------------------------------- atomic writes


def _tmp_sibling(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary sibling and :func:`os.replace`: readers see
    either the old file or the complete new one, never a partial write."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_sibling(path)
    try:
        with tmp.open("wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically (non-finite floats as strings)."""
    return atomic_write_text(path, json.dumps(_canonical(obj), indent=2, sort_keys=False) + "\n")


def atomic_write_parquet(path: str | Path, df: pd.DataFrame) -> Path:
    """Write ``df`` as parquet (no index), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_sibling(path)
    try:
        df.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


# --------------------------------------------------------------------------- metrics


def flatten(obj: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten a nested dict with ``.``-joined keys (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``).
    Lists of scalars are kept as they are; numbers stay numbers."""
    out: dict[str, Any] = {}
    for key, value in obj.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def nested_get(obj: Mapping[str, Any], dotted: str, default: Any = None) -> Any:
    """``obj["a"]["b"]`` for ``"a.b"``; ``default`` when a level is missing."""
    node: Any = obj
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return default
        node = node[part]
    return node


def read_json(path: str | Path) -> dict[str, Any]:
    """Read a JSON object; errors are one-line ValueErrors naming the file."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: invalid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{p}: expected a JSON object")
    return data


# --------------------------------------------------------------------------- run directories


def is_run_dir(path: str | Path) -> bool:
    """A finished run directory (``metrics.json`` present)."""
    p = Path(path)
    return p.is_dir() and (p / RUN_MARKER).is_file()


def is_sweep_dir(path: str | Path) -> bool:
    """A sweep directory (``sweep.json``/``results.parquet``, or a ``runs/`` folder)."""
    p = Path(path)
    if not p.is_dir():
        return False
    return any((p / m).is_file() for m in SWEEP_MARKERS) or (p / "runs").is_dir()


class RunDir:
    """Read access to one run directory. Tables are loaded on demand; a missing table is
    ``None`` (the trace level may have switched it off)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise ValueError(f"{self.path}: no such run directory")
        if not (self.path / RUN_MARKER).is_file():
            raise ValueError(f"{self.path}: not a run directory (no {RUN_MARKER})")

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    @property
    def run_id(self) -> str:
        """The folder name (the content hash inside a sweep)."""
        return self.path.name

    @cached_property
    def info(self) -> dict[str, Any]:
        """``run.json`` (empty dict when absent)."""
        p = self.path / "run.json"
        return read_json(p) if p.is_file() else {}

    @cached_property
    def metrics(self) -> dict[str, Any]:
        """``metrics.json`` as written (nested)."""
        return read_json(self.path / RUN_MARKER)

    @cached_property
    def flat_metrics(self) -> dict[str, Any]:
        """``metrics.json`` flattened with ``.`` keys."""
        return flatten(self.metrics)

    @property
    def method(self) -> str:
        """The cooperation method (run.json, else the scenario's sim.method)."""
        m = self.info.get("method") or nested_get(self.scenario, "sim.method")
        return str(m) if m is not None else "?"

    @property
    def seed(self) -> int | None:
        """The run seed (run.json, else the scenario's sim.seed)."""
        s = self.info.get("seed", nested_get(self.scenario, "sim.seed"))
        return int(s) if s is not None else None

    @property
    def scenario(self) -> dict[str, Any]:
        """The resolved scenario dict of run.json (empty when absent)."""
        sc = self.info.get("scenario", {})
        return sc if isinstance(sc, dict) else {}

    @property
    def sim_s(self) -> float | None:
        """Simulated seconds of the run (run.json ``sim_s``, else the scenario duration)."""
        v = self.info.get("sim_s", nested_get(self.scenario, "sim.duration_s"))
        return float(v) if v is not None else None

    def has_table(self, name: str) -> bool:
        """Whether ``<name>.parquet`` exists."""
        return (self.path / f"{name}.parquet").is_file()

    def table(self, name: str, columns: list[str] | None = None) -> pd.DataFrame | None:
        """``<name>.parquet`` as a DataFrame (only ``columns`` if given), or None if absent."""
        p = self.path / f"{name}.parquet"
        if not p.is_file():
            return None
        return pd.read_parquet(p, columns=columns)


# --------------------------------------------------------------------------- locks


class FileLock:
    """An exclusive ``flock`` on ``path``, created if needed, holding ``"<pid> <host>"``.

    The lock belongs to the open file description: a child given :attr:`fd` (``pass_fds``)
    keeps it held after this process dies. :meth:`release` unlinks the file while still
    holding the lock; an acquirer therefore checks that the file it locked is still the one
    at ``path`` (else it locked an unlinked leftover) and retries.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.fd: int | None = None

    def __repr__(self) -> str:
        return f"FileLock({str(self.path)!r}, held={self.fd is not None})"

    def try_acquire(self) -> bool:
        """Take the lock if it is free; False if another open file holds it."""
        if self.fd is not None:
            raise RuntimeError(f"{self.path}: already held by this FileLock")
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                return False
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the previous holder unlinked it between our open and flock
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
            self.fd = fd
            return True

    def acquire(self, poll_s: float = 0.5) -> None:
        """Wait until the lock is free, then take it (polling, so a signal interrupts it)."""
        while not self.try_acquire():
            time.sleep(poll_s)

    def release(self) -> None:
        """Unlink the file and drop the lock (no-op when not held)."""
        if self.fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self.fd)
        self.fd = None

    def holder(self) -> str:
        """``"pid <pid> on <host>"`` as written by the current holder ('' if unreadable)."""
        try:
            pid, host = self.path.read_text(encoding="utf-8").split()[:2]
        except (OSError, ValueError, UnicodeDecodeError):
            return ""
        return f"pid {pid} on {host}"

    def __enter__(self) -> FileLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def run_lock_path(run_dir: str | Path) -> Path:
    """The claim file of a run directory ``runs/<id>``: ``runs/.<id>.lock``."""
    p = Path(run_dir)
    return p.parent / f".{p.name}.lock"


def _owner(name: str) -> str | None:
    """The run id an entry of ``runs/`` belongs to: ``<id>``, ``.<id>.lock`` and the
    runner's temporaries ``.<id>.tmp-<pid>`` / ``.<id>.old-<pid>``; None for anything else."""
    head = name[1:].split(".", 1)[0] if name.startswith(".") else name
    return head if is_run_id(head) else None


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


def remove_leftovers(run_dir: str | Path) -> list[Path]:
    """Remove what killed attempts of run ``runs/<id>`` left: its temporaries and an
    unfinished ``runs/<id>``. The caller holds the run's lock. Returns what was removed."""
    run_dir = Path(run_dir)
    removed = []
    for p in run_dir.parent.glob(f".{run_dir.name}.*"):
        if p.name != run_lock_path(run_dir).name:
            _remove(p)
            removed.append(p)
    if (run_dir.exists() or run_dir.is_symlink()) and not is_run_dir(run_dir):
        _remove(run_dir)
        removed.append(run_dir)
    return removed


def cluster_sizes(clusters: pd.DataFrame) -> pd.Series:
    """Cluster sizes, the one definition behind ``metrics.json`` ``cluster.size_mean``.

    A cluster is a leader with at least one member in one cycle (a CAV of role ``single`` is
    not a cluster); its size counts the leader and the CAVs of role ``member`` that name it as
    their ``leader`` in that cycle. Returns the sizes (CAVs) indexed by (cycle, leader)."""
    lead = clusters.loc[clusters["role"] == "leader", ["cycle", "vehicle"]]
    members = clusters[clusters["role"] == "member"].groupby(["cycle", "leader"],
                                                             observed=True).size()
    idx = pd.MultiIndex.from_frame(lead.rename(columns={"vehicle": "leader"}))
    return (1 + members.reindex(idx, fill_value=0)).rename("size")


def iter_run_dirs(root: str | Path) -> Iterator[Path]:
    """Finished run directories under a sweep directory's ``runs/`` (sorted by name)."""
    runs = Path(root) / "runs"
    if not runs.is_dir():
        return
    for p in sorted(runs.iterdir()):
        if not p.name.startswith(".") and is_run_dir(p):
            yield p


def clean_stale(runs_dir: str | Path) -> list[Path]:
    """Remove everything in ``runs_dir`` that is not a finished run named by its run id:
    temporaries of killed runs (even one that already holds its metrics), unfinished run
    directories, free lock files and stray files. What belongs to a run whose lock is held
    (a run still executing somewhere) is left alone. Returns what was removed."""
    removed: list[Path] = []
    runs = Path(runs_dir)
    if not runs.is_dir():
        return removed
    groups: dict[str | None, list[Path]] = {}
    for p in sorted(runs.iterdir()):
        groups.setdefault(_owner(p.name), []).append(p)
    for rid, entries in groups.items():
        if rid is None:
            for p in entries:
                _remove(p)
                removed.append(p)
            continue
        lock = FileLock(run_lock_path(runs / rid))
        if not lock.try_acquire():
            continue
        try:
            removed += remove_leftovers(runs / rid)
        finally:
            lock.release()  # also removes the (free) lock file
    return removed
