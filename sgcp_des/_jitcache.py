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
* ``$XDG_CACHE_HOME/sgcp-des/numba/<hash>`` (default ``~/.cache/...``) for an installed package;
* ``<tempdir>/sgcp-des-numba/<hash>`` when that one cannot be created.

``NUMBA_CACHE_DIR`` is set in the environment (child processes, e.g. the dask workers of a
sweep, inherit it) and, when numba is already imported, in ``numba.config`` too. With
``NUMBA_DISABLE_JIT=1`` nothing is compiled and nothing is changed.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
import time
from pathlib import Path

#: environment variable recording the root the versioned directory was put in, so a child
#: process (which inherits our NUMBA_CACHE_DIR) puts its own version beside it, not inside it
ROOT_ENV = "SGCP_DES_NUMBA_CACHE_ROOT"
#: a file in each version directory whose mtime is the last import that used it
STAMP = "last-used"
#: version directories kept whatever their age (the most recently used ones)
KEEP_RECENT = 4
#: a version directory used within this time is never removed: a process may still run it [s]
MIN_IDLE_S = 86_400.0

_PKG_DIR = Path(__file__).resolve().parent
_VERSION_DIR = re.compile(r"^[0-9a-f]{16}$")


def _jit_disabled() -> bool:
    flag = os.environ.get("NUMBA_DISABLE_JIT", "").strip()
    return flag not in ("", "0")


def source_hash(pkg_dir: Path = _PKG_DIR) -> str:
    """16 hex digits of SHA-256 over the relative path and bytes of every ``.py`` file under
    ``pkg_dir`` (sorted; ``__pycache__`` skipped). About 3 ms for the package's ~1 MB."""
    h = hashlib.sha256()
    for dirpath, dirnames, filenames in os.walk(pkg_dir):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for name in sorted(filenames):
            if not name.endswith(".py"):
                continue
            path = os.path.join(dirpath, name)
            rel = os.path.relpath(path, pkg_dir).replace(os.sep, "/")
            with open(path, "rb") as fh:
                data = fh.read()
            h.update(f"{rel}\0{len(data)}\0".encode())
            h.update(data)
    return h.hexdigest()[:16]


def cache_root(environ: dict[str, str] | os._Environ[str], pkg_dir: Path = _PKG_DIR) -> Path:
    """The directory holding one subdirectory per source version (see the module docstring)."""
    user = environ.get("NUMBA_CACHE_DIR")
    inherited = environ.get(ROOT_ENV)
    if user and inherited and Path(user).parent == Path(inherited):
        return Path(inherited)      # set by an sgcp_des parent process: the same root
    if user:
        return Path(user) / "sgcp-des"
    checkout = pkg_dir.parent
    if (checkout / "pyproject.toml").exists():
        return checkout / ".cache" / "numba"
    base = Path(environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "sgcp-des" / "numba"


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
            used.append((e.stat(follow_symlinks=False).st_mtime, e.path))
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
    version = source_hash()
    root = cache_root(os.environ)
    path = _prepare(root, version)
    if path is None:
        import tempfile  # rarely needed: not imported with the package

        root = Path(tempfile.gettempdir()) / "sgcp-des-numba"
        path = _prepare(root, version)
        if path is None:
            return None
    prune(root, version)
    os.environ[ROOT_ENV] = str(root)
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    config = sys.modules.get("numba.core.config")
    if config is not None:
        setattr(config, "CACHE_DIR", str(path))  # noqa: B010  (a module global of numba)
    return path
