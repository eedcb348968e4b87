"""Mobility interface: per-cycle snapshots of every vehicle, and the factory.

A :class:`Mobility` source yields a :class:`Snapshot` at t = 0 (:meth:`Mobility.start`) and at
every later multiple of its ``step_us`` (:meth:`Mobility.advance`). Snapshots hold numpy arrays
(one entry per reported vehicle, sorted by id), never Python objects per vehicle, so the radio
gain cache and the LiDAR model can consume them vectorized.

Conventions (for every source):

* positions are the **centre** of the vehicle's bounding box in metres, in the network's x-y
  frame (SUMO reports the front bumper; the SUMO and FCD sources convert);
* heading is in radians, mathematical convention: 0 = +x (east), counter-clockwise positive,
  in (-pi, pi]; SUMO's compass angle (0 = north, clockwise, degrees) is converted by
  :func:`compass_deg_to_heading`;
* ids are stable int64 numbers; SUMO string ids map to 0, 1, 2, ... in order of first
  appearance in the reported set (ties within one snapshot broken by the string id), see
  :class:`IdMap`; ``Mobility.names`` maps them back.

Vehicles entering or leaving the reported set are found by comparing the ids of two
consecutive snapshots (:func:`diff_ids`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from ..units import s_to_us

if TYPE_CHECKING:  # imported for annotations only: keeps the import graph one-directional
    from ..config import MobilityConfig, Scenario
    from ..rng import RngStreams


@dataclass(frozen=True)
class Snapshot:
    """State of every reported vehicle at one instant (arrays of equal length n, sorted by id).

    Attributes:
        t_us: simulation time of the snapshot, integer us (t = 0 is the start of the
            measured run including the radio warm-up, i.e. after ``sumo_warmup_s``).
        ids: int64 stable vehicle ids, ascending.
        x, y: box centre, m.
        speed: m/s (>= 0).
        heading: rad, 0 = +x, counter-clockwise positive.
        length, width, height: box size, m.
        vtype: object array of vehicle-type names (str).
        is_cav: bool, whether the vehicle is a connected automated vehicle (a radio).
    """

    t_us: int
    ids: np.ndarray
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    vtype: np.ndarray
    is_cav: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def index_of(self, vid: int) -> int:
        """Row of vehicle ``vid`` in the arrays; KeyError when it is not in the snapshot."""
        i = int(np.searchsorted(self.ids, vid))
        if i < len(self.ids) and self.ids[i] == vid:
            return i
        raise KeyError(f"vehicle {vid} not in the snapshot at t = {self.t_us} us")

    def velocity_xy(self) -> np.ndarray:
        """Velocity vectors (n, 2), m/s: speed * (cos heading, sin heading)."""
        return np.column_stack((self.speed * np.cos(self.heading),
                                self.speed * np.sin(self.heading)))

    def positions(self) -> np.ndarray:
        """Box centres (n, 2), m."""
        return np.column_stack((self.x, self.y))


@runtime_checkable
class Mobility(Protocol):
    """A source of vehicle snapshots (scripted, libsumo, FCD replay)."""

    step_us: int
    wrap_length_m: float | None
    buildings: list[np.ndarray]
    names: dict[int, str]

    def start(self) -> Snapshot:
        """Prepare the source and return the snapshot at t = 0."""
        ...

    def advance(self, t_us: int) -> Snapshot:
        """Advance to ``t_us`` (a multiple of ``step_us``, not before the last one)."""
        ...

    def close(self) -> None:
        """Release external resources (idempotent)."""
        ...


# --------------------------------------------------------------------------- helpers


def diff_ids(prev: Snapshot | None, cur: Snapshot) -> tuple[np.ndarray, np.ndarray]:
    """Vehicles that entered and left between two snapshots: (entered ids, left ids), sorted.

    ``prev = None`` means every vehicle of ``cur`` entered.
    """
    if prev is None:
        return cur.ids.copy(), np.empty(0, dtype=np.int64)
    if np.array_equal(prev.ids, cur.ids):  # the usual step: nobody entered or left
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    entered = np.setdiff1d(cur.ids, prev.ids, assume_unique=True)
    left = np.setdiff1d(prev.ids, cur.ids, assume_unique=True)
    return entered, left


def compass_deg_to_heading(angle_deg: np.ndarray | float) -> np.ndarray:
    """SUMO's compass angle (deg, 0 = north, clockwise) -> math heading (rad, 0 = east, CCW).

    heading = (90 deg - angle) wrapped to (-pi, pi].
    """
    h = np.radians(90.0 - np.asarray(angle_deg, dtype=float))
    return wrap_angle(h)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angle(s) in rad wrapped to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def front_to_centre(x_front: np.ndarray, y_front: np.ndarray, heading: np.ndarray,
                    length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Box centre from the front-bumper point SUMO reports: length/2 behind it along heading, m."""
    half = 0.5 * np.asarray(length, dtype=float)
    return x_front - half * np.cos(heading), y_front - half * np.sin(heading)


def empty_snapshot(t_us: int) -> Snapshot:
    """A snapshot without vehicles."""
    f = np.empty(0, dtype=float)
    return Snapshot(t_us=int(t_us), ids=np.empty(0, dtype=np.int64), x=f, y=f.copy(),
                    speed=f.copy(), heading=f.copy(), length=f.copy(), width=f.copy(),
                    height=f.copy(), vtype=np.empty(0, dtype=object),
                    is_cav=np.empty(0, dtype=bool))


