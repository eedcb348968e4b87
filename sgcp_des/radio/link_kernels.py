"""The medium's per-link estimates (numba, ``cache=True``; plain Python with
``NUMBA_DISABLE_JIT=1``).

For unicast link adaptation the medium keeps, per (transmitter, receiver) radio pair, the last
effective SINR measured on the link and an EWMA of the interference plus noise per subchannel
on the link's own subchannels (:meth:`~sgcp_des.radio.medium.Medium.link_mean_sinr_db`).
The slot kernel (:func:`~sgcp_des.radio.physics.resolve_block`) applies :func:`ewma_mw` to
each pair as it evaluates it; :func:`update_links` is the reference pass over a block's
evaluated pairs in pair order (the package no longer calls it; the tests compare the kernel's
estimates with it).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def ewma_mw(current_mw: float, sample_mw: float, weight: float) -> float:
    """Exponentially weighted mean of linear powers (mW), ``w x + (1 - w) cur``; the first
    sample (``current`` NaN) starts it."""
    if np.isnan(current_mw):
        return sample_mw
    return weight * sample_mw + (1.0 - weight) * current_mw


@njit(cache=True)
def update_links(pair_tb, pair_col, tx, cols, sinr_db, inn_mw, cause, skip_cause, cap,
                 last_sinr, link_inn, weight):
    """Apply every evaluated pair of a block to the link estimates, in pair order (slot
    order, so a link measured in several slots of the block ends with its newest sample).

    Pair q is TB ``pair_tb[q]`` (transmitter radio ``tx[pair_tb[q]]``) at column
    ``pair_col[q]`` (radio ``cols[pair_col[q]]``), with effective SINR ``sinr_db[q]`` (dB) and
    interference plus noise ``inn_mw[q]`` (mW); pairs whose ``cause`` is ``skip_cause``
    (half-duplex: nothing was measured) are skipped. ``last_sinr`` and ``link_inn`` are the
    flat (``cap * cap``) views of the (transmitter, receiver) arrays, updated in place."""
    for q in range(pair_tb.size):
        if cause[q] == skip_cause:
            continue
        li = tx[pair_tb[q]] * cap + cols[pair_col[q]]
        last_sinr[li] = sinr_db[q]
        link_inn[li] = ewma_mw(link_inn[li], inn_mw[q], weight)

