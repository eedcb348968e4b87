"""A CAV's role: the state's shortcut and the frozen view agree (one rule, ``role_of``)."""

from __future__ import annotations

import pytest

from sgcp_des.protocol.agent_state import CavState, ClusterView, role_of


@pytest.mark.parametrize(("leader", "members", "role"), [
    (3, set(), "single"), (3, {5}, "leader"), (3, {5, 9}, "leader"), (5, set(), "member"),
])
def test_state_role_is_view_role(leader, members, role):
    st = CavState(vid=3, leader=leader, members=set(members))
    assert st.role == st.view().role == role == role_of(3, leader, bool(members))
    assert ClusterView(3, leader, frozenset(members)).role == role


def test_beacon_receivers_share_one_frozen_record():
    import dataclasses

    import numpy as np

    from sgcp_des.protocol.agent import neighbour_of
    from sgcp_des.protocol.messages import DensityQuantizer, StatusBeacon
    q = DensityQuantizer()
    msg = StatusBeacon(src=4, cycle=7, x_m=1.25, y_m=-3.5, vx_mps=2.0, vy_mps=0.5,
                       role="leader", cluster=4, cells=np.array([10, 12]),
                       density_code=q.encode(np.array([0.5, 3.0])), cluster_size=2,
                       members=np.array([9]))
    a, b = neighbour_of(msg, q), neighbour_of(msg, q)
    assert a is b
    assert (a.vid, a.cycle, a.role, a.cluster, a.cluster_size, a.members) == (
        4, 7, "leader", 4, 2, frozenset({9}))
    np.testing.assert_array_equal(a.xy, [1.25, -3.5])
    np.testing.assert_array_equal(a.rho, q.decode(msg.density_code))
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.cycle = 8  # type: ignore[misc]
