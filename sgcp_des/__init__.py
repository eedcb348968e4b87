"""SGCP-DES: a discrete-event NR-V2X sidelink co-simulator for decentralized collaborative
perception (the SGCP framework) on a SimPy core.

The public Python API (see the README section "Python API")::

    import sgcp_des as sd
    res = sd.run("scenarios/intersection.toml", method="sgcp", seed=1, duration_s=5)

``run``, ``load_run``, ``load_sweep``, ``tiny_scene`` and the result classes are imported on
first use, so ``import sgcp_des`` stays cheap (~8 ms of its own, most of it the hash). Its one side
effect: ``NUMBA_CACHE_DIR`` is pointed at a directory keyed on a hash of the package's sources
(``sgcp_des/_jitcache.py``), before any compiled kernel is imported, so an edited source never
loads a stale compiled kernel.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from . import _jitcache
from ._version import __version__

_jitcache.configure()

_API = ("run", "load_run", "load_sweep", "tiny_scene", "RunResult", "SweepResult")

if TYPE_CHECKING:
    from .api import RunResult, SweepResult, load_run, load_sweep, run, tiny_scene

__all__ = ["RunResult", "SweepResult", "__version__", "load_run", "load_sweep", "run",
           "tiny_scene"]


def __getattr__(name: str) -> Any:
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'sgcp_des' has no attribute {name!r}")
