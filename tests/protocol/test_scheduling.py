"""PDPG / PPS and the delay model against hand calculations and brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sgcp_des.protocol import coalition as co
from sgcp_des.protocol import dataplane as dp
from sgcp_des.protocol import scheduling as sc

RHO_TH, EPS = 2.0, 0.05
RHO0 = RHO_TH / math.log(1.0 / EPS)
CELL = 10.0
R_SENS, R_REQ = 30.0, 60.0


def f(rho):
    return 1.0 - np.exp(-np.asarray(rho, dtype=float) / RHO0)


def fs(r: float) -> float:
    """Scalar f for hand calculations."""
    return 1.0 - math.exp(-r / RHO0)


def grid_cells(x):
    """Local universe: 10 m cells with centre within R_REQ of some vehicle; centres."""
    lo = np.floor((x.min(axis=0) - R_REQ) / CELL).astype(int)
    hi = np.floor((x.max(axis=0) + R_REQ) / CELL).astype(int)
    ix, iy = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1),
                         indexing="ij")
    cxy = np.stack([(ix.ravel() + 0.5) * CELL, (iy.ravel() + 0.5) * CELL], axis=-1)
    keep = (np.linalg.norm(cxy[None] - x[:, None], axis=-1) <= R_REQ).any(axis=0)
    return cxy[keep]


def instance(seed: int, n: int):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 120.0, size=(n, 2))
    v = rng.uniform(-10.0, 10.0, size=(n, 2))
    cxy = grid_cells(x)
    d = np.linalg.norm(cxy[None] - x[:, None], axis=-1)
    sens, req = d <= R_SENS, d <= R_REQ
    rho = np.where(sens & (rng.random(sens.shape) < 0.8),
                   5.0 / (1.0 + d / 6.0) ** 2 * rng.uniform(0.5, 1.5, sens.shape), 0.0)
    # densities as point counts per 100 m^2 cell, as the LiDAR model produces them
    rho = np.rint(rho * 100.0) / 100.0
    return x, v, rho, sens, req


def clusters_of(x, v, rho, sens, req):
    res = co.form_coalitions(x, v, rho, sens, req, f, n_max=3, t_stab_s=0.5, r_sens=R_SENS,
                             cells_within=None, cells=np.arange(rho.shape[1]),
                             neighbour_dist=2 * R_SENS, max_iter=50)
    return {int(res.leaders[c]): res.members(c) for c in range(res.n_clusters)}


def random_schedule(rng, h, members, sens, req_c, n_sub):
    ms = [int(m) for m in members if m != h]
    chosen = [m for m in ms if rng.random() < 0.7]
    cells = {m: sens[m] & req_c & (rng.random(sens.shape[1]) < 0.5) for m in chosen}
    cells = {m: c for m, c in cells.items() if c.any()}
    subch = {m: int(k) for m, k in zip(cells, rng.permutation(n_sub), strict=False)}
    return sc.Schedule(h, cells, subch)


# ------------------------------------------------------------------ basics


def test_max_others_brute_force():
    r = np.random.default_rng(1).random((6, 9))
    ref = np.array([np.delete(r, k, axis=0).max(axis=0) for k in range(6)])
    np.testing.assert_allclose(sc.max_others(r), ref)
    np.testing.assert_allclose(sc.max_others(r[:1]), np.zeros((1, 9)))


def test_fused_density_and_potential_hand():
    rho = np.array([[1.0, 0.0, 0.2], [0.5, 0.7, 0.0], [0.0, 0.0, 3.0]])
    s = sc.Schedule(0, {1: np.array([True, True, False])}, {1: 4})
    np.testing.assert_allclose(sc.fused_density(0, s, rho), [1.5, 0.7, 0.2])
    rh = sc.rho_hat_matrix(rho, {0: s})
    np.testing.assert_allclose(rh[0], [1.5, 0.7, 0.2])
    np.testing.assert_allclose(rh[1:], rho[1:])  # non-leaders keep their own rho
    assert sc.potential_phi(rh, f) == pytest.approx(fs(1.5) + fs(0.7) + fs(3.0))
    req = np.array([True, False, True])
    assert sc.leader_utility(req, rh, f) == pytest.approx(fs(1.5) + fs(3.0))
    assert s.members.tolist() == [1] and s.subchannels.tolist() == [4]
    assert s == sc.Schedule(0, {1: np.array([True, True, False])}, {1: 4})
    assert s != sc.Schedule(0, {1: np.array([True, True, False])}, {1: 3})
    with pytest.raises(ValueError):
        sc.Schedule(0, {1: np.ones(3, bool)}, {})


def test_delay_model_hand_values():
    # 1 MB x 8 bit x 2000 FLOP/bit / 1 TFLOPS = 16 ms
    assert sc.compute_delay_s(1e6, 2000.0, 1e12) == pytest.approx(0.016)
    # 55 ms budget - 30 ms window - 5 ms detector = 20 ms of T_cp = 0.02 x 1e12 / 40000 B
    dm = sc.DelayModel(cell_area_m2=100.0, t_budget_s=0.055, n_bit=5000.0, f_flops=1e12,
                       base_s=0.005, window_s=0.030)
    assert dm.payload_room_bytes() == pytest.approx(500_000.0)
    # 0.25 points/m^2 on a 100 m^2 cell = 25 points
    assert dm.cell_points([0.25, 0.104]).tolist() == [25, 10]


def budget_of(tb_rows, n_tbs=1):
    """LinkBudget with tb_bytes[n, w] from rows (column 0 prepended), MCS 0."""
    tb = np.array([[0, *r] for r in tb_rows], dtype=np.int64)
    return dp.LinkBudget(tb, np.zeros_like(tb), n_tbs, dp.UploadFormat())


# ------------------------------------------------------------------ exact potential


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 8))
def test_exact_potential_identity(seed, n):
    x, v, rho, sens, req = instance(seed, n)
    cl = clusters_of(x, v, rho, sens, req)
    rng = np.random.default_rng(seed)
    req_c = {h: sc.cluster_requirement(m, req) for h, m in cl.items()}
    a = {h: random_schedule(rng, h, m, sens, req_c[h], 10) for h, m in cl.items()}
    for h in cl:
        b = dict(a)
        b[h] = random_schedule(rng, h, cl[h], sens, req_c[h], 10)
        ra, rb = sc.rho_hat_matrix(rho, a), sc.rho_hat_matrix(rho, b)
        du = sc.leader_utility(req_c[h], rb, f) - sc.leader_utility(req_c[h], ra, f)
        dphi = sc.potential_phi(rb, f) - sc.potential_phi(ra, f)
        assert du == pytest.approx(dphi, abs=1e-9)


def test_identity_needs_uploads_inside_requirement_region():
    # leader 2 has G_Sh^req = {cell 0}; its member 1 uploads cell 1 (outside it, as can
    # happen only if R_sens > R_req): Phi rises by f(1.5) - f(1.0), U_h does not change
    rho2 = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.5]])
    a2 = {2: sc.Schedule.empty(2)}
    b2 = {2: sc.Schedule(2, {1: np.array([False, True])}, {1: 0})}
    ra, rb = sc.rho_hat_matrix(rho2, a2), sc.rho_hat_matrix(rho2, b2)
    dphi = sc.potential_phi(rb, f) - sc.potential_phi(ra, f)
    du = sc.leader_utility(np.array([True, False]), rb, f) - sc.leader_utility(
        np.array([True, False]), ra, f)
    assert dphi == pytest.approx(fs(1.5) - fs(1.0)) and du == 0.0


# ------------------------------------------------------------------ PPS by hand


def pps_hand_case():
    # vehicles: leader 0, members 1..3, vehicle 4 of another cluster; four cells
    rho = np.array([[0.5, 0.0, 1.0, 2.5],
                    [1.0, 0.8, 0.0, 0.0],
                    [0.0, 0.6, 1.5, 0.0],
                    [0.0, 0.0, 0.0, 1.0],
                    [0.0, 2.2, 0.0, 0.0]])
    sens = rho > 0
    req_c = np.ones(4, dtype=bool)
    others = sc.max_others(rho)[0]  # nobody has fused anything yet
    return rho, sens, req_c, others


def test_pps_hand_computed():
    rho, sens, req_c, others = pps_hand_case()
    np.testing.assert_allclose(others, [1.0, 2.2, 1.5, 1.0])
    # G_cand: max(rho_h, others) = [1.0, 2.2, 1.5, 2.5] < 2 -> cells 0 and 2
    cand = sc.candidate_cells(0, rho, others, req_c, RHO_TH)
    assert cand.tolist() == [True, False, True, False]
    s1 = fs(1.0 + 0.5) - fs(0.5)   # member 1 on cell 0 (cell 1 is saturated by vehicle 4)
    s2 = fs(1.5 + 1.0) - fs(1.0)   # member 2 on cell 2
    scores, _ = sc.perception_scores(0, np.array([1, 2, 3]), rho, sens, cand, f)
    np.testing.assert_allclose(scores, [s1, s2, 0.0])
    assert s1 > s2 > 0.0
    kw = dict(rho_th=RHO_TH)
    one = sc.pps(0, [0, 1, 2, 3], rho, others, req_c, sens, f, budget=1,
                 subchannels=np.arange(5), **kw)
    assert one.members.tolist() == [1]
    assert one.member_cells[1].tolist() == [True, False, False, False]
    assert one.member_subch == {1: 0}
    pref = sc.subchannel_preference(5, claimed_higher=[0, 2])
    assert pref.tolist() == [1, 3, 4, 0, 2]
    three = sc.pps(0, [1, 2, 3], rho, others, req_c, sens, f, budget=3, subchannels=pref, **kw)
    assert three.members.tolist() == [1, 2]  # member 3 has S_3 = 0: not scheduled
    assert three.member_cells[2].tolist() == [False, False, True, False]
    assert three.member_subch == {1: 1, 2: 3}
    # U_h of the result, by hand: cells 0..3 -> max(f(rho_hat_h), f(others))
    u = fs(1.5) + fs(2.2) + fs(2.5) + fs(2.5)
    rh = sc.rho_hat_matrix(rho, {0: three})
    assert sc.leader_utility(req_c, rh, f) == pytest.approx(u)
    # everything saturated -> empty schedule
    empty = sc.pps(0, [1, 2], rho, np.full(4, 5.0), req_c, sens, f, budget=3,
                   subchannels=pref, **kw)
    assert empty.members.size == 0


def test_pps_cuts_cells_to_the_grant():
    # one member, three cells of 30 / 20 / 10 points, leader sees none; one TB per grant.
    # A message costs 40 (header) + 14 (fixed) + 4 per cell + 16 per point: cells 0 and 1
    # take 54 + 484 + 324 = 862 B; one point of cell 2 needs 20 B more
    rho = np.array([[0.0, 0.0, 0.0], [0.3, 0.2, 0.1]])
    sens = rho > 0
    req_c = np.ones(3, bool)
    dm = sc.DelayModel(cell_area_m2=100.0, t_budget_s=1.0, n_bit=0.0)
    kw = dict(rho_th=RHO_TH, budget=1, subchannels=np.arange(2), delay=dm)
    s = sc.pps(0, [1], rho, np.zeros(3), req_c, sens, f, links=budget_of([[0], [862]]), **kw)
    assert s.member_cells[1].tolist() == [True, True, False]
    s = sc.pps(0, [1], rho, np.zeros(3), req_c, sens, f, links=budget_of([[0], [881]]), **kw)
    assert s.member_cells[1].tolist() == [True, True, False]
    # 882 B: one point of cell 2 fits, the cell is scheduled (the member sends what fits)
    s = sc.pps(0, [1], rho, np.zeros(3), req_c, sens, f, links=budget_of([[0], [882]]), **kw)
    assert s.member_cells[1].tolist() == [True, True, True]
    assert sc.schedule_feasible(s, rho, budget_of([[0], [882]]), dm)
    # too small for one point: not scheduled
    s = sc.pps(0, [1], rho, np.zeros(3), req_c, sens, f, links=budget_of([[0], [73]]), **kw)
    assert s.members.size == 0


def test_pps_widens_grants_with_left_budget():
    # one member, cells of 30 / 20 / 10 points; widths 1..3 carry 538 / 862 / 2000 B per TB
    rho = np.array([[0.0, 0.0, 0.0], [0.3, 0.2, 0.1]])
    sens = rho > 0
    dm = sc.DelayModel(cell_area_m2=100.0, t_budget_s=1.0, n_bit=0.0)
    links = budget_of([[0, 0, 0], [538, 862, 2000]])
    kw = dict(rho_th=RHO_TH, subchannels=np.arange(4), delay=dm, links=links)
    s1 = sc.pps(0, [1], rho, np.zeros(3), np.ones(3, bool), sens, f, budget=1, **kw)
    assert s1.member_cells[1].tolist() == [True, False, False] and s1.width(1) == 1
    s2 = sc.pps(0, [1], rho, np.zeros(3), np.ones(3, bool), sens, f, budget=2, **kw)
    assert s2.member_cells[1].tolist() == [True, True, False] and s2.block(1) == (0, 2)
    # everything fits at width 3: a 4th subchannel would add nothing and is not taken
    s4 = sc.pps(0, [1], rho, np.zeros(3), np.ones(3, bool), sens, f, budget=4, **kw)
    assert s4.member_cells[1].all() and s4.block(1) == (0, 3)
    assert s4.subchannels.tolist() == [0, 1, 2]


def test_assign_blocks_contiguous():
    # subchannel 2 claimed by a higher-priority leader (last in preference)
    pref = sc.subchannel_preference(6, claimed_higher=[2])
    first, width = sc.assign_blocks([7, 8], {7: 2, 8: 3}, pref)
    assert (first[7], width[7]) == (0, 2) and (first[8], width[8]) == (3, 3)
    # the previous block (own previous claims rank first) is kept
    pref2 = sc.subchannel_preference(6, claimed_higher=[2], own_previous=[4, 5])
    first, width = sc.assign_blocks([7], {7: 2}, pref2, previous={7: 4})
    assert first[7] == 4
    first, width = sc.assign_blocks([7], {7: 2}, pref, previous={7: 4})
    assert first[7] == 0  # not among the best-ranked subchannels: not kept
    # no contiguous room for 4: the widest free block
    first, width = sc.assign_blocks([7, 8], {7: 1, 8: 4}, np.array([0, 2, 3, 5]))
    assert first[7] == 0 and width[8] == 2 and first[8] == 2


def test_pps_delay_trimming_compute_couples_members():
    rho = np.array([[0.0] * 4, [0.3, 0.2, 0.0, 0.0], [0.0, 0.0, 0.3, 0.1]])
    sens = rho > 0
    req_c = np.ones(4, bool)
    # no link limit; T_cp = 8e-6 s per payload byte
    kw = dict(rho_th=RHO_TH, budget=2, subchannels=np.arange(4))

    def dm(budget_s):
        return sc.DelayModel(cell_area_m2=100.0, t_budget_s=budget_s, bytes_per_point=16,
                             n_bit=1000.0, f_flops=1e9)

    # member 1 (higher score) takes 800 B = 6.4 ms; 10 ms leave 450 B: member 2's best cell
    # (480 B) does not fit, trimming lowest gain first removes both of its cells
    s = sc.pps(0, [1, 2], rho, np.zeros(4), req_c, sens, f, delay=dm(0.010), **kw)
    assert s.members.tolist() == [1]
    # 10.3 ms leave 487 B: member 2 keeps its 0.3 cell only
    s = sc.pps(0, [1, 2], rho, np.zeros(4), req_c, sens, f, delay=dm(0.0103), **kw)
    assert s.members.tolist() == [1, 2]
    assert s.member_cells[2].tolist() == [False, False, True, False]
    assert sc.schedule_feasible(s, rho, None, dm(0.0103))


# ------------------------------------------------------------------ subchannels


def test_subchannel_rules():
    assert sc.subchannel_preference(4).tolist() == [0, 1, 2, 3]
    assert sc.subchannel_preference(4, [0], own_previous=[3]).tolist() == [3, 1, 2, 0]
    assert sc.subchannel_preference(4, [1], unavailable=[2]).tolist() == [0, 3, 1]
    pref = np.array([5, 2, 7, 1])
    assert sc.assign_subchannels([10, 11], pref) == {10: 5, 11: 2}
    assert sc.assign_subchannels([10, 11], pref, {11: 5}) == {11: 5, 10: 2}
    with pytest.raises(ValueError):
        sc.assign_subchannels([1, 2, 3], np.array([0, 1]))


def test_conflict_graph():
    x = np.array([[0.0, 0.0], [150.0, 0.0], [450.0, 0.0], [260.0, 0.0]])
    cl = {0: np.array([0]), 1: np.array([1]), 2: np.array([2, 3])}
    g = sc.conflict_graph(np.array([0, 1, 2]), cl, x, 100.0)
    # 0-1: 150 <= 200; 1-2: 300 > 200 but member 3 is 110 m from leader 1 ... > 100;
    # 0-2: far apart
    assert g.tolist() == [[False, True, False], [True, False, False], [False, False, False]]
    g2 = sc.conflict_graph(np.array([0, 1, 2]), cl, x, 110.0)
    assert g2[1, 2] and g2[2, 1]  # member 3 within 110 m of leader 1


# ------------------------------------------------------------------ PDPG


def check_schedules(res, cl, rho, sens, req, budget, links, dm):
    for h, s in res.schedules.items():
        req_c = sc.cluster_requirement(cl[h], req)
        assert sum(s.width(m) for m in s.member_cells) <= budget
        blocks = [set(range(*(lambda b: (b[0], b[0] + b[1]))(s.block(m)))) for m in
                  s.member_cells]
        assert sum(len(b) for b in blocks) == len(set().union(*blocks))  # disjoint
        for m, mask in s.member_cells.items():
            assert m in cl[h] and m != h
            assert not np.any(mask & ~req_c) and not np.any(mask & ~sens[m])
        assert sc.schedule_feasible(s, rho, links, dm)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 8), budget=st.integers(1, 3),
       max_rounds=st.integers(1, 6))
def test_pdpg_sequential_monotone_and_parallel_terminates(seed, n, budget, max_rounds):
    x, v, rho, sens, req = instance(seed, n)
    cl = clusters_of(x, v, rho, sens, req)
    rng = np.random.default_rng(seed)
    tb1 = rng.integers(0, 1500, n)  # 0: unknown link
    links = budget_of([[int(t) * w for w in range(1, 4)] for t in tb1], n_tbs=4)
    dm = sc.DelayModel(cell_area_m2=100.0, t_budget_s=0.03)
    kw = dict(rho_th=RHO_TH, budget=budget, n_subchannels=4, max_rounds=max_rounds,
              links=links, delay=dm)
    seq = sc.pdpg_sequential(cl, rho, sens, req, f, x, **kw)
    assert np.all(np.diff(seq.phi_trace) >= -1e-12)
    assert 1 <= seq.rounds <= max_rounds
    check_schedules(seq, cl, rho, sens, req, budget, links, dm)
    assert seq.phi_trace[-1] == pytest.approx(
        sc.potential_phi(sc.rho_hat_matrix(rho, seq.schedules), f))
    par = sc.pdpg(cl, rho, sens, req, f, x, **kw)
    assert 1 <= par.rounds <= max_rounds and len(par.phi_trace) == par.rounds + 1
    check_schedules(par, cl, rho, sens, req, budget, links, dm)
    # PPS only adds uploads: Phi never falls below no cooperation
    phi_nc = sc.potential_phi(rho, f)
    assert seq.phi_trace.min() >= phi_nc - 1e-12 and par.phi_trace.min() >= phi_nc - 1e-12


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 8))
def test_pdpg_sequential_converges_to_fixed_point(seed, n):
    x, v, rho, sens, req = instance(seed, n)
    cl = clusters_of(x, v, rho, sens, req)
    res = sc.pdpg_sequential(cl, rho, sens, req, f, x, rho_th=RHO_TH, budget=2,
                             n_subchannels=8, max_rounds=30)
    assert res.converged
    # no leader changes its strategy against the final state
    hs = np.array(sorted(cl))
    conf = sc.conflict_graph(hs, cl, x, 100.0)
    rh = sc.rho_hat_matrix(rho, res.schedules)
    others = sc.max_others(rh)
    for a, h in enumerate(hs):
        hi = set()
        for b in np.flatnonzero(conf[a]):
            if hs[b] < h:
                hi.update(res.schedules[int(hs[b])].subchannels.tolist())
        br = sc.best_response(int(h), cl[int(h)], rho, others[h],
                              sc.cluster_requirement(cl[int(h)], req), sens, f, rho_th=RHO_TH,
                              budget=2, n_subchannels=8, claimed_higher=hi,
                              current=res.schedules[int(h)])
        assert br == res.schedules[int(h)]
        # at most n - H <= 7 members upload, so 8 subchannels always suffice and the greedy
        # colouring leaves no two conflicting leaders on a common subchannel
        for b in np.flatnonzero(conf[a]):
            common = set(res.schedules[int(h)].subchannels.tolist()) & set(
                res.schedules[int(hs[b])].subchannels.tolist())
            assert not common


def test_best_response_inertia():
    rho, sens, req_c, others = pps_hand_case()
    # current strategy: member 2 uploads cells 1 and 2 -- PPS (members 1 and 2) is better
    cur = sc.Schedule(0, {2: np.array([False, True, True, False])}, {2: 3})
    new = sc.best_response(0, [1, 2, 3], rho, others, req_c, sens, f, rho_th=RHO_TH,
                           budget=2, n_subchannels=5, current=cur)
    assert new.members.tolist() == [1, 2]
    assert new.member_subch[2] == 3  # kept its subchannel
    # a current strategy better than PPS's answer is kept: it also lets member 3 add its
    # points to cell 3, which PPS skips as saturated (rho_h = 2.5) although f still rises
    best = sc.Schedule(0, {1: np.array([True, False, False, False]),
                           2: np.array([False, False, True, False]),
                           3: np.array([False, False, False, True])}, {1: 0, 2: 1, 3: 2})
    kw = dict(rho_th=RHO_TH, budget=3, n_subchannels=5)
    kept = sc.best_response(0, [1, 2, 3], rho, others, req_c, sens, f, current=best, **kw)
    assert kept.same_cells(best)
    # ... but its subchannels move away from a higher-priority neighbour's claim
    moved = sc.best_response(0, [1, 2, 3], rho, others, req_c, sens, f, current=best,
                             claimed_higher=[0], **kw)
    assert moved.same_cells(best) and 0 not in moved.subchannels
    # same U_h with more points (member 1 also uploads cell 1, where vehicle 4's 2.2 beat
    # the fused 1.4): replaced by PPS's leaner answer
    bulky = sc.Schedule(0, {1: np.array([True, True, False, False]),
                            2: np.array([False, False, True, False])}, {1: 0, 2: 1})
    lean = sc.best_response(0, [1, 2, 3], rho, others, req_c, sens, f, current=bulky, **kw)
    assert lean.member_cells[1].tolist() == [True, False, False, False]
    # without inertia PPS's answer is always taken
    raw = sc.best_response(0, [1, 2, 3], rho, others, req_c, sens, f, current=best,
                           inertia=False, **kw)
    assert 3 not in raw.member_cells


def test_saturated_utility():
    fsat = sc.saturated_utility(f, RHO_TH)
    np.testing.assert_allclose(fsat(np.array([0.0, 1.0, 2.0, 5.0])),
                               [0.0, fs(1.0), fs(2.0), fs(2.0)])


def test_pps_skips_member_without_rate():
    rho, sens, req_c, others = pps_hand_case()
    dm = sc.DelayModel(cell_area_m2=100.0, t_budget_s=0.05)
    links = budget_of([[0], [0], [0], [5000], [5000]])
    s = sc.pps(0, [1, 2, 3], rho, others, req_c, sens, f, rho_th=RHO_TH, budget=3,
               subchannels=np.arange(5), links=links, delay=dm)
    assert s.members.size == 0  # members 1 and 2 have no usable rate, member 3 S_3 = 0


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 60), levels=st.integers(1, 6),
       area=st.sampled_from([0.04, 0.25, 1.0, 2.5]))
def test_compiled_cell_ranking_is_best_first_and_cell_points(seed, n, levels, area):
    """PPS's compiled ranking (`_rank_cells`) = `_best_first` (stable on -gain: ties by
    cell index; gains drawn from a few levels so ties occur) and `DelayModel.cell_points`
    of the ranked cells."""
    rng = np.random.default_rng(seed)
    mask = rng.random(n) < 0.6
    gains = rng.integers(0, levels, n) * 0.125
    rho = rng.uniform(0, 40, (2, n)) * (rng.random((2, n)) < 0.8)
    delay = sc.DelayModel(cell_area_m2=area, t_budget_s=0.1)
    idx, pts = sc._ranked(1, mask, gains, rho, delay)
    ref = sc._best_first(mask, gains)
    assert np.array_equal(idx, ref)
    assert np.array_equal(pts, delay.cell_points(rho[1, ref])) and pts.dtype == np.int64


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 40), tb_bytes=st.integers(0, 3000),
       n_tbs=st.integers(0, 5), room=st.floats(0.0, 2e5))
def test_compiled_grant_fit_is_fit_counts_then_room_prefix(seed, n, tb_bytes, n_tbs, room):
    """`_fit_room` = `dataplane.fit_counts` (cells and points a grant of ``n_tbs`` TBs of
    ``tb_bytes`` carries) followed by `_room_prefix` (the T^cp prefix), as `_fit_member`
    did them before."""
    rng = np.random.default_rng(seed)
    pts = rng.integers(0, 60, n).astype(np.int64)
    fmt = dp.UploadFormat()
    k, sent = dp.fit_counts(pts, tb_bytes, n_tbs, fmt)
    ref = sc._room_prefix(pts, k, sent, 16, float(room))
    got = sc._fit_room(pts, tb_bytes - fmt.header_bytes - fmt.fixed_bytes,
                       int(fmt.per_cell_bytes), int(fmt.bytes_per_point), max(0, n_tbs), 16,
                       float(room))
    assert tuple(int(x) for x in got) == tuple(int(x) for x in ref)


def test_subchannel_preference_is_the_sort_by_its_key():
    """The four runs equal the definition: sorted by (claimed by a higher leader, not own
    previous, index), unavailable ones left out."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(0, 12))
        hi, own, bad = ([int(k) for k in rng.choice(14, size=int(rng.integers(0, 6)))]
                        for _ in range(3))
        ref = sorted((k for k in range(n) if k not in bad),
                     key=lambda k: (k in hi, k not in own, k))
        got = sc.subchannel_preference(n, hi, np.array(own, dtype=np.int64), bad)
        assert got.dtype == np.int64 and got.tolist() == ref


