"""SGCP as message exchanges in the simulator (issue 5 item 7): scripted layouts, loss
injection, a leader leaving."""

from __future__ import annotations

import numpy as np
import pytest

from sgcp_des.config import load_scenario
from sgcp_des.mobility.scripted import StaticMobility
from sgcp_des.protocol import coalition
from sgcp_des.sim import Simulation
from sgcp_des.units import ms_to_us

# two groups of three CAVs, 400 m apart, plus background cars that occlude
GROUP_A = [[0.0, 0.0], [12.0, 3.5], [24.0, 0.0]]
GROUP_B = [[400.0, 0.0], [414.0, -3.5], [426.0, 0.0]]


def _scenario(positions, duration=2.0, **over):
    sets = {"mobility.kind": "static", "mobility.positions": positions,
            "sim.method": "sgcp", "sim.duration_s": duration, "sim.warmup_s": 0.5,
            "sim.progress": False, "sim.trace_level": "messages"}
    sets.update(over)
    return load_scenario(None, sets)


def _views(method):
    """{vid: (leader, members)} as the agents hold them now."""
    return {v: (st.leader, frozenset(st.members)) for v, st in method.cavs.items()}


def _inconsistent(method) -> set[int]:
    """Vehicles whose cluster view disagrees with their leader's (or members')."""
    bad = set()
    for v, st in method.cavs.items():
        if st.leader != v:
            ld = method.cavs.get(st.leader)
            if ld is None or ld.leader != ld.vid or v not in ld.members:
                bad.add(v)
        for m in st.members:
            ms = method.cavs.get(m)
            if ms is None or ms.leader != v:
                bad.add(v)
    return bad


