"""The numba cache directory keyed on the package's sources (sgcp_des/_jitcache.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import sgcp_des
from sgcp_des import _jitcache as jc

PKG = Path(sgcp_des.__file__).resolve().parent


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


def test_same_sources_same_hash_and_any_change_another(tmp_path: Path) -> None:
    files = {"a.py": "X = 1\n", "radio/k.py": "def f():\n    return 2\n"}
    a = _tree(tmp_path / "a", files)
    b = _tree(tmp_path / "b", files)   # another checkout with the same sources
    h = jc.source_hash(a)
    assert len(h) == 16 and int(h, 16) >= 0
    assert jc.source_hash(b) == h
    # bytecode caches and non-Python files do not count
    _tree(b, {"radio/__pycache__/k.cpython-311.pyc": "junk", "radio/notes.txt": "x"})
    assert jc.source_hash(b) == h
    # a callee in another module changed: a new directory (the case numba misses)
    _tree(b, {"radio/k.py": "def f():\n    return 3\n"})
    assert jc.source_hash(b) != h
    # a new module, a renamed one
    c = _tree(tmp_path / "c", {**files, "new.py": ""})
    assert jc.source_hash(c) != h
    d = _tree(tmp_path / "d", {"a.py": "X = 1\n", "radio/k2.py": files["radio/k.py"]})
    assert jc.source_hash(d) != h


def test_the_package_hash_is_the_configured_directory() -> None:
    if jc._jit_disabled():
        assert jc.configure() is None
        return
    path = Path(os.environ["NUMBA_CACHE_DIR"])
    assert path.name == jc.source_hash(PKG)
    assert path.parent == Path(os.environ[jc.ROOT_ENV])
    assert (path / jc.STAMP).exists()


def test_root_user_dir_checkout_installed_and_inherited(tmp_path: Path) -> None:
    checkout = _tree(tmp_path / "co", {"pyproject.toml": '[project]\nname = "sgcp-des"\n',
                                        "pkg/a.py": ""})
    installed = _tree(tmp_path / "site", {"pkg/a.py": ""})
    # another project that vendors the package is not our checkout: the user's cache
    other = _tree(tmp_path / "vendor", {"pyproject.toml": '[project]\nname = "theirs"\n',
                                         "pkg/a.py": ""})
    assert jc.cache_root({}, checkout / "pkg") == checkout / ".cache" / "numba"
    assert (jc.cache_root({"XDG_CACHE_HOME": str(tmp_path / "xdg")}, other / "pkg")
            == tmp_path / "xdg" / "sgcp-des" / "numba")
    assert (jc.cache_root({"XDG_CACHE_HOME": str(tmp_path / "xdg")}, installed / "pkg")
            == tmp_path / "xdg" / "sgcp-des" / "numba")
    user = str(tmp_path / "mine")
    assert jc.cache_root({"NUMBA_CACHE_DIR": user}, checkout / "pkg") == Path(user) / "sgcp-des"
    # a child process inherits our NUMBA_CACHE_DIR: its version goes beside ours, not inside
    root = tmp_path / "mine" / "sgcp-des"
    env = {"NUMBA_CACHE_DIR": str(root / "0123456789abcdef"), jc.ROOT_ENV: str(root)}
    assert jc.cache_root(env, checkout / "pkg") == root
    # ... unless the user has pointed NUMBA_CACHE_DIR elsewhere since
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "other")
    assert jc.cache_root(env, checkout / "pkg") == tmp_path / "other" / "sgcp-des"


def _version_dir(root: Path, name: str, age_s: float, now: float) -> Path:
    p = root / name
    p.mkdir(parents=True)
    (p / jc.STAMP).touch()
    (p / "k.nbi").write_text("x")
    os.utime(p / jc.STAMP, (now - age_s, now - age_s))
    return p


def test_prune_keeps_current_recent_and_foreign(tmp_path: Path) -> None:
    now = time.time()
    day = jc.MIN_IDLE_S
    current = _version_dir(tmp_path, "f" * 16, 10 * day, now)        # old stamp, but current
    fresh = [_version_dir(tmp_path, f"{i:016x}", 2 * day + i, now) for i in range(jc.KEEP_RECENT)]
    busy = _version_dir(tmp_path, "a" * 16, 0.5 * day, now)          # used within a day
    old = [_version_dir(tmp_path, f"{i:016x}", 20 * day + i, now) for i in range(10, 13)]
    foreign = tmp_path / "not-a-version"
    foreign.mkdir()
    (foreign / "user.txt").write_text("keep")
    removed = jc.prune(tmp_path, current.name, now)
    # the 4 most recent others are busy + fresh[:3]; fresh[3] is 5th and idle for 2 days
    assert sorted(removed) == sorted([*old, fresh[-1]])
    assert all(not p.exists() for p in removed)
    assert all(p.exists() for p in [current, busy, *fresh[:-1]])
    assert (foreign / "user.txt").read_text() == "keep"
    assert jc.prune(tmp_path / "missing", "x") == []


def test_prune_removes_beyond_keep_recent_only_when_idle(tmp_path: Path) -> None:
    now = time.time()
    dirs = [_version_dir(tmp_path, f"{i:016x}", (i + 1) * 3600.0, now) for i in range(8)]
    assert jc.prune(tmp_path, "f" * 16, now) == []      # all used within a day
    removed = jc.prune(tmp_path, "f" * 16, now + jc.MIN_IDLE_S)
    assert sorted(removed) == sorted(dirs[jc.KEEP_RECENT:])


_CHILD = r"""
import json, os
import numpy as np
from sgcp_des.perception.box_kernels import _sum24
import numba
total = float(_sum24(np.arange(24.0)))
print("RESULT " + json.dumps({"env": os.environ.get("NUMBA_CACHE_DIR"), "total": total,
                              "config": numba.config.CACHE_DIR}))
