"""Keep SUMO's outputs away from the user's files: every output goes into a private folder.

A user's sumocfg may name outputs (``tripinfo-output``, ``log``, ``summary-output``, any
``*-output`` option) and their additional files may name detector outputs (an e1
``<inductionLoop file=...>``, ``<edgeData file=...>``, a calibrator ``output=``...). SUMO
resolves a relative output path of a configuration file against that file's folder, and a
detector ``file`` against its additional file's folder, so by default it writes next to the
user's network, and parallel runs of a sweep overwrite each other's files.

SUMO's ``--output-prefix`` cannot help: it is prepended to the *last component* of the already
resolved path (measured with SUMO 1.28: ``--output-prefix /run/dir/`` with ``<log
value="sumo_log.txt"/>`` in ``/maps/u.sumocfg`` tries to open ``/maps//run/dir/sumo_log.txt``).
What works is that options given on the command line override those of the configuration
file. So :func:`plan_outputs`

* gives every output option set in the sumocfg an absolute path inside the run's private
  output folder on the command line (same file name; a clash gets a numeric suffix), the
  list of output options being read from SUMO's own option template (``sumo --save-template``:
  options of type FILE in the ``output`` and ``report`` sections, and every ``*-output`` /
  ``*.output`` option, not the ``*input*`` ones, plus ``device.ssm.file`` and
  ``device.toc.file``), so it follows the installed SUMO version;
* writes a copy of each additional file that names an output into the private folder, with
  those outputs pointing into the folder and the copy's other relative file references made
  absolute, and passes the copies (with the untouched other additional files) as
  ``--additional-files``.

Nothing is then written outside the private folder; the runner moves its contents into the
run directory's ``sumo/`` folder (and deletes it when no run directory is written).
"""

from __future__ import annotations

import functools
import os
import re
import shutil
import subprocess
import tempfile
import weakref
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

#: attributes naming an output file in additional files, by element ("*": any element that
#: is not listed in :data:`_INPUT_FILE_ELEMENTS`)
_OUTPUT_ATTRS: dict[str, tuple[str, ...]] = {"*": ("file",), "calibrator": ("output",),
                                             "routeProbe": ("file",), "timedEvent": ("dest",)}
#: elements whose ``file`` attribute is an input (read, not written)
_INPUT_FILE_ELEMENTS = frozenset({"rerouter", "variableSpeedSign", "include"})
#: attributes of additional files that reference input files (made absolute in a copy)
_INPUT_ATTRS = ("href", "imgFile")
#: file names SUMO treats as "no output"
_SWITCHED_OFF = frozenset({"nul", "NUL", "/dev/null"})
#: output options of type STR (not FILE) in SUMO's template
_STR_OUTPUT_OPTIONS = ("device.ssm.file", "device.toc.file")
#: common sumocfg options that are surely not outputs: a configuration holding only these
#: (the built-in network's) needs no look at SUMO's template (a 0.5 s subprocess)
_NOT_OUTPUTS = frozenset({
    "net-file", "n", "net", "route-files", "r", "routes", "additional-files", "a",
    "additional", "begin", "b", "end", "e", "step-length", "seed", "random",
    "time-to-teleport", "ignore-junction-blocker", "no-step-log", "no-warnings", "W",
    "lateral-resolution", "collision.action", "default.speeddev", "verbose", "v"})


@dataclass(frozen=True)
class SumoOption:
    """One option of SUMO's template: its name, synonyms, section and type."""

    name: str
    synonyms: tuple[str, ...]
    section: str
    type: str


@functools.lru_cache(maxsize=4)
def sumo_options(sumo: str) -> tuple[SumoOption, ...]:
    """Every option of the ``sumo`` binary at path ``sumo``, from ``--save-template``.

    The template is read with a regular expression rather than an XML parser because SUMO
    1.28 writes some option help texts that are not well-formed XML.
    """
    with tempfile.TemporaryDirectory(prefix="sgcp-des-tpl-") as tmp:
        tpl = Path(tmp) / "template.xml"
        subprocess.run([sumo, "--save-template", str(tpl), "--save-commented"],
                       capture_output=True, check=True, timeout=60)
        text = tpl.read_text(encoding="utf-8", errors="replace")
    out: list[SumoOption] = []
    section = ""
    opt = re.compile(r'<([\w.-]+) value="[^"]*"(?: synonymes="([^"]*)")? type="([^"]*)"')
    for line in text.splitlines():
        sec = re.fullmatch(r"\s{4}<([\w.-]+)>\s*", line)
        if sec:
            section = sec.group(1)
            continue
        m = opt.search(line)
        if m:
            out.append(SumoOption(m.group(1), tuple((m.group(2) or "").split()), section,
                                  m.group(3)))
    return tuple(out)


def is_output_option(o: SumoOption) -> bool:
    """Whether option ``o`` names a file SUMO writes."""
    if o.name in _STR_OUTPUT_OPTIONS:
        return True
    if o.type != "FILE" or "input" in o.name:
        return False
    return (o.section in ("output", "report") or o.name.endswith("-output")
            or o.name.endswith(".output"))


