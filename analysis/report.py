"""``sgcp-des report DIR [DIR ...] [--out FOLDER] [--format text|md|csv|json|html]
[--compare A.csv ...]``: a comparison of run and sweep directories, figures and a report file.

* **Side by side**: one column per input run, and per (case, method) group of an input sweep
  at the base point of its swept keys; rows mAP@0.3/0.5/0.7, V2V data overhead and the air
  load of every message (Mbps), CBR, deadline miss ratio, PRR at 50/100/200/300 m, and per
  message type the delivery ratio and the latency p50/p90/p99 (ms). Cells are the mean over
  seeds with its 95 % Student-t interval clipped to the feasible range (ratios in [0, 1],
  rates and latencies >= 0), and n (seeds) is shown; a sweep group of fewer than 3 seeds gets
  a warning. Combined figures, one per message type and labelled with it: latency CDFs and
  PRR vs distance (broadcast types with receptions), and the load by message type.
* **Per input** (below the comparison): a run directory's PRR at 50/100/200/300 m (from
  receptions.parquet, else its metrics), channel load, mAP, protocol and cluster statistics,
  overhead and latency by message type, with its figures; a sweep's mAP and overhead per
  method, each swept factor (x ticks at the design points), PRR and CBR per method, overhead
  and latency figures. The paper's Table II (with the paper's values in brackets and its bar
  figure) only for a reproduction sweep: one whose file says ``paper = "table_ii"`` in
  ``[sweep]``.

Everything goes into ``--out`` (default: a new folder ``reports/<input name>``, made unique
with ``-2``, ``-3`` ...), created under the rules of :mod:`sgcp_des.experiments.outdir`, and
never into an input directory: ``report.<txt|md|csv|json|html>`` and the PNG figures (each
input's own figures in a sub-folder when there are several inputs). ``--compare`` overlays
PRR-vs-distance CSVs (distance, PRR) of other simulators on every PRR figure and tabulates
them at the report distances.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from scipy import stats

from sgcp_des.config import ScenarioError
from sgcp_des.experiments import store
from sgcp_des.experiments.outdir import check_out_dir, claim_dir
from sgcp_des.experiments.sweep import PAPER_FLAGS

from . import causes, plots, tables, validation
from . import report_compare as rc

#: output formats of the report file (and of the command's standard output)
FORMATS = ("text", "md", "csv", "json", "html")
EXTENSIONS = {"text": "txt", "md": "md", "csv": "csv", "json": "json", "html": "html"}
#: the sweep-file flag ([sweep] paper = ...) marking the reproduction of the paper's table
REPRODUCTION_FLAG = PAPER_FLAGS[0]
#: fewer seeds than this per sweep group: the report warns that its intervals mean little
MIN_SEEDS = 3
#: default parent folder of reports
REPORTS_DIR = Path("reports")

_CLUSTER_KEYS = ("formation_iterations.mean", "pdpg_iterations.mean",
                 "cluster.lifetime_s_mean", "cluster.reconfigurations_per_s")


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _fixed(x: float, digits: int) -> str:
    """``x`` with ``digits`` decimals; a value that rounds to zero prints without a sign
    (``-0.0001`` as ``0.000``, not ``-0.000``)."""
    text = f"{x:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def _fmt(v: Any, digits: int = 3) -> str:
    x = _num(v)
    return "-" if x is None or not math.isfinite(x) else _fixed(x, digits)


def _pm(mean: float, ci: float, digits: int = 3) -> str:
    """``mean ± half`` of a difference (paired differences are not clipped)."""
    if mean is None or not math.isfinite(mean):
        return "-"
    if ci is None or not math.isfinite(ci):
        return _fixed(mean, digits)
    return f"{_fixed(mean, digits)} ± {ci:.{digits}f}"


def _frame_text(df: pd.DataFrame, indent: str = "  ") -> str:
    text = df.to_string(index=False, float_format=lambda x: f"{x:.3f}", na_rep="-")
    return "\n".join(indent + ln for ln in text.splitlines())


def _compare_rows(compare: Mapping[str, pd.DataFrame]) -> list[str]:
    lines = []
    for label, c in compare.items():
        vals = tables.interpolate_prr(c, tables.PRR_DISTANCES_M)
        cells = ", ".join(f"{d:g} m {_fmt(v)}" for d, v in
                          zip(tables.PRR_DISTANCES_M, vals, strict=True))
        lines.append(f"  {label} (CSV, interpolated): {cells}")
    return lines


def _label(method: str) -> str:
    return tables.METHOD_LABELS.get(method, method)


# --------------------------------------------------------------------------- one run


#: the periodic status message: PRR is reported for it alone when the run has it (fixed size
#: and MCS, the PRR of TR 37.885); otherwise for every broadcast type
STATUS_TYPE = "beacon"


def _run_pairs(rd: store.RunDir) -> pd.DataFrame | None:
    """Broadcast (packet, receiver) pairs of a run: beacons when present, else every
    broadcast type. None without a receptions table."""
    rec = rd.table("receptions", columns=["t_us", "rx", "msg_id", "msg_type", "distance_m",
                                          "delivered"])
    if rec is None:
        return None
    msg = rd.table("messages", columns=["msg_id", "msg_type", "dst"])
    tx = rd.table("transmissions", columns=["msg_id", "retx"]) if rd.has_table(
        "transmissions") else None
    types = None
    if msg is not None:
        types = tables.broadcast_types(msg)
        if STATUS_TYPE in types:
            types = [STATUS_TYPE]
    pairs = tables.broadcast_pairs(rec, msg, tx, msg_types=types)
    pairs.attrs["msg_types"] = sorted(pairs["msg_type"].unique()) if len(pairs) else []
    return pairs


def _run_head(path: Path, rd: store.RunDir) -> list[str]:
    info = rd.info
    head = [f"method {rd.method}", f"seed {rd.seed}"]
    if rd.scenario.get("name"):
        head.append(f"scenario {rd.scenario['name']}")
    sim_s, wall_s = _num(info.get("sim_s")), _num(info.get("wall_s"))
    if sim_s is not None:
        head.append(f"{sim_s:g} s simulated")
    if wall_s is not None:
        head.append(f"{wall_s:.1f} s wall")
        if sim_s and wall_s > 0:
            head.append(f"real-time factor {sim_s / wall_s:.2f}")
    return [f"Run {path}", "  " + ", ".join(head)]


def _run_prr(rd: store.RunDir, fig_dir: Path, compare: Mapping[str, pd.DataFrame],
             bin_m: float) -> tuple[list[str], pd.DataFrame | None]:
    lines = []
    counts = None
    pairs = _run_pairs(rd)
    points = tables.prr_metrics(rd.flat_metrics)
    kinds = "broadcast"
    if pairs is not None and not pairs.empty:
        at = tables.prr_at(pairs, bin_m=bin_m)
        kinds = ", ".join(pairs.attrs.get("msg_types", [])) or "broadcast"
        lines.append(f"PRR of {kinds} broadcasts (receptions.parquet, {len(pairs)} packet x "
                     f"receiver pairs; d ± {bin_m / 2:g} m, 95 % Wilson CI):")
        for r in at.itertuples():
            lines.append(f"  {r.distance_m:5.0f} m: {_fmt(r.prr)} [{_fmt(r.ci_lo)}, "
                         f"{_fmt(r.ci_hi)}] (n={r.n})")
        counts = tables.prr_counts(pairs, bin_m)
    elif points:
        kinds = STATUS_TYPE
        lines.append("PRR (metrics.json): " + ", ".join(f"{d:g} m {_fmt(v)}"
                                                       for d, v in points.items()))
    elif pairs is not None:
        lines.append("PRR: no broadcast receptions in receptions.parquet")
    else:
        lines.append("PRR: no receptions table and no prr metrics")
    if compare:
        lines += _compare_rows(compare)
    if counts is not None or points or compare:
        curves = {f"{_label(rd.method)} seed {rd.seed}":
                  tables.prr_from_counts(counts)} if counts is not None else {}
        plots.prr_vs_distance(curves, fig_dir / "prr_vs_distance.png", bin_m, compare,
                              points=None if counts is not None else {"run": points},
                              title=f"PRR vs distance of {kinds} broadcasts")
    return lines, counts


def _run_channel(rd: store.RunDir) -> list[str]:
    load = tables.channel_load(rd)
    if not load:
        return []
    parts = []
    if "cbr_mean" in load:
        parts.append(f"CBR mean {load['cbr_mean']:.3f} (TS 38.215)")
    if "resource_utilisation" in load:
        parts.append(f"slot x subchannel utilisation {load['resource_utilisation']:.3f}")
    return ["Channel: " + ", ".join(parts)]


def _run_perception(rd: store.RunDir) -> list[str]:
    flat = rd.flat_metrics
    maps = [(k, flat[k]) for k in ("map_03", "map_05", "map_07") if _num(flat.get(k))
            is not None]
    if not maps:
        return []
    lines = ["Perception: " + ", ".join(f"{plots._MAP_LABELS[k]} {_fmt(v)}"
                                        for k, v in maps)]
    ev = rd.info.get("evaluation") or {}
    if ev.get("region"):
        lines.append(f"  evaluated: egos = {ev.get('egos')}; region = "
                     f"{ev['region'].get('shape')} of {ev['region'].get('radius_m'):g} m; "
                     f"ground truth = {ev.get('ground_truth')}; ranking "
                     f"{ev.get('ranking')}; {ev.get('n_frames')} frames, "
                     f"{ev.get('n_gt')} ground-truth boxes")
    return lines


def _run_protocol(rd: store.RunDir) -> list[str]:
    flat = rd.flat_metrics
    lines = []
    extra = [(k, flat[k]) for k in ("deadline_miss_ratio", *_CLUSTER_KEYS)
             if _num(flat.get(k)) is not None]
    if extra:
        lines.append("Protocol: " + ", ".join(f"{k} {_fmt(v)}" for k, v in extra))
    clusters = rd.table("clusters")
    if clusters is not None and not clusters.empty and {"cycle", "vehicle", "leader",
                                                            "role"} <= set(clusters.columns):
        # the one definition of metrics.json: a leader with at least one member
        sizes = store.cluster_sizes(clusters)
        n_cycles = clusters["cycle"].nunique()
        singles = int((clusters["role"].astype(str) == "single").sum())
        lines.append(f"Clusters: mean size {sizes.mean():.2f} CAVs, {len(sizes) / n_cycles:.2f} "
                     f"clusters per cycle over {n_cycles} cycles (a cluster: a leader with at "
                     f"least one member; {singles / n_cycles:.2f} single CAVs per cycle)")
    return lines


def _run_traffic(rd: store.RunDir, fig_dir: Path) -> list[str]:
    lines = []
    total = _num(rd.flat_metrics.get("overhead_mbps.total"))
    ovh = tables.overhead_by_type(rd)
    if total is not None or not ovh.empty:
        lines.append(f"Overhead: total {_fmt(total)} Mbps (metrics)")
        if not ovh.empty:
            lines.append(f"  by message type (Mbps, from {ovh['source'].iloc[0]}):")
            lines.append(_frame_text(ovh[["msg_type", "mbps"]].sort_values(
                "mbps", ascending=False), "    "))
            plots.overhead_stacked(ovh.assign(method=rd.method), fig_dir /
                                   "overhead_by_type.png")
    msgs = rd.table("messages")
    if msgs is not None and not msgs.empty:
        lines.append("Latency per message type (delivered, ms):")
        lines.append(_frame_text(tables.latency_by_type(msgs), "    "))
        samples = tables.latency_samples(msgs)
        if not samples.empty:
            plots.latency_cdf(samples, fig_dir / "latency_cdf.png",
                              f"latency CDF per message type ({rd.method}, seed {rd.seed})")
    return lines


def report_run(path: Path, fig_dir: Path, compare: Mapping[str, pd.DataFrame],
               bin_m: float = tables.PRR_BIN_M) -> tuple[str, pd.DataFrame | None]:
    """Text summary and figures of one run directory. Returns the text and the run's PRR
    bin counts (None without receptions), for overlays across runs."""
    rd = store.RunDir(path)
    lines = _run_head(path, rd)
    prr_lines, counts = _run_prr(rd, fig_dir, compare, bin_m)
    lines += prr_lines
    lines += _run_channel(rd)
    lines += _run_perception(rd)
    lines += _run_protocol(rd)
    lines += _run_traffic(rd, fig_dir)
    return "\n".join(lines), counts


# --------------------------------------------------------------------------- sweeps


def is_reproduction(meta: Mapping[str, Any]) -> bool:
    """Whether a sweep (its ``sweep.json``) reproduces the paper's Table II: its sweep file
    says ``paper = "table_ii"`` in ``[sweep]``."""
    spec = meta.get("spec") or {}
    head = spec.get("sweep") if isinstance(spec, Mapping) else None
    return isinstance(head, Mapping) and head.get("paper") == REPRODUCTION_FLAG


def _ci_cell(r: Mapping[str, Any], m: str, digits: int) -> str:
    return rc.cell(r.get(m, math.nan), r.get(f"{m}_lo", math.nan), r.get(f"{m}_hi", math.nan),
                   digits)


def _table_ii_text(t2: pd.DataFrame, paper: bool) -> list[str]:
    """mAP and V2V data overhead per method (mean [clipped 95 % CI], n seeds); with the
    paper's value in brackets for the reproduction sweep."""
    cols = ["mAP@0.3", "mAP@0.5", "mAP@0.7", "V2V data (Mbps)"]
    rows = []
    for r in t2.to_dict("records"):
        row = {"method": _label(r["method"])}
        for name, m in zip(cols, tables.TABLE_II_METRICS, strict=True):
            text = _ci_cell(r, m, 2 if m.startswith("overhead") else 3)
            if paper:
                p = r.get(f"paper_{m}", math.nan)
                text += f" [{p:g}]" if p is not None and math.isfinite(p) else " [-]"
            row[name] = text
        row["n"] = str(int(r["n"]))
        rows.append(row)
    return [_frame_text(pd.DataFrame(rows))]


