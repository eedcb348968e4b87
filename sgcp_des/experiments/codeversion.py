"""The code version a run was made by: the package version plus a hash of its source files.

Sweeps put it into every run id (:func:`sgcp_des.experiments.store.content_hash`) and the
runner records it in ``run.json``, so a sweep resumed after the simulator changed does not
reuse runs of the old code: they stay where they are, and the new code computes its own runs
beside them. The hash covers every ``.py`` file of the package (path and contents, in path
order); an edit anywhere in the simulator, even a comment, is a new code version.
"""

from __future__ import annotations

import functools
from pathlib import Path

from .._jitcache import source_digest
from .._version import __version__

#: hex digits of the source hash kept in the code version
SOURCE_DIGITS = 12
#: the package's folder (``sgcp_des``)
PACKAGE_DIR = Path(__file__).resolve().parents[1]


def source_hash(package_dir: Path = PACKAGE_DIR) -> str:
    """SHA-256 (hex) over the relative path and bytes of every ``.py`` file under
    ``package_dir`` (``__pycache__`` and editors' dot files excluded), in sorted path order:
    :func:`sgcp_des._jitcache.source_digest`, which also keys the numba cache."""
    return source_digest(package_dir)


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``<package version>+<first SOURCE_DIGITS hex digits of source_hash()>`` of the code
    this process runs (computed once per process: the code a process runs does not change)."""
    return f"{__version__}+{source_hash()[:SOURCE_DIGITS]}"
