"""Message sizes at hand-computed points and the density quantiser's error bound."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgcp_des.config import ProtocolConfig
from sgcp_des.protocol import messages as msg

Q = msg.DEFAULT_QUANTIZER


def beacon(n_cells=81, role="single", n_fused=0):
    return msg.StatusBeacon(src=7, cycle=3, t_created_us=100, x_m=1.0, y_m=2.0, vx_mps=3.0,
                            vy_mps=0.0, role=role, cluster=7, cells=np.arange(n_cells),
                            density_code=np.full(n_cells, 9), cluster_size=4,
                            fused_cells=np.arange(n_fused), fused_code=np.full(n_fused, 3))


def test_sizes_hand_computed():
    # header 40 + pos 8 + vel 4 + role 1 + cluster 4 + cell set (6 + 81 x (2 + 1))
    assert beacon().size_bytes() == 40 + 17 + 6 + 243 == 306
    # a leader adds size 1 + fused cell set 6 + 150 x 3
    assert beacon(role="leader", n_fused=150).size_bytes() == 306 + 1 + 6 + 450
    # fused densities are ignored in the size of a non-leader (it does not send them)
    assert beacon(role="member", n_fused=10).size_bytes() == 306
    jr = msg.JoinRequest(src=1, dst=2, cluster=2, old_cluster=1, delta_v=0.5, delta_phi=0.1)
    assert jr.size_bytes() == 40 + 16
    # cluster 4 + epoch 4 + leader 4 + count 1 + 4 B per member
    assert msg.JoinAccept(src=2, dst=1, cluster=2, epoch=5, leader=1,
                          members=[2, 7]).size_bytes() == 40 + 13 + 8
    assert msg.JoinReject(src=2, dst=1, cluster=2, reason="full").size_bytes() == 45
    assert msg.Leave(src=1, dst=3, cluster=3, new_cluster=2).size_bytes() == 48
    cu = msg.ClusterUpdate(src=2, cluster=2, leader=2, epoch=6, members=[1, 2, 5])
    assert cu.size_bytes() == 40 + 12 + 1 + 12
    dc = msg.DensityClaim(src=2, cluster=2, round=1, cells=np.arange(200),
                          density_code=np.ones(200), subchannels=[3, 4])
    assert dc.size_bytes() == 40 + 4 + 1 + 1 + 2 + 6 + 600
    gr = msg.Grant(src=2, dst=1, cluster=2, slot_start=80, n_slots=60, subchannels=[3],
                   cells=np.arange(30))
    assert gr.size_bytes() == 40 + 4 + 1 + 1 + 4 + 2 + 1 + 6 + 60  # ... + MCS 1
    pc = msg.PointCloudSegment(src=1, dst=2, cluster=2, cells=[5, 6, 7],
                               points_per_cell=[10, 20, 5], seg=0, n_seg=1)
    assert pc.n_points == 35
    assert pc.size_bytes() == 40 + 4 + 4 + (6 + 3 * 4) + 35 * 16
    det = msg.Detections(src=1, x=[0, 1, 2], y=[0, 0, 0], yaw=[0, 0, 0], length=[4.5] * 3,
                         width=[1.8] * 3, score=[0.9, 0.8, 0.7])
    assert det.size_bytes() == 40 + 2 + 3 * 35
    enc = msg.Encoding(header_bytes=100, bytes_per_point=12, det_bytes_per_object=29)
    assert det.size_bytes(enc) == 100 + 2 + 87
    assert pc.size_bytes(enc) == 100 + 8 + 18 + 35 * 12


def test_encoding_and_quantizer_from_config():
    cfg = ProtocolConfig()
    enc = msg.Encoding.from_config(cfg)
    assert (enc.header_bytes, enc.bytes_per_point, enc.det_bytes_per_object) == (
        cfg.header_bytes, cfg.bytes_per_point, cfg.det_bytes_per_object)
    q = msg.DensityQuantizer.from_config(cfg)
    assert q == Q
    with pytest.raises(ValueError):
        msg.DensityQuantizer(1.0, 0.5)


def test_messages_immutable_and_validated():
    b = beacon()
    assert not b.cells.flags.writeable
    with pytest.raises(ValueError):
        b.cells[0] = 5
    with pytest.raises(AttributeError):
        b.x_m = 3.0  # frozen
    src = np.arange(4)
    dc = msg.DensityClaim(src=1, cluster=1, round=0, cells=src, density_code=np.ones(4))
    src[0] = 99
    assert dc.cells[0] == 0  # copied on construction
    with pytest.raises(ValueError):
        msg.StatusBeacon(src=1, x_m=0, y_m=0, vx_mps=0, vy_mps=0, role="boss")
    with pytest.raises(ValueError):
        msg.StatusBeacon(src=1, x_m=0, y_m=0, vx_mps=0, vy_mps=0, cells=[1, 2],
                         density_code=[1])
    with pytest.raises(ValueError):
        msg.JoinReject(src=1, cluster=1, reason="because")
    with pytest.raises(ValueError):
        msg.Detections(src=1, x=[1.0], y=[])
    assert b.dst == msg.BROADCAST and b.msg_type == "beacon"


def test_msg_types():
    # ten SGCP messages + the two FullPerception messages (blind-spot request, assignment)
    assert len(set(msg.MSG_TYPES)) == len(msg.MSG_TYPES) == 12
    assert msg.MSG_TYPES == tuple(c.MSG_TYPE for c in msg.MESSAGE_CLASSES)


# ------------------------------------------------------------------ quantiser


def test_quantizer_resolution():
    r = (Q.rho_max / Q.rho_min) ** (1 / 255)
    assert Q.ratio == pytest.approx(r)
    assert Q.max_rel_error == pytest.approx(math.sqrt(r) - 1) and Q.max_rel_error < 0.023
    codes = np.arange(256, dtype=np.uint8)
    np.testing.assert_array_equal(Q.encode(Q.decode(codes)), codes)  # decode is a fixed point
    assert Q.encode(0.0) == 0 and Q.decode(0) == 0.0
    assert Q.encode(Q.rho_min) == 1 and Q.encode(1e9) == 255


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=0.01, max_value=1000.0))
def test_quantizer_relative_error_bound(rho):
    dec = float(Q.decode(Q.encode(rho)))
    assert abs(dec - rho) / rho <= Q.max_rel_error * (1 + 1e-9)


@settings(max_examples=100, deadline=None)
@given(st.floats(min_value=1e-12, max_value=0.01, exclude_max=True))
def test_quantizer_below_floor(rho):
    dec = float(Q.decode(Q.encode(rho)))
    assert dec == pytest.approx(Q.rho_min * math.sqrt(Q.ratio))
    assert abs(dec - rho) < Q.rho_min * math.sqrt(Q.ratio)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(min_value=0.0, max_value=5000.0), min_size=2, max_size=50))
def test_quantizer_monotone(values):
    v = np.sort(np.array(values))
    c = Q.encode(v)
    assert np.all(np.diff(c.astype(int)) >= 0)
    assert c.dtype == np.uint8
    with pytest.raises(ValueError):
        Q.encode([-1.0])


def test_leader_beacon_carries_its_member_list():
    b = msg.StatusBeacon(src=7, x_m=0.0, y_m=0.0, vx_mps=0.0, vy_mps=0.0, role="leader",
                         cluster=7, cluster_size=4, members=[1, 2, 3])
    # header 40 + 17 + empty cell sets (6 + 6) + size 1 + 3 members x 4 B
    assert b.size_bytes() == 40 + 17 + 6 + 1 + 6 + 12
    assert list(b.members) == [1, 2, 3]


def test_fullperception_message_sizes():
    r = msg.BlindSpotRequest(src=1, dst=9, x_m=0.0, y_m=0.0, vx_mps=0.0, vy_mps=0.0,
                             cells=np.arange(10), density_code=np.ones(10),
                             blind_cells=np.arange(30))
    # header 40 + pos 8 + vel 4 + (6 + 10 x 3) + (6 + 30 x 2)
    assert r.size_bytes() == 40 + 12 + 36 + 66
    a = msg.UploadAssignment(src=9, dst=1, receiver=2, subchannel=3, slot_start=100,
                             n_slots=60, cells=np.arange(5))
    # header 40 + receiver 4 + subchannel 1 + slot 4 + window 2 + MCS 1 + (6 + 5 x 2)
    assert a.size_bytes() == 40 + 12 + 16


def test_arrays_are_copied_unless_nobody_can_write_them():
    """A message copies every array its sender could still change (writeable, or a read-only
    view of a writeable one) and keeps sealed arrays (and read-only views of them) as
    they are; its arrays are read-only either way."""
    cells = np.arange(6, dtype=np.int64)
    a = msg.Grant(src=1, dst=2, cycle=0, cluster=1, slot_start=0, n_slots=4, cells=cells)
    cells[0] = 99
    assert a.cells[0] == 0 and not a.cells.flags.writeable
    view = cells[1:4]
    view.setflags(write=False)  # read-only, but its base is not: still copied
    b = msg.Grant(src=1, dst=2, cycle=0, cluster=1, slot_start=0, n_slots=4, cells=view)
    cells[1] = 77
    assert b.cells.tolist() == [1, 2, 3]
    sealed = msg.seal(np.arange(10, dtype=np.int64))
    c = msg.Grant(src=1, dst=2, cycle=0, cluster=1, slot_start=0, n_slots=4,
                  cells=sealed[2:5], subchannels=sealed)
    assert c.subchannels is sealed and np.shares_memory(c.cells, sealed)
    assert c.cells.tolist() == [2, 3, 4] and not c.cells.flags.writeable
    with pytest.raises(ValueError):
        c.cells[0] = 5


def test_beacon_content_is_decoded_once_for_all_receivers():
    """Every receiver of a beacon reads the same decoded content (one decode per message),
    equal to decoding it itself, and cannot change it."""
    q = msg.DensityQuantizer()
    rho = np.array([0.5, 2.0, 30.0])
    b = msg.StatusBeacon(src=3, x_m=1.5, y_m=-2.0, vx_mps=10.0, vy_mps=0.5,
                         cells=np.array([4, 7, 9]), density_code=q.encode(rho),
                         role="leader", members=np.array([5, 6]))
    got = b.received(q)
    assert b.received(q) is got
    assert got.xy.tolist() == [1.5, -2.0] and got.v.tolist() == [10.0, 0.5]
    assert np.array_equal(got.rho, q.decode(q.encode(rho))) and got.members == {5, 6}
    assert not (got.rho.flags.writeable or got.xy.flags.writeable)
    assert "_memo" not in b.field_dict()


def test_segment_of_sealed_equals_the_constructor():
    """:meth:`PointCloudSegment.of_sealed` (slots set one by one) builds the message the
    constructor builds from the same sealed arrays: every field (each a different value, so
    two setters swapped fail), the memo unset, no copy; and its size (hand-computed)."""
    cells = msg.seal(np.arange(10, 20, dtype=np.int64))
    ppc = msg.seal(np.arange(1, 11, dtype=np.int64))
    args = dict(src=3, dst=8, cycle=12, t_created_us=1_200_000, cluster=5,
                cells=cells[2:6], points_per_cell=ppc[2:6], seg=1, n_seg=4,
                point_bytes=321)
    got = msg.PointCloudSegment.of_sealed(**args)
    ref = msg.PointCloudSegment(**args)
    for f in fields(msg.PointCloudSegment):
        a, b = getattr(got, f.name), getattr(ref, f.name)
        if isinstance(b, np.ndarray):
            assert a is args[f.name] and a.tobytes() == b.tobytes() and not a.flags.writeable
        else:
            assert a == b and type(a) is type(b), f.name
    assert got._memo is None and type(got) is msg.PointCloudSegment
    enc = msg.Encoding(header_bytes=40)
    # header + id + two segment fields + the cell set (6 + 4 x (2 + 2)) + the points
    assert got.size_bytes(enc) == ref.size_bytes(enc) == 40 + 4 + 2 * 2 + (6 + 4 * (2 + 2)) + 321


def test_segment_payload_bytes_of_is_the_messages_payload_bytes():
    """:meth:`PointCloudSegment.payload_bytes_of` (what the sender sizes its packets with)
    against hand-computed sizes and the message's own :meth:`payload_bytes`."""
    f = msg.PointCloudSegment.payload_bytes_of
    # id 4 + seg 2 + n_seg 2 + cell set (6 + 4 per cell) + the points' bytes
    assert f(0, 0) == 4 + 4 + 6
    assert f(3, 560) == 4 + 4 + (6 + 3 * 4) + 560
    assert f(7, 1) == 4 + 4 + 6 + 28 + 1
    for n, pb in [(1, 16), (4, 321), (40, 9000), (0, 5)]:
        m = msg.PointCloudSegment(src=1, dst=2, cluster=2, cells=np.arange(n),
                                  points_per_cell=np.ones(n), point_bytes=pb)
        assert m.payload_bytes() == f(n, pb)
        assert m.size_bytes() == 40 + f(n, pb)