_SPLIT_LABELS = {"v2v_data": "V2V data", "point_cloud": "point clouds",
                 "detections": "detections", "control": "control", "v2i": "V2I"}


def _overhead_split_text(rows: pd.DataFrame) -> list[str]:
    """Overhead as the paper defines it (V2V data) beside control and V2I traffic, Mbps."""
    s = tables.summarize(rows, tables.OVERHEAD_SPLIT, ("method",))
    if s.empty:
        return []
    cols = [k for k in tables.OVERHEAD_SPLIT if k in set(s["metric"])]
    table = []
    for method in sorted(s["method"].unique(), key=rc.method_key):
        sm = s[s["method"] == method].set_index("metric")
        row = {"method": _label(method)}
        for c in cols:
            row[_SPLIT_LABELS[c.split(".", 1)[1]]] = (
                rc.cell(sm.at[c, "mean"], sm.at[c, "ci_lo"], sm.at[c, "ci_hi"], 2)
                if c in sm.index else "-")
        row["n"] = str(int(sm["n"].max()))
        table.append(row)
    return ["  overhead (Mbps, mean [95 % CI] over seeds):", _frame_text(pd.DataFrame(table))]


_PAIRED = ("map_03", "map_05", "map_07", "overhead_split_mbps.v2v_data")
_PAIRED_HEAD = ("d mAP@0.3", "d mAP@0.5", "d mAP@0.7", "d V2V data (Mbps)")


