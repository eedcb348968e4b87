"""SUMO mobility through libsumo.

SUMO runs in-process (``libsumo``) at ``mobility.step_s`` (0.1 s by default), seeded with
``--seed = rng.integer_seed("sumo")``. ``sumo_warmup_s`` of SUMO time are simulated before
t = 0 so that the network is filled when the radio starts: t = 0 is the state SUMO's outputs
(FCD) label with the time begin + sumo_warmup_s. Each snapshot reports the vehicles whose box
centre lies within the area of interest (AOI; centre ``aoi_center`` or, by default, the
network's busiest signalized junction, radius ``aoi_radius_m``). It reads only the vehicles
near the AOI: a context subscription (set after the warm-up, which reads nothing) on a point of
interest at the AOI centre returns position, angle and speed of every vehicle within
``aoi_radius_m`` + :data:`CONTEXT_MARGIN_M` of its front bumper, so a large city costs what its
AOI holds: no per-step call lists every vehicle of the network (``vehicle.getIDList``). The exact
centre test follows; nothing depends on the order the vehicles are read in (new ids are
numbered by name within a snapshot, :class:`~.base.IdMap`, and rows are sorted by id), so
snapshots equal those of reading every vehicle.

Warm-up state cache (``mobility.sumo_state_cache``, :mod:`.sumo_state`): the state SUMO
reaches at the end of the warm-up is saved in a tool-owned cache keyed by every input that
determines it, and later runs load it instead of simulating the warm-up again (Bologna acosta:
9 CPU s -> 0.2 CPU s). A run with a fresh warm-up simulates it in a child process, saves the
state and starts from it like a cached run does (``--load-state``), so both give identical
snapshots. Off by default (``false``); ``"auto"`` uses the cache unless SUMO writes outputs of
its own besides its logs (those outputs then cover the warm-up, as without the cache); with
the cache, SUMO's outputs cover t >= 0. :attr:`SumoMobility.command` reproduces the
in-memory warm-up (``sumo_state_cache = false``). The state is saved one step before t = 0
and the run's SUMO makes that step after subscribing: a context subscription made right after
a start holds the results of the process's previous libsumo session too (measured with
libsumo 1.28), and the step replaces them.

Conversions: SUMO's ``vehicle.getPosition`` is the front bumper; the box centre is length/2
behind it along the heading. SUMO's angle (deg, 0 = north, clockwise) becomes the math heading
(rad, 0 = east, counter-clockwise).

libsumo is a process-wide singleton: one simulation per process, and a second ``start`` would
silently replace the first. :meth:`SumoMobility.start` therefore refuses to start while
``libsumo.simulation.isLoaded()`` is true, and :meth:`SumoMobility.close` must be called
(or the object used as a context manager). Run parallel simulations in separate processes.

Inputs (paths relative to the scenario file): ``sumocfg``, or ``net`` + ``routes``
(+ ``additional``), or the built-in ``network = "intersection"`` (:mod:`.netgen`). Files are
checked before SUMO starts: a missing or malformed file is a one-line
:class:`~sgcp_des.config.ScenarioError` naming it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import MobilityConfig, Scenario, ScenarioError, check_input_file, show
from ..rng import RngStreams
from ..units import s_to_us
from . import sumo_state
from .base import (
    CavSelector,
    IdMap,
    Snapshot,
    compass_deg_to_heading,
    front_to_centre,
    sorted_snapshot,
)
from .netgen import IntersectionSpec, ensure_intersection, sumo_binary
from .sumo_outputs import OutputPlan, plan_outputs
from .sumo_outputs import split_files as _split_files

#: libsumo's INVALID_DOUBLE_VALUE (-2^30) marks positions of vehicles not on the network.
_INVALID_COORD = -1.0e9

#: Context-subscription range beyond the AOI radius, m: more than half the longest vehicle,
#: so that every vehicle whose box centre is inside the AOI has its front bumper in range.
CONTEXT_MARGIN_M = 100.0
#: SUMO's log options: diagnostics, not data (the state cache's "auto" ignores them)
_LOG_OPTIONS = frozenset({"--log", "--error-log", "--message-log"})
#: id of the point of interest the context subscription is attached to
_AOI_POI = "sgcp-des-aoi"


# --------------------------------------------------------------------------- input files


def check_xml(path: Path, what: str, root_tag: str | None = None) -> ET.Element | None:
    """Check that ``path`` exists and is well-formed XML (optionally with root ``root_tag``).

    Returns the root element for small files it had to parse whole (sumocfg), else None.
    Raises ScenarioError naming the file.
    """
    if not path.exists():
        raise ScenarioError(f"{show(path)}: {what} not found")
    check_input_file(path, what)
    try:
        it = ET.iterparse(path, events=("start",))
        _, first = next(it)
        if root_tag is not None and first.tag != root_tag:
            raise ScenarioError(f"{path}: not a SUMO {what} (root element <{first.tag}>, "
                                f"expected <{root_tag}>)")
        for _ in it:  # parse to the end: a truncated file is caught here
            pass
        return first  # the root element, complete now
    except ET.ParseError as exc:
        raise ScenarioError(f"{show(path)}: broken XML in {what} ({show(exc)})") from None
    except StopIteration:
        raise ScenarioError(f"{path}: empty {what}") from None


class _Captured:
    text = ""


@contextlib.contextmanager
def _stderr_to_file() -> Iterator[_Captured]:
    """Redirect file descriptor 2 (where libsumo's C++ core writes) to a temporary file for
    the block; the text is in the yielded object afterwards."""
    out = _Captured()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.text = tmp.read(1 << 20).decode("utf-8", "replace")


@dataclass(frozen=True)
class SumoInputs:
    """What SUMO is started with: command-line input options and the files behind them."""

    args: list[str]
    net: Path
    routes: list[Path] = field(default_factory=list)
    additional: list[Path] = field(default_factory=list)
    label: Path | None = None  # the file named in error messages (sumocfg or net)


def _sumocfg_inputs(cfg_path: Path) -> SumoInputs:
    root = check_xml(cfg_path, "sumocfg file")
    assert root is not None
    base = cfg_path.parent

    def opt(*names: str) -> list[Path]:
        # SUMO accepts an option by its name or a synonym (``<additional value=...>``)
        for name in names:
            el = root.find(f".//{name}")
            if el is not None:
                return [base / v for v in _split_files(el.get("value", ""))]
        return []

    nets = opt("net-file", "n", "net")
    if not nets:
        raise ScenarioError(f"{cfg_path}: sumocfg names no net-file")
    for p in nets:
        check_xml(p, "net file", "net")
    routes = opt("route-files", "r", "routes")
    adds = opt("additional-files", "a", "additional")
    for p in routes:
        check_xml(p, "route file")
    for p in adds:
        check_xml(p, "additional file")
    return SumoInputs(args=["-c", str(cfg_path)], net=nets[0], routes=routes,
                      additional=adds, label=cfg_path)


def resolve_inputs(scenario: Scenario, rng: RngStreams) -> SumoInputs:
    """SUMO inputs of the scenario's [mobility] section, files checked (ScenarioError)."""
    cfg = scenario.mobility
    if cfg.sumocfg:
        return _sumocfg_inputs(scenario.resolve_path(cfg.sumocfg))
    if cfg.net:
        net = scenario.resolve_path(cfg.net)
        check_xml(net, "net file", "net")
        routes = [scenario.resolve_path(r) for r in _split_files(cfg.routes)]
        adds = [scenario.resolve_path(a) for a in _split_files(cfg.additional)]
        for p in routes:
            check_xml(p, "route file")
        for p in adds:
            check_xml(p, "additional file")
        args = ["-n", str(net)]
        if routes:
            args += ["-r", ",".join(map(str, routes))]
        if adds:
            args += ["-a", ",".join(map(str, adds))]
        return SumoInputs(args=args, net=net, routes=routes, additional=adds, label=net)
    if cfg.network == "intersection":
        files = ensure_intersection(intersection_spec(cfg, rng))
        return _sumocfg_inputs(files.sumocfg)
    raise ScenarioError(f"mobility.network: unknown built-in network {cfg.network!r} "
                        "(give sumocfg or net)")


def intersection_spec(cfg: MobilityConfig, rng: RngStreams) -> IntersectionSpec:
    """The built-in network's parameters for this scenario (demand seeded from the run)."""
    return IntersectionSpec(period_s=cfg.demand_period_s,
                            demand_duration_s=cfg.demand_duration_s,
                            seed=rng.integer_seed("randomtrips"),
                            buildings=cfg.buildings is not False)


def busiest_tls_junction(net_path: Path) -> tuple[str, float, float]:
    """(id, x_m, y_m) of the signalized junction with most incoming lanes.

    Ties are broken by the number of connections through the junction, then by id. Without
    any signalized junction the same rule runs over every (non-internal) junction.
    """
    import sumolib  # local: heavy import, only needed here

    try:
        net = sumolib.net.readNet(str(net_path))
    except Exception as exc:  # sumolib raises assorted errors on bad nets
        raise ScenarioError(f"{show(net_path)}: cannot read the net file ({show(exc)})") \
            from None
    nodes = [n for n in net.getNodes() if n.getType() != "internal"]
    tls = [n for n in nodes if n.getType().startswith("traffic_light")]
    pool = tls or nodes
    if not pool:
        raise ScenarioError(f"{net_path}: the network has no junctions")

    def key(n) -> tuple:
        lanes = sum(e.getLaneNumber() for e in n.getIncoming())
        return (-lanes, -len(n.getConnections()), n.getID())

    best = min(pool, key=key)
    x, y = best.getCoord()[:2]
    return best.getID(), float(x), float(y)


def aoi_centre(cfg: MobilityConfig, net_path: Path | None) -> tuple[float, float]:
    """AOI centre (x, y), m: ``aoi_center`` when given, else the busiest TLS junction."""
    if cfg.aoi_center:
        c = cfg.aoi_center
        if len(c) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                  for v in c):
            raise ScenarioError(f"mobility.aoi_center: expected [x, y], got {c!r}")
        return float(c[0]), float(c[1])
    if net_path is None:
        raise ScenarioError("mobility.aoi_center: required when no network is given")
    _, x, y = busiest_tls_junction(net_path)
    return x, y


