"""arrays.values_at against the numpy lookup it replaces (CavFrame.rho_of's old code)."""

import numpy as np
import pytest

from sgcp_des.protocol.arrays import values_at


def numpy_lookup(keys, vals, queries):
    out = np.zeros(len(queries))
    if len(keys) == 0:
        return out
    pos = np.minimum(np.searchsorted(keys, queries), len(keys) - 1)
    hit = keys[pos] == queries
    out[hit] = vals[pos[hit]]
    return out


@pytest.mark.parametrize("seed", range(8))
def test_values_at_is_the_numpy_lookup(seed):
    rng = np.random.default_rng(seed)
    for n, m in [(0, 5), (1, 1), (1, 0), (3, 40), (200, 150), (500, 2000)]:
        # packed cell ids (ix 2**31 + iy) around a vehicle, negative ids and the int64 ends
        pool = np.concatenate([
            (rng.integers(-40, 40, 300) * 2**31 + rng.integers(0, 60, 300)),
            rng.integers(-50, 50, 20),
            np.array([np.iinfo(np.int64).min, np.iinfo(np.int64).max])]).astype(np.int64)
        keys = np.unique(rng.choice(pool, size=min(n, pool.size), replace=False))
        vals = rng.random(keys.size) * 10 - 1  # negative and zero values too
        vals[::7] = 0.0
        queries = np.concatenate([rng.choice(pool, size=m), keys[: m // 3]]).astype(np.int64)
        rng.shuffle(queries)
        got = values_at(keys, vals, queries)
        assert got.dtype == np.float64 and got.shape == queries.shape
        assert got.tobytes() == numpy_lookup(keys, vals, queries).tobytes()
        if keys.size and queries.size:  # every query that is a key gets its value
            hit = np.isin(queries, keys)
            assert np.array_equal(got[hit], vals[np.searchsorted(keys, queries[hit])])
            assert not got[~hit].any()


def test_values_at_other_dtypes_take_the_numpy_path():
    keys = np.array([2, 5, 9], dtype=np.int32)
    vals = np.array([1.0, 2.0, 3.0], dtype=np.float32)
    q = np.array([9, 1, 5, 10], dtype=np.int32)
    got = values_at(keys, vals, q)
    assert got.tolist() == [3.0, 0.0, 2.0, 0.0]
    assert got.tobytes() == numpy_lookup(keys, vals, q).tobytes()
    assert values_at(np.zeros(0, dtype=np.int64), np.zeros(0),
                     np.array([1, 2], dtype=np.int64)).tolist() == [0.0, 0.0]