def _paired_table(d: pd.DataFrame, column: str, label: Any) -> str:
    rows = []
    for value in dict.fromkeys(d[column]):
        dm = d[d[column] == value].set_index("metric")
        row = {column: label(value)}
        for head, m in zip(_PAIRED_HEAD, _PAIRED, strict=True):
            row[head] = (_pm(dm.at[m, "mean"], dm.at[m, "ci"],
                             2 if m.startswith("overhead") else 3) if m in dm.index else "-")
        row["n"] = str(int(dm["n"].max()))
        rows.append(row)
    return _frame_text(pd.DataFrame(rows))


def _paired_text(rows: pd.DataFrame, reference: str = "sgcp") -> list[str]:
    """Paired differences (method - SGCP on the same seed) with 95 % intervals."""
    d = tables.paired_differences(rows, _PAIRED, reference)
    if d.empty:
        return []
    return [f"  paired differences vs {_label(reference)} (same seed = same mobility; mean ± "
            "95 % CI of the per-seed difference):", _paired_table(d, "method", _label)]


def _paired_cases_text(rows: pd.DataFrame, reference: str) -> list[str]:
    """Per method, paired differences of each case against case ``reference`` (same seed)
    on mAP and the V2V data overhead (ablations)."""
    out: list[str] = []
    for method in sorted(rows["method"].unique(), key=rc.method_key):
        sub = rows[rows["method"] == method].assign(case=lambda d: d["case"].astype(str))
        d = tables.paired_differences(sub, _PAIRED, reference, column="case")
        if d.empty:
            continue
        out.append(f"  {_label(method)}: paired differences vs case {reference} (same seed; "
                   "mean ± 95 % CI):")
        out.append(_paired_table(d, "case", str))
    return out


