"""Point-cloud payloads: what an upload really carries on the air, and what the receiver fuses.

A member's upload is the list of its points (global x, y, z in m) with an intensity per point,
encoded by ``perception.payload_encoding``:

* ``raw``: float32 x, y, z, intensity, 16 B per point (CARLA's and OPV2V's point format).
* ``int16``: fixed point at ``payload_precision_m`` (1 cm): a 12 B float32 origin per segment,
  then int16 offsets x, y, z (6 B) and a uint8 intensity (1 B) per point, 7 B per point; int16
  at 1 cm spans +-327 m around the origin, enough for any 50 m sensor's points.
* ``draco``: Google Draco point-cloud compression (``DracoPy``): positions quantized on a
  cube of the segment's extent with ``ceil(log2(extent / precision))`` bits per axis (step
  <= ``payload_precision_m``), intensity as a uint8 generic attribute, point order preserved,
  compression level 1 (higher levels were not smaller on LiDAR scans here, and slower).

Intensity is CARLA's LiDAR model, ``I = exp(-a d)`` with ``a = 0.004`` per m (CARLA's
``atmosphere_attenuation_rate``) and ``d`` the distance to the sensor, quantized to 8 bits by
the fixed-point codecs.

The bytes on the air are ``len(encode(...))`` of the actual points; the receiver decodes them
and fuses the decoded positions (quantization error included). What each point hit, its cell
and sensor origin travel beside the bytes: they are the simulator's ground truth and
bookkeeping, not transmitted data.

Optional ground removal before upload (``perception.ground_removal``): a plane
``z = a x + b y + c`` is fitted by least squares to the lowest returns (the points within
``GROUND_SEED_M`` of the 5th-percentile height), refitted once to those within
``payload_ground_threshold_m`` of the first fit, and every point within
``payload_ground_threshold_m`` above the plane is dropped (the usual height-over-ground-plane
filter of LiDAR pipelines). Vehicle returns below the threshold go with it.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from numba import njit

from ..config import PerceptionConfig
from .lidar import PointCloud

#: encodings of ``perception.payload_encoding``
ENCODINGS = ("raw", "int16", "draco")
#: CARLA's LiDAR atmosphere attenuation rate, 1/m
ATTENUATION_PER_M = 0.004
#: ground seed band above the 5th-percentile height, m
GROUND_SEED_M = 0.5
#: bytes per point of the fixed formats
RAW_BYTES_PER_POINT = 16
INT16_BYTES_PER_POINT = 7
INT16_HEADER_BYTES = 12


def intensity(points: np.ndarray, src_xy: np.ndarray | None, height_m: float) -> np.ndarray:
    """CARLA's intensity ``exp(-a d)`` (n,) in (0, 1]; ``d`` the 3-D distance from the sensor
    at ``(src_xy, height_m)`` (1 where the sensor is unknown)."""
    p = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    if src_xy is None:
        return np.ones(len(p))
    return _intensity(p, np.ascontiguousarray(src_xy, dtype=float), float(height_m),
                      ATTENUATION_PER_M)


@njit(cache=True, inline="always")
def _carla_intensity(dx, dy, dz, a):
    """CARLA's ``exp(-a d)`` of the offset ``(dx, dy, dz)`` m from the sensor (same
    arithmetic as the array form ``exp(-a sqrt(dx^2 + dy^2 + dz^2))``, 1 where the distance
    is not finite)."""
    d = np.sqrt(dx * dx + dy * dy + dz * dz)
    return np.exp(-a * d) if np.isfinite(d) else 1.0


@njit(cache=True)
def _intensity(p, src_xy, height_m, a):
    """:func:`intensity` in one pass over the points."""
    out = np.empty(p.shape[0])
    for k in range(p.shape[0]):
        out[k] = _carla_intensity(p[k, 0] - src_xy[k, 0], p[k, 1] - src_xy[k, 1],
                                  p[k, 2] - height_m, a)
    return out


def raw_records(points: np.ndarray, src_xy: np.ndarray | None,
                height_m: float) -> np.ndarray:
    """The ``raw`` records (n, 4) float32 of ``points`` (n, 3) m: x, y, z and the
    :func:`intensity` of each point clipped to [0, 1], in one pass (the values of
    :func:`encode` ``raw`` of the points and their intensity, to the bit)."""
    p = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    if src_xy is None:
        return _raw_records(p, np.zeros((0, 2)), False, float(height_m), ATTENUATION_PER_M)
    return _raw_records(p, np.ascontiguousarray(src_xy, dtype=float), True, float(height_m),
                        ATTENUATION_PER_M)


@njit(cache=True)
def _raw_records(p, src_xy, has_src, height_m, a):
    """:func:`raw_records`: float64 to float32 as numpy casts (round to nearest), the
    intensity 1 where the sensor is unknown, clipped as ``np.clip`` (NaN kept)."""
    out = np.empty((p.shape[0], 4), dtype=np.float32)
    for k in range(p.shape[0]):
        x, y, z = p[k, 0], p[k, 1], p[k, 2]
        i = (_carla_intensity(x - src_xy[k, 0], y - src_xy[k, 1], z - height_m, a)
             if has_src else 1.0)
        if i < 0.0:
            i = 0.0
        elif i > 1.0:
            i = 1.0
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = z
        out[k, 3] = i
    return out


def encode(points: np.ndarray, inten: np.ndarray, encoding: str,
           precision_m: float = 0.01) -> bytes:
    """The encoded bytes of ``points`` (n, 3) m and ``inten`` (n,) in [0, 1]."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    i = np.clip(np.asarray(inten, dtype=np.float64), 0.0, 1.0)
    if encoding == "raw":
        flat = np.empty((len(p), 4), dtype="<f4")
        flat[:, :3] = p
        flat[:, 3] = i
        return flat.tobytes()
    i8 = np.round(i * 255.0).astype(np.uint8)
    if encoding == "int16":
        origin = p.min(axis=0) if len(p) else np.zeros(3)
        q = np.round((p - origin) / precision_m) - 32768.0
        if len(q) and (q.max() > 32767 or q.min() < -32768):
            raise ValueError("int16 payload: points span more than 655 m")
        rec = np.zeros(len(p), dtype=[("q", "<i2", 3), ("i", "u1")])
        rec["q"] = q.astype(np.int16)
        rec["i"] = i8
        return struct.pack("<3f", *origin) + rec.tobytes()
    if encoding == "draco":
        import DracoPy

        if len(p) == 0:
            return b""
        lo = p.min(axis=0)
        extent = max(float((p.max(axis=0) - lo).max()), precision_m)
        bits = int(min(30, max(1, np.ceil(np.log2(extent / precision_m)))))
        return bytes(DracoPy.encode(p.astype(np.float32), quantization_bits=bits,
                                    quantization_range=extent,
                                    quantization_origin=lo.astype(np.float32).tolist(),
                                    preserve_order=True, compression_level=1,
                                    generic_attributes={1: i8[:, None]}))
    raise ValueError(f"payload encoding: {encoding!r} is not one of {ENCODINGS}")