def sorted_snapshot(t_us: int, ids: np.ndarray, **cols: np.ndarray) -> Snapshot:
    """Build a Snapshot with rows sorted by id (all columns reordered alike)."""
    ids = np.asarray(ids, dtype=np.int64)
    order = np.argsort(ids, kind="stable")
    out = {k: np.asarray(v)[order] for k, v in cols.items()}
    out["vtype"] = out["vtype"].astype(object)
    out["is_cav"] = out["is_cav"].astype(bool)
    return Snapshot(t_us=int(t_us), ids=ids[order], **out)


class ReplayMobility:
    """Mixin of the mobility sources whose snapshot at any time is computed directly
    (scripted layouts in closed form, FCD traces by interpolation): subclasses provide
    :meth:`snapshot_at`; the clock only moves forward."""

    _t_us: int = 0

    def __init__(self, cfg: MobilityConfig, wrap_length_m: float | None = None) -> None:
        self.cfg = cfg
        self.step_us = s_to_us(cfg.step_s)
        self.wrap_length_m = wrap_length_m
        self.buildings: list[np.ndarray] = []
        self._t_us = 0

    def snapshot_at(self, t_us: int) -> Snapshot:  # pragma: no cover - abstract
        raise TypeError(f"{type(self).__name__} must define snapshot_at")

    def start(self) -> Snapshot:
        """Snapshot at t = 0."""
        self._t_us = 0
        return self.snapshot_at(0)

    def advance(self, t_us: int) -> Snapshot:
        """Snapshot at ``t_us`` (must not go back in time)."""
        if t_us < self._t_us:
            raise ValueError(f"advance({t_us}) before the current time {self._t_us} us")
        self._t_us = int(t_us)
        return self.snapshot_at(self._t_us)

    def close(self) -> None:
        """Nothing to release."""


class IdMap:
    """Stable int ids for string vehicle ids, in order of first appearance.

    Within one call of :meth:`lookup`, unseen names are numbered in sorted order so that the
    numbering does not depend on the order in which a source happens to list vehicles.
    """

    def __init__(self) -> None:
        self._ids: dict[str, int] = {}
        self.names: dict[int, str] = {}

    def lookup(self, names: Sequence[str]) -> np.ndarray:
        """int64 ids of ``names`` (new names get the next free numbers)."""
        ids = self._ids
        new = sorted({n for n in names if n not in ids})
        for n in new:
            vid = len(ids)
            ids[n] = vid
            self.names[vid] = n
        return np.fromiter((ids[n] for n in names), dtype=np.int64, count=len(names))


class CavSelector:
    """Decides once per vehicle whether it is a CAV, deterministically from the run seed.

    With a non-empty ``cav_vtypes`` list a vehicle is a CAV iff its vType is listed. Otherwise
    it is a CAV with probability ``cav_share``: the decision compares u(name) < cav_share where
    u is a uniform number in [0, 1) obtained by hashing the vehicle's SUMO id with a 64-bit salt
    drawn once from the ``"cav"`` stream. The decision thus depends only on (run seed, SUMO id):
    it is the same whatever the order of appearance, in a live libsumo run and in the replay of
    its FCD trace, and a vehicle leaving and re-entering the area keeps its role.
    """

    def __init__(self, cfg: MobilityConfig, rng: np.random.Generator) -> None:
        self.share = float(cfg.cav_share)
        self.vtypes = frozenset(str(v) for v in cfg.cav_vtypes)
        self._salt = int(rng.integers(0, 2**63, dtype=np.int64)).to_bytes(8, "little")
        self._known: dict[str, bool] = {}

    def uniform(self, name: str) -> float:
        """The vehicle's uniform draw in [0, 1) (53-bit resolution)."""
        d = hashlib.blake2b(name.encode("utf-8"), digest_size=8, key=self._salt).digest()
        return (int.from_bytes(d, "little") >> 11) / float(1 << 53)

    def is_cav(self, names: Iterable[str], vtypes: Iterable[str]) -> np.ndarray:
        """bool array: CAV decision for each (name, vtype), made at first sight and kept."""
        known = self._known
        out = []
        for n, t in zip(names, vtypes, strict=True):
            c = known.get(n)
            if c is None:
                c = (t in self.vtypes) if self.vtypes else (self.uniform(n) < self.share)
                known[n] = c
            out.append(c)
        return np.asarray(out, dtype=bool)


def make_mobility(scenario: Scenario, rng: RngStreams) -> Mobility:
    """The mobility source named by ``scenario.mobility.kind`` (highway, static, sumo, fcd)."""
    kind = scenario.mobility.kind
    if kind == "highway":
        from .scripted import HighwayMobility
        return HighwayMobility(scenario, rng)
    if kind == "static":
        from .scripted import StaticMobility
        return StaticMobility(scenario, rng)
    if kind == "sumo":
        from .sumo import SumoMobility
        return SumoMobility(scenario, rng)
    if kind == "fcd":
        from .fcd import FcdMobility
        return FcdMobility(scenario, rng)
    from ..config import ScenarioError
    raise ScenarioError(f"mobility.kind: unknown mobility {kind!r}")