def _ranking_text(t2: pd.DataFrame, metric: str = "map_05") -> list[str]:
    if metric not in t2.columns:
        return []
    known = t2[t2["method"].isin(tables.PAPER_TABLE_II)].dropna(subset=[metric])
    if len(known) < 2:
        return []
    # ties in the simulated values keep the paper's order: only real inversions "differ"
    sim = known.sort_values([metric, f"paper_{metric}"], ascending=False)["method"].tolist()
    paper = known.sort_values(f"paper_{metric}", ascending=False)["method"].tolist()
    return [f"  ranking by {plots._MAP_LABELS[metric]}: simulated "
            + " > ".join(_label(m) for m in sim) + "; paper "
            + " > ".join(_label(m) for m in paper)
            + ("" if sim == paper else "  (differs)")]


@dataclass
class _Sweep:
    """What the sections of a sweep report share."""

    path: Path
    fig_dir: Path
    name: str
    meta: dict[str, Any]
    ok: pd.DataFrame
    base: pd.DataFrame
    cases: list[str]
    axes: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def multi_case(self) -> bool:
        return len(self.cases) > 1

    @property
    def groups(self) -> list[str]:
        return ["case", "method"] if self.multi_case else ["method"]

    def group_label(self, row: Mapping[str, Any]) -> str:
        m = _label(row["method"])
        return f"{row['case']} / {m}" if self.multi_case else m

    def run_dirs(self, rows: pd.DataFrame) -> list[Path]:
        dirs = [self.path / "runs" / str(r) for r in rows["run_id"]]
        return [d for d in dirs if store.is_run_dir(d)]


def _sweep_status(results: pd.DataFrame, ok: pd.DataFrame) -> list[str]:
    status = results["status"].value_counts().to_dict() if "status" in results else {}
    lines = [f"  {len(results)} runs: " + ", ".join(f"{v} {k}" for k, v in
                                                   sorted(status.items()))]
    if "status" in results.columns:
        for r in results[results["status"] == "failed"].head(5).itertuples():
            lines.append(f"  failed {r.run_id} ({r.method}, seed {r.seed}): {r.error}")
    return lines


