"""Selected resources between their selection and their transmission (pure, no SimPy).

A TB the MAC has selected a resource for is a :class:`PlannedTB` until it is handed to the
medium. Re-evaluation and pre-emption (TS 38.214 8.1.4, TS 38.321 5.22.1.2) may move it in
the meantime; the copies of one broadcast TB (its blind retransmissions) form a *chain*
whose first-stage SCIs announce the later copies (TS 38.212 SCI format 1-A: up to
``sl-MaxNumPerReserve - 1 = 2`` further resources, all within 32 slots). :func:`pick_chain`
chooses such a chain from a candidate set; :func:`announced` is what the SCI of one copy
announces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .selection import choose

#: TS 38.212 SCI format 1-A time resource assignment: the resources a first-stage SCI
#: indicates lie within 32 slots (offsets 1 .. 31 from the SCI's own slot)
RESERVATION_SPAN_SLOTS = 31
#: sl-MaxNumPerReserve = 3 (TS 38.331; 5G-LENA's examples use 3): an SCI announces at most
#: two further resources of its TB
MAX_ANNOUNCED = 2


@dataclass(slots=True, eq=False)
class PlannedTB:
    """One TB with a selected resource, not yet on the air.

    ``msg`` is the MAC's message record (opaque here), ``seg`` / ``retx`` its segment and
    transmission index, ``slot`` / ``first`` / ``count`` the resource. ``flow`` is the SB-SPS
    flow of an SPS TB (``None`` for dynamic TBs); ``signalled``: a prior SCI announced the
    resource (pre-emption applies, not re-evaluation). ``chain`` lists every copy of the same
    TB (itself included), sorted by slot, for blind retransmissions; ``None`` for a TB alone.
    """

    msg: Any
    seg: int
    retx: int
    slot: int
    first: int
    count: int
    rri_slots: int = 0
    reserved_next: bool = False
    flow: Any = None
    signalled: bool = False
    chain: list[PlannedTB] | None = None
    emitted: bool = False


def announced(p: PlannedTB) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """``(slots, first subchannels)`` the SCI of ``p`` announces: the next (at most
    :data:`MAX_ANNOUNCED`) copies of its chain after it, within
    :data:`RESERVATION_SPAN_SLOTS`."""
    if p.chain is None:
        return (), ()
    later = [q for q in p.chain if q.slot > p.slot
             and q.slot - p.slot <= RESERVATION_SPAN_SLOTS][:MAX_ANNOUNCED]
    return tuple(q.slot for q in later), tuple(q.first for q in later)


def span_rows(rows: list[int], n_rows: int, span: int = RESERVATION_SPAN_SLOTS) -> np.ndarray:
    """Rows ``0 .. n_rows - 1`` a further copy may take so that every copy of ``rows`` (row
    indices of the same grid, possibly outside it) stays within ``span`` slots of every other
    and in a slot of its own (all rows when ``rows`` is empty)."""
    ok = np.ones(n_rows, dtype=bool)
    if rows:
        lo, hi = max(rows) - span, min(rows) + span
        ok[:min(max(lo, 0), n_rows)] = False
        ok[max(hi + 1, 0):] = False
        inside = [r for r in rows if 0 <= r < n_rows]
        ok[inside] = False
    return ok


def pick_chain(mask: np.ndarray, fallback: np.ndarray, rng: np.random.Generator,
               copies: int, span: int = RESERVATION_SPAN_SLOTS) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``copies`` resources ``(rows, starts)`` in distinct rows (slots) of the candidate
    grid ``mask[row, start]``, each uniform among the candidates that keep the chain within
    ``span`` slots (TS 38.321 5.22.1.1: retransmission resources that a prior SCI can
    indicate); where ``mask`` has none, uniform among ``fallback`` (the UE transmits rather
    than drop). Sorted by row; fewer when both run out."""
    rows: list[int] = []
    starts: list[int] = []
    for _ in range(int(copies)):
        ok = span_rows(rows, mask.shape[0], span)[:, None]
        r, s = choose(mask & ok, rng, 1)
        if r.size == 0:
            r, s = choose(fallback & ok, rng, 1)
            if r.size == 0:
                break
        rows.append(int(r[0]))
        starts.append(int(s[0]))
    order = np.argsort(rows, kind="stable")
    return (np.asarray(rows, dtype=np.int64)[order], np.asarray(starts, dtype=np.int64)[order])
