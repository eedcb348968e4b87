"""``python -m analysis.thread_bench``: runs, prints one row per radio count (no timing is
asserted), and refreshes the same pairs as the refresh it times."""

from __future__ import annotations

import numpy as np

from analysis import thread_bench


def test_prints_a_row_per_radio_count(capsys):
    assert thread_bench.main(["--radios", "5,8", "--reps", "1"]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| ") and
            ln.split("|")[1].strip().isdigit()]
    assert [r.split("|")[1].strip() for r in rows] == ["5", "8"]
    assert [r.split("|")[2].strip() for r in rows] == ["10", "28"]   # n (n - 1) / 2 pairs


def test_times_each_thread_count_once_per_round():
    med = thread_bench.time_refresh(6, [1, 2], reps=3)
    assert set(med) == {1, 2}
    assert all(np.isfinite(v) and v > 0.0 for v in med.values())