def _sweep_methods_text(sw: _Sweep) -> list[str]:
    """mAP and V2V data overhead per method at the base point; the paper's Table II (values
    in brackets, ranking, bar figure) only for the reproduction sweep."""
    lines: list[str] = []
    paper = is_reproduction(sw.meta)
    for case in sw.cases:
        sub = sw.base[sw.base["case"].astype(str) == case]
        t2 = tables.table_ii(sub)
        has_map = any(m in t2.columns and t2[m].notna().any()
                      for m in ("map_03", "map_05", "map_07"))
        if t2.empty or not has_map:
            continue
        where = f" case {case}" if sw.multi_case else ""
        at = " at the base point of the swept parameters" if sw.axes else ""
        if paper:
            lines.append(f"Table II{where}{at} (mean [95 % CI] over n seeds; the paper's "
                         "value in brackets):")
        else:
            lines.append(f"mAP and V2V data overhead per method{where}{at} (mean [95 % CI] "
                         "over n seeds):")
        lines += _table_ii_text(t2, paper)
        if paper:
            lines += _ranking_text(t2)
        lines += _overhead_split_text(sub)
        lines += _paired_text(sub)
        if paper:
            suffix = f"_{case}" if sw.multi_case else ""
            plots.table_ii_bars(t2, sw.fig_dir / f"table_ii{suffix}.png")
    if sw.multi_case:
        lines += _paired_cases_text(sw.base, sw.cases[0] if "full" not in sw.cases
                                    else "full")
    return lines


def _factor_groups(sw: _Sweep) -> dict[str, dict[str, Any]]:
    return sw.meta.get("groups") or {
        k: {"keys": [k], "points": [[v] for v in ax.get("values", [])],
            "base": [ax.get("baseline")], "kind": ax.get("kind", "grid")}
        for k, ax in sw.axes.items()}


def _factor_text(sw: _Sweep, gname: str, grp: Mapping[str, Any],
                 groups: dict[str, dict[str, Any]]) -> list[str]:
    key = grp["keys"][0]
    if not all(k in sw.ok.columns for k in grp["keys"]):
        return []
    rows = tables.group_rows(sw.ok, gname, groups)
    s = tables.summarize(rows, ("map_03", "map_05", "map_07", "overhead_mbps.total",
                                "cbr_mean", "deadline_miss_ratio"), (key, "method"))
    if s.empty:
        return []
    with_keys = [k for k in grp["keys"] if k != key]
    label = key + (f" (with {', '.join(with_keys)})" if with_keys else "")
    lines = [f"vs {label} (other factors at their base values; mean [95 % CI], n seeds):"]
    for metric in ("map_05", "overhead_mbps.total", "cbr_mean"):
        sm = s[s["metric"] == metric]
        if sm.empty:
            continue
        sm = sm.assign(cell=[rc.cell(a, lo, hi) + f" n={n}" for a, lo, hi, n in
                             zip(sm["mean"], sm["ci_lo"], sm["ci_hi"], sm["n"], strict=True)])
        wide = sm.pivot(index=key, columns="method", values="cell").fillna("-")
        wide = wide[sorted(wide.columns, key=rc.method_key)]
        wide.columns = [_label(c) for c in wide.columns]
        lines.append(f"  {plots._MAP_LABELS.get(metric, metric)}:")
        lines.append(_frame_text(wide.reset_index(), "    "))
    xlabel = plots.param_label(key) + (f" (with {', '.join(with_keys)})" if with_keys else "")
    plots.metric_vs_param(s, key, sw.fig_dir / f"vs_{gname.replace('.', '_')}.png",
                          xlabel=xlabel)
    return lines


def _sweep_factors_text(sw: _Sweep) -> list[str]:
    groups = _factor_groups(sw)
    lines: list[str] = []
    for gname, grp in groups.items():
        lines += _factor_text(sw, gname, grp, groups)
    return lines


def _prr_cols(base: pd.DataFrame) -> list[str]:
    return sorted((c for c in base.columns if tables._PRR_KEY.match(c)),
                  key=lambda c: float(c.split(".", 1)[1]))


def _sweep_prr_cbr_text(sw: _Sweep) -> list[str]:
    prr_cols = _prr_cols(sw.base)
    if not prr_cols and "cbr_mean" not in sw.base.columns:
        return []
    s = tables.summarize(sw.base, [*prr_cols, "cbr_mean"], sw.groups)
    if s.empty:
        return []
    s = s.assign(cell=[rc.cell(a, lo, hi) for a, lo, hi in zip(s["mean"], s["ci_lo"],
                                                              s["ci_hi"], strict=True)])
    wide = s.pivot_table(index=sw.groups, columns="metric", values="cell", aggfunc="first")
    wide = wide[[c for c in [*prr_cols, "cbr_mean"] if c in wide.columns]]
    n = s.groupby(sw.groups)["n"].max()
    wide["n"] = n.reindex(wide.index).astype(int).astype(str)
    wide = wide.reset_index().sort_values("method", key=tables.method_sort_key)
    wide["method"] = wide["method"].map(_label)
    wide.columns = [f"PRR@{c.split('.', 1)[1]}m" if c in prr_cols else c
                    for c in wide.columns]
    what = " and ".join((["PRR of beacons (run metrics)"] if prr_cols else [])
                        + (["CBR"] if "cbr_mean" in sw.base.columns else []))
    return [f"{what} per " + " and ".join(sw.groups) + " (mean [95 % CI] over n seeds):",
            _frame_text(wide, "  ")]


