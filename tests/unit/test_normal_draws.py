"""The compiled standard normal draws (:mod:`sgcp_des.radio.normal_draws`) against numpy's
own ``Generator.standard_normal``: the same values in the same order, the same generator
state afterwards, also through the ziggurat's rare rejection paths."""

from __future__ import annotations

import numpy as np
import pytest
from numba.np.random import _constants as zig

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
    missed = rabs >= np.asarray(zig.ki_double, dtype=np.uint64)[layer]
    assert missed.sum() > 5000
    assert (missed & (layer == 0)).sum() > 100
    # numpy's tail values lie beyond the base layer's edge r
    assert np.abs(want).max() > zig.ziggurat_nor_r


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
