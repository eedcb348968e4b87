"""SGCP messages: typed, immutable, with a documented encoded size in bytes.

Every message is a frozen dataclass (keyword-only fields) whose numpy array fields are
copied and made read-only on construction (an array nobody can write any more, see
:func:`seal`, is kept as it is): one message object is delivered to many receivers and must
not be changed by any of them. ``size_bytes(enc)`` is the size on the air
at the application layer: the common header plus the payload below. The radio MAC adds its
own (PDCP/RLC/MAC) overhead when it segments the message into transport blocks.

**Common header** (``Encoding.header_bytes``, default 40 B = ProtocolConfig.header_bytes):
message type 1 B, flags 1 B, payload length 2 B, source id 4 B, destination id 4 B
(broadcast = all ones), cycle number 4 B, sequence number 4 B, generation time 8 B (us),
integrity tag 12 B (a truncated AES-GCM/HMAC tag of a pre-shared group key). Certificates and
ECDSA signatures of ETSI TS 103 097 (about 100 B more) are not assumed; raise
``header_bytes`` to model them.

**Field encodings** used in the payload sizes:

=================  ======  ===========================================================
field              bytes   encoding
=================  ======  ===========================================================
vehicle/cluster id    4    uint32 (a cluster is named by an id, e.g. its founder's)
position              8    2 x int32, 1 cm resolution (x, y in the global frame)
velocity              4    2 x int16, 0.01 m/s resolution (+-327 m/s)
role, round, count    1    uint8
cell-set header       6    anchor cell (ix, iy) 2 x int16 + cell count uint16
cell id               2    (dx, dy) 2 x int8 offset from the anchor (+-127 cells: 1.27 km
                           on 10 m cells, far beyond any requirement region)
density               1    8-bit log code (:class:`DensityQuantizer`)
float metric          4    float32 (Delta V, dPhi)
subchannel            1    uint8 index
slot                  4    uint32 slot index; window length 2 B (uint16 slots)
point                16    x, y, z, intensity as float32 (ProtocolConfig.bytes_per_point)
detected object      35    CPM perceived-object container (ETSI TS 103 324): object id,
                           measurement time offset, x/y position and x/y speed with
                           confidences, heading, length and width, classification and
                           score (ProtocolConfig.det_bytes_per_object; REFERENCES.md
                           quotes 29 B per object plus FoV containers for a mock CPM)
=================  ======  ===========================================================

**Density quantisation** (:class:`DensityQuantizer`): code 0 is rho = 0; codes 1..255 split
[rho_min, rho_max] into 255 log-uniform bins of ratio r = (rho_max / rho_min)^(1/255),
decoded at the bin's geometric centre. For rho_min <= rho <= rho_max the relative error is at
most sqrt(r) - 1 (2.3 % with the defaults 0.01 .. 1000 points/m^2); densities in
(0, rho_min) decode to rho_min sqrt(r) (absolute error below rho_min sqrt(r)); densities
above rho_max decode to the top code. Receivers use the decoded values, so the error is
part of the simulated protocol.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from ..radio.types import read_only
from .quant_kernels import codes_of, log_args

ID_BYTES = 4
POS_BYTES = 8
VEL_BYTES = 4
U8_BYTES = 1
CELLSET_HEADER_BYTES = 6
CELL_ID_BYTES = 2
DENSITY_BYTES = 1
FLOAT_BYTES = 4
SUBCH_BYTES = 1
SLOT_BYTES = 4
SLOT_LEN_BYTES = 2
SEG_BYTES = 2  # segment index / count, uint16
CELL_COUNT_BYTES = 2  # points of one cell in a segment, uint16
#: a broadcast destination in the header
BROADCAST = -1
#: roles carried in the status beacon
ROLES = ("single", "member", "leader")
#: reasons of a JoinReject
REJECT_REASONS = ("full", "not_leader", "stale", "busy")


def cellset_bytes(n_cells: int, per_cell_extra: int = 0) -> int:
    """Bytes of an encoded cell list of ``n_cells`` cells with ``per_cell_extra`` bytes of
    value per cell (1 for a quantised density)."""
    return CELLSET_HEADER_BYTES + int(n_cells) * (CELL_ID_BYTES + per_cell_extra)


# --------------------------------------------------------------------------- quantiser


@dataclass(frozen=True, slots=True)
class DensityQuantizer:
    """8-bit log quantiser of point densities (points/m^2), see the module docstring.

    Defaults: ``rho_min`` = 0.01 points/m^2 (one point in a 10 m x 10 m cell, the smallest
    non-zero density of the default grid) and ``rho_max`` = 1000 points/m^2 (above any
    fused 10 m cell: a whole 5 600-point LiDAR frame in one cell is 56 points/m^2)."""

    rho_min: float = 0.01
    rho_max: float = 1000.0

    def __post_init__(self) -> None:
        if not 0.0 < self.rho_min < self.rho_max:
            raise ValueError("DensityQuantizer: need 0 < rho_min < rho_max")

    @classmethod
    def from_config(cls, protocol) -> DensityQuantizer:
        """From ProtocolConfig.density_q_min_pts_m2 / density_q_max_pts_m2."""
        return cls(protocol.density_q_min_pts_m2, protocol.density_q_max_pts_m2)

    @property
    def ratio(self) -> float:
        """Bin ratio r = (rho_max / rho_min)^(1/255)."""
        return float((self.rho_max / self.rho_min) ** (1.0 / 255.0))

    @property
    def max_rel_error(self) -> float:
        """sqrt(r) - 1: the relative error bound inside [rho_min, rho_max]."""
        return float(np.sqrt(self.ratio) - 1.0)

    def encode(self, rho) -> np.ndarray:
        """uint8 codes of densities ``rho`` (points/m^2; negative values are an error)."""
        r = np.asarray(rho, dtype=float)
        # floor(log(max(r, min) / min) / log(ratio)) + 1 clipped to 1..255, 0 where r is 0:
        # the check and the log's argument in one compiled pass, numpy's log, then the rest
        # in another (quant_kernels: the same operations in the same order, to the bit)
        flat = np.ascontiguousarray(r).reshape(-1)
        k = np.empty(flat.size)
        # every value finite and non-negative (NaN fails), as min >= 0 and max < inf
        if not log_args(flat, float(self.rho_min), k):
            raise ValueError("DensityQuantizer.encode: densities must be finite and >= 0")
        np.log(k, out=k)
        codes = np.empty(flat.size, dtype=np.uint8)
        codes_of(flat, k, _log_ratio(self.rho_min, self.rho_max), codes)
        return codes.reshape(r.shape)

    def decode(self, code) -> np.ndarray:
        """Densities (points/m^2) of uint8 ``code``: 0 -> 0, k -> rho_min r^(k - 1/2)."""
        code = np.asarray(code)
        if code.dtype == np.uint8:
            return self._decode_table()[code]
        c = code.astype(float)
        val = self.rho_min * np.power(self.ratio, c - 0.5)
        return np.where(c > 0, val, 0.0)


    def _decode_table(self) -> np.ndarray:
        """:meth:`decode` of the 256 codes (read-only), computed once per quantiser."""
        return _decode_table(self.rho_min, self.rho_max)


@functools.lru_cache(maxsize=16)
def _log_ratio(rho_min: float, rho_max: float) -> float:
    """ln r of ``DensityQuantizer(rho_min, rho_max)`` (memoised)."""
    return float(np.log(DensityQuantizer(rho_min, rho_max).ratio))


@functools.lru_cache(maxsize=16)
def _decode_table(rho_min: float, rho_max: float) -> np.ndarray:
    """Densities of the codes 0..255 of ``DensityQuantizer(rho_min, rho_max)`` (a pure
    function of its arguments, memoised)."""
    table = DensityQuantizer(rho_min, rho_max).decode(np.arange(256, dtype=np.int64))
    table.setflags(write=False)
    return table


DEFAULT_QUANTIZER = DensityQuantizer()


def quantize_density(rho, q: DensityQuantizer = DEFAULT_QUANTIZER) -> np.ndarray:
    """uint8 codes of ``rho`` (points/m^2) with quantiser ``q``."""
    return q.encode(rho)


def dequantize_density(code, q: DensityQuantizer = DEFAULT_QUANTIZER) -> np.ndarray:
    """Decoded densities (points/m^2) of ``code`` with quantiser ``q``."""
    return q.decode(code)


# --------------------------------------------------------------------------- encoding


@dataclass(frozen=True, slots=True)
class Encoding:
    """Sizes that come from the configuration (ProtocolConfig): header, point and
    detected-object bytes."""

    header_bytes: int = 40
    bytes_per_point: int = 16
    det_bytes_per_object: int = 35

    @classmethod
    def from_config(cls, protocol) -> Encoding:
        """From a :class:`~sgcp_des.config.ProtocolConfig`."""
        return cls(protocol.header_bytes, protocol.bytes_per_point,
                   protocol.det_bytes_per_object)


DEFAULT_ENCODING = Encoding()

# dtype objects, not scalar types: ``a.dtype == _I64`` is then an identity test
_I64 = np.dtype(np.int64)
_U8 = np.dtype(np.uint8)
_F64 = np.dtype(np.float64)


def _array_field() -> Any:
    """Default of an array field: empty (``__post_init__`` gives it its dtype, read-only).
    Callers may pass any sequence; the field always holds a numpy array."""
    return field(default_factory=lambda: np.zeros(0))


def seal(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only, for arrays a sender builds once and shares between messages
    (a message keeps a sealed array, or a read-only view of one, without copying it; the
    caller promises never to make it writeable again: the radio's
    :func:`~sgcp_des.radio.types.read_only`)."""
    return read_only(a)


