"""What the CAVs hold at the deadline (CooperativeMethod._held_columns) against one
held_detections per CAV, the per-CAV reference written out here."""

from __future__ import annotations

import types
from unittest import mock

import numpy as np
import pytest

from sgcp_des.perception.detector import Detections, held_columns
from sgcp_des.perception.fusion import late_fusion
from sgcp_des.protocol.methods.common import CavFrame, CooperativeMethod

#: the base class's method as imported (a test below patches the class)
BASE_HELD = CooperativeMethod.held_detections


def _dets(rng, n, src, dtype=np.float64):
    """``n`` random boxes around a few places (so that NMS merges some), labelled ``src``."""
    c = rng.integers(0, 4, n) * 6.0
    cols = [c + rng.normal(0, 0.5, n), c + rng.normal(0, 0.5, n), rng.normal(0, 0.3, n),
            4.5 + rng.normal(0, 0.2, n), 1.8 + rng.normal(0, 0.1, n),
            np.round(rng.uniform(0.1, 0.9, n), 1)]
    return Detections(*(np.asarray(a, dtype=dtype) for a in cols), rng.integers(-1, 9, n),
                      rng.integers(0, 9, n), np.full(n, src, dtype=object))


def _method(cls=CooperativeMethod, late=True, cavs=(0, 1, 2, 3), iou=0.1):
    m = cls.__new__(cls)
    m.late_fusion = late
    m.pcfg = types.SimpleNamespace(late_fusion_iou=iou)
    m.cavs = dict.fromkeys(cavs)
    return m


def _ctx(frames, cycle=3):
    return types.SimpleNamespace(frames={fr.vid: fr for fr in frames}, cycle=cycle)


def _frame(vid, own, result=None, received=()):
    fr = CavFrame(vid, None, None, None, None, None, None)
    fr.own, fr.result, fr.received = own, result, list(received)
    return fr


def _reference(m, ctx):
    """One table per cycle of each CAV's held list, the per-CAV way: its result (else its
    own list), merged with the received lists by late_fusion when the method does."""
    held = []
    for vid, fr in ctx.frames.items():
        if vid not in m.cavs:
            continue
        base = fr.result if fr.result is not None else fr.own
        if type(m).held_detections is not BASE_HELD or "held_detections" in vars(m):
            d = m.held_detections(ctx, fr)  # an override holds what it says
        elif m.late_fusion and fr.received:
            d = late_fusion([base, *fr.received], m.pcfg.late_fusion_iou)
        else:
            d = base
        held.append((vid, d))
    return held_columns(ctx.cycle, held) if held else None


def _assert_same(got, want):
    assert (got is None) == (want is None)
    if want is None:
        return
    assert list(got) == list(want)
    for c in want:
        a, b = got[c], want[c]
        assert a.dtype == b.dtype and a.shape == b.shape, c
        if c == "source":
            assert [(type(v), v) for v in a.tolist()] == [(type(v), v) for v in b.tolist()]
        else:
            assert a.tobytes() == b.tobytes(), c


def _random_frames(rng, n_cavs, pool):
    out = []
    for vid in range(n_cavs):
        own = _dets(rng, int(rng.integers(0, 5)) * (rng.random() < 0.7), "own")
        res = _dets(rng, int(rng.integers(0, 4)), "early") if rng.random() < 0.3 else None
        rec = [pool[i] for i in rng.integers(0, len(pool), int(rng.integers(0, 4)))]
        out.append(_frame(vid, own, res, rec))
    return out


@pytest.mark.parametrize("late", [True, False])
def test_held_columns_equal_one_held_list_per_cav(late):
    """Random cycles (0-5 vehicles, not all CAVs, lists shared between receivers and
    received twice, empty lists): the same table as one held list per CAV."""
    rng = np.random.default_rng(11)
    for _ in range(150):
        pool = [_dets(rng, int(rng.integers(0, 6)), "late") for _ in range(4)]
        m = _method(late=late, cavs=[v for v in range(5) if rng.random() < 0.8],
                    iou=float(rng.choice([0.05, 0.5])))
        ctx = _ctx(_random_frames(rng, int(rng.integers(0, 6)), pool))
        _assert_same(m._held_columns(ctx), _reference(m, ctx))


def test_held_columns_late_fusion_off_holds_the_own_lists():
    rng = np.random.default_rng(1)
    pool = [_dets(rng, 4, "late") for _ in range(2)]
    frames = [_frame(v, _dets(rng, 3, "own"), received=pool) for v in range(3)]
    m, ctx = _method(late=False), _ctx(frames)
    got = m._held_columns(ctx)
    _assert_same(got, _reference(m, ctx))
    assert got["ego"].tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert set(got["source"].tolist()) == {"own"}


def test_held_columns_none_without_cavs():
    rng = np.random.default_rng(2)
    assert _method()._held_columns(_ctx([])) is None
    frames = [_frame(v, _dets(rng, 3, "own")) for v in (5, 6)]
    assert _method(cavs=(0, 1))._held_columns(_ctx(frames)) is None


def test_held_columns_one_cav_with_rows_keeps_its_list_as_built():
    """At most one CAV holds rows: its list is the table as it is (float32 columns stay
    float32), merged or not; none holds rows: an empty table."""
    rng = np.random.default_rng(3)
    empty = _dets(rng, 0, "late")
    one = _dets(rng, 4, "own", np.float32)
    for frames in ([_frame(0, one), _frame(1, _dets(rng, 0, "own"), received=[empty])],
                   [_frame(0, _dets(rng, 0, "own")), _frame(1, one, received=[empty])],
                   [_frame(0, _dets(rng, 0, "own"), received=[_dets(rng, 5, "late")]),
                    _frame(1, _dets(rng, 0, "own"))],
                   [_frame(0, _dets(rng, 0, "own")), _frame(1, _dets(rng, 0, "own"))]):
        m, ctx = _method(), _ctx(frames)
        _assert_same(m._held_columns(ctx), _reference(m, ctx))
    m, ctx = _method(), _ctx([_frame(0, one), _frame(1, _dets(rng, 0, "own"))])
    assert m._held_columns(ctx)["x"].dtype == np.float32


class _FirstTwo(CooperativeMethod):
    def held_detections(self, ctx, fr):
        h = super().held_detections(ctx, fr)
        return h.subset(np.arange(min(2, len(h))))


def _first(self, ctx, fr):
    """An override holding the first row of the own list only."""
    return fr.own.subset(np.arange(min(1, len(fr.own))))


def _override_ctx():
    rng = np.random.default_rng(4)
    pool = [_dets(rng, 5, "late") for _ in range(2)]
    return _ctx([_frame(v, _dets(rng, 4, "own"), received=pool) for v in range(3)])


def test_held_columns_follow_a_subclass_override():
    m, ctx = _method(_FirstTwo), _override_ctx()
    got = m._held_columns(ctx)
    _assert_same(got, _reference(m, ctx))
    assert got["ego"].tolist() == [0, 0, 1, 1, 2, 2]


def test_held_columns_follow_a_patched_class_and_an_instance_attribute():
    ctx = _override_ctx()
    m = _method()
    with mock.patch.object(CooperativeMethod, "held_detections", _first):
        got = m._held_columns(ctx)
        _assert_same(got, _reference(m, ctx))
    assert got["ego"].tolist() == [0, 1, 2]
    m.held_detections = types.MethodType(_first, m)
    got = m._held_columns(ctx)
    _assert_same(got, _reference(m, ctx))
    assert got["ego"].tolist() == [0, 1, 2]
    del m.held_detections
    assert len(m._held_columns(ctx)["x"]) > 3      # the base merge again
