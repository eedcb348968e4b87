"""Cache of SUMO's state after the warm-up (``simulation.saveState`` / ``loadState``).

A SUMO city needs minutes of simulated warm-up before the radio starts (``sumo_warmup_s``);
for a large network that costs more CPU than the measured run. The state SUMO reaches at the
end of the warm-up is a function of its inputs only, so it is saved once and reused:

* the key (:func:`state_key`) is a SHA-256 over :data:`STATE_CACHE_VERSION`, the libsumo
  version, the SUMO command line without its output redirections (inputs, step length, seed,
  every option), the warm-up length in steps, and the contents of every input file: the
  sumocfg, every file named in its ``<input>`` section, and the net, route and additional
  files. Changing any of them gives a new key; a stale entry is never looked up.
* An entry is a folder ``<cache root>/<key>/`` with ``state.xml.gz`` (saved with
  ``--save-state.precision 17``: every double as it is) and ``meta.json`` (the key, the
  SHA-256 of the state file, SUMO's time at the end of the warm-up, teleports during the
  warm-up). It is written in a temporary folder that is renamed into place when complete. On
  use (:func:`read_entry`) the meta file, the key and the state file's hash are checked, and
  SUMO must accept the state and resume at the recorded time; anything else (a corrupt,
  truncated or foreign entry) is ignored and the warm-up runs afresh (and replaces it).

SUMO's saved state is not all of its memory (junction approach and lane-change bookkeeping
are rebuilt on load, SUMO issues #16765 and #2380), so continuing in memory after the warm-up
and continuing from the saved state differ by a step's worth of driver behaviour. Both paths
here therefore start the run's SUMO from the saved state (``--load-state``): a run from the
cache and a run with a fresh warm-up give identical snapshots (tested). RNG states are not
saved (``--save-state.rng``): after the load SUMO draws from the generators its own start
seeded, the same in both paths.

The fresh warm-up runs in a child process (:func:`warm_up_in_child`, ``python -m
sgcp_des.mobility.sumo_state``), so it is always the first SUMO session of its process and
leaves the run's process one libsumo session.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from .netgen import DEFAULT_CACHE_ROOT
from .sumo_outputs import split_files

#: bump when what is saved, or how the key is made, changes (invalidates every entry)
STATE_CACHE_VERSION = 3
#: where entries live by default: beside the generated networks (``.cache/sumo-state`` of a
#: source checkout, else ``$XDG_CACHE_HOME/sgcp-des/sumo-state``)
DEFAULT_STATE_ROOT = DEFAULT_CACHE_ROOT.parent / "sumo-state"
#: options of the saving SUMO: every double written as it is
SAVE_OPTIONS = ("--save-state.precision", "17")
STATE_FILE = "state.xml.gz"
META_FILE = "meta.json"


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sumocfg_input_files(cfg_path: Path) -> list[Path]:
    """Every existing file named by an option of the sumocfg's ``<input>`` section (paths
    relative to the sumocfg's folder)."""
    root = ET.parse(cfg_path).getroot()
    out: list[Path] = []
    for section in root.iter("input"):
        for el in section:
            for name in split_files(el.get("value", "")):
                p = cfg_path.parent / name
                if p.is_file():
                    out.append(p)
    return out


def sumo_version() -> str:
    """Version of the installed libsumo (the SUMO that computes the state)."""
    try:
        return metadata.version("libsumo")
    except metadata.PackageNotFoundError:  # pragma: no cover - a dependency of the package
        return "unknown"


def state_key(command: Iterable[str], files: Iterable[Path], warmup_steps: int,
              version: str | None = None) -> str:
    """Cache key (hex SHA-256) of the state after ``warmup_steps`` SUMO steps of
    ``command`` (the SUMO command line without output redirections) over ``files``."""
    h = hashlib.sha256()
    head = {"cache_version": STATE_CACHE_VERSION, "sumo": version or sumo_version(),
            "command": list(command), "warmup_steps": int(warmup_steps)}
    h.update(json.dumps(head, sort_keys=True).encode())
    for p in sorted({Path(f).resolve() for f in files}):
        h.update(f"\n{p}\n{_file_digest(p)}".encode())
    return h.hexdigest()


@dataclass(frozen=True)
class StateEntry:
    """A checked cache entry: the state file and what the warm-up left besides SUMO's
    state (SUMO's time in s, teleports counted during the warm-up)."""

    state: Path
    time_s: float
    teleports: int


def read_entry(root: Path, key: str) -> StateEntry | None:
    """The entry of ``key`` under ``root`` if it is complete and intact, else None."""
    folder = root / key
    try:
        meta = json.loads((folder / META_FILE).read_text())
        state = folder / STATE_FILE
        if (not isinstance(meta, dict) or meta.get("key") != key
                or meta.get("version") != STATE_CACHE_VERSION
                or meta.get("sha256") != _file_digest(state)):
            return None
        return StateEntry(state=state, time_s=float(meta["time_s"]),
                          teleports=int(meta["teleports"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def new_entry_dir(root: Path) -> Path:
    """A private temporary folder under ``root`` to save a state into (see :func:`publish`)."""
    root.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=".tmp-", dir=root))


def publish(root: Path, key: str, tmp: Path, time_s: float, teleports: int) -> None:
    """Complete the entry saved in ``tmp`` (``tmp / STATE_FILE``) and move it into place
    as ``root / key``; an existing entry of the key is kept if intact, else replaced. ``tmp``
    is gone afterwards."""
    try:
        meta = {"key": key, "version": STATE_CACHE_VERSION, "time_s": float(time_s),
                "teleports": int(teleports), "sha256": _file_digest(tmp / STATE_FILE)}
        (tmp / META_FILE).write_text(json.dumps(meta, indent=1))
        final = root / key
        if final.exists() and read_entry(root, key) is None:
            shutil.rmtree(final, ignore_errors=True)  # a broken entry of ours: replaced
        try:
            os.rename(tmp, final)
        except OSError:
            pass  # another run published the same key first: theirs is as good
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def warm_up_in_child(command: list[str], steps: int, state: Path) -> StateEntry:
    """Run ``steps`` SUMO steps of ``command`` in a child process and save the final state
    to ``state``. Raises RuntimeError with SUMO's last error line on failure."""
    spec = json.dumps({"command": list(command), "steps": int(steps), "state": str(state)})
    proc = subprocess.run([sys.executable, "-m", "sgcp_des.mobility.sumo_state", spec],
                          capture_output=True, text=True, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("STATE ")]
    if proc.returncode != 0 or not lines:
        said = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
        errors = [ln for ln in said if "rror" in ln] or said[-1:]
        raise RuntimeError(" ".join(errors) or f"exit status {proc.returncode}")
    out = json.loads(lines[-1][len("STATE "):])
    return StateEntry(state=state, time_s=float(out["time_s"]),
                      teleports=int(out["teleports"]))


def _child_main(spec_json: str) -> int:
    """The child of :func:`warm_up_in_child`: warm up, save, print ``STATE {json}``."""
    import libsumo  # local: only the child needs it here

    spec = json.loads(spec_json)
    libsumo.start(spec["command"])
    try:
        sim = libsumo.simulation
        teleports = 0
        for _ in range(int(spec["steps"])):
            sim.step()
            teleports += sim.getStartingTeleportNumber()
        sim.saveState(spec["state"])
        print("STATE " + json.dumps({"time_s": sim.getTime(), "teleports": teleports}),
              flush=True)
    finally:
        libsumo.close()
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1]))