def decode(data: bytes, encoding: str, precision_m: float = 0.01,
           ) -> tuple[np.ndarray, np.ndarray]:
    """``(points (n, 3) m, intensity (n,))`` from :func:`encode`'s bytes."""
    if encoding == "raw":
        a = np.frombuffer(data, dtype="<f4").reshape(-1, 4).astype(np.float64)
        return a[:, :3], a[:, 3]
    if encoding == "int16":
        origin = np.array(struct.unpack_from("<3f", data, 0), dtype=np.float64)
        rec = np.frombuffer(data, dtype=[("q", "<i2", 3), ("i", "u1")],
                            offset=INT16_HEADER_BYTES)
        pts = origin + (rec["q"].astype(np.float64) + 32768.0) * precision_m
        return pts.reshape(-1, 3), rec["i"].astype(np.float64) / 255.0
    if encoding == "draco":
        import DracoPy

        if not data:
            return np.zeros((0, 3)), np.zeros(0)
        d = DracoPy.decode(data)
        att = d.get_attribute_by_unique_id(1)
        return (np.asarray(d.points, dtype=np.float64).reshape(-1, 3),
                np.asarray(att["data"], dtype=np.float64).ravel() / 255.0)
    raise ValueError(f"payload encoding: {encoding!r} is not one of {ENCODINGS}")


class _Upload:
    """What the segments of one upload share: the points in segment order, their
    bookkeeping, the encoded bytes of the ``raw`` format (one fixed record per point, so a
    segment's bytes are a slice of them) and, once a segment is decoded, the decode of those
    bytes (a segment's decode is then a slice of it: the same values to the bit)."""

    __slots__ = ("cloud", "encoding", "precision_m", "raw", "decoded")

    def __init__(self, cloud: PointCloud, encoding: str, precision_m: float, raw: bytes):
        self.cloud = cloud
        self.encoding = encoding
        self.precision_m = precision_m
        self.raw = raw
        self.decoded: np.ndarray | None = None

    def raw_points(self) -> np.ndarray:
        """The decoded positions (n, 3) of the ``raw`` bytes of the whole upload."""
        if self.decoded is None:    # contiguous: the fusion concatenates the segments' rows
            pts = np.ascontiguousarray(decode(self.raw, "raw", self.precision_m)[0])
            pts.flags.writeable = False  # every receiver's segment is a view of it
            self.decoded = pts
        return self.decoded

    def decoded_run(self, a: int, z: int) -> PointCloud:
        """The receiver's point cloud of the upload's points ``a .. z`` (``raw`` format)."""
        c = self.cloud
        return PointCloud(self.raw_points()[a:z], c.hit[a:z], c.cell[a:z], c.grid_m,
                          None if c.src_xy is None else c.src_xy[a:z])


