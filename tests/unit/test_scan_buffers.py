"""scan_many's buffer pool (``lidar.ScanBuffers``): frames equal to those of fresh buffers,
a set reused only once every view of it is gone, frames still held never overwritten."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from sgcp_des.config import PerceptionConfig
from sgcp_des.perception.lidar import (
    ScanBuffers,
    corner_buildings,
    random_urban_boxes,
    scan_many,
)

CFG = PerceptionConfig()


def _arrays(frame):
    """Every array a frame exposes (its tally included), copied."""
    cells, counts = frame.cell_counts()
    return [a.copy() for a in (frame.points, frame.hit, frame.cell, frame.src_xy,
                               frame.origin, cells, counts)]


def _same(a, b) -> bool:
    return len(a) == len(b) and all(x.dtype == y.dtype and x.shape == y.shape
                                    and x.tobytes() == y.tobytes()
                                    for x, y in zip(a, b, strict=True))


def test_pooled_frames_equal_fresh_ones_and_held_frames_stay_intact():
    """Cycles of scans with a pool, each cycle's frames held for three cycles (as the
    method's contexts are), against the same scans with new buffers: the same frames every
    cycle; frames still held keep their values while later cycles scan into the pool; a
    set comes back only after its frames (and a tally held alone) are dropped."""
    pool = ScanBuffers(keep=3)
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    layout = np.random.default_rng(9)
    held: list[tuple[list, list]] = []
    seen_sets: list[int] = []
    kept_tally = None
    for cycle in range(9):
        n_cav = int(layout.integers(3, 12))
        boxes = random_urban_boxes(60, layout, n_cav=n_cav)
        cav = np.flatnonzero(boxes.is_cav)
        pooled = scan_many(cav, boxes, corner_buildings(), CFG, rng_a, buffers=pool)
        fresh = scan_many(cav, boxes, corner_buildings(), CFG, rng_b)
        assert len(pooled) == len(fresh) == n_cav
        for p, f in zip(pooled, fresh, strict=True):
            assert _same(_arrays(p), _arrays(f))
            assert p.sensor_id == f.sensor_id
        seen_sets.append(id(pooled[0].points.base))
        if cycle == 2:
            kept_tally = pooled[1].cell_counts()  # outlives its frames
            kept_copy = [a.copy() for a in kept_tally]
        held.append((pooled, [_arrays(p) for p in pooled]))
        if len(held) > 3:
            held.pop(0)
        for frames, copies in held:  # the frames still held are intact
            assert all(_same(_arrays(p), c) for p, c in zip(frames, copies, strict=True))
        if kept_tally is not None:
            assert _same(list(kept_tally), kept_copy)
            # the set of cycle 2 is never handed out while its tally is held
            assert cycle == 2 or seen_sets[-1] != seen_sets[2]
        if cycle == 6:
            kept_tally = None
    # the pool reused sets (fewer distinct buffers than cycles) and holds at most 3
    assert len(set(seen_sets)) < len(seen_sets)
    assert len(pool._sets) <= 3
    held.clear()
    again = scan_many(cav, boxes, corner_buildings(), CFG, rng_a, buffers=pool)
    assert any(again[0].points.base is s[0] for s in pool._sets)


def test_no_cav_and_a_full_pool():
    """No CAV: no frame; a pool whose every set is in use makes a new one (not kept)."""
    pool = ScanBuffers(keep=1)
    boxes = random_urban_boxes(20, np.random.default_rng(2), n_cav=4)
    assert scan_many([], boxes, None, CFG, buffers=pool) == []
    cav = np.flatnonzero(boxes.is_cav)
    first = scan_many(cav, boxes, None, CFG, buffers=pool)
    second = scan_many(cav, boxes, None, CFG, buffers=pool)
    assert first[0].points.base is not second[0].points.base
    assert len(pool._sets) == 1
    ref = [_arrays(f) for f in scan_many(cav, boxes, None, CFG)]
    assert all(_same(_arrays(f), r) for f, r in zip(first, ref, strict=True))
    assert all(_same(_arrays(f), r) for f, r in zip(second, ref, strict=True))


@njit
def _tail(a):
    """A view made by compiled code (its base is numba's, which holds ``a``)."""
    return a[1:]


@pytest.mark.parametrize("which", range(6))
def test_one_array_held_alone_keeps_its_set(which):
    """Any one of a set's six arrays still referred to (a slice, a view of a view, an
    np.asarray wrapper, a view a compiled function returned), every frame dropped: the set
    is not handed out, the held values stay intact; once dropped the set comes back."""
    pool = ScanBuffers(keep=2)
    boxes = random_urban_boxes(40, np.random.default_rng(3), n_cav=6)
    cav = np.flatnonzero(boxes.is_cav)
    frames = scan_many(cav, boxes, corner_buildings(), CFG, np.random.default_rng(1),
                       buffers=pool)
    f = frames[1]
    cells, counts = f.cell_counts()
    parts = [np.asarray(f.points)[::2], _tail(f.hit), f.cell[2:5][1:], cells[1:],
             counts[:3], f.src_xy[1:]]
    held = parts[which]
    copy = held.copy()
    base_id = id(f.points.base)
    del frames, f, cells, counts, parts
    rng = np.random.default_rng(2)
    again: list = []
    for _ in range(3):
        again = scan_many(cav, boxes, corner_buildings(), CFG, rng, buffers=pool)
        assert id(again[0].points.base) != base_id
        assert held.tobytes() == copy.tobytes()
    assert base_id in {id(s[0]) for s in pool._sets}
    del held, again
    last = scan_many(cav, boxes, corner_buildings(), CFG, rng, buffers=pool)
    assert id(last[0].points.base) == base_id