def _sweep_prr_pooled(sw: _Sweep, compare: Mapping[str, pd.DataFrame],
                      bin_m: float) -> list[str]:
    pooled: dict[str, list[pd.DataFrame]] = {}
    pooled_at: dict[str, list[pd.DataFrame]] = {}
    kinds: set[str] = set()
    for r in sw.base.to_dict("records"):
        rd_path = sw.path / "runs" / str(r["run_id"])
        if not store.is_run_dir(rd_path):
            continue
        pairs = _run_pairs(store.RunDir(rd_path))
        if pairs is not None and not pairs.empty:
            kinds |= set(pairs.attrs.get("msg_types", []))
            pooled.setdefault(sw.group_label(r), []).append(tables.prr_counts(pairs, bin_m))
            pooled_at.setdefault(sw.group_label(r), []).append(tables.prr_at(pairs,
                                                                             bin_m=bin_m))
    points: dict[str, dict[float, float]] = {}
    prr_cols = _prr_cols(sw.base)
    if not pooled and prr_cols:
        kinds = {STATUS_TYPE}
        for key, g in sw.base.groupby(sw.groups):
            key = key if isinstance(key, tuple) else (key,)
            lab = sw.group_label({"case": key[0], "method": key[-1]})
            points[lab] = {float(c.split(".", 1)[1]): float(g[c].mean()) for c in prr_cols}
    lines = _compare_rows(compare) if compare else []
    if not (pooled or points or compare):
        return lines
    curves = {k: tables.prr_from_counts(pd.concat(v)) for k, v in pooled.items()}
    what = ", ".join(sorted(kinds)) or "broadcast"
    plots.prr_vs_distance(curves, sw.fig_dir / "prr_vs_distance.png", bin_m, compare,
                          points=points, title=f"PRR vs distance of {what} broadcasts, "
                                               f"{sw.name}")
    if pooled_at:
        lines.append(f"PRR of {what} broadcasts pooled over seeds (receptions, d ± "
                     f"{bin_m / 2:g} m, 95 % Wilson CI):")
        for k, parts in pooled_at.items():
            at = pd.concat(parts).groupby("distance_m", as_index=False)[
                ["n", "delivered"]].sum()
            lo, hi = tables.wilson_interval(at["delivered"], at["n"])
            cells = [f"{r.distance_m:g} m {_fmt(r.delivered / r.n if r.n else math.nan)}"
                     f" [{_fmt(a)}, {_fmt(b)}] (n={r.n})"
                     for r, a, b in zip(at.itertuples(), lo, hi, strict=True)]
            lines.append(f"  {k}: " + ", ".join(cells))
    return lines + validation.sweep_validation_lines(sw.meta, curves, sw.fig_dir, bin_m)


def _sweep_overhead_text(sw: _Sweep) -> list[str]:
    pre = "overhead_mbps.by_type."
    type_cols = [c for c in sw.base.columns if c.startswith(pre)]
    if not type_cols:
        return []
    long = sw.base.melt(id_vars=sw.groups, value_vars=type_cols, var_name="msg_type",
                        value_name="mbps").dropna(subset=["mbps"])
    long["msg_type"] = long["msg_type"].str[len(pre):]
    if sw.multi_case:
        long["method"] = long["case"].astype(str) + "/" + long["method"]
    if long.empty:
        return []
    plots.overhead_stacked(long, sw.fig_dir / "overhead_by_type.png")
    mean = long.pivot_table(index="msg_type", columns="method", values="mbps", aggfunc="mean")
    return ["Overhead by message type (Mbps, mean over seeds):",
            _frame_text(mean.reset_index(), "  ")]


def _sweep_latency_figures(sw: _Sweep) -> None:
    """Latency CDF per message type of each method (pooled over seeds)."""
    for method, g in sw.base.groupby("method"):
        samples = []
        for d in sw.run_dirs(g):
            m = store.RunDir(d).table("messages", columns=[
                "msg_type", "t_created_us", "t_delivered_us"])
            if m is not None and not m.empty:
                samples.append(tables.latency_samples(m))
        if samples:
            plots.latency_cdf(pd.concat(samples), sw.fig_dir / f"latency_cdf_{method}.png",
                              f"latency CDF per message type, {_label(str(method))}")