class EncodedCloud:
    """An encoded upload segment: the bytes on the air and the bookkeeping that travels
    beside them (hit labels, cells, sensor origins of the points, in order).

    A segment is its upload's points ``a .. z`` (:func:`encode_segments`); its fields are
    views of the upload's arrays, made when asked for, so that cutting an upload into
    segments costs no array work per segment."""

    __slots__ = ("_up", "_a", "_z", "_data")

    def __init__(self, up: _Upload, a: int, z: int, data: bytes | None = None):
        self._up = up
        self._a = a
        self._z = z
        self._data = data      # the encoded bytes of a format coded per segment

    @property
    def data(self) -> bytes:
        """The encoded bytes."""
        if self._data is not None:
            return self._data
        return self._up.raw[self._a * RAW_BYTES_PER_POINT:self._z * RAW_BYTES_PER_POINT]

    @property
    def encoding(self) -> str:
        """``perception.payload_encoding`` of the bytes."""
        return self._up.encoding

    @property
    def precision_m(self) -> float:
        """Quantisation step of the fixed-point formats, m."""
        return self._up.precision_m

    @property
    def hit(self) -> np.ndarray:
        """What each point hit (:class:`~sgcp_des.perception.lidar.PointCloud`)."""
        return self._up.cloud.hit[self._a:self._z]

    @property
    def cell(self) -> np.ndarray:
        """Packed grid cell of each point."""
        return self._up.cloud.cell[self._a:self._z]

    @property
    def src_xy(self) -> np.ndarray | None:
        """Sensor x-y of each point, m (None: unknown)."""
        src = self._up.cloud.src_xy
        return None if src is None else src[self._a:self._z]

    @property
    def grid_m(self) -> float:
        """Grid side of the cells, m."""
        return self._up.cloud.grid_m

    @property
    def size_bytes(self) -> int:
        """Encoded size, bytes."""
        if self._data is not None:
            return len(self._data)
        return (self._z - self._a) * RAW_BYTES_PER_POINT

    def decode(self) -> PointCloud:
        """The point cloud the receiver fuses: decoded positions, original labels."""
        if self._data is None:
            return self._up.decoded_run(self._a, self._z)
        pts, _ = decode(self._data, self.encoding, self.precision_m)
        return PointCloud(pts, self.hit, self.cell, self.grid_m, self.src_xy)

    @property
    def sliced(self) -> bool:
        """Whether the decode is a slice of the upload's decode (``raw``: a fixed record per
        point, so consecutive segments decode as one run, :func:`decode_received`)."""
        return self._data is None

    @property
    def n_points(self) -> int:
        """Points of a :attr:`sliced` segment (its decode has as many)."""
        return self._z - self._a


def decode_received(parts: Sequence[PointCloud | EncodedCloud]) -> list[PointCloud]:
    """The point clouds of received upload parts in order (decoded :class:`PointCloud` s,
    or :attr:`~EncodedCloud.sliced` segments still to decode): a run of segments that are
    consecutive pieces of one upload decodes as one slice of it (the same points, in the
    same order, as one decode per segment; so :meth:`PointCloud.concat` of the result is
    the concatenation of the segments' decodes)."""
    out: list[PointCloud] = []
    run: tuple[_Upload, int, int] | None = None
    for p in parts:
        if isinstance(p, EncodedCloud) and p.sliced:
            if run is not None and run[0] is p._up and run[2] == p._a:
                run = (run[0], run[1], p._z)
                continue
            if run is not None:
                out.append(run[0].decoded_run(run[1], run[2]))
            run = (p._up, p._a, p._z)
            continue
        if run is not None:
            out.append(run[0].decoded_run(run[1], run[2]))
            run = None
        out.append(p.decode() if isinstance(p, EncodedCloud) else p)
    if run is not None:
        out.append(run[0].decoded_run(run[1], run[2]))
    return out


def encode_cloud(cloud: PointCloud, cfg: PerceptionConfig) -> EncodedCloud:
    """``cloud`` encoded with ``cfg.payload_encoding`` at ``cfg.payload_precision_m``."""
    return encode_segments(cloud, np.array([0, len(cloud)]), cfg)[0]