@pytest.mark.parametrize("n", [0, 1, 17])
def test_detections_of_boxes_equals_the_constructor(n):
    """:meth:`Detections.of_boxes` (one sealed copy of the six columns) builds the message
    the constructor builds: every field (each column different, so two rows swapped fail),
    float64 read-only arrays that alias nothing the caller can write, the memo unset, the
    size; unequal lengths are refused."""
    rng = np.random.default_rng(n)
    cols = [rng.normal(size=n) for _ in range(6)]
    cols[5] = cols[5].astype(np.float32)  # converted to float64 as the constructor does
    names = ("x", "y", "yaw", "length", "width", "score")
    got = msg.Detections.of_boxes(4, msg.BROADCAST, 9, 700_000, *cols)
    ref = msg.Detections(src=4, dst=msg.BROADCAST, cycle=9, t_created_us=700_000,
                         **dict(zip(names, cols, strict=True)))
    for f in fields(msg.Detections):
        a, b = getattr(got, f.name), getattr(ref, f.name)
        if isinstance(b, np.ndarray):
            assert a.dtype == b.dtype == np.float64 and a.shape == b.shape == (n,)
            assert a.tobytes() == b.tobytes() and not a.flags.writeable
            assert msg._sealed(a)
        else:
            assert a == b and type(a) is type(b), f.name
    assert got._memo is None and type(got) is msg.Detections
    assert got.size_bytes() == ref.size_bytes() == 40 + 2 + 35 * n
    cols[0][...] = 99.0  # the caller's arrays are not aliased
    assert n == 0 or got.x[0] != 99.0
    with pytest.raises(ValueError):
        msg.Detections.of_boxes(4, msg.BROADCAST, 9, 0, *cols[:5], np.zeros(n + 1))


def test_slot_setters_need_every_field_once():
    """The setters of a message built without its constructor cover each field once (a
    field added later and not set would be left unset)."""
    names = [f.name for f in fields(msg.Detections)]
    assert len(msg._slot_setters(msg.Detections, *names)) == len(names)
    for bad in (names[:-1], names + names[:1], names[:-1] + ["nope"]):
        with pytest.raises(TypeError):
            msg._slot_setters(msg.Detections, *bad)
