"""The compiled standard normal draws (:mod:`sgcp_des.radio.normal_draws`) against numpy's
own ``Generator.standard_normal``: the same values in the same order, the same generator
state afterwards, also through the ziggurat's rare rejection paths."""

from __future__ import annotations

import importlib.util
import sys

import numba
import numba.np.random
import numpy as np
import pytest

from sgcp_des.radio import normal_draws
from sgcp_des.radio.normal_draws import standard_normal_into


def _twins(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    return (np.random.Generator(np.random.PCG64(seed)),
            np.random.Generator(np.random.PCG64(seed)))


@pytest.mark.parametrize("seed", [0, 1, 12345, 2**63 + 7])
@pytest.mark.parametrize("sizes", [(1,), (0, 3, 0, 1), (4950, 17, 100_000)])
def test_draws_and_state_equal_numpys(seed, sizes) -> None:
    ref, gen = _twins(seed)
    for n in sizes:
        want = ref.standard_normal(n)
        got = np.full(n, np.nan)
        standard_normal_into(gen, got)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))  # bits, -0.0 too
        assert gen.bit_generator.state == ref.bit_generator.state
    # the stream goes on identically afterwards, whoever draws
    assert np.array_equal(gen.standard_normal(5), ref.standard_normal(5))


def test_long_stream_through_the_rejection_paths() -> None:
    """2 million draws: equal to numpy's, and the raw stream they consumed held thousands of
    misses of the ziggurat's fast path, among them base-layer tails (layer 0)."""
    n = 2_000_000
    ref, gen = _twins(20261218)
    raw = np.random.PCG64(20261218).random_raw(int(n * 1.01))
    want = ref.standard_normal(n)
    got = np.empty(n)
    standard_normal_into(gen, got)
    assert np.array_equal(got, want)
    assert gen.bit_generator.state == ref.bit_generator.state
    layer = (raw & 0xFF).astype(np.int64)
    rabs = (raw >> np.uint64(9)) & np.uint64(0x000FFFFFFFFFFFFF)
    missed = rabs >= normal_draws._KI.astype(np.uint64)[layer]
    assert missed.sum() > 5000
    assert (missed & (layer == 0)).sum() > 100
    # numpy's tail values lie beyond the base layer's edge r
    assert np.abs(want).max() > normal_draws._NOR_R


def test_buffered_half_of_next32_is_kept() -> None:
    """PCG64 keeps the upper half of a 64-bit draw for the next 32-bit one; the normals
    (64-bit draws) leave it in place, as numpy's do."""
    ref, gen = _twins(99)
    for g in (ref, gen):
        g.integers(0, 2**32 - 1, size=3, dtype=np.uint32)
    assert gen.bit_generator.state["has_uint32"] == 1
    want = ref.standard_normal(1000)
    got = np.empty(1000)
    standard_normal_into(gen, got)
    assert np.array_equal(got, want)
    assert gen.bit_generator.state == ref.bit_generator.state
    assert np.array_equal(gen.integers(0, 2**32 - 1, size=3, dtype=np.uint32),
                          ref.integers(0, 2**32 - 1, size=3, dtype=np.uint32))


def test_other_bit_generators_draw_through_numpy() -> None:
    for make in (np.random.MT19937, np.random.Philox, np.random.PCG64DXSM):
        ref, gen = np.random.Generator(make(5)), np.random.Generator(make(5))
        got = np.empty(777)
        standard_normal_into(gen, got)
        assert np.array_equal(got, ref.standard_normal(777))
        assert np.array_equal(gen.bit_generator.random_raw(9), ref.bit_generator.random_raw(9))


def test_spawned_generator_shared_with_other_draws() -> None:
    """A generator of a spawned SeedSequence (as :class:`~sgcp_des.rng.RngStreams` makes
    them), whose stream is also drawn by numpy's other methods in between (``normal``,
    ``random``, 32-bit ``integers``): every draw and the state equal numpy's."""
    ss = np.random.SeedSequence(entropy=7, spawn_key=(3, 1)).spawn(2)[1]
    ref = np.random.Generator(np.random.PCG64(ss))
    gen = np.random.Generator(np.random.PCG64(ss))
    for n in (5, 0, 1, 300, 2, 4950):
        for g in (ref, gen):
            g.normal(0.0, 4.0, size=n % 7)
            g.random(n % 3)
            g.integers(0, 10, size=n % 2, dtype=np.uint32)
        want = ref.standard_normal(n)
        got = np.empty(n)
        standard_normal_into(gen, got)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        assert gen.bit_generator.state == ref.bit_generator.state


def test_other_outputs_draw_through_numpy() -> None:
    """An ``out`` the loop does not take (2-D, strided, float32) goes to numpy's call: the
    same values, or numpy's own error."""
    ref, gen = _twins(3)
    want, got = ref.standard_normal((4, 5)), np.empty((4, 5))
    standard_normal_into(gen, got)
    assert np.array_equal(got, want)
    for out in (np.empty(8)[::2], np.empty(4, dtype=np.float32)):
        with pytest.raises((TypeError, ValueError)):
            standard_normal_into(gen, out)
    assert gen.bit_generator.state == ref.bit_generator.state


def test_without_numbas_tables_numpy_draws(monkeypatch) -> None:
    """The ziggurat tables come from a private numba module: if a numba release drops it, the
    module still imports, and numpy draws the normals (same values, same state)."""
    monkeypatch.delattr(numba.np.random, "_constants", raising=False)
    monkeypatch.setitem(sys.modules, "numba.np.random._constants", None)  # import fails
    spec = importlib.util.spec_from_file_location("_normal_draws_without_tables",
                                                  normal_draws.__file__)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod._zig is None and not mod._compiled()
    mod.warm_up()
    ref, gen = _twins(11)
    for n in (0, 1, 1000):
        got = np.empty(n)
        mod.standard_normal_into(gen, got)
        assert np.array_equal(got, ref.standard_normal(n))
        assert gen.bit_generator.state == ref.bit_generator.state


def test_numbas_tables_are_found() -> None:
    """The installed numba has the tables (else the draws silently fall back to numpy's, about
    3x slower): numpy's ziggurat, whose base layer ends at ``r = 3.6541528853610088``."""
    assert normal_draws._TABLES
    assert normal_draws._NOR_R == 3.6541528853610088
    assert abs(normal_draws._NOR_INV_R * normal_draws._NOR_R - 1.0) < 1e-15
    assert normal_draws._compiled() == (not numba.config.DISABLE_JIT)