def _sealed(a: np.ndarray) -> bool:
    """Nobody can write ``a``: read-only, and owning its memory or a view of a read-only
    owner (:func:`seal`)."""
    if a.flags.writeable:
        return False
    base = a.base
    return base is None or (type(base) is np.ndarray and base.base is None
                            and not base.flags.writeable)


def _frozen_array(value: Any, dtype: np.dtype) -> np.ndarray:
    # a copy unless sealed: the array aliases nothing the caller can still write
    a: np.ndarray
    if type(value) is np.ndarray and value.ndim == 1 and value.dtype == dtype:
        if _sealed(value):
            return value
        a = value.copy()  # the common case (protocol arrays), without the conversion
    else:
        a = np.array(value, dtype=dtype).reshape(-1)
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Message:
    """Common header fields: source, destination (``BROADCAST`` = -1), cycle number and
    generation time (us)."""

    MSG_TYPE: ClassVar[str] = "message"
    #: array fields and their dtypes (copied read-only on construction)
    ARRAYS: ClassVar[dict[str, np.dtype]] = {}

    src: int
    dst: int = BROADCAST
    cycle: int = -1
    t_created_us: int = 0
    #: what receivers decode of the message, memoised (:meth:`_memoised`)
    _memo: dict[Any, Any] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        for name, dtype in self.ARRAYS.items():
            object.__setattr__(self, name, _frozen_array(getattr(self, name), dtype))

    def memo_hit(self, name: str, q: DensityQuantizer) -> tuple[DensityQuantizer, Any] | None:
        """The stored ``(quantiser, value)`` of :meth:`_memoised` ``name`` when it holds the
        value for ``q``, else None (for a caller that would otherwise build ``compute`` in
        vain)."""
        memo = self._memo
        hit = memo.get(name) if memo is not None else None
        if hit is not None and (hit[0] is q or hit[0] == q):
            return hit
        return None

    def _memoised(self, name: str, q: DensityQuantizer, compute: Any) -> Any:
        """``compute()`` once per ``name`` and quantiser ``q``: a message is immutable and one
        object reaches all its receivers, so what they decode of it is computed once
        (read-only results)."""
        hit = self.memo_hit(name, q)
        if hit is not None:
            return hit[1]
        memo = self._memo
        if memo is None:
            memo = {}
            object.__setattr__(self, "_memo", memo)
        out = compute()
        memo[name] = (q, out)
        return out

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        """Payload bytes (after the common header)."""
        raise TypeError(f"{type(self).__name__} has no payload encoding")

    def size_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        """Encoded size on the air at the application layer: header + payload, bytes."""
        return int(enc.header_bytes) + int(self.payload_bytes(enc))

    @property
    def msg_type(self) -> str:
        """Type name (one of :data:`MSG_TYPES`)."""
        return self.MSG_TYPE

    def field_dict(self) -> dict:
        """Fields as a dict (arrays included), for traces and debugging."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if not f.name.startswith("_")}


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StatusBeacon(Message):
    """Periodic status beacon (SB-SPS, 100 ms).

    Payload: position 8 + velocity 4 + role 1 + cluster id 4, then the quantised densities
    of the sender's sensing cells (``cells`` global ids, ``density_code`` uint8: cell-set
    header 6 + 3 B per cell). Leaders add the cluster size (1 B), the fused densities of the
    cluster (``fused_cells``, ``fused_code``: 6 + 3 B per cell) and the member list
    (``members``, 4 B each: members check their membership against it every cycle, so a
    lost ClusterUpdate cannot leave a cluster inconsistent for more than one cycle)."""

    MSG_TYPE: ClassVar[str] = "beacon"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"cells": _I64, "density_code": _U8,
                                         "fused_cells": _I64, "fused_code": _U8,
                                         "members": _I64}

    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    role: str = "single"
    cluster: int = -1
    cells: np.ndarray = _array_field()
    density_code: np.ndarray = _array_field()
    cluster_size: int = 1
    fused_cells: np.ndarray = _array_field()
    fused_code: np.ndarray = _array_field()
    members: np.ndarray = _array_field()

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        if self.role not in ROLES:
            raise ValueError(f"StatusBeacon.role must be one of {ROLES}, got {self.role!r}")
        if self.cells.size != self.density_code.size:
            raise ValueError("StatusBeacon: cells and density_code differ in length")
        if self.fused_cells.size != self.fused_code.size:
            raise ValueError("StatusBeacon: fused_cells and fused_code differ in length")

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        n = POS_BYTES + VEL_BYTES + U8_BYTES + ID_BYTES + cellset_bytes(self.cells.size,
                                                                       DENSITY_BYTES)
        if self.role == "leader":
            n += (U8_BYTES + cellset_bytes(self.fused_cells.size, DENSITY_BYTES)
                  + ID_BYTES * self.members.size)
        return n

    def densities(self, q: DensityQuantizer = DEFAULT_QUANTIZER) -> np.ndarray:
        """Decoded rho of ``cells`` (points/m^2)."""
        return q.decode(self.density_code)

    def fused_densities(self, q: DensityQuantizer = DEFAULT_QUANTIZER) -> np.ndarray:
        """Decoded rho_hat of ``fused_cells`` (points/m^2)."""
        return q.decode(self.fused_code)

    def received(self, q: DensityQuantizer = DEFAULT_QUANTIZER) -> BeaconContent:
        """What a receiver reads of this beacon (read-only arrays; decoded once for all the
        receivers of the broadcast)."""
        out: BeaconContent = self._memoised("received", q, lambda: BeaconContent(
            _frozen_array([self.x_m, self.y_m], _F64),
            _frozen_array([self.vx_mps, self.vy_mps], _F64),
            seal(self.densities(q)), frozenset(self.members.tolist())))
        return out


@dataclass(frozen=True, slots=True)
class BeaconContent:
    """A status beacon as its receivers read it: position (2,) m, velocity (2,) m/s, the
    decoded densities of its ``cells`` (points/m^2) and the member set."""

    xy: np.ndarray
    v: np.ndarray
    rho: np.ndarray
    members: frozenset[int]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class JoinRequest(Message):
    """v_i asks the leader (``dst``) of coalition ``cluster`` to admit it (Alg. 1 move).

    Payload: target cluster 4 + old cluster 4 + Delta V_i float32 4 + dPhi float32 4 (the
    leader orders concurrent requests by them)."""

    MSG_TYPE: ClassVar[str] = "join_request"

    cluster: int
    old_cluster: int
    delta_v: float
    delta_phi: float

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return 2 * ID_BYTES + 2 * FLOAT_BYTES


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class JoinAccept(Message):
    """The leader admits the requester and tells it the result of the re-election: the
    cluster's (new) ``leader`` and its ``members`` (without the leader), so that a requester
    elected leader takes over even if the ClusterUpdate is lost. Payload: cluster 4 + epoch 4
    + leader 4 + member count 1 + 4 B per member."""

    MSG_TYPE: ClassVar[str] = "join_accept"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"members": _I64}

    cluster: int
    epoch: int
    leader: int = -1
    members: np.ndarray = _array_field()

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return 3 * ID_BYTES + U8_BYTES + ID_BYTES * self.members.size


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class JoinReject(Message):
    """The leader refuses (``reason`` in :data:`REJECT_REASONS`). Payload: cluster 4 +
    reason 1."""

    MSG_TYPE: ClassVar[str] = "join_reject"

    cluster: int
    reason: str = "full"

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        if self.reason not in REJECT_REASONS:
            raise ValueError(f"JoinReject.reason must be one of {REJECT_REASONS}")

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return ID_BYTES + U8_BYTES


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Leave(Message):
    """v_i tells its old leader it leaves. Payload: old cluster 4 + new cluster 4."""

    MSG_TYPE: ClassVar[str] = "leave"

    cluster: int
    new_cluster: int = -1

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return 2 * ID_BYTES


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ClusterUpdate(Message):
    """Membership announcement after (re-)election. Payload: cluster 4 + leader 4 + epoch 4
    + member count 1 + 4 B per member."""

    MSG_TYPE: ClassVar[str] = "cluster_update"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"members": _I64}

    cluster: int
    leader: int
    epoch: int
    members: np.ndarray = _array_field()

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return 3 * ID_BYTES + U8_BYTES + ID_BYTES * self.members.size


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class DensityClaim(Message):
    """A leader's PDPG announcement for ``round`` (Alg. 2): its fused rho_hat over the
    cluster requirement region, non-zero cells only (``cells``, ``density_code``; the others
    are 0 by definition), and the subchannels it claims. Payload: cluster 4 + round 1 +
    subchannel count 1 + 1 B per subchannel + cell set 6 + 3 B per cell."""

    MSG_TYPE: ClassVar[str] = "density_claim"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"cells": _I64, "density_code": _U8,
                                         "subchannels": _I64}

    cluster: int
    round: int
    cells: np.ndarray = _array_field()
    density_code: np.ndarray = _array_field()
    subchannels: np.ndarray = _array_field()

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        if self.cells.size != self.density_code.size:
            raise ValueError("DensityClaim: cells and density_code differ in length")

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return (ID_BYTES + 2 * U8_BYTES + SUBCH_BYTES * self.subchannels.size
                + cellset_bytes(self.cells.size, DENSITY_BYTES))

    def densities(self, q: DensityQuantizer = DEFAULT_QUANTIZER) -> np.ndarray:
        """Decoded rho_hat of ``cells`` (points/m^2; read-only, decoded once for all the
        leaders that receive the claim)."""
        out: np.ndarray = self._memoised("densities", q,
                                         lambda: seal(q.decode(self.density_code)))
        return out


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Grant(Message):
    """Leader -> member (``dst``): upload ``cells`` (in priority order) on ``subchannels``
    (contiguous, one TB over all of them per slot) in the slot window [slot_start,
    slot_start + n_slots) at MCS ``mcs`` (the leader's link adaptation for the member's
    uplink). Payload: cluster 4 + subchannel count 1 + 1 B each + slot 4 + window 2 + MCS 1
    + cell set 6 + 2 B per cell."""

    MSG_TYPE: ClassVar[str] = "grant"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"cells": _I64, "subchannels": _I64}

    cluster: int
    slot_start: int
    n_slots: int
    subchannels: np.ndarray = _array_field()
    cells: np.ndarray = _array_field()
    mcs: int = 0

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return (ID_BYTES + U8_BYTES + SUBCH_BYTES * self.subchannels.size + SLOT_BYTES
                + SLOT_LEN_BYTES + U8_BYTES + cellset_bytes(self.cells.size))


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PointCloudSegment(Message):
    """Member -> leader upload: the points of ``cells`` (``points_per_cell`` each), segment
    ``seg`` of ``n_seg``. Payload: cluster 4 + seg 2 + n_seg 2 + cell set 6 + (2 B id + 2 B
    count) per cell + bytes_per_point (16) per point."""

    MSG_TYPE: ClassVar[str] = "point_cloud"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"cells": _I64, "points_per_cell": _I64}

    cluster: int
    cells: np.ndarray = _array_field()
    points_per_cell: np.ndarray = _array_field()
    seg: int = 0
    n_seg: int = 1
    #: encoded point bytes (perception.payload); -1: bytes_per_point x points
    point_bytes: int = -1

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        if self.cells.size != self.points_per_cell.size:
            raise ValueError("PointCloudSegment: cells and points_per_cell differ in length")

    @classmethod
    def of_sealed(cls, src: int, dst: int, cycle: int, t_created_us: int, cluster: int,
                  cells: np.ndarray, points_per_cell: np.ndarray, seg: int, n_seg: int,
                  point_bytes: int) -> PointCloudSegment:
        """The segment of these fields whose two arrays are already sealed int64 arrays of
        the same length (:func:`seal`, or read-only views of one): the sender of an upload
        makes tens of segments sharing two arrays, so the checks of the constructor are
        done once for all of them by the caller."""
        out = object.__new__(cls)
        # one call per slot, unrolled (half the cost of a loop over a tuple of values)
        s_src, s_dst, s_cycle, s_t, s_memo, s_cl, s_cells, s_ppc, s_seg, s_n, s_pb = (
            _SEGMENT_SETTERS)
        s_src(out, src)
        s_dst(out, dst)
        s_cycle(out, cycle)
        s_t(out, t_created_us)
        s_memo(out, None)
        s_cl(out, cluster)
        s_cells(out, cells)
        s_ppc(out, points_per_cell)
        s_seg(out, seg)
        s_n(out, n_seg)
        s_pb(out, point_bytes)
        return out

    @property
    def n_points(self) -> int:
        """Points carried."""
        return int(self.points_per_cell.sum())

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        pts = enc.bytes_per_point * self.n_points if self.point_bytes < 0 else self.point_bytes
        return self.payload_bytes_of(self.cells.size, pts)

    @staticmethod
    def payload_bytes_of(n_cells: int, point_bytes: int) -> int:
        """Payload bytes of a segment of ``n_cells`` cells carrying ``point_bytes`` bytes of
        points (:meth:`payload_bytes` without a message, for a sender sizing its packets)."""
        return ID_BYTES + 2 * SEG_BYTES + cellset_bytes(n_cells, CELL_COUNT_BYTES) + point_bytes


def _slot_setters(cls: type, *names: str) -> tuple[Any, ...]:
    """The slot setters of the fields ``names`` of message class ``cls``, in that order, for
    a classmethod that builds a message without its constructor (a frozen class's fields
    are set through their slot descriptors, as its __init__ does through
    ``object.__setattr__``); ``names`` must be all of its fields, so that none is left unset."""
    if sorted(names) != sorted(f.name for f in fields(cls)):
        raise TypeError(f"{cls.__name__}: its fields are not {names}")
    return tuple(getattr(cls, name).__set__ for name in names)


#: the slot setters of every PointCloudSegment field, in :meth:`PointCloudSegment.of_sealed`
#: order
_SEGMENT_SETTERS = _slot_setters(
    PointCloudSegment, "src", "dst", "cycle", "t_created_us", "_memo", "cluster", "cells",
    "points_per_cell", "seg", "n_seg", "point_bytes")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Detections(Message):
    """CPM-like detection broadcast (late fusion): boxes x, y (m), yaw (rad), length, width
    (m), score. Payload: object count 2 + det_bytes_per_object (35) per object."""

    MSG_TYPE: ClassVar[str] = "detections"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"x": _F64, "y": _F64, "yaw": _F64, "length": _F64,
                                         "width": _F64, "score": _F64}

    x: np.ndarray = _array_field()
    y: np.ndarray = _array_field()
    yaw: np.ndarray = _array_field()
    length: np.ndarray = _array_field()
    width: np.ndarray = _array_field()
    score: np.ndarray = _array_field()

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        n = self.x.size
        if any(getattr(self, k).size != n for k in ("y", "yaw", "length", "width", "score")):
            raise ValueError("Detections: box arrays differ in length")

    @classmethod
    def of_boxes(cls, src: int, dst: int, cycle: int, t_created_us: int, x: np.ndarray,
                 y: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray,
                 score: np.ndarray) -> Detections:
        """The message the constructor builds from these boxes (1-D arrays of one length;
        the same fields and array values), with the six arrays copied at once: they are
        the rows of one sealed (6, n) float64 copy (a broadcast per CAV and cycle; six
        copies and checks cost several times more)."""
        rows = np.array([x, y, yaw, length, width, score], dtype=_F64)
        if rows.ndim != 2:
            raise ValueError("Detections: box arrays differ in length")
        seal(rows)
        out = object.__new__(cls)
        # one call per slot, unrolled, as in PointCloudSegment.of_sealed
        s_src, s_dst, s_cycle, s_t, s_memo, s_x, s_y, s_yaw, s_len, s_w, s_score = (
            _DETECTION_SETTERS)
        s_src(out, src)
        s_dst(out, dst)
        s_cycle(out, cycle)
        s_t(out, t_created_us)
        s_memo(out, None)
        s_x(out, rows[0])
        s_y(out, rows[1])
        s_yaw(out, rows[2])
        s_len(out, rows[3])
        s_w(out, rows[4])
        s_score(out, rows[5])
        return out

    @property
    def n_objects(self) -> int:
        """Objects carried."""
        return int(self.x.size)

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return SEG_BYTES + enc.det_bytes_per_object * self.n_objects


#: the slot setters of every Detections field, in :meth:`Detections.of_boxes` order
_DETECTION_SETTERS = _slot_setters(
    Detections, "src", "dst", "cycle", "t_created_us", "_memo", "x", "y", "yaw", "length",
    "width", "score")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class BlindSpotRequest(Message):
    """FullPerception: CAV -> RSU (unicast over PC5) once per cycle: position, velocity, the
    quantised densities of its sensing cells and the cells of its requirement region it sees
    below rho_th (its blind spots). Payload: position 8 + velocity 4 + cell set with a
    density per cell (6 + 3 B per cell) + blind-cell set (6 + 2 B per cell)."""

    MSG_TYPE: ClassVar[str] = "blind_spot_request"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"cells": _I64, "density_code": _U8,
                                         "blind_cells": _I64}

    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    cells: np.ndarray = _array_field()
    density_code: np.ndarray = _array_field()
    blind_cells: np.ndarray = _array_field()

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        if self.cells.size != self.density_code.size:
            raise ValueError("BlindSpotRequest: cells and density_code differ in length")

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return (POS_BYTES + VEL_BYTES + cellset_bytes(self.cells.size, DENSITY_BYTES)
                + cellset_bytes(self.blind_cells.size))


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class UploadAssignment(Message):
    """FullPerception: RSU -> provider (unicast): upload ``cells`` to ``receiver`` on
    ``subchannel`` in the slot window [slot_start, slot_start + n_slots) at MCS ``mcs``.
    Payload: receiver 4 + subchannel 1 + slot 4 + window 2 + MCS 1 + cell set 6 + 2 B per
    cell."""

    MSG_TYPE: ClassVar[str] = "upload_assignment"
    ARRAYS: ClassVar[dict[str, np.dtype]] = {"cells": _I64}

    receiver: int
    subchannel: int
    slot_start: int
    n_slots: int
    cells: np.ndarray = _array_field()
    mcs: int = 0

    def payload_bytes(self, enc: Encoding = DEFAULT_ENCODING) -> int:
        return (ID_BYTES + SUBCH_BYTES + SLOT_BYTES + SLOT_LEN_BYTES + U8_BYTES
                + cellset_bytes(self.cells.size))


MESSAGE_CLASSES: tuple[type[Message], ...] = (StatusBeacon, JoinRequest, JoinAccept, JoinReject,
                                              Leave, ClusterUpdate, DensityClaim, Grant,
                                              PointCloudSegment, Detections,
                                              BlindSpotRequest, UploadAssignment)
#: message type names, as in the ``msg_type`` column of the traces
MSG_TYPES: tuple[str, ...] = tuple(c.MSG_TYPE for c in MESSAGE_CLASSES)