def _schedule_members_ref(leader, wanted, rho, budget, subchannels, links, delay,
                          previous=None):
    """`_schedule_members` as it was written before: a cell mask (`_fit_member`) for every
    width tried."""
    cap = min(int(budget), len(subchannels))
    room = delay.payload_room_bytes() if delay is not None else float("inf")
    chosen, cells, payload, want, ranks, widths = [], {}, {}, {}, {}, {}
    for m, mask, g in wanted:
        if len(chosen) >= cap:
            break
        if delay is not None:
            ranks[m] = sc._ranked(m, mask, g, rho, delay)
            out, pay = sc._fit_member(m, mask, ranks[m], 1, links, delay, room)
            if out is None:
                continue
            mask_m = out
            room -= pay
            payload[m] = pay
        else:
            mask_m = mask
        chosen.append(m)
        cells[m] = mask_m
        widths[m] = 1
        want[m] = mask
    left = cap - len(chosen)
    if delay is not None and links is not None:
        for m in list(chosen):
            while left > 0 and widths[m] < links.max_width:
                out, pay = sc._fit_member(m, want[m], ranks[m], widths[m] + 1, links, delay,
                                          room + payload[m])
                if out is None or pay <= payload[m]:
                    break
                room += payload[m] - pay
                payload[m] = pay
                cells[m] = out
                widths[m] += 1
                left -= 1
    first, width = sc.assign_blocks(chosen, widths, np.asarray(subchannels, np.int64),
                                    previous)
    for m in chosen:
        if width[m] < widths[m] and delay is not None:
            out, _ = sc._fit_member(m, want[m], ranks[m], width[m], links, delay,
                                    float("inf"))
            if out is not None:
                cells[m] = out & cells[m]
    return sc.Schedule(int(leader), cells, first, {m: w for m, w in width.items() if w != 1})


