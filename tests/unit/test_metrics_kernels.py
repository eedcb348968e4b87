"""The end-of-run metrics without DataFrames (metrics.py): the compiled message tally and the
transmission aggregates give what numpy and pandas give on the whole table."""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des import metrics as metrics_module
from sgcp_des import metrics_kernels
from sgcp_des.config import load_scenario
from sgcp_des.metrics import (
    _MAX_BINS,
    MessageTally,
    overhead_split,
    transmission_metrics,
)
from sgcp_des.sim import Simulation
from sgcp_des.trace import CATEGORIES, TraceSinks

ROOT = Path(__file__).resolve().parents[2]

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
    _assert_tally_equals_brute_force(tally, codes, dl, late, created)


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


def _assert_tally_equals_brute_force(tally: MessageTally, codes, dl, late, created) -> None:
    """The tally's counts and latency parts equal np.bincount / np.unique on the rows (the
    latencies as numpy computes ``dl - created``)."""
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


@pytest.mark.parametrize("ctype", [np.float64, np.float32, np.int32, np.uint64])
def test_message_tally_float_and_other_creation_times(ctype) -> None:
    """Creation times of another type than the table's int64 (floats with fractions and NaN,
    narrower or unsigned integers) give the latencies numpy's ``dl - created`` gives."""
    rng = np.random.default_rng(7)
    n = 400
    codes = rng.integers(0, 4, n)
    created = rng.integers(0, 10**6, n).astype(ctype)
    if np.dtype(ctype).kind == "f":
        created[codes == 1] += np.asarray(0.5, dtype=ctype)  # fractions: the sorting path
        created[rng.random(n) < 0.05] = np.nan  # NaN latencies of delivered rows
    dl = np.where(rng.random(n) < 0.3, np.nan,
                  created.astype(np.float64) + rng.integers(0, 3000, n))
    late = rng.random(n) < 0.4
    tally = MessageTally()
    tally.add(codes.astype(np.int16), dl, late, created)
    _assert_tally_equals_brute_force(tally, codes, dl, late, created)


def test_message_tally_bins_stay_within_max_bins(monkeypatch) -> None:
    """Types whose latency ranges together exceed _MAX_BINS: the flat bins array never is
    wider than _MAX_BINS (the memory of one distinct_counts bincount), the types left out go
    through distinct_counts, and the result equals brute force."""
    widths: list[int] = []
    real = metrics_module.latency_bins

    def recording(codes, t_del, t_cre, lo, offset, width):
        widths.append(int(width))
        return real(codes, t_del, t_cre, lo, offset, width)

    monkeypatch.setattr(metrics_module, "latency_bins", recording)
    rng = np.random.default_rng(3)
    n = 300
    codes = rng.integers(0, 5, n)
    created = rng.integers(0, 10**6, n).astype(np.int64)
    lat = rng.integers(0, 100, n).astype(float)
    span = int(0.45 * _MAX_BINS)  # two types fit, the third and later do not
    dl = np.where(rng.random(n) < 0.2, np.nan, created + lat)
    for c in range(5):  # the wide latency of each type delivered
        dl[np.flatnonzero(codes == c)[0]] = created[np.flatnonzero(codes == c)[0]] + span
    late = rng.random(n) < 0.4
    tally = MessageTally()
    tally.add(codes.astype(np.int16), dl, late, created)
    assert widths and max(widths) <= _MAX_BINS
    _assert_tally_equals_brute_force(tally, codes, dl, late, created)


@pytest.mark.parametrize("case", ["all_negative", "some_negative", "short_created",
                                  "short_delivered", "short_late", "float_codes", "2d_codes"])
def test_message_tally_rejects_bad_inputs(case) -> None:
    """Negative or non-integer codes and columns of unequal lengths raise before the
    compiled passes (which do no bounds check), leaving the tally as it was."""
    n = 6
    codes = np.array([0, 1, 2, 0, 1, 2])
    dl = np.array([5.0, np.nan, 7.0, 8.0, 9.0, 10.0])
    late = np.zeros(n, dtype=bool)
    created = np.zeros(n, dtype=np.int64)
    tally = MessageTally()
    tally.add(codes, dl, late, created)
    before = (tally.rows.tolist(), tally.lost.tolist(), tally.late.tolist(),
              {c: [p[1].tolist() for p in parts] for c, parts in tally._lat.items()})
    args = [codes, dl, late, created]
    error: type[Exception] = ValueError
    if case == "all_negative":
        args[0] = np.full(n, -1)
    elif case == "some_negative":
        args[0] = np.array([0, -1, 2, 0, 1, 2], dtype=np.int16)
    elif case == "short_created":
        args[3] = created[:-1]
    elif case == "short_delivered":
        args[1] = dl[:-1]
    elif case == "short_late":
        args[2] = late[:-2]
    elif case == "float_codes":
        args[0], error = codes.astype(float), TypeError
    else:
        args[0] = codes.reshape(2, 3)
    with pytest.raises(error):
        tally.add(*args)
    assert (tally.rows.tolist(), tally.lost.tolist(), tally.late.tolist(),
            {c: [p[1].tolist() for p in parts] for c, parts in tally._lat.items()}) == before


def test_transmission_metrics_reject_float_tb_bytes() -> None:
    """TB sizes that are not integers would be truncated by the exact int64 sums: refused."""

    class _Floats:
        def iter_columns(self, cols):
            yield {"msg_type": np.array([0, 1], dtype=np.int16),
                   "tb_bytes": np.array([10.5, 3.0])}

        def categories(self, col):
            return ["beacon", "grant"]

    with pytest.raises(TypeError):
        transmission_metrics(_Floats(), 1.0)  # type: ignore[arg-type]


def test_tally_kernels_load_at_setup(monkeypatch) -> None:
    """warm_up (Simulation.__init__, messages table on) loads the argument types the end of a
    real run passes to the tally kernels: every call of the run has types warm_up already
    used, and (compiled) the run adds no signature."""
    kernels = ("tally_pass", "latency_bins")
    seen: dict[str, list[tuple]] = {name: [] for name in kernels}

    def recording(name):
        real = getattr(metrics_module, name)

        def call(*args):
            seen[name].append(tuple(numba.typeof(a) for a in args))
            return real(*args)
        return call

    for name in kernels:
        monkeypatch.setattr(metrics_module, name, recording(name))
    sim = Simulation(load_scenario(ROOT / "scenarios" / "highway.toml", {
        "mobility.road_length_m": 600.0, "mobility.density_per_km": 100.0,
        "sim.duration_s": 0.4, "sim.warmup_s": 0.1, "sim.trace_level": "full",
        "sim.progress": False}))
    warm = {name: set(seen[name]) for name in kernels}
    compiled = hasattr(metrics_kernels.tally_pass, "signatures")
    before = ([len(getattr(metrics_kernels, k).signatures) for k in kernels] if compiled
              else None)
    for name in kernels:
        seen[name].clear()
    sim.run()
    sim.close()
    assert all(warm[name] for name in kernels)
    assert all(seen[name] for name in kernels)  # the run did use both kernels
    for name in kernels:
        assert set(seen[name]) <= warm[name]
    if compiled:
        assert min(before) >= 1
        assert [len(getattr(metrics_kernels, k).signatures) for k in kernels] == before
