"""Command line: ``sgcp-des run | sweep | report | calibrate | params``.

Bad input (unknown key, wrong type, out-of-range value, missing or broken file) prints one
line ``sgcp-des: error: ...`` naming the key or file and exits with status 2; no partial
output is left behind (runs are written to a temporary name and renamed when complete).
Warnings are one line each, ``sgcp-des: warning: ...``, on stderr. Every subcommand takes
``--quiet`` (no progress bar, nothing on stdout but what the command is for) and
``--verbose`` (also the resolved inputs: SUMO command line, files written).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import typing
import warnings
from pathlib import Path

from . import registry
from ._version import __version__
from .config import (
    ScenarioError,
    check_input_file,
    describe,
    load_scenario,
    parse_override,
    show,
)
from .experiments.sweep_format import FILE_FORMAT

#: ``report --format`` choices (analysis.report.FORMATS; analysis is imported lazily)
REPORT_FORMATS = ("text", "md", "csv", "json", "html")

#: scenario keys holding file paths (a comma list for routes/additional). Given with --set
#: they resolve against the working directory, like any path typed on a command line; in a
#: scenario file they resolve against that file's folder.
PATH_KEYS = ("mobility.sumocfg", "mobility.net", "mobility.routes", "mobility.additional",
             "mobility.fcd_file")
_LIST_PATH_KEYS = ("mobility.routes", "mobility.additional")

EPILOG = """\
examples:
  sgcp-des run scenarios/intersection.toml                 # SGCP on the default scene
  sgcp-des run scenarios/highway.toml --method beacons --duration 5 --out runs/hw
  sgcp-des run scenarios/intersection.toml --method mug --seed 3 --set protocol.n_max=6
  sgcp-des report runs/hw                                  # PRR vs distance, CBR, mAP ...
  sgcp-des report runs/hw --compare other_simulator.csv    # overlay PRR curves
  sgcp-des sweep scenarios/sweeps/reproduce.toml --out results/reproduce
  sgcp-des params | grep mode2                             # every scenario key + help

methods:
""" + "\n".join(f"  {line}" for line in registry.help_lines())


SWEEP_EPILOG = """\
Each run is a separate `sgcp-des run` process that dies with the sweep (also on SIGKILL) and
holds a lock on runs/.<id>.lock, so no two processes ever compute one run at once.
results.parquet is rewritten after every finished run. The last line counts the runs:
`8 ok, 1 failed, 3 reused`. Exit status: 0 all runs done, 1 some run failed (see
failures/<id>.json; retried on the next invocation), 2 bad input, 128+N ended by signal N.

Run ids include the code version (package version + hash of its source files, in each
run.json): a sweep resumed after the simulator changed reuses no run of the old code; it
computes new runs into new ids, keeps the old ones in runs/ untouched (it says how many),
and results.parquet lists the current code's runs only.

--scheduler must be a cluster you trust: the sweep sends it pickled functions that its
workers execute, and a scheduler can make this process unpickle what it sends back. Locally
no Dask scheduler is started: no port is opened."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as the tool's one line (``sgcp-des: error: ...``, exit 2)
    instead of a usage block; ``--help`` still prints the full help."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"sgcp-des: error: {show(' '.join(message.split()))}{_hint(message)} "
                     f"(see {self.prog} --help)\n")


