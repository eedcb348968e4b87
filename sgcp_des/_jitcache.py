"""Where numba caches the compiled kernels: a directory keyed on a hash of the package's
sources, chosen before any kernel module is imported.

numba's ``cache=True`` checks a cached kernel against its own source file only. A kernel that
calls a compiled function of another module (or reads a module-level constant) has that
function's machine code inside its own; when only the other module changes, numba loads the
stale caller (seen: a segfault after such an edit). Keying the whole cache on a hash of every
``.py`` file of the package makes any source change start from an empty cache; identical
sources find their kernels again.

The directory, in this order:

* ``$NUMBA_CACHE_DIR/sgcp-des/<hash>`` when the user set ``NUMBA_CACHE_DIR``;
* ``<checkout>/.cache/numba/<hash>`` when the package runs from a source checkout (git-ignored,
  ``make clean`` removes it);
* ``$XDG_CACHE_HOME/sgcp-des/numba/<hash>`` (default ``~/.cache/...``) for an installed package,
  or when the checkout's directory cannot be written;
* ``<tempdir>/sgcp-des-numba-<uid>/<hash>`` when neither can: private to the user (0o700,
  refused when another user owns it or can write it, since numba unpickles its cache files).

Whatever goes wrong here (an unreadable source, no home directory, a race with another process
pruning), ``import sgcp_des`` goes on and numba keeps its own default directory.

Limitation: the hash is taken at ``import sgcp_des``, the kernel modules are imported at the
first run. A kernel source edited in between is compiled under the hash of the sources before
the edit (a later process with those sources restored would load it): restart the process
after editing kernel sources.

``NUMBA_CACHE_DIR`` is set in the environment (child processes, e.g. the dask workers of a
sweep, inherit it) and, when numba is already imported, in ``numba.config`` too. With
``NUMBA_DISABLE_JIT=1`` nothing is compiled and nothing is changed.

Several processes: numba's cache is not safe for two processes compiling the same function at
the same time (numba issues #4807 and #10128: each process numbers the overloads it compiles
from its own counter, so one process's index can name another's machine code; seen here as a
segmentation fault in every later run). :func:`compile_lock` is an exclusive lock on the
version directory that a run holds while its components load or compile their kernels, so the
runs of a sweep started together take turns: the first compiles, the others load.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import sys
import time
from collections.abc import Iterator
from pathlib import Path

#: environment variable recording the root the versioned directory was put in, so a child
#: process (which inherits our NUMBA_CACHE_DIR) puts its own version beside it, not inside it
ROOT_ENV = "SGCP_DES_NUMBA_CACHE_ROOT"
#: a file in each version directory whose mtime is the last import that used it
STAMP = "last-used"
#: the file in each version directory that :func:`compile_lock` locks
LOCK = "compile.lock"
#: version directories kept whatever their age (the most recently used ones)
KEEP_RECENT = 4
#: a version directory used within this time is never removed: a process may still run it (its
#: stamp is touched at import only, so a long sweep or notebook must not look idle) [s]
MIN_IDLE_S = 30 * 86_400.0

_PKG_DIR = Path(__file__).resolve().parent
_VERSION_DIR = re.compile(r"^[0-9a-f]{16}$")


def _jit_disabled(environ: dict[str, str] | os._Environ[str] = os.environ) -> bool:
    flag = environ.get("NUMBA_DISABLE_JIT", "").strip()
    return flag not in ("", "0")


def source_digest(pkg_dir: Path = _PKG_DIR) -> str:
    """SHA-256 (hex) over the relative path and bytes of every ``.py`` file under
    ``pkg_dir`` (``__pycache__`` skipped), in sorted path order (component by component, as
    ``sorted()`` of the paths orders them). Also the code version of runs
    (:mod:`sgcp_des.experiments.codeversion`). About 3 ms for the package's ~1 MB."""
    files: list[tuple[tuple[str, ...], str]] = []
    for dirpath, dirnames, filenames in os.walk(pkg_dir):
        dirnames[:] = [d for d in dirnames if d != "__pycache__"]
        for name in filenames:
            # editors' lock and backup files (".#agent.py", a dangling link while a buffer
            # has unsaved edits) are not sources
            if name.endswith(".py") and not name.startswith("."):
                path = os.path.join(dirpath, name)
                rel = os.path.relpath(path, pkg_dir).replace(os.sep, "/")
                files.append((tuple(rel.split("/")), path))
    h = hashlib.sha256()
    for parts, path in sorted(files):
        try:
            if not os.path.isfile(path):
                continue
            with open(path, "rb") as fh:
                data = fh.read()
        except OSError:  # a file gone since the walk
            continue
        h.update(f"{'/'.join(parts)}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def source_hash(pkg_dir: Path = _PKG_DIR) -> str:
    """The first 16 hex digits of :func:`source_digest` (the cache's version directory)."""
    return source_digest(pkg_dir)[:16]


def cache_root(environ: dict[str, str] | os._Environ[str], pkg_dir: Path = _PKG_DIR) -> Path:
    """The directory holding one subdirectory per source version (see the module docstring)."""
    user = environ.get("NUMBA_CACHE_DIR")
    inherited = environ.get(ROOT_ENV)
    if user and inherited and Path(user).parent == Path(inherited):
        return Path(inherited)      # set by an sgcp_des parent process: the same root
    if user:
        return Path(user) / "sgcp-des"
    checkout = pkg_dir.parent
    if _is_own_checkout(checkout):
        return checkout / ".cache" / "numba"
    return _user_cache_root(environ)


def _is_own_checkout(path: Path) -> bool:
    """Whether ``path`` is a source checkout of this project (its ``pyproject.toml`` names
    ``sgcp-des``), not another project that vendors the package or puts it on PYTHONPATH."""
    try:
        text = (path / "pyproject.toml").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    return re.search(r'^name\s*=\s*"sgcp-des"', text, flags=re.MULTILINE) is not None


def _user_cache_root(environ: dict[str, str] | os._Environ[str]) -> Path:
    """``$XDG_CACHE_HOME/sgcp-des/numba`` (default ``~/.cache/...``)."""
    base = Path(environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "sgcp-des" / "numba"


def _private_tmp_root() -> Path | None:
    """``<tempdir>/sgcp-des-numba-<uid>``, created private (0o700) and used only when this
    user owns it and nobody else can write it: numba unpickles what it finds in its cache."""
    import tempfile  # rarely needed: not imported with the package

    uid = os.getuid() if hasattr(os, "getuid") else 0
    root = Path(tempfile.gettempdir()) / f"sgcp-des-numba-{uid}"
    try:
        root.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(root)
    except OSError:
        return None
    import stat

    if not stat.S_ISDIR(st.st_mode) or (hasattr(os, "getuid") and st.st_uid != uid) \
            or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return None
    return root


def _prepare(root: Path, version: str) -> Path | None:
    """Create ``root/version`` and mark it used now; None when it cannot be written."""
    path = root / version
    try:
        path.mkdir(parents=True, exist_ok=True)
        (path / STAMP).touch()
    except OSError:
        return None
    return path


def prune(root: Path, current: str, now: float | None = None) -> list[Path]:
    """Remove old version directories under ``root``: every one except ``current``, the
    ``KEEP_RECENT`` most recently used others and those used within ``MIN_IDLE_S``. Only
    directories named like a version (16 hex digits) are candidates; anything else in the
    root is left alone. Returns the removed paths."""
    now = time.time() if now is None else now
    try:
        entries = [e for e in os.scandir(root)
                   if e.is_dir(follow_symlinks=False) and _VERSION_DIR.match(e.name)
                   and e.name != current]
    except OSError:
        return []
    used = []
    for e in entries:
        try:
            used.append((os.stat(os.path.join(e.path, STAMP)).st_mtime, e.path))
        except OSError:
            try:  # no stamp, or another process (an xdist or dask worker) removed it now
                used.append((e.stat(follow_symlinks=False).st_mtime, e.path))
            except OSError:
                continue
    used.sort(reverse=True)
    removed = []
    for last, path in used[KEEP_RECENT:]:
        if now - last > MIN_IDLE_S:
            import shutil  # rarely needed: not imported with the package

            shutil.rmtree(path, ignore_errors=True)
            removed.append(Path(path))
    return removed


def configure() -> Path | None:
    """Point numba's cache at the versioned directory of the current sources (idempotent);
    returns it, or None when the JIT is disabled or no directory could be created (numba then
    keeps its own default)."""
    if _jit_disabled():
        return None
    try:  # the cache's placement must never stop ``import sgcp_des``
        return _configure()
    except Exception:  # noqa: BLE001 (numba then keeps its own default directory)
        return None


def _configure() -> Path | None:
    version = source_hash()
    root = cache_root(os.environ)
    path = _prepare(root, version)
    if path is None:  # e.g. a read-only checkout: the user's cache, then a private temp dir
        candidates = [_user_cache_root(os.environ), _private_tmp_root()]
        for alt in candidates:
            if alt is not None and alt != root:
                path = _prepare(alt, version)
                if path is not None:
                    root = alt
                    break
        if path is None:
            return None
    prune(root, version)
    os.environ[ROOT_ENV] = str(root)
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    config = sys.modules.get("numba.core.config")
    if config is not None:
        setattr(config, "CACHE_DIR", str(path))  # noqa: B010  (a module global of numba)
    return path


@contextlib.contextmanager
def compile_lock(environ: dict[str, str] | os._Environ[str] = os.environ) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``$NUMBA_CACHE_DIR/compile.lock`` for the duration (the
    setup of a run, where every component loads or compiles its kernels). Another process
    waits at this point until the holder is done, then loads what it compiled. No lock (and
    no wait) with ``NUMBA_DISABLE_JIT=1``, without ``NUMBA_CACHE_DIR``, where ``fcntl`` is
    missing (Windows) or the lock file cannot be opened: the lock must never stop a run.

    Not re-entrant: a second ``compile_lock`` inside the first, in the same process, waits
    for ever (``flock`` locks belong to open files, not processes)."""
    folder = environ.get("NUMBA_CACHE_DIR")
    fd = -1
    if folder and not _jit_disabled(environ):
        try:
            import fcntl  # POSIX only

            fd = os.open(os.path.join(folder, LOCK), os.O_RDWR | os.O_CREAT, 0o600)
            fcntl.flock(fd, fcntl.LOCK_EX)
        except (ImportError, OSError):
            if fd >= 0:
                os.close(fd)
            fd = -1
    try:
        yield
    finally:
        if fd >= 0:
            os.close(fd)  # closing the file releases its lock
