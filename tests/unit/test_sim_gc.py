"""The run's garbage-collector settings are confined to the run."""

import gc

import pytest

from sgcp_des.sim import RUN_GC_GEN0, collector_for_run


def test_collector_settings_apply_inside_and_are_restored():
    before = gc.get_threshold()
    frozen = gc.get_freeze_count()
    with collector_for_run():
        assert gc.get_threshold()[0] == RUN_GC_GEN0
        assert gc.get_threshold()[1:] == before[1:]
        if frozen == 0:  # nothing frozen by a caller: the run froze what was alive
            assert gc.get_freeze_count() > 0
    assert gc.get_threshold() == before
    assert gc.get_freeze_count() == frozen


def _tracked(obj) -> bool:
    """Whether ``obj`` is in one of the collector's generations (not frozen)."""
    return any(o is obj for o in gc.get_objects())


def test_a_callers_own_freeze_is_kept():
    """Nothing is frozen or unfrozen for a caller that froze objects itself. (Checked on
    objects, not on ``gc.get_freeze_count()`` alone: frozen objects that die of their
    reference count leave the frozen set, whatever an earlier test left behind.)"""
    keep = [object() for _ in range(10)]
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        probe: list[int] = []  # made after the caller's freeze: collectable
        assert not _tracked(keep) and _tracked(probe)
        with collector_for_run():
            assert _tracked(probe) and not _tracked(keep)
            assert gc.get_freeze_count() <= frozen  # no freeze of its own
        assert _tracked(probe) and not _tracked(keep)  # the caller's freeze kept
        assert 0 < gc.get_freeze_count() <= frozen
    finally:
        gc.unfreeze()
    del keep


def test_collector_settings_are_restored_when_the_run_raises():
    before = gc.get_threshold()
    frozen = gc.get_freeze_count()
    with pytest.raises(RuntimeError), collector_for_run():
        raise RuntimeError("boom")
    assert gc.get_threshold() == before
    assert gc.get_freeze_count() == frozen


def test_cycles_made_inside_are_still_collected():
    import weakref

    class Node:
        pass

    with collector_for_run():
        a, b = Node(), Node()
        a.other, b.other = b, a
        ref = weakref.ref(a)
        del a, b
        gc.collect()
        assert ref() is None
