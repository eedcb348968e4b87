"""Settings for the whole suite.

Hypothesis' per-example deadline (200 ms by default) is a timing assertion: on a loaded machine
(2 cores shared, the suite on both of them) a plain example can exceed it and fail a correct
test. The suite asserts behaviour only, so the deadline is off everywhere; the example counts
stay those each test states.

Each pytest-xdist worker compiles into a numba cache of its own (``.cache/numba-tests/<worker>``,
before any kernel module is imported): numba's cache files are not safe for several processes
compiling the same kernels at once (two workers saving one kernel can leave an index entry
whose machine code is another compilation's; seen: every later run of the checkout crashed in
the mean-gain refresh's kernel until its cache was deleted), and the suite must not write the
cache that ``sgcp-des`` runs of the checkout load. A directory given by the user in
``NUMBA_CACHE_DIR`` is kept (each worker then gets a subdirectory of it)."""

from __future__ import annotations

import os
from pathlib import Path

from hypothesis import settings

_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER:
    _base = os.environ.get("NUMBA_CACHE_DIR") or str(
        Path(__file__).resolve().parent.parent / ".cache" / "numba-tests")
    os.environ["NUMBA_CACHE_DIR"] = str(Path(_base) / _WORKER)

settings.register_profile("sgcp-des", deadline=None)
settings.load_profile("sgcp-des")
