"""Round 8's compiled passes of the reception side against the numpy formulations they
replace: the message-row columns of buffered broadcasts (``np.repeat`` by the messages' row
counts, ``drop_cause_index`` per row) and the sensing log's compaction gather (``np.take``
row by row, in place or into a new log)."""

from __future__ import annotations

import numpy as np
import pytest

from sgcp_des.radio.message_rows import _DROP_INDEX, _RADIO_DROP, DROP_CAUSES
from sgcp_des.radio.reassembly_kernels import message_columns
from sgcp_des.radio.sensing_kernels import gather_columns
from sgcp_des.radio.types import CAUSES


def _numpy_columns(per_msg, counts, t, fail, lut):
    """The formulation ``MessageRows._extend`` had: repeats, then where and gathers."""
    deadline = np.repeat(per_msg[:, 5], counts)
    reason, type_codes = np.repeat(per_msg[:, 6:].T, counts, axis=1)
    delivered = np.isfinite(t)
    lost = np.where(reason >= 0, reason, _RADIO_DROP[fail])
    codes = lut[np.where(delivered, _DROP_INDEX["delivered"], lost)]
    return type_codes.astype(np.int16), codes, delivered & (t > deadline)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("with_types", [True, False])
def test_message_columns_are_the_repeats_and_drop_causes(seed, with_types):
    """Every per-row column (type codes, drop causes, late flags) as the numpy repeats give
    it: messages with no row, MAC reasons or none, radio causes incl. -1 (none), NaN /
    +-inf / finite delivery times before, at and after the deadline."""
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 12))
    counts = rng.integers(0, 7, m).astype(np.int64)
    rows = int(counts.sum())
    deadline = rng.integers(0, 50, m)
    per_msg = np.stack([rng.integers(0, 10**9, m), rng.integers(0, 400, m),
                        rng.integers(1, 2000, m), rng.integers(0, 10**7, m),
                        rng.integers(-1, 30, m), deadline,
                        np.where(rng.random(m) < 0.5, -1, rng.integers(0, len(DROP_CAUSES), m)),
                        rng.integers(0, 12, m)], axis=1).astype(np.int64)
    t = rng.choice(np.array([np.nan, np.inf, -np.inf, 0.0, 25.0, 49.0, 50.0, 51.5]), rows)
    t = np.where(rng.random(rows) < 0.3, np.repeat(deadline, counts).astype(float), t)
    fail = rng.integers(-1, len(CAUSES), rows).astype(np.int16)
    lut = rng.permutation(40)[:len(DROP_CAUSES)].astype(np.int16)
    types = np.full(rows if with_types else 0, -7, dtype=np.int16)
    codes = np.full(rows, -7, dtype=np.int16)
    late = np.zeros(rows, dtype=bool)
    message_columns(per_msg[:, 5:].T.copy(), counts, t, fail, _RADIO_DROP,
                    _DROP_INDEX["delivered"], lut, types, codes, late)
    w_types, w_codes, w_late = _numpy_columns(per_msg, counts, t, fail, lut)
    np.testing.assert_array_equal(codes, w_codes)
    np.testing.assert_array_equal(late, w_late)
    if with_types:
        np.testing.assert_array_equal(types, w_types)
    # the draws reach every branch: late and on-time rows, lost rows with a MAC reason and
    # with a radio cause
    lost_reason = np.repeat(per_msg[:, 6], counts)[~np.isfinite(t)]
    assert w_late.any() and (np.isfinite(t) & ~w_late).any()
    assert (lost_reason >= 0).any() and (lost_reason < 0).any()


def test_message_columns_by_hand():
    """Three rows of one message without a MAC reason, lost with radio causes -1 (none),
    "ok" and "collision", then a row delivered 1 us late and one at its deadline."""
    per_msg = np.array([[5, 2, 300, 10, 1, 40, -1, 3],
                        [6, 4, 200, 20, 2, 50, -1, 7]], dtype=np.int64)
    counts = np.array([3, 2], dtype=np.int64)
    t = np.array([np.nan, np.nan, np.inf, 51.0, 50.0])
    fail = np.array([-1, CAUSES.index("ok"), CAUSES.index("collision"), -1, 0], dtype=np.int16)
    lut = (100 + np.arange(len(DROP_CAUSES))).astype(np.int16)
    types, codes = np.zeros(5, dtype=np.int16), np.zeros(5, dtype=np.int16)
    late = np.ones(5, dtype=bool)
    message_columns(per_msg[:, 5:].T.copy(), counts, t, fail, _RADIO_DROP,
                    _DROP_INDEX["delivered"], lut, types, codes, late)
    want = [100 + DROP_CAUSES.index(c)
            for c in ("not_received", "not_received", "collision", "delivered", "delivered")]
    assert codes.tolist() == want
    assert late.tolist() == [False, False, False, True, False]
    assert types.tolist() == [3, 3, 3, 7, 7]


@pytest.mark.parametrize("seed", range(8))
def test_gather_columns_is_take_row_by_row(seed):
    """Into a new log and in place (ascending kept entries: each read before a write reaches
    it), row by row as ``np.take``; the entries after the kept ones are left alone in place."""
    rng = np.random.default_rng(seed)
    rows, n = int(rng.integers(1, 6)), int(rng.integers(1, 40))
    src = rng.standard_normal((rows, n)).astype(np.float32)
    src[rng.random(src.shape) < 0.3] = -np.inf
    # NaNs with payloads (quiet and signalling): compared as bits, not as NaN == NaN
    bits = src.view(np.uint32)
    nan = rng.random(src.shape) < 0.2
    bits[nan] = (np.uint32(0x7F800000) | rng.integers(1, 1 << 23, src.shape, dtype=np.uint32)
                 | (rng.integers(0, 2, src.shape, dtype=np.uint32) << np.uint32(31)))[nan]
    keep = np.flatnonzero(rng.random(n) < rng.random()).astype(np.int64)
    want = np.stack([np.take(src[r], keep) for r in range(rows)]).view(np.uint32)
    fill = np.uint32(0x7FC01234)
    out = np.full((rows, n + 5), fill, dtype=np.uint32).view(np.float32)
    gather_columns(src, keep, out)
    np.testing.assert_array_equal(out[:, :keep.size].view(np.uint32), want)
    assert (out[:, keep.size:].view(np.uint32) == fill).all()
    same = src.copy()
    gather_columns(same, keep, same)
    np.testing.assert_array_equal(same[:, :keep.size].view(np.uint32), want)
    np.testing.assert_array_equal(same[:, keep.size:].view(np.uint32), bits[:, keep.size:])
