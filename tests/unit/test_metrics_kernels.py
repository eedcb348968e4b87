"""The end-of-run metrics without DataFrames (metrics.py): the compiled message tally and the
transmission aggregates give what numpy and pandas give on the whole table."""

from __future__ import annotations

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.metrics import (
    _MAX_BINS,
    MessageTally,
    overhead_split,
    transmission_metrics,
)
from sgcp_des.trace import CATEGORIES, TraceSinks

#: latency draws (us): whole numbers in a narrow range (binned), fractions, a range wider
#: than the bins, an infinite one (the sorting paths)
_KINDS = ("whole", "fraction", "wide", "inf")


def _chunk(rng: np.random.Generator, n: int, types: int, kind: str):
    codes = rng.integers(0, types, n)
    created = rng.integers(0, 10**6, n).astype(np.int64)
    lat = rng.integers(0, 3000, n).astype(float)
    if kind == "fraction":
        lat = lat + rng.choice([0.0, 0.25, 0.5], n)
    elif kind == "wide":
        lat[rng.random(n) < 0.3] = 2.0 * _MAX_BINS + 7.0
    elif kind == "inf":
        lat[rng.random(n) < 0.2] = np.inf
    dl = np.where(rng.random(n) < 0.3, np.nan, created + lat)
    return codes, dl, rng.random(n) < 0.4, created


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 60), st.integers(1, 6), st.sampled_from(_KINDS),
                          st.integers(0, 2**31 - 1)), min_size=1, max_size=8),
       st.booleans())
def test_message_tally_equals_brute_force(chunks, int16) -> None:
    """Rows, lost and late rows per type and the distinct latencies with their counts equal
    np.unique / counts on the concatenated table, whatever the latencies (binned or sorted
    per type and chunk) and the codes' integer type."""
    parts = [_chunk(np.random.default_rng(seed), n, types, kind)
             for n, types, kind, seed in chunks]
    tally = MessageTally()
    for codes, dl, late, created in parts:
        tally.add(codes.astype(np.int16 if int16 else np.int64), dl, late, created)
    codes, dl, late, created = (np.concatenate(c) for c in zip(*parts, strict=True))
    k = int(codes.max()) + 1 if codes.size else 0
    lost = np.isnan(dl)
    assert tally.rows.tolist()[:k] == np.bincount(codes, minlength=k).tolist()
    assert tally.lost.tolist()[:k] == np.bincount(codes[lost], minlength=k).tolist()
    assert tally.late.tolist()[:k] == np.bincount(codes[late & ~lost], minlength=k).tolist()
    lat = dl - created
    for c in range(k):
        v, cnt = tally._latency([c])
        rv, rc = np.unique(lat[(codes == c) & ~lost], return_counts=True)
        assert v.tobytes() == (rv / 1000.0).tobytes()
        assert cnt.tolist() == rc.tolist()


def test_message_tally_without_creation_times_counts_only() -> None:
    """Without creation times (the late/lost ratios) the counts are kept, no latencies."""
    codes, dl, late, created = _chunk(np.random.default_rng(1), 50, 3, "whole")
    a, b = MessageTally(), MessageTally()
    a.add(codes, dl, late)
    b.add(codes, dl, late, created)
    assert a.rows.tolist() == b.rows.tolist() and a.late.tolist() == b.late.tolist()
    assert a.lost.tolist() == b.lost.tolist() and not a._lat and b._lat
    cats = ["beacon", "grant", "point_cloud"]
    assert a.late_lost(cats) == b.late_lost(cats)


def _pandas_transmission_metrics(tx: pd.DataFrame, dur_s: float) -> dict:
    """The formulation compute_metrics had: a DataFrame grouped by type."""
    by_type = (tx.groupby("msg_type", observed=True)["tb_bytes"].sum() * 8 / dur_s / 1e6)
    return {"overhead_mbps": {"total": float(by_type.sum()),
                              "by_type": {str(k): float(v) for k, v in by_type.items()}},
            "tbs_per_s": len(tx) / dur_s,
            "overhead_split_mbps": overhead_split(tx["tb_bytes"].to_numpy(),
                                                  tx["msg_type"].to_numpy(), dur_s)}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 40), st.integers(1, 13), st.integers(0, 2**31 - 1)),
                min_size=0, max_size=10),
       st.sampled_from([None, 16, 64]), st.sampled_from([0.3, 1.0, 7.77]))
def test_transmission_metrics_equal_the_pandas_formulation(blocks, chunk_rows, dur_s) -> None:
    """overhead_mbps (its float total over up to 13 types: numpy's pairwise sum, as pandas),
    tbs_per_s and overhead_split_mbps equal the DataFrame formulation bit for bit, on
    in-memory and spilled tables, a new type beyond the fixed list and an empty table."""
    sinks = TraceSinks("full", chunk_rows=chunk_rows)
    t = sinks["transmissions"]
    names = np.array(list(CATEGORIES["msg_type"]) + ["mystery"])
    for n, types, seed in blocks:
        rng = np.random.default_rng(seed)
        t.extend(t_us=rng.integers(0, 10**6, n), slot=0, tx=1, msg_id=np.arange(n),
                 msg_type=names[rng.integers(0, types, n)], subch_first=0, subch_count=1,
                 tb_bytes=rng.integers(1, 10**5, n), mcs=5, retx=0)
    got = transmission_metrics(t, dur_s)
    want = _pandas_transmission_metrics(t.frame(), dur_s)
    assert got == want
    assert list(got["overhead_mbps"]["by_type"]) == list(want["overhead_mbps"]["by_type"])
    sinks.close()