def encode_segments(cloud: PointCloud, bounds: np.ndarray,
                    cfg: PerceptionConfig) -> list[EncodedCloud]:
    """:func:`encode_cloud` of each run ``bounds[j] .. bounds[j + 1]`` of ``cloud``'s points
    (the segments of one upload, in order). The intensity is a function of each point alone,
    so it is computed once for the whole upload; so are the ``raw`` bytes (a fixed record per
    point, cut at the segment boundaries) and their decode at the receiver. Other encodings
    code each segment on its own (their headers and quantisation depend on the segment's
    extent)."""
    enc, prec = cfg.payload_encoding, cfg.payload_precision_m
    b = np.asarray(bounds).tolist()
    if enc == "raw":
        # the bytes encode() gives for the points and their intensity, in one compiled pass
        raw = raw_records(cloud.points, cloud.src_xy, cfg.lidar_height_m).astype(
            "<f4", copy=False).tobytes()
        up = _Upload(cloud, enc, prec, raw)
        return list(map(EncodedCloud, [up] * (len(b) - 1), b[:-1], b[1:]))
    inten = intensity(cloud.points, cloud.src_xy, cfg.lidar_height_m)
    up = _Upload(cloud, enc, prec, b"")
    return [EncodedCloud(up, a, z, encode(cloud.points[a:z], inten[a:z], enc, prec))
            for a, z in zip(b[:-1], b[1:], strict=True)]


def fit_ground_plane(points: np.ndarray, threshold_m: float) -> np.ndarray:
    """``(a, b, c)`` of the ground plane ``z = a x + b y + c`` (procedure in the module
    docstring); a flat plane at the lowest height when fewer than 3 seed points."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(3)
    z0 = float(np.percentile(p[:, 2], 5))
    coef = np.array([0.0, 0.0, z0])
    seed = p[p[:, 2] <= z0 + GROUND_SEED_M]
    for _ in range(2):
        if len(seed) < 3:
            break
        a = np.column_stack([seed[:, 0], seed[:, 1], np.ones(len(seed))])
        coef = np.linalg.lstsq(a, seed[:, 2], rcond=None)[0]
        res = p[:, 2] - (coef[0] * p[:, 0] + coef[1] * p[:, 1] + coef[2])
        seed = p[np.abs(res) <= threshold_m]
    return coef


def remove_ground(cloud: PointCloud, threshold_m: float) -> PointCloud:
    """``cloud`` without the points within ``threshold_m`` above the fitted ground plane."""
    if len(cloud) == 0:
        return cloud
    a, b, c = fit_ground_plane(cloud.points, threshold_m)
    p = cloud.points
    return cloud.take(p[:, 2] - (a * p[:, 0] + b * p[:, 1] + c) > threshold_m)


def upload_cloud(cloud: PointCloud, cfg: PerceptionConfig) -> PointCloud:
    """The points a member may upload: ``cloud``, ground removed when
    ``cfg.ground_removal``."""
    return remove_ground(cloud, cfg.payload_ground_threshold_m) if cfg.ground_removal else cloud


def bench_payload(repeats: int = 20, seed: int = 0, cfg: PerceptionConfig | None = None,
                  ground_removal: bool = False) -> dict[str, dict[str, float]]:
    """Per encoding: bytes per point, encode and decode wall time per frame (ms, mean) and the
    largest position error (m) over ``repeats`` LiDAR frames of one CAV among 100 vehicles on
    the crossing streets with corner buildings (the frame a member would upload whole)."""
    import time

    from .lidar import corner_buildings, random_urban_boxes, scan

    cfg = cfg or PerceptionConfig()
    rng = np.random.default_rng(seed)
    frames: list[PointCloud] = []
    for _ in range(repeats):
        scanned = scan(0, random_urban_boxes(100, rng), corner_buildings(), cfg, rng)
        frames.append(remove_ground(scanned, cfg.payload_ground_threshold_m)
                      if ground_removal else scanned)
    out: dict[str, dict[str, float]] = {}
    for enc in ENCODINGS:
        n = size = 0
        t_enc = t_dec = err = 0.0
        for f in frames:
            inten = intensity(f.points, f.src_xy, cfg.lidar_height_m)
            t0 = time.perf_counter()
            data = encode(f.points, inten, enc, cfg.payload_precision_m)
            t1 = time.perf_counter()
            pts, _ = decode(data, enc, cfg.payload_precision_m)
            t2 = time.perf_counter()
            t_enc += t1 - t0
            t_dec += t2 - t1
            n += len(f)
            size += len(data)
            err = max(err, float(np.abs(pts - f.points).max()) if len(f) else 0.0)
        out[enc] = {"bytes_per_point": size / max(n, 1), "points_per_frame": n / repeats,
                    "encode_ms": 1e3 * t_enc / repeats, "decode_ms": 1e3 * t_dec / repeats,
                    "max_error_m": err}
    return out
