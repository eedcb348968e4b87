"""Trace tables streamed to parquet row groups (trace.py): same frames and files as in memory,
and a whole run gives the reference tables whether or not its traces spill."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import load_scenario
from sgcp_des.metrics import (
    _MAX_PARTS,
    PHASES,
    MessageTally,
    distinct_counts,
    message_metrics,
    percentiles_of_counts,
)
from sgcp_des.sim import Simulation
from sgcp_des.trace import TraceSinks
from tests.perf.test_reference_hashes import CASES, table_hash


def test_trace_spills_row_groups_and_reads_back_the_same(tmp_path) -> None:
    """A table spilled to parquet row groups gives the frame and file of an in-memory one."""
    def fill(sinks):
        t = sinks["receptions"]
        rng = np.random.default_rng(3)
        for k in range(7):
            n = 5 + k
            t.extend(t_us=np.arange(n) + 100 * k, slot=np.arange(n), tx=rng.integers(0, 9, n),
                     rx=rng.integers(0, 9, n), msg_id=np.arange(n), msg_type="beacon" if k % 2
                     else np.array(["cpm", "beacon"] * n)[:n], distance_m=rng.random(n),
                     sinr_db=rng.normal(size=n), delivered=rng.random(n) < 0.5,
                     cause=np.array(["ok", "sinr", "collision"] * n)[:n])
            t.add_values(1, 2, 3, 4, 5, f"type{k}", 1.5, 2.5, True, "sci")
        return t

    mem = fill(TraceSinks("full", chunk_rows=None))
    spl = fill(TraceSinks("full", chunk_rows=8))
    assert spl.spilled and not mem.spilled
    a, b = mem.frame(), spl.frame()
    pd.testing.assert_frame_equal(a, b)
    mem_dir, spl_dir = tmp_path / "m", tmp_path / "s"
    mem_dir.mkdir()
    spl_dir.mkdir()
    mem.write_parquet(mem_dir / "r.parquet")
    spl.write_parquet(spl_dir / "r.parquet")
    ra, rb = pd.read_parquet(mem_dir / "r.parquet"), pd.read_parquet(spl_dir / "r.parquet")
    pd.testing.assert_frame_equal(ra.astype({c: str for c in ("msg_type", "cause")}),
                                  rb.astype({c: str for c in ("msg_type", "cause")}))
    # more rows after a read: still all there
    spl.add_values(9, 9, 9, 9, 9, "late", 0.0, 0.0, False, "ok")
    assert len(spl.frame()) == len(a) + 1


def test_a_run_that_spills_gives_the_same_tables(tmp_path) -> None:
    path, sets = CASES["highway-60"]
    frames = []
    for chunk in (None, 700):
        sim = Simulation(load_scenario(path, dict(sets, **{"sim.progress": False})))
        for t in sim.sinks.tables.values():
            t.chunk_rows = chunk
        res = sim.run()
        if chunk:
            assert sim.sinks["receptions"].spilled and sim.sinks["messages"].spilled
        frames.append({k: table_hash(v) for k, v in sim.sinks.frames().items()})
        frames[-1]["metrics"] = json.dumps(res.metrics, sort_keys=True, default=str)
        sim.sinks.write(tmp_path)
        assert len(pd.read_parquet(tmp_path / "receptions.parquet")) == sim.sinks[
            "receptions"].count
        sim.sinks.close()
        sim.close()
    assert frames[0] == frames[1]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-5, 5) | st.floats(-1e3, 1e3, allow_nan=False), min_size=1,
                max_size=40))
def test_percentiles_of_counts_equal_numpy_bit_for_bit(xs) -> None:
    x = np.asarray(xs, dtype=float) / 7.0
    v, cnt = np.unique(x, return_counts=True)
    q = (0, 1, 25, 50, 90, 99, 100)
    assert percentiles_of_counts(v, cnt, q) == [float(p) for p in np.percentile(x, q)]


def test_message_metrics_stream_equal_the_whole_table_by_hand(tmp_path) -> None:
    """Streaming aggregates over spilled row groups give what pandas gives on the whole
    table: rows, lost and late shares per type and phase, latency percentiles."""
    rng = np.random.default_rng(5)
    types = np.array(["beacon", "grant", "upload_assignment", "point_cloud", "mystery"])
    sinks = TraceSinks("messages", chunk_rows=50)
    t = sinks["messages"]
    for k in range(30):
        n = int(rng.integers(1, 20))
        created = rng.integers(0, 10_000, n)
        dl = np.where(rng.random(n) < 0.3, np.nan, created + rng.integers(0, 40, n) * 500.0)
        t.extend(msg_id=k, msg_type=types[rng.integers(0, 5 if k > 3 else 1, n)],
                 src=1, dst=np.arange(n), bytes=300, t_created_us=created,
                 t_delivered_us=dl, cycle=0, late=rng.random(n) < 0.4, deadline_us=100_000,
                 drop_cause=np.where(np.isnan(dl), "deadline", "delivered"))
    assert t.spilled
    got = message_metrics(t)
    df = t.frame()
    df["type"] = df["msg_type"].astype(str)
    df["phase"] = df["type"].map(PHASES).fillna("other")
    ok = df["t_delivered_us"].notna()
    lat = (df["t_delivered_us"] - df["t_created_us"]) / 1000.0
    for ty, g in df.groupby("type"):
        okg = g["t_delivered_us"].notna()
        assert got["delivery_ratio"][ty] == okg.mean()
        assert got["lost_ratio"]["by_type"][ty] == (~okg).mean()
        assert got["late_ratio"]["by_type"][ty] == (g["late"] & okg).mean()
        ref = np.percentile(lat[g.index][okg], [50, 90, 99]) if okg.any() else []
        assert [got["latency_ms"][ty].get(p) for p in ("p50", "p90", "p99")][:len(ref)] == \
            list(ref)
    for ph, g in df.groupby("phase"):
        okg = g["t_delivered_us"].notna()
        assert got["lost_ratio"]["by_phase"][ph] == (~okg).mean()
        if okg.any():
            assert got["phase_latency_ms"][ph]["p90"] == np.percentile(lat[g.index][okg], 90)
            assert got["phase_latency_ms"][ph]["n"] == int(okg.sum())
    assert ok.any() and not set(got["phase_latency_ms"]) - set(df["phase"])
    empty = MessageTally()
    assert empty.metrics([]) == {"latency_ms": {}, "delivery_ratio": {},
                                 "late_ratio": {"by_type": {}, "by_phase": {}},
                                 "lost_ratio": {"by_type": {}, "by_phase": {}}}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 30), st.integers(0, 2**31 - 1)), min_size=0,
                max_size=12), st.sampled_from([None, 7, 40]))
def test_reception_metrics_stream_equal_the_whole_table(chunks, chunk_rows) -> None:
    """prr and reception_causes streamed over (spilled) chunks equal prr_at and the value
    counts on the whole frame, ties of the causes included (few causes, random counts)."""
    from sgcp_des.metrics import _value_counts, prr_at, reception_metrics

    sinks = TraceSinks("full", chunk_rows=chunk_rows)
    t = sinks["receptions"]
    causes = np.array(["ok", "collision", "half_duplex", "propagation"])
    for n, seed in chunks:
        rng = np.random.default_rng(seed)
        t.extend(t_us=0, slot=0, tx=1, rx=np.arange(n), msg_id=seed,
                 msg_type=np.array(["beacon", "grant"])[rng.integers(0, 2, n)],
                 distance_m=rng.choice([44.9, 45.0, 54.99, 55.0, 100.0, 104.0, 305.0], n),
                 sinr_db=0.0, delivered=rng.random(n) < 0.6,
                 cause=causes[rng.integers(0, int(rng.integers(1, 5)), n)])
    got = reception_metrics(t)
    rx = t.frame()
    want = {"prr": prr_at(rx)}
    if len(rx):
        want["reception_causes"] = _value_counts(rx["cause"])
    assert got == want
    assert list(got.get("reception_causes", {})) == list(want.get("reception_causes", {}))
    sinks.close()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-10, 10**5) | st.sampled_from([0.5, 2.25, 1e12, -3.0]),
                min_size=0, max_size=60))
def test_distinct_counts_equal_numpy_unique(xs) -> None:
    """The binned count of whole numbers (and the sorting fallback for fractions and wide
    ranges) gives np.unique's values and counts, same dtypes."""
    x = np.asarray(xs, dtype=float)
    v, c = distinct_counts(x)
    rv, rc = np.unique(x, return_counts=True)
    assert v.dtype == rv.dtype and c.dtype == np.int64
    assert v.tobytes() == rv.tobytes() and c.tolist() == rc.tolist()


def test_message_tally_merging_its_parts_changes_nothing() -> None:
    """A tally fed many more chunks than it keeps parts gives the latency percentiles of
    one tally fed the whole table at once."""
    rng = np.random.default_rng(3)
    chunks = []
    for _ in range(3 * _MAX_PARTS):
        n = int(rng.integers(1, 30))
        created = rng.integers(0, 10_000, n).astype(np.int64)
        dl = np.where(rng.random(n) < 0.2, np.nan, created + rng.integers(0, 400, n) * 250.0)
        chunks.append((rng.integers(0, 2, n), dl, rng.random(n) < 0.3, created))
    many, one = MessageTally(), MessageTally()
    for ch in chunks:
        many.add(*ch)
    one.add(*(np.concatenate(col) for col in zip(*chunks, strict=True)))
    assert max(len(p) for p in many._lat.values()) <= _MAX_PARTS
    assert many.metrics(["beacon", "grant"]) == one.metrics(["beacon", "grant"])
