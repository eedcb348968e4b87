"""Settings for the whole suite.

Hypothesis' per-example deadline (200 ms by default) is a timing assertion: on a loaded machine
(2 cores shared, the suite on both of them) a plain example can exceed it and fail a correct
test. The suite asserts behaviour only, so the deadline is off everywhere; the example counts
stay those each test states."""

from __future__ import annotations

from hypothesis import settings

settings.register_profile("sgcp-des", deadline=None)
settings.load_profile("sgcp-des")