def report_sweep(path: Path, fig_dir: Path, compare: Mapping[str, pd.DataFrame],
                 bin_m: float = tables.PRR_BIN_M) -> str:
    """Text summary and figures of one sweep directory."""
    results = tables.load_results(path)
    meta = tables.load_sweep_meta(path)
    name = meta.get("name", path.name)
    lines = [f"Sweep {name} ({path})"]
    if results.empty:
        return "\n".join(lines + ["  no runs"])
    ok = tables.ok_runs(results)
    lines += _sweep_status(results, ok)
    if ok.empty:
        return "\n".join(lines)
    if "case" not in ok.columns:
        ok = ok.assign(case="")
    axes: dict[str, dict[str, Any]] = meta.get("params", {}) or {}
    sw = _Sweep(path=path, fig_dir=fig_dir, name=name, meta=meta, ok=ok,
                base=rc.base_rows(ok, axes), cases=sorted(ok["case"].astype(str).unique()),
                axes=axes)
    methods = sorted(ok["method"].unique(), key=rc.method_key)
    lines.append(f"  methods: {', '.join(methods)}; "
                 f"seeds: {', '.join(map(str, sorted(ok['seed'].dropna().unique())))}"
                 + (f"; cases: {', '.join(sw.cases)}" if sw.multi_case else ""))
    lines += _sweep_methods_text(sw)
    lines += _sweep_factors_text(sw)
    lines += _sweep_prr_cbr_text(sw)
    lines += _sweep_prr_pooled(sw, compare, bin_m)
    lines += causes.sweep_cause_lines(path, sw.base[sw.base["method"] == "beacons"], fig_dir)
    lines += _sweep_overhead_text(sw)
    _sweep_latency_figures(sw)
    return "\n".join(lines)


# --------------------------------------------------------------------------- entry


@dataclass
class Report:
    """A finished report: the comparison (long tidy table, one row per column x metric),
    the text of each input's section, the figures and warnings, and where it was written."""

    out: Path
    inputs: list[str]
    comparison: pd.DataFrame
    wide: pd.DataFrame
    sections: list[str]
    figures: list[Path]
    warnings: list[str]
    file: Path | None = None

    def render(self, fmt: str = "text") -> str:
        """The report in ``fmt`` (one of :data:`FORMATS`)."""
        if fmt not in FORMATS:
            raise ValueError(f"--format {fmt}: expected one of {', '.join(FORMATS)}")
        return _RENDER[fmt](self)


def _figure_names(r: Report) -> list[str]:
    return [p.relative_to(r.out).as_posix() for p in r.figures]


def _render_text(r: Report) -> str:
    parts = ["Comparison (mean [95 % CI, clipped to the feasible range] over n seeds):",
             rc.wide_text(r.wide)]
    parts += [f"warning: {w}" for w in r.warnings]
    for s in r.sections:
        parts += ["", s]
    parts += ["", f"Figures ({len(r.figures)}) in {r.out}"]
    return "\n".join(parts)


def _render_md(r: Report) -> str:
    parts = ["# sgcp-des report", "", "Inputs: " + ", ".join(f"`{i}`" for i in r.inputs), "",
             "## Comparison", "", "Mean [95 % CI, clipped to the feasible range] over n "
             "seeds.", "", rc.wide_markdown(r.wide), ""]
    parts += [f"> **warning**: {w}" for w in r.warnings]
    for s in r.sections:
        title = s.splitlines()[0] if s else ""
        parts += ["", f"## {title}", "", "```", *s.splitlines()[1:], "```"]
    parts += ["", "## Figures", ""] + [f"![{n}]({n})" for n in _figure_names(r)]
    return "\n".join(parts) + "\n"


def _render_csv(r: Report) -> str:
    return str(r.comparison.to_csv(index=False))


def _render_json(r: Report) -> str:
    comp = r.comparison.astype(object).where(r.comparison.notna(), None)
    doc = {"inputs": r.inputs, "comparison": comp.to_dict("records"),
           "sections": r.sections, "figures": _figure_names(r), "warnings": r.warnings}
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def _render_html(r: Report) -> str:
    import html

    secs = "".join(f"<h2>{html.escape(s.splitlines()[0])}</h2><pre>"
                   f"{html.escape(chr(10).join(s.splitlines()[1:]))}</pre>"
                   for s in r.sections if s)
    warn = "".join(f"<p class='warning'>warning: {html.escape(w)}</p>" for w in r.warnings)
    figs = "".join(f"<figure><img src='{html.escape(n)}' alt='{html.escape(n)}'>"
                   f"<figcaption>{html.escape(n)}</figcaption></figure>"
                   for n in _figure_names(r))
    return ("<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>sgcp-des report"
            "</title><style>table{border-collapse:collapse}td,th{border:1px solid #ccc;"
            "padding:2px 6px;text-align:right}img{max-width:100%}</style></head><body>\n"
            f"<h1>sgcp-des report</h1>\n<h2>Comparison</h2>\n<p>Mean [95 % CI, clipped to "
            f"the feasible range] over n seeds.</p>\n{rc.wide_html(r.wide)}\n{warn}\n{secs}\n"
            f"<h2>Figures</h2>\n{figs}\n</body></html>\n")


_RENDER = {"text": _render_text, "md": _render_md, "csv": _render_csv, "json": _render_json,
           "html": _render_html}