class Sampler:
    """Samples the agents' views once per cycle, just after the beacon reconciliation."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        self.samples: list[tuple[int, dict, set[int]]] = []
        off = ms_to_us(sim.scenario.protocol.t_beacon_ms) + 1
        sim.env.process(self._run(off))

    def _run(self, off):
        env = self.sim.env
        yield env.timeout(off)
        while True:
            m = self.sim.method
            self.samples.append((self.sim.cycle, _views(m), _inconsistent(m)))
            yield env.timeout(self.sim.cycle_us)


def _run(sc, mobility=None, drop=None):
    sim = Simulation(sc)
    if mobility is not None:
        sim.mobility = mobility
    if drop is not None:
        sim.method.drop_filter = drop
    sampler = Sampler(sim)
    res = sim.run()
    sim.close()
    return sim, res, sampler


def _partition(views) -> set[frozenset]:
    return {frozenset({ld, *mem}) for v, (ld, mem) in views.items() if ld == v}


def test_clusters_form_through_messages_and_match_the_pure_algorithm():
    # a seed whose radio realization lets the clusters form in the order the pure algorithm
    # takes (an early lost join can leave a stable cluster under another leader)
    sim, res, sampler = _run(_scenario(GROUP_A + GROUP_B, **{"sim.seed": 2}))
    method = sim.method
    final = _views(method)
    part = _partition(final)
    # every CAV in exactly one cluster
    assert sorted(v for s in part for v in s) == list(range(6))
    assert all(len(s) <= sim.scenario.protocol.n_max for s in part)
    # the pure Alg. 1 (sequential reference, same acceptance rule) on the true densities of
    # the last cycle: the two far-apart groups give the same partition
    ctx = method.ctxs[max(method.ctxs)]
    vids = sorted(ctx.frames)
    xy = np.array([ctx.frames[v].xy for v in vids])
    vel = np.array([ctx.frames[v].v for v in vids])
    grid = method.grid
    req_l = [grid.requirement_region(p, sim.scenario.perception.r_req_m) for p in xy]
    sens_l = [ctx.frames[v].sens_cells for v in vids]
    cells = np.unique(np.concatenate(req_l + sens_l))
    rho = np.array([ctx.frames[v].rho_of(cells) for v in vids])
    sens = np.array([np.isin(cells, s) for s in sens_l])
    req = np.array([np.isin(cells, r) for r in req_l])
    pure = coalition.form_coalitions(
        xy, vel, rho, sens, req, method.utility.f, n_max=sim.scenario.protocol.n_max,
        t_stab_s=0.5, r_sens=50.0, cells_within=grid.cells_within, cells=cells,
        neighbour_dist=100.0, ids=np.array(vids))
    pure_part = {frozenset(vids[i] for i in pure.members(c)) for c in range(pure.n_clusters)}
    assert part == pure_part
    # leaders by the election formula
    for s in part:
        idx = [vids.index(v) for v in sorted(s)]
        k = coalition.elect_leader(np.arange(len(idx)), xy[idx], vel[idx], 0.7,
                                   ids=np.array(sorted(s)))
        assert final[sorted(s)[k]][0] == sorted(s)[k]
    # the result is stable: nothing moved in the measured second
    assert method.cstats["join_requests"] > 0
    assert res.metrics["cluster"]["size_mean"] >= 2
    assert not sampler.samples[-1][2]
    assert 0.0 <= res.metrics["map_05"] <= 1.0


@pytest.mark.parametrize("seed", [3, 7])
@pytest.mark.parametrize("kind", ["join_accept", "grant", "point_cloud", "cluster_update"])
def test_lost_messages_leave_no_lasting_inconsistency(kind, seed):
    rng = np.random.default_rng(seed)

    def drop(vid, packet, t_us):
        return packet.msg_type == kind and rng.random() < 0.5

    sim, res, sampler = _run(_scenario(GROUP_A + GROUP_B, duration=3.0), drop=drop)
    assert sim.method.stats["dropped_injected"] > 0
    # a vehicle may be out of step for one cycle after a loss, never for two in a row
    for (_, _, bad_a), (_, _, bad_b) in zip(sampler.samples, sampler.samples[1:],
                                            strict=False):
        assert not (bad_a & bad_b), (bad_a, bad_b)
    for _, views, _ in sampler.samples:
        for v, (_ld, mem) in views.items():
            assert len(mem) + 1 <= sim.scenario.protocol.n_max
            assert v not in mem
    assert 0.0 <= res.metrics["map_03"] <= 1.0


def test_dropped_uploads_remove_early_fusion_and_do_not_help_detection():
    sets = {"sim.trace_level": "full"}
    base, rb, _ = _run(_scenario(GROUP_A + GROUP_B, **sets))
    lossy, rl, _ = _run(_scenario(GROUP_A + GROUP_B, **sets),
                        drop=lambda vid, p, t: p.msg_type == "point_cloud")
    assert base.method.stats["uploads_received"] > 0
    assert lossy.method.stats["uploads_received"] == 0
    assert lossy.method.stats["fusions"] == 0
    # without uploads no ego holds an early-fused box, and detection is no better at the
    # IoU thresholds where extra points add objects (0.3, 0.5). At 0.7 this scene's
    # early-fused boxes are slightly less tight than the own ones (0.946 with uploads,
    # 0.95 without): no order is asserted there.
    src_b = set(base.sinks["detections"].frame()["source"].astype(str))
    src_l = set(lossy.sinks["detections"].frame()["source"].astype(str))
    assert "early" in src_b and "early" not in src_l
    for k in ("map_03", "map_05"):
        assert rl.metrics[k] <= rb.metrics[k], k


class LeavingMobility(StaticMobility):
    """Static layout where vehicle ``gone`` leaves the map at ``t_leave_us``."""

    def __init__(self, sc, rng, gone: int, t_leave_us: int):
        super().__init__(sc, rng)
        self.gone, self.t_leave_us = gone, t_leave_us

    def snapshot_at(self, t_us):
        snap = super().snapshot_at(t_us)
        if t_us < self.t_leave_us:
            return snap
        keep = snap.ids != self.gone
        return type(snap)(**{k: (getattr(snap, k)[keep] if isinstance(getattr(snap, k),
                                                                        np.ndarray)
                                 else getattr(snap, k))
                             for k in snap.__dataclass_fields__})


def test_leader_leaving_triggers_reformation():
    sc = _scenario(GROUP_A + [[36.0, 3.5]], duration=3.0)
    probe = Simulation(sc)
    probe.run()
    probe.close()
    leaders = [v for v, (ld, mem) in _views(probe.method).items() if ld == v and mem]
    assert leaders, "a cluster must form"
    gone = leaders[0]
    members = set(probe.method.cavs[gone].members)
    sim = Simulation(sc)
    sim.mobility = LeavingMobility(sc, sim.rng, gone, 2_000_000)
    sampler = Sampler(sim)
    sim.run()
    sim.close()
    assert gone not in sim.method.cavs
    final = _views(sim.method)
    for ld, mem in final.values():
        assert ld != gone and gone not in mem
    # the remaining vehicles cooperate again under a new leader
    part = _partition(final)
    assert any(len(s & members) >= 2 for s in part)
    assert not sampler.samples[-1][2]


def test_fusion_that_misses_the_deadline_is_counted_and_not_used():
    # T_cp = bits x n_bit / f: 1e5 FLOP/bit on 1 TFLOPS makes any fused frame take > 0.5 s
    sc = _scenario(GROUP_A + GROUP_B, **{"protocol.n_bit_flop": 1e5,
                                          "sim.trace_level": "full"})
    sim = Simulation(sc)
    res = sim.run()
    sim.close()
    st = sim.method.stats
    assert st["fusion_deadline_misses"] > 0
    det = sim.sinks["detections"].frame()
    assert len(det) > 0 and "early" not in set(det["source"].astype(str))
    assert res.metrics["deadline_miss_ratio"] > 0
    # nothing a receiver used arrived after its deadline: the MAC never transmits late
    msg = sim.sinks["messages"].frame()
    assert not msg["late"].any()
    delivered = msg["t_delivered_us"].notna()
    assert (msg.loc[delivered, "t_delivered_us"] <= msg.loc[delivered, "deadline_us"]).all()
    assert ((msg["drop_cause"] == "delivered") == delivered).all()


# ---------------------------------------------------------------------- vehicle-local agents


def test_every_cav_is_its_own_process_with_typed_state():
    from sgcp_des.protocol.agent import CavAgent
    from sgcp_des.protocol.agent_state import CavState

    sim, _, _ = _run(_scenario(GROUP_A + GROUP_B, duration=1.0))
    agents = list(sim.method.cavs.values())
    assert len(agents) == 6
    assert all(isinstance(a, CavAgent) and isinstance(a.state, CavState) for a in agents)
    procs = {id(a.process) for a in agents}
    assert len(procs) == 6 and all(a.process.is_alive for a in agents)


def test_a_cav_whose_inbox_is_cut_acts_as_an_isolated_singleton():
    victim = 1  # the middle CAV of group A
    timeout = 5  # protocol.neighbour_timeout_cycles

    sim, res, sampler = _run(_scenario(GROUP_A + GROUP_B, duration=3.0),
                             drop=lambda vid, p, t: vid == victim)
    m = sim.method
    a = m.cavs[victim]
    # it heard nothing: no neighbour, never in a cluster, never granted anything
    assert not a.state.neighbours and not a.state.heard
    for cycle, views, _ in sampler.samples:
        assert views[victim] == (victim, frozenset())
        if cycle > timeout + 1:  # the others drop it once it has been silent long enough
            assert all(victim not in mem for _, mem in views.values())
    assert res.metrics["protocol"]["dropped_injected"] > 0
    # it sends what a singleton sends: beacons and its own detections, nothing else
    msgs = sim.sinks["messages"].frame()
    sent = set(msgs.loc[msgs["src"] == victim, "msg_type"].astype(str))
    assert sent <= {"beacon", "detections"}, sent
    # the others carry on: both groups cooperate without it
    part = _partition(_views(m))
    assert any(s <= {0, 2} and len(s) == 2 for s in part)
    assert any(s <= {3, 4, 5} and len(s) >= 2 for s in part)
    assert m.stats["uploads_received"] > 0 and m.stats["fusions"] > 0


class _Log:
    """One agent's inputs (sensor frames, hear / receive calls) and its decisions (every
    call it made on its AgentIO), with the answers the world gave."""

    def __init__(self):
        self.inputs: list[tuple[int, str, tuple]] = []
        self.answers: list[tuple[str, tuple, object]] = []
        self.outputs: list[tuple[int, str, tuple]] = []


class _RecordingIO:
    def __init__(self, inner, log, env):
        self.inner, self.log, self.env = inner, log, env

    def _out(self, kind, *args):
        self.log.outputs.append((int(self.env.now), kind, args))

    def _ask(self, kind, args, value):
        self.log.answers.append((kind, args, value))
        return value

    def send(self, msg, deadline_us, priority):
        self._out("send", msg, deadline_us, priority)
        self.inner.send(msg, deadline_us, priority)

    def send_beacon(self, msg, deadline_us):
        self._out("beacon", msg, deadline_us)
        self.inner.send_beacon(msg, deadline_us)

    def planning_links(self, ids, max_width):
        return self._ask("links", (tuple(ids), max_width),
                         self.inner.planning_links(ids, max_width))

    def concurrent_mcs(self, uploads):
        return self._ask("mcs", tuple(uploads), self.inner.concurrent_mcs(uploads))

    def upload_cells(self, cycle, dst, cells, grant, deadline_us, cluster):
        self._out("upload", cycle, dst, np.asarray(cells).copy(), grant, deadline_us, cluster)
        return self._ask("uploaded", (cycle, dst), self.inner.upload_cells(
            cycle, dst, cells, grant, deadline_us, cluster))

    def perceive(self, cycle, fuse):
        self._out("perceive", cycle, fuse)
        return self._ask("perceive", (cycle, fuse), self.inner.perceive(cycle, fuse))

    def publish(self, cycle, detections, broadcast):
        self._out("publish", cycle, broadcast)
        self.inner.publish(cycle, detections, broadcast)

    def region(self, xy, radius_m):
        return self.inner.region(xy, radius_m)


class _ReplayIO(_RecordingIO):
    """Answers from the log, decisions into a new log; no radio, no other vehicle."""

    def __init__(self, answers, log, env, grid):
        super().__init__(None, log, env)
        self.queue = list(answers)
        self.grid = grid

    def _next(self, kind, args):
        k, a, value = self.queue.pop(0)
        assert (k, a) == (kind, args), ((k, a), (kind, args))
        return value

    def send(self, msg, deadline_us, priority):
        self._out("send", msg, deadline_us, priority)

    def send_beacon(self, msg, deadline_us):
        self._out("beacon", msg, deadline_us)

    def planning_links(self, ids, max_width):
        return self._next("links", (tuple(ids), max_width))

    def concurrent_mcs(self, uploads):
        return self._next("mcs", tuple(uploads))

    def upload_cells(self, cycle, dst, cells, grant, deadline_us, cluster):
        self._out("upload", cycle, dst, np.asarray(cells).copy(), grant, deadline_us, cluster)
        return self._next("uploaded", (cycle, dst))

    def perceive(self, cycle, fuse):
        self._out("perceive", cycle, fuse)
        return self._next("perceive", (cycle, fuse))

    def publish(self, cycle, detections, broadcast):
        self._out("publish", cycle, broadcast)

    def region(self, xy, radius_m):
        return self.grid.cells_within(np.asarray(xy, dtype=float), radius_m)


def _logged(fn, name, log, env):
    def wrap(*args):
        log.inputs.append((int(env.now), name, args))
        return fn(*args)
    return wrap


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if hasattr(a, "field_dict"):
        fa, fb = a.field_dict(), b.field_dict()
        return type(a) is type(b) and fa.keys() == fb.keys() and all(
            _same(fa[k], fb[k]) for k in fa)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_an_agent_replayed_alone_on_its_recorded_inbox_decides_the_same():
    """The agent's decisions are a function of its own inputs only: replayed alone (no
    radio, no other agent, a fresh clock) on what it received in a full run, every agent
    sends the same messages, uploads and detections at the same times."""
    import simpy

    from sgcp_des.perception.grid import Grid
    from sgcp_des.protocol.agent import CavAgent, NullRecorder
    from sgcp_des.rng import RngStreams

    sc = _scenario(GROUP_A + GROUP_B + [[36.0, 3.5]], duration=1.5,
                   **{"protocol.loss_injection": 0.2})
    sim = Simulation(sc)
    m = sim.method
    logs: dict[int, _Log] = {}
    make = m.make_agent

    def recording_make_agent(vid):
        agent = make(vid)
        log = logs[vid] = _Log()
        agent.io = _RecordingIO(agent.io, log, sim.env)
        for name in ("sense", "hear", "receive"):
            setattr(agent, name, _logged(getattr(agent, name), name, log, sim.env))
        return agent

    m.make_agent = recording_make_agent
    sim.run()
    sim.close()
    assert len(logs) == 7
    kinds = {type(o[2][0]).__name__ for lg in logs.values() for o in lg.outputs
             if o[1] == "send"}
    assert {"JoinRequest", "JoinAccept", "DensityClaim", "Grant"} <= kinds
    assert any(o[1] == "upload" for lg in logs.values() for o in lg.outputs)
    for vid, log in logs.items():
        env = simpy.Environment()
        replay = _Log()
        io = _ReplayIO(log.answers, replay, env, Grid(sc.perception.grid_m))
        agent = CavAgent(vid, env, m.params, m.strategies, io, NullRecorder(), m.utility.f,
                         RngStreams(sc.sim.seed).get(f"sgcp/{vid}"))

        def driver(agent=agent, env=env, log=log):
            for t, name, args in log.inputs:
                if t > env.now:
                    yield env.timeout(t - env.now)
                getattr(agent, name)(*args)

        env.process(driver())
        env.run(until=sim.end_us)
        assert not io.queue, f"vehicle {vid}: {len(io.queue)} answers not asked for"
        assert len(replay.outputs) == len(log.outputs), vid
        for got, want in zip(replay.outputs, log.outputs, strict=True):
            assert _same(got, want), (vid, got, want)


def test_a_lone_leader_ends_pdpg_after_one_round():
    """Local convergence: with no other leader nothing new is ever heard, so a leader
    best-responds once per cycle and sends one DensityClaim."""
    sim, res, _ = _run(_scenario(GROUP_A + [[36.0, 3.5]], duration=2.0))
    assert res.metrics["cluster"]["size_mean"] >= 2
    assert res.metrics["pdpg_iterations"] == {"mean": 1.0, "max": 1, "cycle_max_mean": 1.0}
    msgs = sim.sinks["messages"].frame()
    claims = msgs[msgs["msg_type"].astype(str) == "density_claim"]
    per_cycle = claims.groupby(["src", "cycle"])["msg_id"].nunique()
    assert len(per_cycle) > 0 and (per_cycle == 1).all()


# ---------------------------------------------------------------------- loss injection


def _spells(sampler) -> list[int]:
    """Lengths of the runs of consecutive cycles in which one vehicle is out of step."""
    runs: dict[int, int] = {}
    out = []
    for _, _, bad in sampler.samples:
        for v in list(runs):
            if v not in bad:
                out.append(runs.pop(v))
        for v in bad:
            runs[v] = runs.get(v, 0) + 1
    return out + list(runs.values())


def test_loss_injection_knob_is_validated():
    from sgcp_des.config import ScenarioError

    assert _scenario(GROUP_A).protocol.loss_injection == 0.0
    for bad in (-0.1, 1.5):
        with pytest.raises(ScenarioError, match="protocol.loss_injection"):
            _scenario(GROUP_A, **{"protocol.loss_injection": bad})


def test_total_loss_injection_isolates_everyone():
    sim, res, sampler = _run(_scenario(GROUP_A, duration=1.0,
                                       **{"protocol.loss_injection": 1.0}))
    assert res.metrics["protocol"]["uploads_received"] == 0
    assert res.metrics["protocol"]["detections_received"] == 0
    assert all(views == {v: (v, frozenset()) for v in range(3)}
               for _, views, _ in sampler.samples)


@pytest.mark.parametrize("p_loss", [0.1, 0.3, 0.5])
def test_injected_loss_of_every_message_type(p_loss):
    sim, res, sampler = _run(_scenario(GROUP_A + GROUP_B, duration=4.0,
                                       **{"protocol.loss_injection": p_loss}))
    stats = res.metrics["protocol"]
    assert stats["dropped_injected"] > 0
    for _, views, _ in sampler.samples:
        for v, (_ld, mem) in views.items():
            assert len(mem) + 1 <= sim.scenario.protocol.n_max and v not in mem
    # a spell out of step ends at the first beacon of the other side that arrives, or when
    # nothing of it arrived for neighbour_timeout_cycles: with loss p per reception a spell
    # of k cycles has probability ~p^(k-1); over these ~270 vehicle-cycles none reaches 6
    assert max(_spells(sampler), default=0) <= 5
    assert 0.0 <= res.metrics["map_05"] <= 1.0


def test_views_recover_once_losses_stop():
    """70 % loss of every message for 2 s, then none: every view is back in step within
    two cycles and stays so. (70 %, not 50 %: at 50 % a 25-cycle spell of loss leaves these
    six CAVs out of step in only ~1 % of vehicle-cycles, so a given seed may show none and
    the recovery would go untested.)"""
    sc = _scenario(GROUP_A + GROUP_B, duration=3.0)
    sim = Simulation(sc)
    rng = np.random.default_rng(5)
    stop_us = 2_500_000
    sim.method.drop_filter = lambda vid, p, t: t < stop_us and rng.random() < 0.7
    sampler = Sampler(sim)
    sim.run()
    sim.close()
    stop_cycle = stop_us // sim.cycle_us
    assert any(bad for c, _, bad in sampler.samples if c < stop_cycle)
    after = [bad for c, _, bad in sampler.samples if c >= stop_cycle + 2]
    assert after and not any(after)


def test_no_early_fusion_keeps_clusters_and_sends_no_uploads():
    sim, res, _ = _run(_scenario(GROUP_A + GROUP_B, **{"sim.ablation": "no_early_fusion"}))
    assert res.metrics["cluster"]["size_mean"] >= 2
    assert res.metrics["sgcp"]["claims"] > 0
    assert res.metrics["sgcp"]["grants_sent"] == 0
    assert res.metrics["protocol"]["uploads_sent"] == 0
    assert res.metrics["protocol"]["detections_received"] > 0  # late fusion still runs