@settings(max_examples=120, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6), c=st.integers(1, 40),
       budget=st.integers(1, 6), with_links=st.booleans(), with_delay=st.booleans(),
       t_budget=st.sampled_from([0.005, 0.02, 0.1]))
def test_schedule_members_equals_the_mask_per_width_version(seed, n, c, budget, with_links,
                                                            with_delay, t_budget):
    """`_schedule_members` (cuts by counts, one mask per member for the width it keeps) =
    the version that made a mask for every width tried: the same members, cells (also
    the masks' order), blocks and widths."""
    rng = np.random.default_rng(seed)
    rho = rng.uniform(0, 30, (n + 1, c)) * (rng.random((n + 1, c)) < 0.7)
    W = int(rng.integers(1, 5))
    tb = rng.integers(0, 900, (n + 1, W + 1)) * (rng.random((n + 1, W + 1)) < 0.85)
    tb = np.sort(tb, axis=1)  # wider grants carry no fewer bytes
    links = (dp.LinkBudget(tb.astype(np.int64), np.zeros_like(tb, dtype=np.int64),
                           int(rng.integers(0, 6)), dp.UploadFormat()) if with_links else None)
    delay = sc.DelayModel(cell_area_m2=0.25, t_budget_s=t_budget) if with_delay else None
    wanted = []
    for m in rng.permutation(np.arange(1, n + 1)).tolist():
        mask = (rng.random(c) < 0.6) & (rho[m] > 0)
        if mask.any():
            wanted.append((m, mask, np.where(mask, rng.integers(1, 5, c) * 0.5, 0.0)))
    subch = rng.permutation(int(rng.integers(1, 8))).astype(np.int64)
    previous = {m: int(rng.integers(0, 8)) for m, _, _ in wanted if rng.random() < 0.3}
    got = sc._schedule_members(0, wanted, rho, budget, subch, links, delay, previous)
    ref = _schedule_members_ref(0, wanted, rho, budget, subch, links, delay, previous)
    assert got == ref
    assert list(got.member_cells) == list(ref.member_cells)
    assert all(got.member_cells[m].dtype == ref.member_cells[m].dtype for m in ref.member_cells)


def test_schedule_subchannels_is_the_union_of_the_blocks():
    rng = np.random.default_rng(5)
    for _ in range(200):
        ms = rng.choice(20, size=int(rng.integers(0, 5)), replace=False).tolist()
        first = {m: int(rng.integers(0, 12)) for m in ms}
        width = {m: int(rng.integers(1, 4)) for m in ms if rng.random() < 0.5}
        s = sc.Schedule(0, {m: np.ones(3, bool) for m in ms}, first, width)
        ref = sorted({k for m in ms for k in range(first[m], first[m] + width.get(m, 1))})
        assert s.subchannels.dtype == np.int64 and s.subchannels.tolist() == ref