def _kind_of(p: Path) -> str:
    if not p.exists():
        raise ValueError(f"{p}: no such directory")
    if store.is_run_dir(p):
        return "run"
    if store.is_sweep_dir(p):
        return "sweep"
    raise ValueError(f"{p}: neither a run directory ({store.RUN_MARKER}) nor a sweep "
                     f"directory (sweep.json, results.parquet or runs/)")


def default_out(dirs: Sequence[Path], parent: Path = REPORTS_DIR) -> Path:
    """A new folder ``reports/<name>`` (``<name>-2``, ... when taken): the input's folder
    name, or the first one's ``-and-<k>-more`` for several."""
    first = dirs[0].resolve().name or "report"
    name = first if len(dirs) == 1 else f"{first}-and-{len(dirs) - 1}-more"
    out = parent / name
    k = 2
    while out.exists() or out.is_symlink():
        out = parent / f"{name}-{k}"
        k += 1
    return out


def _check_outside(out: Path, dirs: Sequence[Path]) -> None:
    """Refuse an output folder inside (or equal to) an input directory."""
    o = out.resolve()
    for d in dirs:
        r = d.resolve()
        if o == r or r in o.parents:
            raise ScenarioError(f"--out {out}: inside the input directory {d} (a report never "
                                "writes into run or sweep directories)")


def _seed_warnings(cols: Sequence[rc.Column]) -> list[str]:
    out = []
    for c in cols:
        if c.kind == "sweep" and c.n < MIN_SEEDS:
            if c.n < 2:
                what = "no interval"
            else:
                t = float(stats.t.ppf(0.975, c.n - 1))
                what = (f"its 95 % intervals are mean ± {t:.1f} s/sqrt({c.n}) (Student t, "
                        f"{c.n - 1} degree{'s' if c.n > 2 else ''} of freedom)")
            out.append(f"{c.label}: {c.n} seed{'s' if c.n != 1 else ''}: {what}; use at "
                       f"least {MIN_SEEDS} seeds")
    return out


def build_report(paths: Sequence[str | Path], compare: Sequence[str | Path] | None = None,
                 out: str | Path | None = None, bin_m: float = tables.PRR_BIN_M,
                 fmt: str = "text") -> Report:
    """Compare run/sweep directories: write figures and ``report.<ext>`` into ``out``
    (default :func:`default_out`) and return the :class:`Report`.

    Raises ValueError with a one-line message naming the path for a missing path, a folder
    that is neither a run nor a sweep directory, or an unreadable CSV; ScenarioError for an
    ``out`` the tool may not write (:mod:`sgcp_des.experiments.outdir`) or inside an input.
    """
    if not paths:
        raise ValueError("report: no run or sweep directory given")
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt}: expected one of {', '.join(FORMATS)}")
    t_start = time.time() - 1.0  # file times have a coarse resolution on some systems
    dirs = [Path(p) for p in paths]
    kinds = [_kind_of(p) for p in dirs]
    cmp = {Path(c).stem: tables.read_compare_csv(c) for c in (compare or [])}
    out_p = Path(out) if out is not None else default_out(dirs)
    _check_outside(out_p, dirs)
    check_out_dir(out_p, "report")
    labels = rc.input_labels(dirs)
    fig_dirs = ([out_p] if len(dirs) == 1 else
                [out_p / rc._safe(lab) for lab in labels])
    for d in fig_dirs:
        check_out_dir(d, "report")
    claim_dir(out_p, "report")
    sections = []
    for p, kind, fig_dir in zip(dirs, kinds, fig_dirs, strict=True):
        claim_dir(fig_dir, "report")
        text = (report_run(p, fig_dir, cmp, bin_m)[0] if kind == "run"
                else report_sweep(p, fig_dir, cmp, bin_m))
        sections.append(text)
    cols = rc.columns_of(dirs, kinds)
    comp = rc.comparison_frame(cols)
    if len(cols) > 1:
        rc.combined_figures(cols, out_p, bin_m, cmp)
    warns = _seed_warnings(cols)
    for w in warns:
        warnings.warn(w, stacklevel=2)
    # only this report's figures (an earlier report in the same folder may have left others)
    figures = [f for f in sorted(out_p.rglob("*.png")) if f.stat().st_mtime >= t_start]
    rep = Report(out=out_p, inputs=[str(p) for p in dirs], comparison=comp,
                 wide=rc.wide(comp, [c.label for c in cols]), sections=sections,
                 figures=[f for f in figures if not f.name.startswith(".")], warnings=warns)
    rep.file = out_p / f"report.{EXTENSIONS[fmt]}"
    store.atomic_write_text(rep.file, rep.render(fmt))
    return rep


def report(paths: Sequence[str | Path], compare: Sequence[str | Path] | None = None,
           out: str | Path | None = None, bin_m: float = tables.PRR_BIN_M,
           fmt: str = "text") -> str:
    """:func:`build_report` and return the report rendered in ``fmt`` (what the command
    prints)."""
    return build_report(paths, compare, out, bin_m, fmt).render(fmt)