def _hint(message: str) -> str:
    """" (did you mean X?)" for argparse's invalid-choice errors (a subcommand, --method)."""
    import difflib
    import re

    m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
    if not m:
        return ""
    # Python 3.11 quotes the choices, 3.12.8+ does not
    choices = [c.strip().strip("'") for c in m.group(2).split(",")]
    close = difflib.get_close_matches(m.group(1), choices, n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _common() -> _Parser:
    """--quiet / --verbose, shared by every subcommand."""
    c = _Parser(add_help=False)
    g = c.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar; print only what the command is for (errors and "
                        "warnings still go to stderr)")
    g.add_argument("-v", "--verbose", action="store_true",
                   help="also print the resolved inputs and every file written")
    return c


def _parser() -> argparse.ArgumentParser:
    common = _common()
    p = _Parser(
        prog="sgcp-des",
        description="Discrete-event NR-V2X sidelink Mode 2 co-simulator for decentralized "
                    "collaborative perception (SGCP) with SUMO mobility, a LiDAR model and "
                    "mAP evaluation.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"sgcp-des {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND",
                           parser_class=_Parser)

    r = sub.add_parser("run", help="simulate one scenario and write a run directory",
                       parents=[common],
                       description="Simulate one scenario; write run.json, metrics.json and "
                                   "parquet tables into --out (atomically). Outputs named in "
                                   "a SUMO configuration go into the run directory's sumo/.")
    r.add_argument("scenario", type=Path, help="scenario TOML file")
    r.add_argument("--method", choices=registry.NAMES, help="overrides sim.method")
    r.add_argument("--seed", type=int, help="overrides sim.seed")
    r.add_argument("--duration", type=float, metavar="SECONDS",
                   help="overrides sim.duration_s (measured time after warm-up)")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   dest="overrides", help="override any scenario key (TOML value syntax); "
                                          "repeatable; file paths (mobility.sumocfg, net, "
                                          "routes, additional, fcd_file) are relative to the "
                                          "working directory")
    r.add_argument("--out", help="run directory: a new path, an empty directory or an earlier "
                                 "run directory (replaced when the new run is complete); "
                                 "default runs/<scenario>-<method>-s<seed>")

    s = sub.add_parser("sweep", help="run a grid of methods x parameters x seeds",
                       parents=[common],
                       description="Run a sweep on this machine or on a Dask cluster; "
                                   "finished runs are never redone, a killed sweep resumes.",
                       epilog=FILE_FORMAT + "\n\n" + SWEEP_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("sweep", type=Path, help="sweep TOML file (format below)")
    s.add_argument("--dry-run", action="store_true",
                   help="list the design points and which runs are already done in --out; "
                        "run and write nothing")
    s.add_argument("--out", default=None, help="sweep directory: a new path, an empty directory "
                                               "or an earlier sweep directory (resumed); "
                                               "default results/<sweep name>")
    s.add_argument("--workers", type=int, default=None, help="runs at a time on this machine "
                                                             "(default: all cores; 0: one "
                                                             "after the other)")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of an existing, TRUSTED Dask scheduler (tcp://host:port): "
                        "it runs arbitrary code on this machine's behalf")

    rep = sub.add_parser("report", help="compare runs/sweeps side by side: tables and PNG "
                                        "figures", parents=[common],
                         description="One side-by-side table of the inputs (each run; each "
                                     "case/method of a sweep at its base point): mAP, V2V "
                                     "overhead, CBR, PRR, per message type delivery and "
                                     "latency percentiles (mean [95 % CI clipped to the "
                                     "feasible range] over n seeds), combined figures per "
                                     "message type, and each input's own section. The paper's "
                                     "Table II only for a reproduction sweep ([sweep] paper = "
                                     "\"table_ii\").")
    rep.add_argument("dirs", type=Path, nargs="+", help="run or sweep directories")
    rep.add_argument("--compare", type=Path, nargs="*", default=None, metavar="CSV",
                     help="overlay PRR-vs-distance curves from CSV files (distance_m, prr)")
    rep.add_argument("--out", default=None,
                     help="report folder: a new path, an empty directory or an earlier report "
                          "folder, never inside an input directory (default: a new folder "
                          "reports/<first input's name>)")
    rep.add_argument("--format", default="text", choices=REPORT_FORMATS, dest="fmt",
                     help="of report.<ext> and of what is printed: text (default), md, csv "
                          "(the comparison as a tidy table), json, html")

    c = sub.add_parser("calibrate", help="fit f(rho) from the surrogate detector",
                       parents=[common],
                       description="Fit the utility f(rho) = f_max (1 - exp(-rho/rho0)) from "
                                   "the simulator's own LiDAR + detector versus grid density.")
    c.add_argument("scenario", type=Path, nargs="?", help="scenario TOML (perception section)")
    c.add_argument("--out", default="runs/calibration", help="output folder: a new path, an "
                                                              "empty directory or an earlier "
                                                              "calibration folder")
    c.add_argument("--frames", type=int, default=200, help="synthetic frames to measure")
    c.add_argument("--seed", type=int, default=1)

    sub.add_parser("params", help="list every scenario key with its default and help",
                   parents=[common], description="Every scenario key with its default and "
                   "help (--quiet: only key = default).")
    return p


def _default_out(scenario: Path, method: str, seed: int) -> Path:
    return Path("runs") / f"{scenario.stem}-{method}-s{seed}"


def cwd_paths(overrides: list[str], cwd: Path | None = None) -> list[str]:
    """``--set`` overrides with the relative paths of :data:`PATH_KEYS` made absolute against
    ``cwd`` (default the working directory); other overrides unchanged."""
    base = Path.cwd() if cwd is None else cwd
    out = []
    for text in overrides:
        key, value = parse_override(text)
        if key in PATH_KEYS and isinstance(value, str) and value:
            # a list key holds comma-separated paths; the text is kept otherwise verbatim,
            # so that the scenario's own checks (printable, no line break) still apply
            parts = ([v.strip() for v in value.split(",")] if key in _LIST_PATH_KEYS
                     else [value])
            value = ",".join(str(base / v) if v and not Path(v).is_absolute() else v
                             for v in parts)
            text = f"{key}={json.dumps(value)}"
        out.append(text)
    return out


def resolved_lines(info: dict[str, typing.Any]) -> list[str]:
    """What a run resolved from its inputs (run.json ``resolved``), as summary lines."""
    res = info.get("resolved") or {}
    if not res:
        return []
    line = f"vehicles seen {res.get('vehicles')} (CAVs {res.get('cavs')})"
    if res.get("rsu"):
        line += " + RSU"
    aoi = res.get("aoi_center_m")
    if aoi:
        line += (f"; area of interest centre ({aoi[0]:.1f}, {aoi[1]:.1f}) m, radius "
                 f"{res.get('aoi_radius_m'):g} m")
    line += f"; buildings {res.get('buildings')}"
    return [line]


def cmd_run(a: argparse.Namespace) -> int:
    from .experiments.runner import run
    from .metrics import summary_lines

    overrides = cwd_paths(list(a.overrides))
    if a.method:
        overrides.append(f"sim.method={a.method}")
    if a.seed is not None:
        overrides.append(f"sim.seed={a.seed}")
    if a.duration is not None:
        overrides.append(f"sim.duration_s={a.duration}")
    sc = load_scenario(a.scenario, overrides)
    out = a.out if a.out is not None else _default_out(a.scenario, sc.sim.method, sc.sim.seed)
    # --quiet switches the bar off for this run only; an override of sim.progress is still
    # validated like every other key (appending one would mask a bad value)
    path = run(sc, out, overrides=overrides, progress=False if a.quiet else None)
    if a.quiet:
        return 0
    metrics = json.loads((path / "metrics.json").read_text())
    info = json.loads((path / "run.json").read_text())
    for line in summary_lines(metrics) + resolved_lines(info):
        print(line)
    if a.verbose:
        cmd = (info.get("resolved") or {}).get("sumo_command")
        if cmd:
            print("SUMO command: " + " ".join(cmd))
        for name in sorted(p.relative_to(path).as_posix() for p in path.rglob("*")
                           if p.is_file()):
            print(f"written: {path / name}")
    print(f"run directory: {path}")
    return 0


def cmd_sweep(a: argparse.Namespace) -> int:
    from .experiments.sweep import Interrupted, load_sweep_spec, plan, plan_lines, run_sweep

    if a.dry_run:
        df = plan(a.sweep, a.out)
        keys = load_sweep_spec(a.sweep).param_keys
        if a.verbose:
            print(df.to_string(index=False))
        for line in plan_lines(df, keys):
            print(line)
        return 0

    try:
        df = run_sweep(a.sweep, a.out, workers=a.workers, scheduler=a.scheduler,
                       progress=not a.quiet, echo=None if a.quiet else print)
    except Interrupted as exc:
        print(f"sgcp-des: interrupted ({exc})", file=sys.stderr)
        return 128 + exc.signum
    if a.verbose and "status" in df.columns:
        cols = [c for c in ("run_id", "case", "method", "seed", "status") if c in df.columns]
        print(df[cols].to_string(index=False))
    return 1 if (df["status"] == "failed").any() else 0


def cmd_report(a: argparse.Namespace) -> int:
    from analysis.report import build_report

    for c in a.compare or []:
        check_input_file(c, "CSV file")
    rep = build_report(list(a.dirs), compare=a.compare, out=a.out, fmt=a.fmt)
    if a.quiet:
        return 0
    if a.fmt == "html":
        print(f"report: {rep.file}")
        return 0
    print(rep.render(a.fmt), end="" if a.fmt in ("csv", "json", "md") else "\n")
    if a.fmt == "text":
        print(f"report: {rep.file}")
    if a.verbose:
        for f in rep.figures:
            print(f"written: {f}", file=sys.stderr)
    return 0


def cmd_calibrate(a: argparse.Namespace) -> int:
    import numpy as np

    from .experiments.outdir import check_out_dir, claim_dir
    from .perception.utility import calibrate, plot_calibration

    sc = load_scenario(a.scenario)
    check_out_dir(a.out, "calibration")
    res = calibrate(sc.perception, np.random.default_rng(a.seed), n_frames=a.frames)
    out = claim_dir(a.out, "calibration")
    params = res.to_dict() if hasattr(res, "to_dict") else dict(vars(res))
    (out / "calibration.json").write_text(json.dumps(params, indent=2, default=float))
    plot_calibration(res, out / "calibration.png")
    if a.quiet:
        return 0
    for k, v in params.items():
        if isinstance(v, int | float):
            print(f"{k}: {v:.4g}")
    ex = params.get("extra", {})
    if "paper_rho_95" in ex:
        print(f"detector: {ex['detector']}; fitted rho_95 = {res.rho_95:.3g} points/m^2 "
              f"(paper: {ex['paper_rho_95']:g}; scenarios use perception.rho_th = "
              f"{sc.perception.rho_th:g})")
    print(f"written: {out / 'calibration.json'}, {out / 'calibration.png'}")
    return 0


def cmd_params(a: argparse.Namespace) -> int:
    for key, default, help_text in describe():
        print(f"{key} = {default!r}" + ("" if a.quiet else f"\n    {help_text}"))
    return 0


def _show_warning(message: Warning | str, category: type[Warning], filename: str,
                  lineno: int, file: typing.TextIO | None = None,
                  line: str | None = None) -> None:
    """Warnings as the tool's one stderr line (no source location, no code line)."""
    print(f"sgcp-des: warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``sgcp-des`` console script; returns the exit status.

    Every bad input ends here as one stderr line ``sgcp-des: error: <key or file>: ...`` and
    status 2; a closed stdout (``sgcp-des params | head``) ends quietly.
    """
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, already printed)
        return int(exc.code) if isinstance(exc.code, int) else 2
    with warnings.catch_warnings():  # restored on return: main() may run inside a test
        warnings.showwarning = _show_warning
        return _dispatch(args)


def _dispatch(args: argparse.Namespace) -> int:
    handlers = {"run": cmd_run, "sweep": cmd_sweep, "report": cmd_report,
                "calibrate": cmd_calibrate, "params": cmd_params}
    try:
        return handlers[args.cmd](args)
    except ScenarioError as exc:
        _error(str(exc))
        return 2
    except (ValueError, FileNotFoundError) as exc:
        if args.cmd in ("report", "sweep", "calibrate"):
            _error(str(exc) or repr(exc))
            return 2
        raise
    except BrokenPipeError:
        # stdout went away (a pager or head closed it): no traceback, and keep Python's
        # final flush of stdout from raising again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 141
    except OSError as exc:  # the disk, not the input: one line too, status 1
        where = show(exc.filename) + ": " if exc.filename else ""
        _error(f"{where}{exc.strerror or exc}")
        return 1
    except KeyboardInterrupt:
        print("sgcp-des: interrupted", file=sys.stderr)
        return 130


def _error(text: str) -> None:
    """The one error line: newlines inside the message are folded."""
    print(f"sgcp-des: error: {' '.join(text.split())}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
