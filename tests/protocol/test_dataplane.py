"""The shared upload data plane (issue 10 items 2 and 5): grant capacity, packing of points
into TB-sized messages, and, in simulation, planner bytes == MAC bytes for the same link and
grant."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import load_scenario
from sgcp_des.perception import grid
from sgcp_des.protocol import dataplane as dp
from sgcp_des.protocol.messages import Grant, PointCloudSegment
from sgcp_des.radio.phy import Phy
from sgcp_des.sim import Simulation

ROOT = Path(__file__).resolve().parents[2]

FMT = dp.UploadFormat()  # header 40 + 14 fixed + 4 per cell + 16 per point


def nb_cdf(r: int, n: int, q: float) -> float:
    """P[NB(n, q) <= r]: failures before the n-th success, by the closed form."""
    return sum(math.comb(n + k - 1, k) * q ** n * (1 - q) ** k for k in range(r + 1))


def test_harq_reserve_against_closed_form():
    r = dp.harq_reserve_slots(60, 0.1, 0.99)
    assert nb_cdf(r, 60 - r, 0.9) >= 0.99 and nb_cdf(r - 1, 61 - r, 0.9) < 0.99
    assert r == 12
    assert dp.harq_reserve_slots(60, 0.1, 0.0) == 0
    assert dp.harq_reserve_slots(10, 0.0, 0.99) == 0


def test_pack_points_by_hand():
    # TB of 200 B: 146 B after header and fixed part; cell 0: 4 + 5 x 16 = 84 B, 62 left;
    # cell 1: 4 + 3 x 16 = 52 B; its last 2 points go to the next message
    msgs = dp.pack_points([5, 5], 200, 2, FMT)
    assert msgs == [[(0, 0, 5), (1, 0, 3)], [(1, 3, 2)]]
    assert dp.fit_counts([5, 5], 200, 1, FMT) == (2, 8)
    # a TB too small for one point carries nothing
    assert dp.pack_points([5], 40 + 14 + 4 + 15, 3, FMT) == []


@settings(max_examples=60, deadline=None)
@given(counts=st.lists(st.integers(0, 300), min_size=0, max_size=12),
       tb=st.integers(60, 4000), n_tbs=st.integers(0, 8))
def test_pack_points_fills_tbs_in_priority_order(counts, tb, n_tbs):
    msgs = dp.pack_points(counts, tb, n_tbs, FMT)
    assert len(msgs) <= n_tbs
    taken = [0] * len(counts)
    last = (-1, 0)
    for msg in msgs:
        size = FMT.message_bytes(len(msg), sum(k for _, _, k in msg))
        assert size <= tb  # each message fits one TB (headers counted once per message)
        for pos, start, k in msg:
            assert k > 0 and start == taken[pos] and (pos, start) > last  # in order
            taken[pos] += k
            last = (pos, start)
    assert all(t <= c for t, c in zip(taken, counts, strict=True))
    sent = sum(taken)
    if sent < sum(counts) and len(msgs) < n_tbs:
        # an unused TB is left only when not even one point fits a TB
        assert FMT.message_bytes(1, 1) > tb
    if msgs and sent < sum(counts):
        # the last message is full: one more point (in a new cell entry) does not fit
        m = msgs[-1]
        used = FMT.message_bytes(len(m), sum(k for _, _, k in m))
        assert used + FMT.bytes_per_point > tb or (
            taken[m[-1][0]] == counts[m[-1][0]] and used + FMT.per_cell_bytes
            + FMT.bytes_per_point > tb)


def test_low_mcs_link_sends_the_points_that_fit():
    # regression (header bug): the old code reserved a header for every candidate message,
    # so a low-MCS link with room for k points sent none. Every MCS on one subchannel, one
    # cell with more points than the grant carries: k = (TB - 40 - 14 - 4) // 16 per TB
    phy = Phy(load_scenario(None, {}).phy)
    fitting = 0
    for mcs in range(phy.max_mcs + 1):
        plan = dp.grant_plan(phy, mcs, 1, 60, 12)
        k = max(0, (plan.tb_bytes - FMT.header_bytes - FMT.fixed_bytes
                    - FMT.per_cell_bytes) // 16)
        assert dp.fit_counts([100_000], plan.tb_bytes, plan.n_tbs, FMT)[1] == k * 48
        assert dp.fit_counts([3], plan.tb_bytes, plan.n_tbs, FMT)[1] == min(3, k * 48)
        fitting += k > 0
    assert 0 < fitting < phy.max_mcs + 1  # the lowest MCSs cannot carry one point on 10 PRBs
    assert dp.min_useful_mcs(phy, 1, FMT) == phy.max_mcs + 1 - fitting


def test_grant_plan_uses_the_tbs_of_the_whole_width():
    phy = Phy(load_scenario(None, {}).phy)
    one, three = dp.grant_plan(phy, 20, 1, 60, 12), dp.grant_plan(phy, 20, 3, 60, 12)
    assert one.tb_bytes == phy.tb_bytes(20, 1) and three.tb_bytes == phy.tb_bytes(20, 3)
    # PSCCH comes out of the first subchannel only: a 3-subchannel TB carries more than
    # three 1-subchannel TBs
    assert three.tb_bytes > 3 * one.tb_bytes
    assert three.bytes == 48 * three.tb_bytes
    spec = dp.GrantSpec(100, 4, 2, 3, 20)
    assert spec.resources() == [(100, 2, 3), (101, 2, 3), (102, 2, 3), (103, 2, 3)]


# ------------------------------------------------------------------ in simulation

GROUP = [[0.0, 0.0], [12.0, 3.5], [24.0, 0.0], [36.0, -3.5]]


class Recorder:
    """Wraps the planner's link budgets, the grants sent, the MAC's grant sends and the TBs
    submitted to the medium."""

    def __init__(self, sim: Simulation):
        m, sl = sim.method, sim.sidelink
        self.budgets: dict[tuple[int, int], tuple[np.ndarray, dp.LinkBudget]] = {}
        self.grants: list[tuple[int, Grant]] = []
        self.sends: list[tuple[list, list, int]] = []
        self.tbs: list = []
        self.sim = sim
        plan_links, send_message = m.planning_links, m.send_message
        send_on_grant, submit = sl.send_on_grant, sl.medium.submit

        def planning_links(rx, ids, w):
            b = plan_links(rx, ids, w)
            self.budgets[(sim.cycle, int(rx))] = (np.asarray(ids).copy(), b)
            return b

        def send_msg(msg, deadline_us, payload=None, priority=2):
            if isinstance(msg, Grant):
                self.grants.append((sim.cycle, msg))
            return send_message(msg, deadline_us, payload, priority)

        def sog(packets, grant, mcs=None):
            self.sends.append((list(packets), list(grant), mcs))
            return send_on_grant(packets, grant, mcs)

        def sub(tb, *a, **k):
            self.tbs.append(tb)
            return submit(tb, *a, **k)

        m.planning_links, m.send_message = planning_links, send_msg
        sl.send_on_grant, sl.medium.submit = sog, sub


@pytest.fixture(scope="module")
def sgcp_run():
    sc = load_scenario(None, {"mobility.kind": "static", "mobility.positions": GROUP,
                              "sim.method": "sgcp", "sim.duration_s": 1.5,
                              "sim.warmup_s": 0.5, "sim.progress": False,
                              "sim.trace_level": "messages"})
    sim = Simulation(sc)
    rec = Recorder(sim)
    res = sim.run()
    sim.close()
    return sim, rec, res


def test_planned_bytes_equal_mac_bytes_in_simulation(sgcp_run):
    sim, rec, _ = sgcp_run
    phy, method = sim.sidelink.phy, sim.method
    assert rec.grants, "no grant was sent"
    by_link = {}
    for packets, res, mcs in rec.sends:
        by_link[(packets[0].cycle, packets[0].src, packets[0].dst)] = (packets, res, mcs)
    checked = 0
    for cycle, g in rec.grants:
        # the planner's bytes for this member and width (last PDPG round of the cycle)
        ids, budget = rec.budgets[(cycle, g.src)]
        k = int(np.flatnonzero(ids == g.dst)[0])
        w = int(g.subchannels.size)
        pps = budget.plan(k, w)
        assert pps.tb_bytes == phy.tb_bytes(pps.mcs, w)
        # the leader lowers the MCS where the other members' in-band emission calls for it
        assert g.mcs <= pps.mcs
        planned = dp.grant_plan(phy, g.mcs, w, int(g.n_slots), method.harq_reserve(g.n_slots))
        assert np.array_equal(g.subchannels, np.arange(g.subchannels[0],
                                                       g.subchannels[0] + w))
        hit = by_link.get((cycle, g.dst, g.src))
        if hit is None:
            continue  # the grant was lost on the air
        packets, res, mcs = hit
        reserve = method.harq_reserve(len(res))
        # what the MAC can carry on these resources at this MCS == what PPS planned
        assert mcs == g.mcs
        assert sim.sidelink.grant_capacity_bytes(res, mcs, reserve) == planned.bytes
        assert len(packets) <= planned.n_tbs
        assert all(p.size_bytes <= planned.tb_bytes for p in packets)
        ids_sent = {p.msg_id for p in packets}
        new = [tb for tb in rec.tbs if tb.packet.msg_id in ids_sent and tb.retx == 0]
        # every message in exactly one TB spanning the whole grant, at the planned MCS
        assert len(new) <= len(packets)
        for tb in new:
            assert tb.mcs == g.mcs and tb.subch_count == w and tb.n_seg == 1
            assert tb.subch_first == int(g.subchannels[0])
        assert sum(phy.tb_bytes(tb.mcs, tb.subch_count) for tb in new) <= planned.bytes
        # cells are cut in the grant's (PPS's) priority order: the uploaded cells are a
        # prefix of the granted ones
        sent_cells = list(dict.fromkeys(c for p in packets for c in p.payload[0].cells))
        assert sent_cells == [int(c) for c in g.cells[:len(sent_cells)]]
        checked += 1
    assert checked > 0


def test_no_scheduled_link_sends_nothing_for_lack_of_header_room(sgcp_run):
    _, _, res = sgcp_run
    p = res.metrics["protocol"]
    assert p["upload_links"] > 0 and p["upload_links_empty"] == 0
    assert 0 < p["upload_bytes_sent"] <= p["upload_bytes_planned"]


def test_point_cloud_segments_fill_tbs(sgcp_run):
    sim, rec, _ = sgcp_run
    for packets, res, mcs in rec.sends:
        tb = sim.sidelink.phy.tb_bytes(mcs, res[0][2])
        msgs = [p.payload[0] for p in packets]
        assert all(isinstance(m, PointCloudSegment) for m in msgs)
        # all but the last message are full: no room for one more point (of a new cell)
        for p in packets[:-1]:
            assert p.size_bytes + FMT.per_cell_bytes + FMT.bytes_per_point > tb


def test_upload_packets_are_what_packet_builds_for_their_segments(sgcp_run):
    """Each upload packet of a run is what :meth:`packet` gives for its segment: the same
    fields, its size the message's own
    ``size_bytes``, consecutive message ids, and the bytes sent counted from them."""
    sim, rec, res = sgcp_run
    method = sim.method
    assert rec.sends
    total = 0
    for packets, _, _ in rec.sends:
        ids = [p.msg_id for p in packets]
        assert ids == list(range(ids[0], ids[0] + len(ids)))
        # one upload, one deadline (the link's), after the packets were made
        assert len({p.deadline_us for p in packets}) == 1
        assert packets[0].deadline_us > packets[0].t_created_us
        for p in packets:
            msg, sub = p.payload
            ref = method.packet(msg, p.deadline_us, payload=p.payload)  # (created now)
            assert (p.msg_type, p.src, p.dst, p.size_bytes, p.deadline_us, p.cycle,
                    p.priority) == (ref.msg_type, ref.src, ref.dst, ref.size_bytes,
                                    ref.deadline_us, ref.cycle, ref.priority)
            assert p.size_bytes == msg.size_bytes(method.enc)
            assert msg.point_bytes == sub.size_bytes
            assert type(p.size_bytes) is int and p.t_created_us == msg.t_created_us
            total += p.size_bytes
    assert res.metrics["protocol"]["upload_bytes_sent"] == total


@pytest.mark.parametrize("method", ["rs", "mug", "fullperception"])
def test_baselines_use_planned_mcs_and_slot_level_half_duplex(method):
    # regression: RS/MUG admitted links without the LA margin and ran never-measured links
    # at the default MCS; the half-duplex rule forbade sending and receiving in one window
    sc = load_scenario(None, {"mobility.kind": "static", "mobility.positions": GROUP,
                              "sim.method": method, "sim.duration_s": 0.6,
                              "sim.warmup_s": 0.3, "sim.progress": False,
                              "sim.trace_level": "messages"})
    sim = Simulation(sc)
    rec = Recorder(sim)
    plans = []
    if method != "fullperception":
        plan = sim.method.plan

        def wrapped(ctx):
            out = plan(ctx)
            plans.extend((ctx.cycle, tx, rx, ph, k, mcs) for tx, rx, ph, k, mcs, _ in out)
            return out

        sim.method.plan = wrapped
    sim.run()
    sim.close()
    phy = sim.sidelink.phy
    low = dp.min_useful_mcs(phy, 1, FMT)
    up = [tb for tb in rec.tbs if tb.packet.msg_type == "point_cloud"]
    assert up, "no upload"
    for _packets, res, mcs in rec.sends:
        assert mcs >= low  # every admitted link carries at least one point per TB
        assert len({c for _, _, c in res}) == 1 and res[0][2] == 1  # one subchannel
    if plans:
        want = {(c, tx, rx): mcs for c, tx, rx, _, _, mcs in plans}
        for tb in up:
            p = tb.packet
            assert tb.mcs == want[(p.cycle, p.src, p.dst)]
    # slot-level half-duplex: nobody receives an upload in a slot where it transmits one
    by_slot: dict[int, list] = {}
    for tb in up:
        by_slot.setdefault(tb.slot, []).append(tb.packet)
    for pk in by_slot.values():
        assert not {p.src for p in pk} & {p.dst for p in pk}
        assert len({p.src for p in pk}) == len(pk)  # one upload TB per transmitter and slot
    nodes_tx = {(tb.packet.cycle, tb.packet.src) for tb in up}
    nodes_rx = {(tb.packet.cycle, tb.packet.dst) for tb in up}
    both = len(nodes_tx & nodes_rx)
    if method == "mug":
        assert both > 0  # some CAV uploads and receives within one window


def _reference_pack(counts, tb_bytes, n_tbs, fmt):
    """The greedy fill written as plain loops (the definition :func:`dp.pack_points` runs
    compiled)."""
    out, pos, start = [], 0, 0
    room0 = tb_bytes - fmt.header_bytes - fmt.fixed_bytes
    while len(out) < n_tbs and pos < len(counts):
        room, msg = room0, []
        while pos < len(counts):
            left = counts[pos] - start
            if left <= 0:
                pos, start = pos + 1, 0
                continue
            k = min(left, (room - fmt.per_cell_bytes) // fmt.bytes_per_point)
            if k <= 0:
                break
            msg.append((pos, start, k))
            room -= fmt.per_cell_bytes + k * fmt.bytes_per_point
            start += k
        if not msg:
            break
        out.append(msg)
    return out


@settings(max_examples=80, deadline=None)
@given(counts=st.lists(st.integers(0, 400), min_size=0, max_size=15),
       tb=st.integers(40, 5000), n_tbs=st.integers(0, 10))
def test_pack_pieces_match_the_loop_definition(counts, tb, n_tbs):
    ref = _reference_pack(counts, tb, n_tbs, FMT)
    assert dp.pack_points(counts, tb, n_tbs, FMT) == ref
    msg, pos, start, k = dp.pack_pieces(counts, tb, n_tbs, FMT)
    flat = [(j, *piece) for j, m in enumerate(ref) for piece in m]
    assert list(zip(msg.tolist(), pos.tolist(), start.tolist(), k.tolist(), strict=True)) == flat
    sent = sum(p[2] for m in ref for p in m)
    cells = ref[-1][-1][0] + 1 if ref else 0
    assert dp.fit_counts(counts, tb, n_tbs, FMT) == (cells, sent)


@pytest.mark.parametrize("estimator", ["mean", "last"])
def test_batched_link_estimates_equal_one_query_each(sgcp_run, monkeypatch, estimator):
    """Sidelink.link_sinr_db_many (what PPS's planning links read) = link_sinr_db per link and
    width, to the bit (NaN rows for nodes not on the sidelink), for both link-adaptation
    estimators (both read the scenario's ``phy.la_estimator`` when asked)."""
    sim, _, _ = sgcp_run
    sl = sim.sidelink
    sc = sl._ctx.scenario
    monkeypatch.setattr(sl._ctx, "scenario", dataclasses.replace(
        sc, phy=dataclasses.replace(sc.phy, la_estimator=estimator)))
    ids = sl.node_ids() + [10**9]
    W = sl.phy.n_subch
    finite = 0
    for rx in sl.node_ids():
        got = sl.link_sinr_db_many(ids, rx, W)
        ref = np.array([[np.nan] + [sl.link_sinr_db(m, rx, w) for w in range(1, W + 1)]
                        for m in ids])
        assert np.array_equal(got, ref, equal_nan=True) and got.tobytes() == ref.tobytes()
        finite += int(np.isfinite(got).sum())
    assert finite > 0


def _la_loop(phy, sinr_db, margins, skip, top, default):
    """planned_links by its definition: Phy.la_mcs and Phy.tb_bytes one link and width at a
    time, a link stopping at its first width without a finite SINR."""
    n, w1 = sinr_db.shape
    mcs = np.full((n, w1), default, dtype=np.int64)
    tb = np.zeros((n, w1), dtype=np.int64)
    for k in range(n):
        if skip[k]:
            continue
        for w in range(1, w1):
            s = float(sinr_db[k, w])
            if not np.isfinite(s):
                break
            mcs[k, w] = phy.la_mcs(s, float(margins[w]), top, w)
            tb[k, w] = phy.tb_bytes(int(mcs[k, w]), w)
    return mcs, tb


@pytest.mark.parametrize("phy_set", [{}, {"phy.mcs_table": "qam256"},
                                     {"phy.threshold_model": "wilab"},
                                     {"phy.threshold_model": "fixed"}])
def test_planned_links_equal_link_adaptation_per_link_and_width(phy_set):
    phy = Phy(load_scenario(None, phy_set).phy)
    rng = np.random.default_rng(5)
    K = phy.n_subch
    thr, tb_table = dp.link_adaptation_table(phy)
    for W in (1, 3, K):
        sinr = rng.uniform(-15.0, 45.0, size=(40, W + 1))
        sinr[rng.random(sinr.shape) < 0.1] = np.nan
        sinr[3, 1:] = np.inf
        sinr[4, -1] = -np.inf
        # SINRs exactly at a threshold plus the margin (the comparison is <=)
        margins = np.concatenate([[0.0], rng.uniform(0.0, 10.0, W)])
        sinr[5, 1:] = thr[7, 1:W + 1] + margins[1:]
        skip = rng.random(40) < 0.1
        for top in (0, 15, phy.max_mcs):
            got = dp.planned_links(sinr, margins, skip, thr, tb_table, top, 11)
            ref = _la_loop(phy, sinr, margins, skip, top, 11)
            assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
            assert (got[1] > 0).any() or top == 0


def test_points_by_cell_and_gather_pieces_equal_the_stable_sort():
    """points_by_cell = the runs of a stable argsort by cell, searched per asked cell (repeats
    and cells without points included); gather_pieces gathers pack_pieces' pieces from it."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        point_cell = rng.integers(0, 30, size=int(rng.integers(1, 400))).astype(np.int64)
        cells = rng.integers(0, 40, size=int(rng.integers(1, 25))).astype(np.int64)
        order = np.argsort(point_cell, kind="stable")
        lo = np.searchsorted(point_cell[order], cells, side="left")
        hi = np.searchsorted(point_cell[order], cells, side="right")
        counts, offsets, index = dp.points_by_cell(point_cell, cells)
        assert counts.tolist() == (hi - lo).tolist()
        for j in range(len(cells)):
            got = index[offsets[j]:offsets[j] + counts[j]]
            assert got.tolist() == order[lo[j]:hi[j]].tolist()
        _, pos, start, k = dp.pack_pieces(counts, int(rng.integers(60, 400)), 3, FMT)
        ends = np.cumsum(k)
        ref = (order[np.repeat(lo[pos] + start - (ends - k), k) + np.arange(int(ends[-1]))]
               if len(k) else np.zeros(0, dtype=np.int64))
        assert dp.gather_pieces(index, offsets, pos, start, k).tolist() == ref.tolist()


def test_upload_kernels_are_loaded_before_the_run():
    """protocol.warm covers the argument types of a run (a Grant's read-only cells too): no
    compilation or cache load of the data plane's kernels (nor of the window table of the
    protocol's unions, :func:`sorted_unique`) inside ``sim.run()``."""
    if not hasattr(dp.points_by_cell, "signatures"):
        pytest.skip("NUMBA_DISABLE_JIT=1: nothing is compiled")
    kernels = (dp.points_by_cell, dp.gather_pieces, dp.planned_links, dp._pack,
               grid._window_bounds, grid._table_unique)
    sc = load_scenario(None, {"mobility.kind": "static", "mobility.positions": GROUP,
                              "sim.method": "sgcp", "sim.duration_s": 1.0,
                              "sim.warmup_s": 0.5, "sim.progress": False})
    sim = Simulation(sc)
    before = [len(k.signatures) for k in kernels]
    res = sim.run()
    sim.close()
    assert res.metrics["protocol"]["uploads_sent"] > 0
    assert min(before) >= 1 and [len(k.signatures) for k in kernels] == before


_WARM_ALL = """
from sgcp_des.config import PerceptionConfig
from sgcp_des.perception import box_kernels, detector, grid, shape
from sgcp_des.perception import warm as perception_warm
from sgcp_des.protocol import warm as protocol_warm
from sgcp_des.radio import (gain_kernels, physics, reassembly_kernels, sensing_kernels,
                            trace_kernels)

protocol_warm.warm_up()
perception_warm.warm_up(PerceptionConfig())
detector.warm_up(PerceptionConfig())
for mod in (shape, grid, box_kernels, gain_kernels, reassembly_kernels, trace_kernels):
    mod.warm_up()
physics.warm_up(10)
sensing_kernels.warm_up(10)
print("ok")
"""


def test_every_warm_up_runs_in_plain_python() -> None:
    """The warm-ups call the kernels on tiny inputs; without the JIT (no compilation, but
    numpy's bounds checks) each of them must run: an out-of-range index in a warm-up input
    would otherwise go unnoticed (numba does not check bounds) and break every run under
    ``NUMBA_DISABLE_JIT=1``."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    res = subprocess.run([sys.executable, "-c", _WARM_ALL], capture_output=True, text=True,
                         env=env, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == "ok"


def test_planning_links_memo_answers_as_a_fresh_query(sgcp_run, monkeypatch):
    """The last budget per receiver is reused only for a byte-equal query (ids and SINR
    estimates); any other query gets the budget the kernel gives afresh."""
    sim, _, _ = sgcp_run
    m, sl = sim.method, sim.sidelink
    vids = sorted(int(v) for v in m.cavs)
    assert len(vids) >= 3
    W = 4
    for rx in vids:
        ids = np.array([rx, *[v for v in vids if v != rx]], dtype=np.int64)
        first = m.planning_links(rx, ids, W)
        assert not first.mcs.flags.writeable and not first.tb_bytes.flags.writeable
        assert m.planning_links(rx, ids.copy(), W) is first  # same query: same budget
        m._links_memo.clear()
        fresh = m.planning_links(rx, ids, W)
        assert fresh is not first
        assert np.array_equal(fresh.mcs, first.mcs)
        assert np.array_equal(fresh.tb_bytes, first.tb_bytes)
        assert (fresh.n_tbs, fresh.fmt) == (first.n_tbs, first.fmt)
        # another member order, or another width: not the memoised query
        other = m.planning_links(rx, ids[::-1].copy(), W)
        assert other is not fresh
        assert np.array_equal(other.tb_bytes, fresh.tb_bytes[::-1])
        assert m.planning_links(rx, ids, W - 1).tb_bytes.shape == (len(ids), W)
        # no members: only the width tells two queries apart (the SINR bytes are empty)
        none = np.zeros(0, dtype=np.int64)
        assert m.planning_links(rx, none, W).tb_bytes.shape == (0, W + 1)
        assert m.planning_links(rx, none, W - 1).tb_bytes.shape == (0, W)
    # an estimate that changed between two queries (e.g. a member's TB decoded in between)
    rx = vids[0]
    ids = np.array(vids, dtype=np.int64)
    before = m.planning_links(rx, ids, W)
    true_many = sl.link_sinr_db_many
    monkeypatch.setattr(sl, "link_sinr_db_many",
                        lambda srcs, dst, w: true_many(srcs, dst, w) - 12.0)
    after = m.planning_links(rx, ids, W)
    monkeypatch.undo()
    assert after is not before
    assert after.tb_bytes[1:].sum() < before.tb_bytes[1:].sum()  # 12 dB less: fewer bytes
    m._links_memo.clear()
    monkeypatch.setattr(sl, "link_sinr_db_many",
                        lambda srcs, dst, w: true_many(srcs, dst, w) - 12.0)
    again = m.planning_links(rx, ids, W)
    assert np.array_equal(again.mcs, after.mcs) and np.array_equal(again.tb_bytes,
                                                                   after.tb_bytes)
