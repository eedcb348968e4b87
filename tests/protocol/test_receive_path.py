"""SGCP's receive path: the control-message shortcut of ``SgcpMethod.on_packet`` makes the
agents' calls the shared path (``CooperativeMethod.on_packet``: ``on_heard``, then
``on_control``) makes, in the same order, with and without injected loss."""

from __future__ import annotations

import pytest

from sgcp_des.config import load_scenario
from sgcp_des.protocol.methods.common import CooperativeMethod
from sgcp_des.protocol.methods.sgcp import SgcpMethod
from sgcp_des.sim import Simulation

# two groups of three CAVs 400 m apart (formation, claims, grants, uploads in both)
POSITIONS = [[0.0, 0.0], [12.0, 3.5], [24.0, 0.0], [400.0, 0.0], [414.0, -3.5],
             [426.0, 0.0]]


def _agent_calls(monkeypatch, shared: bool, loss: float, drop: bool):
    """Every ``hear`` / ``receive`` call of every agent (time, vehicle, arguments) and the
    method's counters after a short run; ``shared``: SgcpMethod without its shortcut."""
    with monkeypatch.context() as mp:
        if shared:
            mp.setattr(SgcpMethod, "on_packet", CooperativeMethod.on_packet)
        sc = load_scenario(None, {
            "mobility.kind": "static", "mobility.positions": POSITIONS,
            "sim.method": "sgcp", "sim.duration_s": 1.5, "sim.warmup_s": 0.5,
            "sim.progress": False, "sim.trace_level": "messages",
            "protocol.loss_injection": loss})
        sim = Simulation(sc)
        m = sim.method
        if drop:
            m.drop_filter = lambda vid, p, t: (p.msg_id + vid) % 5 == 0
        log: list[tuple] = []
        make = m.make_agent

        def make_agent(vid):
            agent = make(vid)
            hear, receive = agent.hear, agent.receive

            def logged_hear(src, cycle):
                log.append((int(sim.env.now), vid, "hear", int(src), int(cycle)))
                hear(src, cycle)

            def logged_receive(msg, t_us, deadline_us):
                log.append((int(sim.env.now), vid, "receive", type(msg).__name__,
                            int(msg.src), int(msg.cycle), int(t_us), int(deadline_us)))
                receive(msg, t_us, deadline_us)

            agent.hear, agent.receive = logged_hear, logged_receive
            return agent

        m.make_agent = make_agent
        sim.run()
        sim.close()
        return log, dict(m.stats), dict(m.cstats)


@pytest.mark.parametrize(("loss", "drop"), [(0.0, False), (0.2, False), (0.0, True)])
def test_control_shortcut_makes_the_shared_paths_calls(monkeypatch, loss, drop):
    fast = _agent_calls(monkeypatch, shared=False, loss=loss, drop=drop)
    shared = _agent_calls(monkeypatch, shared=True, loss=loss, drop=drop)
    log = fast[0]
    kinds = {e[3] for e in log if e[2] == "receive"}
    assert {"StatusBeacon", "JoinRequest", "DensityClaim", "Grant"} <= kinds
    assert any(e[2] == "hear" for e in log)
    assert fast == shared
    if loss or drop:
        assert fast[1]["dropped_injected"] > 0
