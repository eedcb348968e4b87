"""Compiled passes of :meth:`~sgcp_des.protocol.messages.DensityQuantizer.encode` (numba,
``cache=True``).

Every beacon and every DensityClaim encodes a few dozen densities; numpy's version makes a
dozen calls on that small array (two reductions for the check, then one pass per
operation), and the call chain, not the arithmetic, is the cost. The two kernels here do
the check and the argument of the logarithm in one pass, and everything after the
logarithm in another. The logarithm itself stays numpy's ``np.log`` (numba's ``log`` is
libm's, numpy's may be a SIMD one on some CPUs: keeping numpy's keeps the codes equal to
the bit everywhere). The other operations are single IEEE operations (max, divide, floor,
add, min, the cast of an integral float to uint8) in the order of the numpy version.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def log_args(r, rho_min, out):
    """``max(r, rho_min) / rho_min`` of every density into ``out`` (same length); False (with
    ``out`` partly written) as soon as a density is negative, infinite or NaN, as the
    numpy check ``min >= 0 and max < inf`` is False exactly then."""
    for i in range(r.size):
        x = r[i]
        if not (x >= 0.0 and x < np.inf):
            return False
        out[i] = (x if x >= rho_min else rho_min) / rho_min
    return True


@njit(cache=True)
def codes_of(r, logs, log_ratio, out):
    """The uint8 codes into ``out``: ``min(max(floor(logs / log_ratio) + 1, 1), 255)``,
    0 where ``r <= 0`` (``r`` the checked densities, ``logs`` the logarithms of
    :func:`log_args`)."""
    for i in range(r.size):
        if r[i] <= 0.0:
            out[i] = 0
            continue
        k = np.floor(logs[i] / log_ratio) + 1.0
        if k < 1.0:
            k = 1.0
        if k > 255.0:
            k = 255.0
        out[i] = np.uint8(k)