"""


def _run_child(env: dict[str, str]) -> dict[str, object]:
    proc = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                          text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    out: dict[str, object] = json.loads(line[len("RESULT "):])
    return out


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", jc.ROOT_ENV, "NUMBA_DISABLE_JIT")}
    env.update(extra)
    return env


def test_a_compiled_kernel_is_cached_in_the_versioned_directory(tmp_path: Path) -> None:
    """A child process with the user's own NUMBA_CACHE_DIR: the kernel's index and data land
    in <it>/sgcp-des/<hash>, a second process loads them (no new files), and the user's
    other files there are untouched."""
    user = tmp_path / "numba-cache"
    user.mkdir()
    (user / "other-project.txt").write_text("mine")
    out = _run_child(_clean_env(NUMBA_CACHE_DIR=str(user)))
    expect = user / "sgcp-des" / jc.source_hash(PKG)
    assert out["env"] == out["config"] == str(expect)
    assert out["total"] == float(sum(range(24)))
    nbi = sorted(expect.rglob("box_kernels._sum24-*.nbi"))
    nbc = sorted(expect.rglob("box_kernels._sum24-*.nbc"))
    assert len(nbi) == 1 and len(nbc) >= 1
    before = {p: p.stat().st_mtime_ns for p in expect.rglob("*.nb?")}
    out2 = _run_child(_clean_env(NUMBA_CACHE_DIR=str(user)))
    assert out2["env"] == str(expect)
    assert {p: p.stat().st_mtime_ns for p in expect.rglob("*.nb?")} == before
    assert (user / "other-project.txt").read_text() == "mine"


def test_numba_imported_first_still_gets_the_versioned_directory(tmp_path: Path) -> None:
    code = ("import numba, os, json; import sgcp_des; "
            "print('RESULT ' + json.dumps({'config': numba.config.CACHE_DIR, "
            "'env': os.environ['NUMBA_CACHE_DIR'], 'total': 0.0}))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=_clean_env(NUMBA_CACHE_DIR=str(tmp_path)), timeout=300,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.split("RESULT ", 1)[1])
    assert out["config"] == out["env"] == str(tmp_path / "sgcp-des" / jc.source_hash(PKG))


def test_disable_jit_changes_nothing(tmp_path: Path) -> None:
    """NUMBA_DISABLE_JIT=1: the kernels run as Python, no cache directory is made and the
    environment is left as it was."""
    out = _run_child(_clean_env(NUMBA_DISABLE_JIT="1", XDG_CACHE_HOME=str(tmp_path)))
    assert out["env"] is None
    assert out["total"] == float(sum(range(24)))
    assert not (tmp_path / "sgcp-des").exists()


def test_editor_lock_files_and_vanished_files_do_not_break_the_hash(tmp_path: Path) -> None:
    files = {"a.py": "X = 1\n", "radio/k.py": "Y = 2\n"}
    tree = _tree(tmp_path / "t", files)
    h = jc.source_hash(tree)
    # Emacs' lock file: a dangling symlink whose name ends in .py
    os.symlink("user@host.1234:1700000000", tree / ".#a.py")
    (tree / ".hidden.py").write_text("Z = 3\n")
    assert jc.source_hash(tree) == h


def test_prune_survives_a_directory_removed_by_another_process(tmp_path: Path,
                                                             monkeypatch) -> None:
    root = tmp_path / "root"
    root.mkdir()

    class Vanished:  # a version directory listed by the scan, removed before its stat
        def __init__(self, name: str) -> None:
            self.name, self.path = name, str(root / name)

        def is_dir(self, follow_symlinks: bool = True) -> bool:
            return True

        def stat(self, follow_symlinks: bool = True):
            raise FileNotFoundError(self.path)

    monkeypatch.setattr(os, "scandir", lambda path: iter([Vanished(f"{k:016x}")
                                                          for k in range(6)]))
    assert jc.prune(root, "f" * 16, now=1e12) == []


def test_configure_never_raises(monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("no home directory")

    monkeypatch.setattr(jc, "source_hash", broken)
    assert jc.configure() is None or jc._jit_disabled()


def _try_lock(path: Path) -> bool:
    """Whether an exclusive flock on ``path`` can be taken now (from another open file, so it
    conflicts with a holder in this process as it would with another process)."""
    import fcntl

    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


def test_compile_lock_is_exclusive_while_held_and_released_after(tmp_path: Path) -> None:
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    lock = tmp_path / jc.LOCK
    with jc.compile_lock(env):
        assert lock.exists()
        assert not _try_lock(lock)
    assert _try_lock(lock)
    # released when the body raises too
    try:
        with jc.compile_lock(env):
            raise RuntimeError("a failed setup")
    except RuntimeError:
        pass
    assert _try_lock(lock)


def test_compile_lock_is_a_no_op_where_it_cannot_or_need_not_lock(tmp_path: Path) -> None:
    with jc.compile_lock({"NUMBA_CACHE_DIR": str(tmp_path), "NUMBA_DISABLE_JIT": "1"}):
        pass
    with jc.compile_lock({}):
        pass
    with jc.compile_lock({"NUMBA_CACHE_DIR": str(tmp_path / "missing" / "dir")}):
        pass
    assert not (tmp_path / jc.LOCK).exists()
    assert not (tmp_path / "missing").exists()


def test_a_run_loads_its_kernels_under_the_lock(monkeypatch) -> None:
    """The radio's and the method's kernels are loaded (or compiled) while the run holds
    the cache's lock, so two runs started together never compile into one cache at once."""
    if jc._jit_disabled() or not os.environ.get("NUMBA_CACHE_DIR"):
        import pytest

        pytest.skip("no kernel cache in this configuration")
    from sgcp_des import api
    from sgcp_des.perception import warm as perception_warm
    from sgcp_des.radio import physics
    from sgcp_des.sim import Simulation

    lock = Path(os.environ["NUMBA_CACHE_DIR"]) / jc.LOCK
    held: list[tuple[str, bool]] = []

    def spy(name: str, fn):
        def wrapped(*args, **kwargs):
            held.append((name, not _try_lock(lock)))
            return fn(*args, **kwargs)
        return wrapped

    monkeypatch.setattr(physics, "warm_up", spy("physics", physics.warm_up))
    monkeypatch.setattr(perception_warm, "warm_up", spy("perception", perception_warm.warm_up))
    sim = Simulation(api.tiny_scene([[0.0, 0.0], [30.0, 0.0]], method="sgcp"))
    try:
        assert {name for name, _ in held} == {"physics", "perception"}
        assert all(h for _, h in held), held
        assert _try_lock(lock)  # released once the run is built
    finally:
        sim.close()
