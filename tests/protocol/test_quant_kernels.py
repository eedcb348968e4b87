"""DensityQuantizer.encode's compiled passes (protocol/quant_kernels.py) against the numpy
version they replace (``encode_numpy`` here), to the bit, and against hand codes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgcp_des.protocol import messages as msg


def encode_numpy(q: msg.DensityQuantizer, rho) -> np.ndarray:
    """``q.encode`` in numpy operations, as it was before its compiled passes (the reference
    they equal)."""
    r = np.asarray(rho, dtype=float)
    # min >= 0 and max < inf: every value finite and non-negative (NaN fails both)
    if r.size and not (r.min() >= 0.0 and r.max() < np.inf):
        raise ValueError("DensityQuantizer.encode: densities must be finite and >= 0")
    # the argument of the log is >= 1 (rho_min > 0), so k >= 1 before the clip
    k = np.empty_like(r)
    np.maximum(r, q.rho_min, out=k)
    k /= q.rho_min
    np.log(k, out=k)
    k /= msg._log_ratio(q.rho_min, q.rho_max)
    np.floor(k, out=k)
    k += 1.0
    np.maximum(k, 1.0, out=k)
    np.minimum(k, 255.0, out=k)
    k[r <= 0] = 0.0  # (r has no NaN here)
    return k.astype(np.uint8)


QUANTIZERS = [msg.DensityQuantizer(), msg.DensityQuantizer(0.05, 40.0),
              msg.DensityQuantizer(1, 1000)]


def _edges(q: msg.DensityQuantizer) -> np.ndarray:
    """Values at and next to the bin edges rho_min r^k, the decoded centres, the ends."""
    k = np.arange(257, dtype=float)
    e = q.rho_min * q.ratio ** k
    near = np.concatenate([e, np.nextafter(e, 0.0), np.nextafter(e, np.inf)])
    return np.concatenate([near, q.decode(np.arange(256, dtype=np.uint8)),
                           [0.0, -0.0, 5e-324, 1e-300, q.rho_min, q.rho_max, 1e300,
                            np.finfo(float).max]])


@pytest.mark.parametrize("q", QUANTIZERS)
def test_encode_equals_the_numpy_version_to_the_bit(q):
    rng = np.random.default_rng(3)
    cases = [_edges(q), np.zeros(0), np.zeros(7), rng.random(1),
             10.0 ** rng.uniform(-6, 5, 500), rng.exponential(3.0, 64) * (rng.random(64) < 0.6)]
    for r in cases:
        with np.errstate(over="ignore"):  # (the numpy version warns on 1e308 / rho_min)
            got, ref = q.encode(r), encode_numpy(q, r)
        assert got.dtype == ref.dtype == np.uint8 and got.shape == ref.shape
        assert got.tobytes() == ref.tobytes()
        ro = r.copy()
        ro.flags.writeable = False  # a read-only rho_hat (its own numba specialisation)
        assert q.encode(ro).tobytes() == ref.tobytes()
    # other shapes and layouts, and Python inputs
    r = 10.0 ** rng.uniform(-3, 4, (6, 5))
    for x in (r, r.T, r[:, ::2], r[::3, 1]):
        got, ref = q.encode(x), encode_numpy(q, x)
        assert got.shape == ref.shape and np.array_equal(got, ref)
    for x in (0.0, 3.7, [0.5, 0.0, 20.0], 12):
        got, ref = q.encode(x), encode_numpy(q, x)
        assert got.shape == ref.shape and got.dtype == np.uint8 and np.array_equal(got, ref)


def test_encode_hand_codes():
    q = msg.DensityQuantizer()
    lr = math.log(q.ratio)
    vals = [0.0, 0.001, 0.01, 0.0123, 1.0, 56.0, 999.0, 1000.0, 5e4]
    want = [0 if v == 0 else min(255, max(1, math.floor(math.log(max(v, q.rho_min) / q.rho_min)
                                                        / lr) + 1)) for v in vals]
    assert q.encode(np.array(vals)).tolist() == want
    assert want[:3] == [0, 1, 1] and want[-1] == 255


@pytest.mark.parametrize("bad", [[-1.0], [1.0, -1e-300], [np.nan], [2.0, np.inf], [-np.inf],
                                 [0.0, 1.0, np.nan, 3.0]])
def test_encode_refuses_what_the_numpy_version_refuses(bad):
    q = msg.DensityQuantizer()
    for f in (q.encode, lambda r: encode_numpy(q, r)):
        with pytest.raises(ValueError, match="finite and >= 0"):
            f(np.array(bad))
