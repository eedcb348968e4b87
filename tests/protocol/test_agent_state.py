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
