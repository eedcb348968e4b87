"""An in-memory table written to parquet straight from its columns (Table.write_parquet) reads
back as the DataFrame written through pandas did (``frame().to_parquet``): same values,
dtypes and categories, with rows, without rows, after a read that merged its chunks."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sgcp_des.trace import TABLES, TraceSinks


def _assert_same_read(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    for c in a.columns:
        if isinstance(a[c].dtype, pd.CategoricalDtype):
            assert a[c].cat.categories.equals(b[c].cat.categories)
            assert a[c].cat.categories.dtype == b[c].cat.categories.dtype


def _fill(t, rng: np.random.Generator, blocks: int) -> None:
    for k in range(blocks):
        n = int(rng.integers(1, 30))
        cols = {}
        for c in t.columns:
            if c in t._vocab:  # strings, a scalar, or codes; a new category now and then
                names = list(t.categories(c)) + ([f"new{k}"] if k % 3 == 0 else [])
                pick = np.array(names, dtype=object)[rng.integers(0, len(names), n)]
                cols[c] = pick if k % 2 else str(pick[0])
            elif c in ("delivered", "late", "is_cav"):
                cols[c] = rng.random(n) < 0.5
            elif c in ("distance_m", "sinr_db", "t_delivered_us", "x", "y", "yaw", "length",
                       "width", "score"):
                v = rng.normal(size=n) * 100
                cols[c] = np.where(rng.random(n) < 0.2, np.nan, v)
            else:
                cols[c] = rng.integers(0, 1000, n) if k % 2 else int(rng.integers(0, 9))
        t.extend(**cols)
        if k % 4 == 1:  # a row through the per-row path
            t.add_values(*[cols[c][0] if isinstance(cols[c], np.ndarray) else cols[c]
                           for c in t.columns])


@pytest.mark.parametrize("name", sorted(TABLES))
@pytest.mark.parametrize("blocks", [0, 1, 9])
@pytest.mark.parametrize("read_first", [False, True])
def test_write_parquet_reads_back_as_the_pandas_file(tmp_path, name, blocks, read_first):
    sinks = TraceSinks("full", chunk_rows=None)
    t = sinks[name]
    _fill(t, np.random.default_rng(blocks), blocks)
    want = tmp_path / "pandas.parquet"
    t.frame().to_parquet(want, index=False)  # the old formulation
    if not read_first:  # a fresh table of the same rows: chunks as written, never merged
        sinks = TraceSinks("full", chunk_rows=None)
        t = sinks[name]
        _fill(t, np.random.default_rng(blocks), blocks)
    got = tmp_path / "direct.parquet"
    t.write_parquet(got)
    _assert_same_read(pd.read_parquet(want), pd.read_parquet(got))
    assert len(pd.read_parquet(got)) == t.count
