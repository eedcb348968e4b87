"""A leader's PDPG round whose game inputs all equal the last round's reuses that round's
schedule (``agent._PlanMemo``): a run with the memo is the run without it, message for
message, and the memo is hit in the scene used."""

from __future__ import annotations

import numpy as np

import sgcp_des as sd
from sgcp_des.protocol import agent as agent_mod
from sgcp_des.protocol.agent import _PlanMemo
from sgcp_des.protocol.dataplane import LinkBudget, UploadFormat
from sgcp_des.protocol.scheduling import Schedule

# two groups of CAVs 60 m apart at a crossing: several conflicting leaders exchange claims
POSITIONS = [[x, y, h, 5.0] for x, y, h in
             [(0, 0, 0), (8, 2, 0), (16, 0, 0), (24, 3, 0), (4, -6, 0),
              (60, 0, 180), (68, 2, 180), (76, 0, 180), (84, 3, 180), (64, -6, 180),
              (30, 30, 90), (32, 38, 90), (28, 46, 90)]]


def _run(monkeypatch, memo: bool) -> tuple[sd.RunResult, list[int]]:
    hits = [0]
    same = _PlanMemo.same_inputs

    def counting(self, *args):
        out = same(self, *args)
        hits[0] += out
        return out and memo

    monkeypatch.setattr(agent_mod._PlanMemo, "same_inputs", counting)
    res = sd.run(sd.tiny_scene(POSITIONS, duration_s=1.0, seed=4, protocol__n_max=4))
    monkeypatch.undo()
    return res, hits


def test_memoised_rounds_change_nothing(monkeypatch):
    with_memo, hits = _run(monkeypatch, True)
    without, _ = _run(monkeypatch, False)
    assert hits[0] > 0  # the scene exercises the memo
    for name in ("messages", "transmissions", "clusters", "detections"):
        a, b = with_memo.tables[name], without.tables[name]
        assert a.equals(b), name
    assert with_memo.metrics["protocol"] == without.metrics["protocol"]


def test_memo_compares_every_round_varying_input():
    fmt = UploadFormat()
    tb = np.array([[0, 0], [0, 900]])
    links = LinkBudget(tb, np.array([[0, 0], [0, 5]]), 4, fmt)
    cur = Schedule(0, {1: np.array([True, False])}, {1: 2})
    others = np.array([0.0, 1.5])
    m = _PlanMemo(others, {3}, cur, links, Schedule.empty(0))
    assert m.same_inputs(others, {3}, cur, links)  # the very budget the memo holds
    same_cur = Schedule(0, {1: np.array([True, False])}, {1: 2})
    assert m.same_inputs(others.copy(), {3}, same_cur, LinkBudget(tb.copy(), links.mcs.copy(),
                                                                 4, fmt))
    assert not m.same_inputs(np.array([0.0, 1.25]), {3}, cur, links)
    assert not m.same_inputs(np.array([-0.0, 1.5]), {3}, cur, links)  # bit for bit
    assert not m.same_inputs(others, {3, 4}, cur, links)
    assert not m.same_inputs(others, {3}, None, links)
    assert not m.same_inputs(others, {3}, Schedule(0, {1: np.array([True, False])}, {1: 3}),
                             links)
    assert not m.same_inputs(others, {3}, cur, LinkBudget(np.array([[0, 0], [0, 800]]),
                                                          links.mcs, 4, fmt))
    assert not m.same_inputs(others, {3}, cur, LinkBudget(tb, links.mcs, 3, fmt))
