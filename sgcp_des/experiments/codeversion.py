"""The code version a run was made by: the package version plus a hash of its source files.

Sweeps put it into every run id (:func:`sgcp_des.experiments.store.content_hash`) and the
runner records it in ``run.json``, so a sweep resumed after the simulator changed does not
reuse runs of the old code: they stay where they are, and the new code computes its own runs
beside them. The hash covers every ``.py`` file of the package (path and contents, in path
order); an edit anywhere in the simulator, even a comment, is a new code version.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from .._version import __version__

#: hex digits of the source hash kept in the code version
SOURCE_DIGITS = 12
#: the package's folder (``sgcp_des``)
PACKAGE_DIR = Path(__file__).resolve().parents[1]


def source_hash(package_dir: Path = PACKAGE_DIR) -> str:
    """SHA-256 (hex) over the relative path and bytes of every ``.py`` file under
    ``package_dir`` (``__pycache__`` excluded), in sorted path order."""
    h = hashlib.sha256()
    files = sorted(p for p in package_dir.rglob("*.py") if "__pycache__" not in p.parts)
    for p in files:
        rel = p.relative_to(package_dir).as_posix()
        data = p.read_bytes()
        h.update(f"{rel}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``<package version>+<first SOURCE_DIGITS hex digits of source_hash()>`` of the code
    this process runs (computed once per process: the code a process runs does not change)."""
    return f"{__version__}+{source_hash()[:SOURCE_DIGITS]}"