def split_files(value: str) -> list[str]:
    """The file names of a comma- or space-separated SUMO option value."""
    return [v for v in value.replace(",", " ").split() if v]


@dataclass
class OutputPlan:
    """How SUMO is kept from writing outside ``folder``.

    Attributes:
        folder: the private output folder (created by :func:`plan_outputs`), or None when
            nothing had to be redirected.
        args: extra command-line options (overrides of the sumocfg's output options and the
            ``--additional-files`` list with the rewritten copies).
        redirected: original path as the user wrote it (resolved, str) -> file name inside
            ``folder``, for every redirected output.
    """

    folder: Path | None = None
    args: list[str] = field(default_factory=list)
    redirected: dict[str, str] = field(default_factory=dict)
    _names: set[str] = field(default_factory=set)
    _cleanup: weakref.finalize | None = field(default=None, repr=False, compare=False)

    def target(self, original: Path) -> Path:
        """The file in :attr:`folder` for the output the user named ``original``: the same
        for the same path (SUMO writes every detector naming one file into that one file),
        a fresh name when two different paths share a file name."""
        if self.folder is None:
            self.folder = Path(tempfile.mkdtemp(prefix="sgcp-des-sumo-"))
            # a plan whose folder nobody takes (a Simulation dropped without
            # release_outputs, a benchmark or notebook that never asks for SUMO's files)
            # still removes it when it is collected or the interpreter exits
            self._cleanup = weakref.finalize(self, shutil.rmtree, str(self.folder), True)
        key = os.path.normpath(original)
        if key in self.redirected:
            return self.folder / self.redirected[key]
        name = original.name or "output"
        stem, dot, ext = name.partition(".")
        k = 1
        while name in self._names:
            k += 1
            name = f"{stem}-{k}{dot}{ext}"
        self._names.add(name)
        self.redirected[key] = name
        return self.folder / name


    def take_folder(self) -> Path | None:
        """Hand the private folder (None: nothing was redirected) to the caller, who moves or
        deletes its contents; the plan forgets it and no longer removes it itself."""
        folder, self.folder = self.folder, None
        if self._cleanup is not None:
            self._cleanup.detach()
            self._cleanup = None
        return folder


def _cfg_values(cfg_root: ET.Element) -> dict[str, str]:
    """Option name (or synonym) -> value of every option element of a sumocfg."""
    return {el.tag: el.get("value", "") for el in cfg_root.iter() if "value" in el.attrib}


def _rewrite_additional(path: Path, plan: OutputPlan) -> Path | None:
    """A copy of additional file ``path`` with its outputs in ``plan.folder``, or None when
    the file names no output."""
    tree = ET.parse(path)
    changed = False
    base = path.parent
    for el in tree.getroot().iter():
        tag = el.tag if isinstance(el.tag, str) else ""
        attrs = _OUTPUT_ATTRS.get(tag, () if tag in _INPUT_FILE_ELEMENTS else _OUTPUT_ATTRS["*"])
        for a in attrs:
            v = el.get(a)
            if v and v not in _SWITCHED_OFF:
                el.set(a, str(plan.target(base / v)))
                changed = True
        for a in _INPUT_ATTRS:
            v = el.get(a)
            if v and not os.path.isabs(v):
                el.set(a, str((base / v).resolve()))
    if not changed:
        return None
    assert plan.folder is not None
    copies = plan.folder / ".additional"
    copies.mkdir(exist_ok=True)
    k = len(list(copies.iterdir()))
    dest = copies / f"{k}-{path.name}"
    tree.write(dest, encoding="utf-8", xml_declaration=True)
    return dest


def plan_outputs(sumo: str, cfg_path: Path | None, additional: list[Path]) -> OutputPlan:
    """Redirect every output of the sumocfg ``cfg_path`` (None: no sumocfg) and of the
    ``additional`` files into a private folder (see the module docstring)."""
    plan = OutputPlan()
    if cfg_path is not None:
        values = _cfg_values(ET.parse(cfg_path).getroot())
        if values.keys() <= _NOT_OUTPUTS:
            values = {}
        for o in sumo_options(sumo) if values else ():
            for key in (o.name, *o.synonyms):
                v = values.get(key, "")
                if v and v not in _SWITCHED_OFF and is_output_option(o):
                    targets = [str(plan.target(cfg_path.parent / f)) for f in split_files(v)]
                    plan.args += [f"--{o.name}", ",".join(targets)]
                    break
        # saved states without a prefix go to "state_<time>.xml" in the working directory
        if values.get("save-state.times") and not any(
                a in plan.args for a in ("--save-state.prefix", "--save-state.files")):
            plan.args += ["--save-state.prefix", str(plan.target(cfg_path.parent / "state"))]
    adds = []
    any_copy = False
    for p in additional:
        copy = _rewrite_additional(p, plan)
        any_copy |= copy is not None
        adds.append(copy or p)
    if any_copy:
        plan.args += ["--additional-files", ",".join(map(str, adds))]
    return plan