# --------------------------------------------------------------------------- mobility


class SumoMobility:
    """Vehicles of a libsumo simulation within the area of interest.

    Attributes:
        command: the SUMO command line used (binary first); running the ``sumo`` binary with
            it (plus ``--fcd-output``) reproduces the same trajectories.
        aoi_xy, aoi_radius_m: area of interest, m.
        teleports: vehicles SUMO teleported since start (jam resolution; 0 when smooth).
        outputs: where SUMO's own outputs (those the user's sumocfg and additional files
            name) went; :meth:`release_outputs` moves them (:mod:`.sumo_outputs`).
    """

    def __init__(self, scenario: Scenario, rng: RngStreams,
                 state_root: Path | None = None) -> None:
        cfg = scenario.mobility
        self.cfg = cfg
        self.step_us = s_to_us(cfg.step_s)
        if self.step_us % 1000:
            raise ScenarioError("mobility.step_s: SUMO needs a whole number of milliseconds")
        self.wrap_length_m: float | None = None
        self.buildings: list[np.ndarray] = []
        self.inputs = resolve_inputs(scenario, rng)
        self.seed = rng.integer_seed("sumo")
        self._base_command = [str(sumo_binary("sumo")), *self.inputs.args,
                              "--step-length", f"{cfg.step_s:g}", "--seed", str(self.seed),
                              "--no-step-log", "true", "--no-warnings", "true"]
        self.command = list(self._base_command)
        self.aoi_xy = aoi_centre(cfg, self.inputs.net)
        self.aoi_radius_m = float(cfg.aoi_radius_m)
        self._idmap = IdMap()
        self.names: dict[int, str] = self._idmap.names
        self._cav = CavSelector(cfg, rng.get("cav"))
        self._static: dict[str, tuple[float, float, float, str]] = {}
        self._warmup_steps = int(round(cfg.sumo_warmup_s / cfg.step_s))
        self._k = 0  # snapshot steps done since t = 0
        self._running = False
        self.teleports = 0
        self._ls: Any = None  # the libsumo module once started (untyped)
        self.outputs = OutputPlan()
        #: the warm-up state cache's folder (:mod:`.sumo_state`)
        self.state_root = Path(state_root) if state_root is not None else (
            Path(os.environ["SGCP_DES_SUMO_STATE_DIR"])
            if os.environ.get("SGCP_DES_SUMO_STATE_DIR") else sumo_state.DEFAULT_STATE_ROOT)
        self._state_key: str | None = None
        #: where the warm-up state came from: "cache", "fresh" (saved, then loaded), or
        #: "memory" (no cache: the warm-up's own SUMO continues)
        self.warmup_source = "memory"

    # -- lifecycle

    def _redirect_outputs(self) -> None:
        """Point every output SUMO would write into a private folder (command-line overrides
        and rewritten additional-file copies), so nothing lands beside the user's files."""
        self.outputs = self._plan_outputs()
        self.command = self._with_outputs(self.outputs)

    def _plan_outputs(self) -> OutputPlan:
        return plan_outputs(self.command[0], self.inputs.label
                            if self.inputs.args[:1] == ["-c"] else None, self.inputs.additional)

    def _with_outputs(self, plan: OutputPlan) -> list[str]:
        """The base command with the redirections of ``plan``."""
        cmd = list(self._base_command)
        if not plan.args:
            return cmd
        if "--additional-files" in plan.args and "-a" in cmd:
            i = cmd.index("-a")  # the copies replace the original list
            del cmd[i:i + 2]
        return cmd + plan.args

    def release_outputs(self, dest: Path | None) -> list[str]:
        """Move SUMO's redirected outputs into folder ``dest`` (created; None: delete them);
        return the names moved. Idempotent; call after :meth:`close` (SUMO flushes then)."""
        folder = self.outputs.take_folder()
        if folder is None or not folder.exists():
            return []
        moved = []
        try:
            files = sorted(p for p in folder.iterdir() if p.is_file())
            if dest is not None and files:
                dest.mkdir(parents=True, exist_ok=True)
                for p in files:
                    shutil.move(str(p), str(dest / p.name))
                    moved.append(p.name)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        return moved

    def start(self) -> Snapshot:
        """Start libsumo, simulate the warm-up (or load its state from the cache), return
        the snapshot at t = 0.

        Raises RuntimeError if a libsumo simulation already runs in this process.
        """
        import libsumo  # local: libsumo prints a pyarrow notice at import

        if libsumo.simulation.isLoaded():
            raise RuntimeError("libsumo already runs a simulation in this process (it is a "
                               "process-wide singleton): close the other SumoMobility first, "
                               "or run the second simulation in another process")
        self._ls = libsumo
        self._redirect_outputs()
        if self._cache_key() is None:
            self._launch(self.command)
            self._after_launch()
            # libsumo's state after the step that SUMO's outputs label time T is reached when
            # simulation.getTime() = T + step: warm-up steps plus one give the state labelled
            # begin + sumo_warmup_s, the same instant the FCD replay calls t = 0.
            for _ in range(self._warmup_steps + 1):
                self._step()
            self._subscribe_aoi()
        else:
            # the state is saved one step before t = 0; the step after subscribing computes
            # the subscription's first results (a subscription made right after a start holds
            # the results of the process's previous session too, measured with libsumo 1.28)
            self._start_from_state()
            self._subscribe_aoi()
            self._step()
        self._k = 0
        return self.snapshot()

    def _launch(self, command: list[str]) -> None:
        """``libsumo.start(command)``; SUMO's own error lines become one ScenarioError."""
        ls = self._ls
        with _stderr_to_file() as captured:
            try:
                ls.start(command)
                failure = None
            except ls.TraCIException as exc:
                failure = exc
        if failure is not None:
            self.release_outputs(None)
            # SUMO's own "Error: ..." lines (printed by the C++ core) become part of our one
            # line instead of preceding it
            said = [ln.strip() for ln in captured.text.splitlines() if ln.strip()]
            errors = [ln for ln in said if ln.startswith("Error")] or said[-1:]
            detail = " ".join(errors + [str(failure).strip()]).strip() or "no message"
            raise ScenarioError(f"{self.inputs.label}: SUMO could not load the simulation "
                                f"({show(' '.join(detail.split()))})") from None
        if captured.text:
            sys.stderr.write(captured.text)  # warnings of a successful start, as SUMO said them
        self._running = True

    def _after_launch(self) -> None:
        self._collect_buildings()
        if not self.buildings and self.cfg.buildings == "blocks":
            from .blocks import network_blocks

            self.buildings = network_blocks(self.inputs.net)

    # -- the warm-up state cache (sumo_state)

    def _cache_key(self) -> str | None:
        """Key of the warm-up state in the cache, or None when the cache is not used (off,
        or no warm-up to save)."""
        mode = self.cfg.sumo_state_cache
        if mode is False or self._warmup_steps == 0:
            return None
        if mode == "auto" and self._writes_outputs():
            return None
        if self._state_key is None:
            files = [self.inputs.net, *self.inputs.routes, *self.inputs.additional]
            if self.inputs.label is not None:
                files.append(self.inputs.label)
                if self.inputs.args[:1] == ["-c"]:
                    files += sumo_state.sumocfg_input_files(self.inputs.label)
            self._state_key = sumo_state.state_key(self._base_command, files,
                                                   self._warmup_steps)
        return self._state_key

    def _writes_outputs(self) -> bool:
        """Whether SUMO writes outputs of its own besides its logs (after the output plan)."""
        opts = self.outputs.args[0::2]
        return any(o not in _LOG_OPTIONS for o in opts)

    def _start_from_state(self) -> None:
        """Start SUMO from the warm-up state (``--load-state``): the cached one when intact
        and accepted, else one saved by a fresh warm-up in a child process (then published
        to the cache)."""
        key = self._cache_key()
        assert key is not None
        root = self.state_root
        entry = sumo_state.read_entry(root, key)
        if entry is not None:
            if self._launch_from(entry, final=False):
                self.warmup_source = "cache"
                return
            shutil.rmtree(root / key, ignore_errors=True)  # SUMO refused it: replaced
        self._warm_up_fresh(root, key)
        self.warmup_source = "fresh"

    def _launch_from(self, entry: sumo_state.StateEntry, final: bool) -> bool:
        """Start SUMO from ``entry``; False (nothing running) if SUMO refuses the state or
        lands at another time than the entry says, unless ``final`` (then SUMO's refusal is
        the one-line ScenarioError of :meth:`_launch`)."""
        cmd = self.command + list(sumo_state.SAVE_OPTIONS) + ["--load-state", str(entry.state)]
        if final:
            self._launch(cmd)
        else:
            try:
                with _stderr_to_file():
                    self._ls.start(cmd)
            except self._ls.TraCIException:
                with contextlib.suppress(Exception):
                    self._ls.close()
                return False
            self._running = True
        if abs(float(self._ls.simulation.getTime()) - entry.time_s) > 1e-9:
            self.close()
            if final:
                raise ScenarioError(f"{self.inputs.label}: SUMO did not resume at the end of "
                                    "the warm-up from the state it saved")
            return False
        self.teleports = entry.teleports
        self._after_launch()
        return True

    def _warm_up_fresh(self, root: Path, key: str) -> None:
        """Fresh warm-up; SUMO started from its state, which is published to the cache (a
        cache folder that cannot be written only costs the publishing)."""
        try:
            tmp, shared = sumo_state.new_entry_dir(root), True
        except OSError:
            tmp, shared = Path(tempfile.mkdtemp(prefix="sgcp-des-state-")), False
        try:
            entry = self._fresh_warmup(tmp)
            self._launch_from(entry, final=True)
            if shared:
                with contextlib.suppress(OSError):
                    sumo_state.publish(root, key, tmp, entry.time_s, entry.teleports)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def _fresh_warmup(self, tmp: Path) -> sumo_state.StateEntry:
        """Simulate the warm-up in a child process (its SUMO outputs into a throw-away
        folder) and save its final state into ``tmp``."""
        plan = self._plan_outputs()
        try:
            return sumo_state.warm_up_in_child(
                self._with_outputs(plan) + list(sumo_state.SAVE_OPTIONS),
                self._warmup_steps, tmp / sumo_state.STATE_FILE)
        except RuntimeError as exc:
            raise ScenarioError(f"{self.inputs.label}: SUMO warm-up failed "
                                f"({show(' '.join(str(exc).split()))})") from None
        finally:
            folder = plan.take_folder()
            if folder is not None:
                shutil.rmtree(folder, ignore_errors=True)

    def _subscribe_aoi(self) -> None:
        """Context subscription of position, angle and speed of the vehicles near the AOI."""
        ls = self._ls
        c = ls.constants
        ls.poi.add(_AOI_POI, float(self.aoi_xy[0]), float(self.aoi_xy[1]), (0, 0, 0, 0))
        ls.poi.subscribeContext(_AOI_POI, c.CMD_GET_VEHICLE_VARIABLE,
                                self.aoi_radius_m + CONTEXT_MARGIN_M,
                                [c.VAR_POSITION, c.VAR_ANGLE, c.VAR_SPEED])

    def advance(self, t_us: int) -> Snapshot:
        """Step SUMO to ``t_us`` (a multiple of step_us, not in the past); its snapshot."""
        if not self._running:
            raise RuntimeError("SumoMobility.advance before start (or after close)")
        if t_us % self.step_us:
            raise ValueError(f"t_us={t_us} is not a multiple of step_us={self.step_us}")
        k = t_us // self.step_us
        if k < self._k:
            raise ValueError(f"advance({t_us}) before the current time "
                             f"{self._k * self.step_us} us")
        for _ in range(k - self._k):
            self._step()
        self._k = k
        return self.snapshot()

    def close(self) -> None:
        """Close libsumo (idempotent)."""
        if self._running and self._ls is not None:
            self._running = False
            self._ls.close()

    def __enter__(self) -> SumoMobility:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals

    def _step(self) -> None:
        sim = self._ls.simulation
        sim.step()
        self.teleports += sim.getStartingTeleportNumber()

    def _collect_buildings(self) -> None:
        """Polygons of the additional files whose type names a building (LiDAR occluders)."""
        poly = self._ls.polygon
        for pid in poly.getIDList():
            if "building" in poly.getType(pid).lower():
                shape = np.asarray(poly.getShape(pid), dtype=float).reshape(-1, 2)
                if len(shape) > 3 and np.array_equal(shape[0], shape[-1]):
                    shape = shape[:-1]  # SUMO closes polygons by repeating the first point
                if len(shape) >= 3:
                    self.buildings.append(shape)

    def _static_of(self, name: str) -> tuple[float, float, float, str]:
        s = self._static.get(name)
        if s is None:
            v = self._ls.vehicle
            s = (v.getLength(name), v.getWidth(name), v.getHeight(name), v.getTypeID(name))
            self._static[name] = s
        return s

    def snapshot(self) -> Snapshot:
        """The current SUMO state as a Snapshot (vehicles whose centre is in the AOI)."""
        c = self._ls.constants
        near = self._ls.poi.getContextSubscriptionResults(_AOI_POI)
        names = sorted(near)
        n = len(names)
        t_us = self._k * self.step_us
        vals = [near[i] for i in names]
        xy = np.array([r[c.VAR_POSITION] for r in vals], dtype=float).reshape(n, 2)
        ang = np.fromiter((r[c.VAR_ANGLE] for r in vals), dtype=float, count=n)
        stat = [self._static_of(i) for i in names]
        length = np.fromiter((s[0] for s in stat), dtype=float, count=n)
        heading = compass_deg_to_heading(ang)
        cx, cy = front_to_centre(xy[:, 0], xy[:, 1], heading, length)
        dx, dy = cx - self.aoi_xy[0], cy - self.aoi_xy[1]
        keep = (xy[:, 0] > _INVALID_COORD) & (dx * dx + dy * dy <= self.aoi_radius_m ** 2)
        idx = np.flatnonzero(keep)
        kn = [names[i] for i in idx]
        kstat = [stat[i] for i in idx]
        m = len(kn)
        vtype = np.array([s[3] for s in kstat], dtype=object)
        return sorted_snapshot(
            t_us, self._idmap.lookup(kn), x=cx[idx], y=cy[idx],
            speed=np.fromiter((vals[i][c.VAR_SPEED] for i in idx), dtype=float, count=m),
            heading=heading[idx], length=length[idx],
            width=np.fromiter((s[1] for s in kstat), dtype=float, count=m),
            height=np.fromiter((s[2] for s in kstat), dtype=float, count=m),
            vtype=vtype, is_cav=self._cav.is_cav(kn, vtype))
