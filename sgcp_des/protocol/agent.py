"""The SGCP CAV agent: one object and one SimPy process per connected vehicle.

A :class:`CavAgent` decides only from its own inputs: the sensor frame its vehicle captured at
the cycle start, its own clock (cycle n starts at n T_c, GNSS-aligned), the messages it
actually received (``hear`` / ``receive``, after any loss), its own radio's link estimates
and its own random stream. It acts only through its :class:`AgentIO` (send a message, upload
points, run the detector, publish its detections). No decision reads another vehicle's state
or a global flag; ``tests/protocol/test_agent.py`` replays one agent's recorded inputs to a
fresh agent alone and gets the same decisions. The pure maths (Alg. 1 acceptance, leader
election, PPS / PDPG best responses) lives in :mod:`~sgcp_des.protocol.coalition` and
:mod:`~sgcp_des.protocol.scheduling`, the ablations in :mod:`~sgcp_des.protocol.strategies`;
the typed state in :mod:`~sgcp_des.protocol.agent_state`.

Cycle timeline (``ProtocolConfig``, ms after the cycle start t0):

====================  =======================================================================
t0                     the agent gets its sensor frame; status beacon (SB-SPS, RRI 100 ms,
                       PDB t_beacon): position, velocity, role, cluster id, quantised rho_i,g
                       of the sensing cells (leaders: also last cycle's fused densities, the
                       cluster size and the member list)
t_beacon               reconciliation of the cluster view with the beacons received; the view
                       is frozen for this cycle's data plane; formation trigger check; a
                       triggered CAV sends a JoinRequest (Alg. 1 move)
t_join                 a leader answers the requests in descending dPhi order while
                       |S| < N_max (JoinAccept / JoinReject), re-elects h* and announces a
                       ClusterUpdate; the mover sends Leave to its old leader
t_formation            end of the formation handshake (later formation messages: late)
[t_beacon, t_claims)   PDPG, at most ``pdpg_max_rounds`` rounds: in round 0 every leader
                       best-responds (PPS) and broadcasts a DensityClaim; in a later round it
                       best-responds again only if it received a claim with new content, and
                       broadcasts only if its answer changed. A leader whose answer is
                       unchanged and that heard nothing new is locally converged: silent
t_claims               the leader's schedule is final; Grants (unicast) to the scheduled
                       members: subchannel, slot window [t_grant, t_upload), cells
[t_grant, t_upload)    a member with a grant of its leader uploads the granted cells' points
t_upload               a leader fuses what arrived (early fusion), T_cp later it broadcasts
                       the fused detections; members and singletons broadcast their own
t_deadline             the detections every CAV holds are evaluated (by the host)
====================  =======================================================================

A phase boundary fires after every delivery of the same instant (a message that arrives
exactly at its deadline is on time), so the order of simultaneous events never changes a
decision.

Formation is asynchronous: a membership change takes effect for the data plane at the next
cycle. Recovery from lost messages (measured in the README): a view that disagrees with the
other side's is corrected at the first reconciliation after the CAV receives a beacon of the
vehicle it disagrees with; a vehicle from which nothing at all arrived for
``neighbour_timeout_cycles`` cycles is forgotten (a member becomes single, a leader drops the
member). Under independent losses no deterministic bound holds: a spell out of step lasts
until the correcting beacon gets through.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from typing import Any, Protocol

import numpy as np
import simpy
from simpy.events import EventPriority

from ..radio.types import BROADCAST
from . import scheduling
from .agent_state import (
    AgentParams,
    CavState,
    ClusterInputs,
    ClusterView,
    CycleState,
    Neighbour,
)
from .arrays import place_rows, positions, same_array, sorted_unique
from .coalition import elect_leader, neighbouring_clusters
from .dataplane import GrantSpec, LinkBudget
from .messages import (
    ClusterUpdate,
    DensityClaim,
    DensityQuantizer,
    Grant,
    JoinAccept,
    JoinReject,
    JoinRequest,
    Leave,
    Message,
    StatusBeacon,
    seal,
)
from .strategies import (
    ClusterGame,
    FormationRule,
    LocalGame,
    SchedulingRule,
    Strategies,
)

#: SimPy priority of a phase boundary: after NORMAL (1) and URGENT (0) events of its instant
_BOUNDARY = 2
_BOUNDARY_PRIORITY = EventPriority(_BOUNDARY)  # simpy's priority type, made once


class AgentIO(Protocol):
    """What an agent can do with the world outside it (its vehicle's radio, detector and
    storage). Implemented by the SGCP method (:mod:`sgcp_des.protocol.methods.sgcp`)."""

    def send(self, msg: Message, deadline_us: int, priority: int) -> None:
        """Send by dynamic selection (unicast or broadcast by ``msg.dst``)."""

    def send_beacon(self, msg: StatusBeacon, deadline_us: int) -> None:
        """Send on the vehicle's semi-persistent beacon flow."""

    def planning_links(self, ids: np.ndarray, max_width: int) -> LinkBudget:
        """The grant capacity of each uplink ``ids[k]`` -> this vehicle for grant widths
        1..``max_width``, at the MCS link adaptation picks from the own radio's SINR
        estimates of those links (no capacity for a link never measured, or for itself)."""

    def concurrent_mcs(self, uploads: list[tuple[int, int, int, int]]) -> list[int]:
        """The MCS of each upload ``(member, first subchannel, width, planned MCS)`` to this
        vehicle that shares the upload window with the others, once their in-band emission
        is counted (never above the planned MCS)."""

    def upload_cells(self, cycle: int, dst: int, cells: np.ndarray, grant: GrantSpec,
                     deadline_us: int, cluster: int) -> int:
        """Upload the own points of ``cells`` (priority order) on ``grant``; returns the
        points sent."""

    def perceive(self, cycle: int, fuse: bool) -> tuple[Any, int]:
        """Run the detector on the own frame (``fuse``: plus the points received for early
        fusion, which closes the upload reception); returns the detections and the compute
        delay T_cp still to wait, us."""

    def publish(self, cycle: int, detections: Any, broadcast: bool) -> None:
        """Hold ``detections`` as the cycle's result; ``broadcast``: also send them (late
        fusion)."""

    def region(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        """Grid cells whose centre is within ``radius_m`` of ``xy`` (geometry only)."""


class AgentRecorder(Protocol):
    """Where an agent reports what it did (metrics only; nothing is read back)."""

    def count(self, key: str, n: int = 1) -> None: ...

    def view(self, cycle: int, t0: int, view: ClusterView) -> None: ...

    def join_request(self, cycle: int) -> None: ...

    def pdpg(self, cycle: int, t0: int, rounds: int) -> None: ...

    def detector_pass(self, missed: bool) -> None:
        """One detector pass of this CAV in a cycle; ``missed``: its result would be ready
        after the cycle deadline (so it is dropped)."""
        ...


class NullRecorder:
    """An :class:`AgentRecorder` that keeps nothing."""

    def count(self, key: str, n: int = 1) -> None:
        pass

    def view(self, cycle: int, t0: int, view: ClusterView) -> None:
        pass

    def join_request(self, cycle: int) -> None:
        pass

    def pdpg(self, cycle: int, t0: int, rounds: int) -> None:
        pass

    def detector_pass(self, missed: bool) -> None:
        pass


class _Boundary(simpy.events.Event):
    """An event ``delay`` us from now that fires after every other event of its instant."""

    def __init__(self, env: simpy.Environment, delay: int) -> None:
        super().__init__(env)
        self._ok = True
        self._value = None
        env.schedule(self, _BOUNDARY_PRIORITY, max(0, int(delay)))


class CavAgent:
    """The SGCP protocol of one CAV, driven by its own SimPy process (:meth:`run`)."""

    def __init__(self, vid: int, env: simpy.Environment, params: AgentParams,
                 strategies: Strategies, io: AgentIO, recorder: AgentRecorder,
                 utility: Callable[[np.ndarray], np.ndarray],
                 rng: np.random.Generator) -> None:
        self.vid = int(vid)
        self.env = env
        self.p = params
        self.strategies = strategies
        self.io = io
        self.rec = recorder
        self.f = utility
        self.rng = rng
        self.state = CavState(vid=self.vid, leader=self.vid)
        self.cycles: dict[int, CycleState] = {}
        self.alive = True
        self.formation_rule = FormationRule(
            n_max=params.n_max, t_stab_s=params.t_stab_us / 1e6, r_sens_m=params.r_sens_m,
            neighbour_dist_m=params.neighbour_dist_m, min_gain=params.formation_min_gain,
            f=utility, cells_within=self.region)
        self.scheduling_rule = SchedulingRule(
            f=utility, rho_th=params.rho_th, budget=params.budget_subchannels,
            n_subchannels=params.n_subchannels, delay=params.delay)
        #: message handlers keyed by message class
        self.handlers: dict[type, Callable[[Any, CycleState, int], None]] = {
            JoinRequest: self._on_join_request, JoinAccept: self._on_join_accept,
            JoinReject: self._on_join_reject, Leave: self._on_leave,
            ClusterUpdate: self._on_cluster_update, DensityClaim: self._on_claim,
            Grant: self._on_grant,
        }
        self._frames = simpy.Store(env)
        self.process = env.process(self.run())

    # ------------------------------------------------------------------ interface

    @property
    def leader(self) -> int:
        return self.state.leader

    @property
    def members(self) -> set[int]:
        return self.state.members

    def view(self) -> ClusterView:
        """The current cluster view."""
        return self.state.view()

    def sense(self, cycle: int, t0: int, frame: Any) -> None:
        """The vehicle's sensor frame of cycle ``cycle`` (captured at ``t0``, us)."""
        self._frames.put(CycleState(cycle=cycle, t0=t0, frame=frame))

    def stop(self) -> None:
        """The vehicle left: the agent's process ends."""
        self.alive = False
        if self.process.is_alive:
            self.process.interrupt()

    def hear(self, src: int, cycle: int) -> None:
        """A message (any type) from ``src`` of cycle ``cycle`` arrived: ``src`` is alive and
        in range."""
        if src != self.vid:
            heard = self.state.heard
            last = heard.get(src)
            if last is None or last < cycle:  # (converted only when stored)
                heard[int(src)] = max(-1, int(cycle))

    def receive(self, msg: Message, t_us: int, deadline_us: int) -> None:
        """A control message arrived at ``t_us`` (its sender's deadline ``deadline_us``)."""
        if isinstance(msg, StatusBeacon):
            self._on_beacon(msg)
            return
        handler = self.handlers.get(type(msg))
        if handler is None:
            return  # not an SGCP control message
        cs = self.cycles.get(msg.cycle)
        if cs is None or t_us > deadline_us:
            self.rec.count("control_late")
            if isinstance(msg, Grant):
                self.rec.count("grants_late")
            return
        handler(msg, cs, t_us)

    def region(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        return self.io.region(xy, radius_m)

    # ------------------------------------------------------------------ the process

    def run(self) -> Generator[Any, Any, None]:
        """One collaboration cycle per sensor frame, for as long as the vehicle is here."""
        try:
            while True:
                cs = yield self._frames.get()
                self.cycles[cs.cycle] = cs
                for old in [c for c in self.cycles if c < cs.cycle - 1]:
                    del self.cycles[old]
                yield from self._cycle(cs)
        except simpy.Interrupt:
            return

    def _until(self, t_us: int) -> simpy.events.Event:
        return _Boundary(self.env, t_us - int(self.env.now))

    def _cycle(self, cs: CycleState) -> Generator[Any, Any, None]:
        p = self.p
        self._send_beacon(cs)
        yield self._until(cs.t0 + p.t_beacon_us)
        self._reconcile(cs)
        cs.view = self.state.view()  # the data plane of this cycle uses this view
        self.rec.view(cs.cycle, cs.t0, cs.view)
        self._formation_step(cs)
        if cs.view.role == "leader":
            yield from self._pdpg(cs)
        yield self._until(cs.t0 + p.t_claims_us)
        if cs.view.role == "leader" and cs.schedule is not None:
            sched = cs.schedule
            self.state.fused_map = (cs.cycle, sched.cells, sched.fused_row())
            if self.strategies.fusion.early:
                self._send_grants(cs)
        yield self._until(cs.t0 + p.t_grant_us)
        if cs.grant is not None:
            self._upload(cs)
        yield self._until(cs.t0 + p.t_upload_us)
        self.env.process(self._detect_and_broadcast(cs))

    # ------------------------------------------------------------------ beacons

    def _send_beacon(self, cs: CycleState) -> None:
        st, fr, q = self.state, cs.frame, self.p.quant
        cells = fr.sens_cells
        rho = fr.rho_of(cells)
        keep = rho > 0
        fused_cells: Any = _NO_CELLS
        fused_code: Any = _NO_CODES
        leader = st.role == "leader"
        if leader and st.fused_map is not None and st.fused_map[0] == cs.cycle - 1:
            _, fused_cells, fused_rho = st.fused_map  # last cycle's rho_hat
            fused_code = seal(q.encode(fused_rho))
        # the arrays built here are the beacon's own (sealed: the message keeps them as they
        # are instead of copying them)
        msg = StatusBeacon(src=self.vid, cycle=cs.cycle, t_created_us=cs.t0,
                           x_m=float(fr.xy[0]), y_m=float(fr.xy[1]), vx_mps=float(fr.v[0]),
                           vy_mps=float(fr.v[1]), role=st.role, cluster=st.cluster,
                           cells=seal(cells[keep]), density_code=seal(q.encode(rho[keep])),
                           cluster_size=1 + len(st.members) if leader else 1,
                           fused_cells=fused_cells, fused_code=fused_code,
                           members=seal(np.array(sorted(st.members) if leader else [],
                                                 dtype=np.int64)))
        self.io.send_beacon(msg, cs.t0 + self.p.t_beacon_us)

    def _on_beacon(self, msg: StatusBeacon) -> None:
        self.state.neighbours[msg.src] = neighbour_of(msg, self.p.quant)

    # ------------------------------------------------------------------ cluster view

    def _become_single(self) -> None:
        st = self.state
        st.leader = st.vid
        st.members = set()
        st.epoch += 1
        st.triggered = True

    def _reconcile(self, cs: CycleState) -> None:
        """Align the cluster view with this cycle's beacons."""
        st, cyc = self.state, cs.cycle
        timeout = self.p.neighbour_timeout_cycles
        if st.pending_join >= 0 and st.pending_cycle < cyc:  # never answered: try again
            st.pending_join = -1
            st.triggered = True
            st.backoff = True
        for vid in [v for v, c in st.heard.items() if cyc - c >= timeout]:
            del st.heard[vid]
            st.neighbours.pop(vid, None)
        if st.role == "member":
            self._check_own_leader(cs)
        if st.role != "member":
            claimers = {v for v, nb in st.neighbours.items()
                        if nb.cycle == cyc and nb.cluster == st.vid and v not in st.members}
            if claimers:
                st.announce = True  # tells them they are not (or no longer) members
        if st.role == "leader":
            self._drop_lost_members(cyc)
        # formation triggers (paper: significant topology change only): a CAV appears or
        # times out, or a neighbour changes cluster (someone else moved: re-check stability)
        topo = frozenset((v, st.neighbours[v].cluster if v in st.neighbours else -1)
                         for v in st.heard)
        if topo != st.last_neighbours:
            st.triggered = True
        st.last_neighbours = topo
        if st.join_pred is not None and cs.t0 - st.join_t_us >= self.p.t_stab_us:
            if np.linalg.norm(cs.frame.xy - st.join_pred) > self.p.motion_deviation_m:
                st.triggered = True
            st.join_pred = None
        if st.announce and st.role != "member":
            self._announce(cs)
        st.announce = False

    def _check_own_leader(self, cs: CycleState) -> None:
        """A member: follow its leader's beacon (the leader joined another cluster, timed out
        or no longer lists it)."""
        st = self.state
        nb = st.neighbours.get(st.leader)
        if nb is not None and nb.cycle == cs.cycle:  # its beacon of this cycle arrived
            if nb.role == "member" and nb.cluster != st.vid:
                self._leader_left(cs, st.leader)  # its Leave was lost
                return
            if nb.role != "leader" or st.vid not in nb.members:
                self._become_single()
                return
        if st.leader not in st.heard:
            self._become_single()

    def _drop_lost_members(self, cyc: int) -> None:
        """A leader: drop the members it no longer hears or that beacon another cluster."""
        st = self.state
        drop = set()
        for m in st.members:
            nb = st.neighbours.get(m)
            if m not in st.heard or (nb is not None and nb.cycle == cyc
                                     and nb.cluster != st.vid):
                drop.add(m)
        if drop:
            st.members -= drop
            st.epoch += 1
            st.announce = True
            st.triggered = True

    def _leader_left(self, cs: CycleState, old: int) -> None:
        """Our leader moved to another cluster: the remaining members re-elect h* among
        themselves from the same beacons (so they agree), the elected one takes over and
        announces it; alone, a CAV becomes single."""
        st = self.state
        rest = sorted({v for v, nb in st.neighbours.items()
                       if nb.cluster == old and v != old and v in st.heard} | {st.vid})
        if len(rest) == 1:
            self._become_single()
            return
        h = self._elect(cs, rest)
        st.leader = h
        st.triggered = True
        if h == st.vid:
            st.members = set(rest) - {st.vid}
            st.epoch += 1
            self._announce(cs)

    def _announce(self, cs: CycleState) -> None:
        st = self.state
        st.announce = False
        msg = ClusterUpdate(src=st.vid, dst=BROADCAST, cycle=cs.cycle,
                            t_created_us=int(self.env.now), cluster=st.vid, leader=st.vid,
                            epoch=st.epoch,
                            members=np.array(sorted(st.members), dtype=np.int64))
        self.rec.count("cluster_updates")
        self.io.send(msg, cs.t0 + self.p.t_formation_us, 1)

    # ------------------------------------------------------------------ formation (Alg. 1)

    def _local_game(self, cs: CycleState) -> LocalGame:
        """The coalition game over the CAVs this one has heard (index 0 = itself)."""
        st, fr, p = self.state, cs.frame, self.p
        age_s = p.cycle_us / 1e6
        reach = p.comm_range_m + 2 * p.r_sens_m
        nbs = [nb for nb in st.neighbours.values() if nb.vid in st.heard
               and _dist(nb.xy, fr.xy) <= reach]
        ids = np.array([st.vid] + [nb.vid for nb in nbs], dtype=np.int64)
        # positions extrapolated from the last beacon with its velocity (row-wise the same
        # floats as nb.xy + nb.v * (cycle - nb.cycle) * age_s)
        vel = np.vstack([fr.v] + [nb.v for nb in nbs])
        xy = vel.copy()
        xy[0] = fr.xy
        if nbs:
            ages = np.array([cs.cycle - nb.cycle for nb in nbs], dtype=float)
            xy[1:] = (np.vstack([nb.xy for nb in nbs])
                      + vel[1:] * ages[:, None] * age_s)
        own_cells = fr.sens_cells
        cell_lists = [own_cells] + [nb.cells for nb in nbs]
        req_lists = [self.region(q, p.r_req_m) for q in xy]
        cells = sorted_unique(np.concatenate(cell_lists + req_lists))
        n, c = len(ids), len(cells)
        labels = np.array([st.cluster] + [nb.cluster for nb in nbs], dtype=np.int64)
        # the move of this CAV (Alg. 1) reads the rows of its own coalition and of the
        # neighbouring ones only (coalition.best_move): the other rows stay empty
        near = set(neighbouring_clusters(0, labels, xy, p.neighbour_dist_m).tolist())
        near.add(int(labels[0]))
        used = [r for r, lab in enumerate(labels.tolist()) if lab in near]
        # the used rows' cells placed at once (densities, then sensing and requirement
        # masks): (row, position in the universe) pairs of one search
        lists = ([cell_lists[r] for r in used] + [self.region(xy[r], p.r_sens_m) for r in used]
                 + [req_lists[r] for r in used])
        pos = positions(cells, np.concatenate(lists))
        rows = np.repeat(np.array(used + [r + n for r in used] + [r + 2 * n for r in used],
                                  dtype=np.int64), [len(a) for a in lists])
        k = sum(len(cell_lists[r]) for r in used)
        rho = np.zeros((n, c))
        vals = np.concatenate([fr.rho_of(own_cells) if r == 0 else nbs[r - 1].rho
                               for r in used])
        masks = np.zeros((2 * n, c), dtype=bool)
        if len(pos) and pos.max() < c:
            # the same elements through flat indices (row-major), one index array each
            rho.reshape(-1)[rows[:k] * c + pos[:k]] = vals
            masks.reshape(-1)[(rows[k:] - n) * c + pos[k:]] = True
        else:  # (a position past the universe: numpy's IndexError, as before)
            rho[rows[:k], pos[:k]] = vals
            masks[rows[k:] - n, pos[k:]] = True
        sens, req = masks[:n], masks[n:]
        sizes = {int(nb.vid): nb.cluster_size for nb in nbs if nb.role == "leader"}
        return LocalGame(ids, xy, vel, cells, rho, sens, req, labels, sizes)

    def _formation_step(self, cs: CycleState) -> None:
        st = self.state
        if not st.triggered:
            return
        if st.backoff and self.rng.random() < 0.5:
            return  # random back-off after a collision of concurrent requests (stay triggered)
        st.triggered = False
        st.backoff = False
        self.rec.count("triggers")
        game = self._local_game(cs)
        if len(game.ids) < 2:
            return
        move = self.strategies.formation.propose(game, st.role, self.formation_rule)
        if move is None:
            return
        leader, dv, dphi = move  # cluster id = its leader's id
        if leader == st.cluster:
            return
        st.pending_join = leader
        st.pending_cycle = cs.cycle
        self.rec.count("join_requests")
        self.rec.join_request(cs.cycle)
        msg = JoinRequest(src=st.vid, dst=leader, cycle=cs.cycle,
                          t_created_us=int(self.env.now), cluster=leader,
                          old_cluster=st.cluster, delta_v=dv, delta_phi=dphi)
        self.io.send(msg, cs.t0 + self.p.t_join_us, 1)

    def _on_join_request(self, msg: JoinRequest, cs: CycleState, t_us: int) -> None:
        st = self.state
        if msg.src in st.members:  # it never learnt it was admitted: forget it
            st.members.discard(msg.src)
            st.epoch += 1
            st.announce = True
        cs.requests.append(msg)
        if len(cs.requests) == 1:
            self.env.process(self._answer_joins(cs))

    def _answer_joins(self, cs: CycleState) -> Generator[Any, Any, None]:
        yield self._until(cs.t0 + self.p.t_join_us)
        if not self.alive:
            return
        st, vid = self.state, self.vid
        reqs = sorted(cs.requests, key=lambda r: (-r.delta_phi, -r.delta_v, r.src))
        cs.requests = []
        deadline = cs.t0 + self.p.t_formation_us
        now = int(self.env.now)
        busy = st.pending_join >= 0 and st.pending_cycle == cs.cycle
        if st.role == "member" or busy:
            # a member cannot admit; a vehicle that is itself asking to move must not admit
            # anyone in the same cycle (crossing requests would split the views)
            for r in reqs:
                self._reply(JoinReject(src=vid, dst=r.src, cycle=cs.cycle, t_created_us=now,
                                       cluster=vid, reason="busy" if busy else "not_leader"),
                            deadline)
            return
        room = self.p.n_max - 1 - len(st.members)
        admitted = [r.src for r in reqs[:max(0, room)]]
        for r in reqs[max(0, room):]:
            self._reply(JoinReject(src=vid, dst=r.src, cycle=cs.cycle, t_created_us=now,
                                   cluster=vid, reason="full"), deadline)
        if not admitted:
            return
        st.members |= set(admitted)
        st.epoch += 1
        self._set_join_prediction(cs)
        # re-election h* over the new cluster (positions from beacons); the accepts carry the
        # result so an elected requester takes over even if the ClusterUpdate is lost
        everyone = {st.vid, *st.members}
        new_leader = self._elect(cs, sorted(everyone))
        others = sorted(everyone - {new_leader})
        for src in admitted:
            self._reply(JoinAccept(src=vid, dst=src, cycle=cs.cycle, t_created_us=now,
                                   cluster=vid, epoch=st.epoch, leader=new_leader,
                                   members=np.array(others, dtype=np.int64)), deadline)
        if new_leader != st.vid:
            msg = ClusterUpdate(src=vid, dst=BROADCAST, cycle=cs.cycle, t_created_us=now,
                                cluster=new_leader, leader=new_leader, epoch=st.epoch,
                                members=np.array(others, dtype=np.int64))
            self.rec.count("cluster_updates")
            self.io.send(msg, deadline, 1)
            st.leader = new_leader
            st.members = set()
        else:
            self._announce(cs)

    def _reply(self, msg: JoinAccept | JoinReject, deadline: int) -> None:
        self.rec.count("join_accepts" if isinstance(msg, JoinAccept) else "join_rejects")
        self.io.send(msg, deadline, 1)

    def _elect(self, cs: CycleState, vids: list[int]) -> int:
        """h* among ``vids`` (own frame for itself, last beacons for the others)."""
        xs, vs, ids = [], [], []
        for v in vids:
            if v == self.vid:
                xs.append(cs.frame.xy)
                vs.append(cs.frame.v)
            else:
                nb = self.state.neighbours.get(v)
                if nb is None:
                    continue
                xs.append(nb.xy)
                vs.append(nb.v)
            ids.append(v)
        k = elect_leader(np.arange(len(ids)), np.array(xs), np.array(vs), self.p.alpha,
                         ids=np.array(ids))
        return int(ids[k])

    def _set_join_prediction(self, cs: CycleState) -> None:
        st, fr = self.state, cs.frame
        mates = [st.neighbours[m] for m in st.members if m in st.neighbours]
        vbar = np.mean([nb.v for nb in mates], axis=0) if mates else fr.v
        st.join_pred = fr.xy + (fr.v - vbar) * self.p.t_stab_us / 1e6
        st.join_t_us = cs.t0

    def _on_join_accept(self, msg: JoinAccept, cs: CycleState, t_us: int) -> None:
        if self.state.pending_join == msg.src:
            self._joined(cs, msg.src, int(msg.leader) if msg.leader >= 0 else int(msg.src),
                         {int(m) for m in msg.members}, msg.epoch)

    def _on_join_reject(self, msg: JoinReject, cs: CycleState, t_us: int) -> None:
        st = self.state
        if st.pending_join == msg.src:
            st.pending_join = -1
            st.triggered = True
            st.backoff = msg.reason == "busy"

    def _on_leave(self, msg: Leave, cs: CycleState, t_us: int) -> None:
        st = self.state
        if st.role == "leader" and msg.src in st.members:
            st.members.discard(msg.src)
            st.epoch += 1
            st.announce = True
        elif st.role == "member" and st.leader == msg.src and msg.dst == BROADCAST:
            self._leader_left(cs, msg.src)

    def _joined(self, cs: CycleState, admitter: int, leader: int, members: set[int],
                epoch: int) -> None:
        """Our JoinRequest to ``admitter`` was accepted (by its JoinAccept, or implicitly by
        its ClusterUpdate listing us when the accept was lost): adopt the cluster led by
        ``leader`` and tell the old leader (or the old members) that we left."""
        st, vid = self.state, self.vid
        st.pending_join = -1
        old = st.leader
        was_leader_with_members = st.role == "leader"
        st.leader = leader
        st.members = (members - {vid}) if leader == vid else set()
        st.epoch = epoch
        st.announce = leader == vid
        self._set_join_prediction(cs)
        deadline = cs.t0 + self.p.t_formation_us
        if old != vid or was_leader_with_members:
            self.rec.count("leaves")
            self.io.send(Leave(src=vid, dst=old if old != vid else BROADCAST, cycle=cs.cycle,
                               t_created_us=int(self.env.now), cluster=old,
                               new_cluster=admitter), deadline, 1)

    def _on_cluster_update(self, msg: ClusterUpdate, cs: CycleState, t_us: int) -> None:
        st = self.state
        members = {int(m) for m in msg.members}
        if st.pending_join == msg.src and (st.vid in members or msg.leader == st.vid):
            # the JoinAccept was lost but the admitter's announcement lists us
            self._joined(cs, msg.src, int(msg.leader), members | {int(msg.leader)},
                         msg.epoch)
            return
        if msg.leader == st.vid and msg.src != st.vid:
            # handover: we were elected leader of the announced cluster
            if st.role == "member" and st.leader != msg.src:
                return
            st.leader = st.vid
            st.members = members - {st.vid}
            st.epoch = msg.epoch
            st.announce = True
            return
        if st.role == "member" and msg.src == st.leader:
            if st.vid not in members:
                self._become_single()
            else:
                st.leader = int(msg.leader)
                st.epoch = msg.epoch

    # ------------------------------------------------------------------ PDPG / PPS

    def _pdpg(self, cs: CycleState) -> Generator[Any, Any, None]:
        """The leader's PDPG rounds; ends on local convergence or at the round budget."""
        p = self.p
        sched = None
        for r in range(p.pdpg_rounds):
            yield self._until(cs.t0 + p.t_beacon_us + r * p.round_us)
            if not self.alive:
                return
            if r > 0 and not cs.new_claim:
                continue  # nothing new heard: the best response cannot change
            cs.new_claim = False
            new = self._best_response(cs, sched)
            if sched is not None and new == sched:
                continue  # unchanged: the others already have this claim
            sched = new
            cs.pdpg_rounds = r + 1
            self._send_claim(cs, new, r)
        cs.schedule = sched
        self.rec.pdpg(cs.cycle, cs.t0, cs.pdpg_rounds)

    def _on_claim(self, msg: DensityClaim, cs: CycleState, t_us: int) -> None:
        if msg.src == self.vid:
            return
        prev = cs.claims.get(msg.src)
        if prev is None or not _same_claim(prev, msg):
            cs.new_claim = True
        cs.claims[msg.src] = msg

    def _cluster_inputs(self, cs: CycleState) -> ClusterInputs:
        """The leader's game inputs over its cluster region, fixed within a cycle: members
        of the frozen view whose beacon of this cycle arrived."""
        if cs.inputs is not None:
            return cs.inputs
        st, fr, p = self.state, cs.frame, self.p
        assert cs.view is not None, "the leader's game runs on a frozen cluster view"
        members = cs.view.members
        mem = [m for m in sorted(members) if m in st.neighbours
               and st.neighbours[m].cycle == cs.cycle]
        ids = np.array([self.vid, *mem], dtype=np.int64)
        xy = np.vstack([fr.xy] + [st.neighbours[m].xy for m in mem])
        cells = sorted_unique(np.concatenate([self.region(q, p.r_req_m) for q in xy]))
        n = len(ids)
        rho = np.zeros((n, len(cells)))
        rho[0] = fr.rho_of(cells)
        nbs = [st.neighbours[m] for m in mem]
        sens_lists = [self.region(q, p.r_sens_m) for q in xy]
        out = [nb for v, nb in st.neighbours.items()
               if v not in members and v != self.vid and nb.cycle == cs.cycle]
        # the members' densities (rows 0..n-2), the sensing regions (n-1..2n-2) and the
        # outsiders' densities (the rest) placed on the universe by one search
        rows, pos, vals = _placed(
            cells, [nb.cells for nb in nbs] + sens_lists + [nb.cells for nb in out],
            [nb.rho for nb in nbs] + [np.zeros(len(c)) for c in sens_lists]
            + [nb.rho for nb in out])
        part = np.searchsorted(rows, [n - 1, 2 * n - 1])  # rows ascend: three runs
        rho[rows[:part[0]] + 1, pos[:part[0]]] = vals[:part[0]]
        sens = np.zeros((n, len(cells)), dtype=bool)
        sens[rows[part[0]:part[1]] - (n - 1), pos[part[0]:part[1]]] = True
        others = np.zeros(len(cells))
        np.maximum.at(others, pos[part[1]:], vals[part[1]:])
        cs.inputs = ClusterInputs(ids, xy, cells, rho, sens, others,
                                  scheduling.upload_gains(0, rho, self.f))
        return cs.inputs

    def _best_response(self, cs: CycleState, current: _LocalSchedule | None) -> _LocalSchedule:
        inp = self._cluster_inputs(cs)
        # Alg. 2: observe the other leaders' latest rho_hat (their DensityClaims)
        others = inp.others.copy()
        claims = list(cs.claims.values())
        _, pos, vals = _placed(inp.cells, [c.cells for c in claims],
                               [c.densities(self.p.quant) for c in claims])
        np.maximum.at(others, pos, vals)
        claimed: set[int] = set()
        for ld, claim in cs.claims.items():
            # subchannels claimed by conflicting leaders of higher priority (lower id)
            nb = self.state.neighbours.get(ld)
            if (ld < self.vid and nb is not None
                    and _dist(nb.xy, inp.xy[0]) <= 2 * self.p.comm_range_m):
                claimed.update(claim.subchannels.tolist())
        cur_local = None
        if (current is not None and same_array(current.ids, inp.ids)
                and same_array(current.cells, inp.cells)):
            cur_local = current.schedule
        links = self._planning_links(inp.ids)
        memo = cs.last_plan
        if memo is not None and memo.same_inputs(others, claimed, cur_local, links):
            # a claim with new content arrived but nothing the game reads changed: the
            # strategy (a pure function of its game) gives the same schedule again
            local = memo.result
        else:
            game = ClusterGame(members=np.arange(1, len(inp.ids)), rho=inp.rho,
                               sens=inp.sens, others=others, claimed=claimed,
                               current=cur_local, links=links, ids=inp.ids, gains=inp.gains)
            local = self.strategies.scheduling.plan(game, self.scheduling_rule)
            cs.last_plan = _PlanMemo(others, claimed, cur_local, links, local)
        # keep the mapping local index -> vehicle id and the cell universe with the schedule
        return _LocalSchedule(local, inp.ids, inp.cells, inp.rho, links.mcs)

    def _planning_links(self, ids: np.ndarray) -> LinkBudget:
        """What a grant of each width up to min(B_h, K) carries on each member's uplink to
        the leader, at the MCS the leader's radio estimates for that link (the data plane's
        :func:`~sgcp_des.protocol.dataplane.grant_plan`, so PPS plans the bytes the MAC
        carries)."""
        return self.io.planning_links(ids, min(self.p.budget_subchannels,
                                               self.p.n_subchannels))

    def _send_claim(self, cs: CycleState, sched: _LocalSchedule, round_: int) -> None:
        fused = sched.fused_row()
        keep = fused > 0
        now = int(self.env.now)
        msg = DensityClaim(src=self.vid, dst=BROADCAST, cycle=cs.cycle, t_created_us=now,
                           cluster=self.vid, round=round_, cells=seal(sched.cells[keep]),
                           density_code=seal(self.p.quant.encode(fused[keep])),
                           subchannels=sched.schedule.subchannels)
        self.rec.count("claims")
        self.io.send(msg, now + self.p.round_us, 2)

    # ------------------------------------------------------------------ data plane

    def _send_grants(self, cs: CycleState) -> None:
        sched = cs.schedule
        s0 = (cs.t0 + self.p.t_grant_us) // self.p.slot_us
        s1 = (cs.t0 + self.p.t_upload_us) // self.p.slot_us
        members = list(sched.schedule.member_cells.items())
        # the upload gains of the cycle's game (the schedule's rho is the inputs' rho)
        gains = cs.inputs.gains if cs.inputs is not None and cs.inputs.rho is sched.rho else None
        blocks = [sched.schedule.block(m_local) for m_local, _ in members]
        mcs = self.io.concurrent_mcs([(int(sched.ids[m_local]), k, w, int(sched.mcs[m_local, w]))
                                      for (m_local, _), (k, w) in zip(members, blocks,
                                                                      strict=True)])
        for (m_local, mask), (k, w), m_mcs in zip(members, blocks, mcs, strict=True):
            m = int(sched.ids[m_local])
            # PPS's priority order (best gain first): the member cuts what does not fit here
            order = scheduling.cell_priority(0, m_local, mask, sched.rho, self.f, gains)
            msg = Grant(src=self.vid, dst=m, cycle=cs.cycle, t_created_us=int(self.env.now),
                        cluster=self.vid, slot_start=int(s0), n_slots=int(s1 - s0),
                        subchannels=seal(np.arange(k, k + w)), cells=seal(sched.cells[order]),
                        mcs=int(m_mcs))
            self.rec.count("grants_sent")
            self.io.send(msg, cs.t0 + self.p.t_grant_us, 1)

    def _on_grant(self, msg: Grant, cs: CycleState, t_us: int) -> None:
        cs.grant = msg
        self.rec.count("grants_received")

    def _upload(self, cs: CycleState) -> None:
        g = cs.grant
        if (cs.view is None or g is None or cs.view.role != "member"
                or g.src != cs.view.leader):
            return
        spec = GrantSpec(int(g.slot_start), int(g.n_slots), int(g.subchannels[0]),
                         int(g.subchannels.size), int(g.mcs))
        self.io.upload_cells(cs.cycle, g.src, g.cells, spec, cs.t0 + self.p.t_upload_us,
                             g.src)

    # ------------------------------------------------------------------ fusion, detections

    def _detect_and_broadcast(self, cs: CycleState) -> Generator[Any, Any, None]:
        fuse = cs.view is not None and cs.view.role == "leader" and self.strategies.fusion.early
        dets, t_cp = self.io.perceive(cs.cycle, fuse)
        missed = int(self.env.now) + t_cp > cs.t0 + self.p.t_deadline_us
        self.rec.detector_pass(missed)
        if missed:
            return
        if t_cp:
            yield self.env.timeout(t_cp)
        if self.alive:
            self.io.publish(cs.cycle, dets, self.strategies.fusion.late)


class _LocalSchedule:
    """A leader's Schedule over its local indices, with the ids and cell universe needed to
    turn it into messages (and ``==`` on the schedule itself)."""

    def __init__(self, schedule: scheduling.Schedule, ids: np.ndarray, cells: np.ndarray,
                 rho: np.ndarray, mcs: np.ndarray) -> None:
        self.schedule = schedule
        self.ids = ids
        self.cells = cells
        self.rho = rho
        self.mcs = mcs  # planned MCS per (local vehicle, grant width)
        self._fused: np.ndarray | None = None

    def fused_row(self) -> np.ndarray:
        """The leader's rho_hat under this schedule (read-only; computed once: the claims
        and the next cycle's beacon read it)."""
        if self._fused is None:
            out = scheduling.fused_density(0, self.schedule, self.rho)
            out.flags.writeable = False
            self._fused = out
        return self._fused

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, _LocalSchedule):
            return NotImplemented
        return (same_array(self.ids, other.ids)
                and same_array(self.cells, other.cells)
                and self.schedule == other.schedule)

    __hash__ = None  # type: ignore[assignment]


class _PlanMemo:
    """The inputs of a leader's last best response in a cycle that vary between PDPG rounds
    (the others' observed densities, the claimed subchannels, the current schedule, the link
    budget) and its result; the rest of the game (ids, cells, rho, sensing masks, gains) is
    the cycle's fixed :class:`ClusterInputs`."""

    __slots__ = ("others", "claimed", "current", "links", "result")

    def __init__(self, others: np.ndarray, claimed: set[int],
                 current: scheduling.Schedule | None, links: LinkBudget,
                 result: scheduling.Schedule) -> None:
        self.others = others
        self.claimed = claimed
        self.current = current
        self.links = links
        self.result = result

    def same_inputs(self, others: np.ndarray, claimed: set[int],
                    current: scheduling.Schedule | None, links: LinkBudget) -> bool:
        """Whether a game with these inputs is the memoised one (bit for bit)."""
        if claimed != self.claimed:
            return False
        # (the radio side answers an unchanged query with the same read-only budget)
        same_links = links is self.links or (
            links.n_tbs == self.links.n_tbs and links.fmt == self.links.fmt
            and same_array(links.tb_bytes, self.links.tb_bytes)
            and same_array(links.mcs, self.links.mcs))
        if not same_links:
            return False
        if (current is None) != (self.current is None):
            return False
        if current is not None and current is not self.current and current != self.current:
            return False
        return others.tobytes() == self.others.tobytes()


_NO_VALUES = np.zeros(0)

#: the empty fused map of a beacon that is not a leader's (sealed: shared by the messages)
_NO_CELLS = seal(np.zeros(0, dtype=np.int64))
_NO_CODES = seal(np.zeros(0, dtype=np.uint8))


def neighbour_of(msg: StatusBeacon, q: DensityQuantizer) -> Neighbour:
    """What a receiver records of beacon ``msg`` (densities decoded with ``q``): one frozen
    record per broadcast, shared by all its receivers (it depends on the message alone)."""
    out: Neighbour
    hit = msg.memo_hit("neighbour", q)  # (every receiver but the first: no closure to build)
    if hit is not None:
        out = hit[1]
        return out

    def record() -> Neighbour:
        got = msg.received(q)
        return Neighbour(msg.src, msg.cycle, got.xy, got.v, msg.role, msg.cluster,
                         msg.cells, got.rho, msg.cluster_size, got.members)

    out = msg._memoised("neighbour", q, record)
    return out


def _same_claim(a: DensityClaim, b: DensityClaim) -> bool:
    """Whether two claims of a leader announce the same rho_hat and subchannels."""
    same = same_array
    return (same(a.cells, b.cells) and same(a.density_code, b.density_code)
            and same(a.subchannels, b.subchannels))


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    """|a - b| in m, the same float as ``np.linalg.norm(a - b)`` (which is sqrt(d . d)) without
    its argument handling."""
    d = a - b
    return math.sqrt(d.dot(d))


def _rows_of(lists: list[np.ndarray]) -> np.ndarray:
    """Row index of every entry of ``np.concatenate(lists)`` (row k: ``lists[k]``)."""
    return np.repeat(np.arange(len(lists)), [len(a) for a in lists])


def _placed(universe: np.ndarray, lists: list[np.ndarray], values: list[np.ndarray] | None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the entries of ``lists`` (row k: ``lists[k]``, cells) fall on the sorted cell
    ``universe``: (row, position, value) of each entry that is in it (``values[k]``: the
    values of ``lists[k]``; None: no values, an empty array is returned)."""
    if not lists or len(universe) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    flat = np.concatenate(lists)
    u = np.asarray(universe)
    if flat.dtype == np.int64 and u.dtype == np.int64 and flat.ndim == 1 and u.ndim == 1:
        # the int64 cell lists of a run: one compiled pass (the same rows, positions and
        # values as the numpy code below, which stays for other inputs)
        lens = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
        if values is None:
            return place_rows(np.ascontiguousarray(u), flat, lens, _NO_VALUES, False)
        v = np.concatenate(values).astype(float, copy=False)
        if v.shape == flat.shape:
            return place_rows(np.ascontiguousarray(u), flat, lens, v, True)
    return _placed_numpy(universe, lists, values)


def _placed_numpy(universe: np.ndarray, lists: list[np.ndarray],
                  values: list[np.ndarray] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_placed` in numpy operations (non-empty ``lists`` and ``universe``)."""
    flat = np.concatenate(lists)
    pos = np.minimum(positions(universe, flat), len(universe) - 1)
    ok = universe[pos] == flat
    vals = (np.concatenate(values).astype(float, copy=False)[ok] if values is not None
            else np.zeros(0))
    return _rows_of(lists)[ok], pos[ok], vals
