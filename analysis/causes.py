"""Loss causes against distance: the counterfactual cause chain of the medium
(``receptions.parquet`` column ``cause``, one per (TB, receiver)) binned by distance.

Causes, in the medium's precedence (``sgcp_des.radio.physics.loss_cause``): ``half_duplex``
(the receiver transmitted in the slot), ``out_of_range`` (mean received power below the
sensitivity), ``ok``, ``propagation`` (would fail with no other transmission in the slot),
``collision`` (fails under the slot's other transmissions, co-channel or in-band, and would
decode without them), ``sci`` (only the PSCCH was lost to that interference).

:func:`cause_counts` gives summable counts per bin (pool them over seeds), :func:`cause_shares`
the share of every cause per bin, :func:`cause_table_text` a text table and
:func:`plot_cause_shares` a stacked PNG; :func:`sweep_cause_lines` does it per case of a sweep
(the sweep report passes the runs of method ``beacons``, the radio-only validation traffic).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from sgcp_des.experiments import store
from sgcp_des.radio.types import CAUSES

#: bin width of the cause table and figure, m
CAUSE_BIN_M = 50.0
#: message type of the periodic beacons (the validation traffic)
BEACON_TYPE = "beacon"


def _codes(col: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """``col`` as (the ``str`` of each category, the row codes with -1 where missing); a
    column that is not categorical goes through ``astype(str)`` first, its missing values
    kept missing whatever the pandas version (pandas 2 would turn them into "nan")."""
    if isinstance(col.dtype, pd.CategoricalDtype):
        cats = np.array([str(c) for c in col.cat.categories], dtype=str)
        return cats, col.cat.codes.to_numpy()
    missing = col.isna().to_numpy()
    cat = col.astype(str).astype("category")
    cats = np.array([str(c) for c in cat.cat.categories], dtype=str)
    codes = cat.cat.codes.to_numpy().copy()
    codes[missing] = -1
    return cats, codes


def _labels(col: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """``col`` as (sorted unique names, index of each row's name in them, -1 where missing),
    the names being ``col.astype(str)``'s: a categorical is mapped through its categories, not
    row by row (two categories with the same ``str`` are one name)."""
    cats, codes = _codes(col)
    uniq, inv = np.unique(cats, return_inverse=True)
    idx = np.full(len(codes), -1, dtype=np.int64)
    present = codes >= 0
    idx[present] = inv[codes[present]]
    return uniq, idx


def _type_mask(col: pd.Series, msg_types: Sequence[str]) -> np.ndarray:
    """Rows whose ``str`` value is one of ``msg_types`` (a missing one is none of them)."""
    cats, codes = _codes(col)
    hit = np.isin(cats, [str(t) for t in msg_types])
    mask = np.zeros(len(codes), dtype=bool)
    present = codes >= 0
    mask[present] = hit[codes[present]]
    return mask


def _empty_counts() -> pd.DataFrame:
    return pd.DataFrame({"bin_lo_m": pd.Series(dtype=float), "bin_hi_m": pd.Series(dtype=float),
                         "cause": pd.Series(dtype=object), "n": pd.Series(dtype="int64")})


def cause_counts(receptions: pd.DataFrame, bin_m: float = CAUSE_BIN_M,
                 max_m: float | None = None,
                 msg_types: Sequence[str] | None = (BEACON_TYPE,)) -> pd.DataFrame:
    """Receptions per distance bin ``[k bin_m, (k+1) bin_m)`` and cause: ``bin_lo_m,
    bin_hi_m, cause, n`` (one row per non-empty (bin, cause), sorted by bin then cause name;
    summable across runs).

    ``receptions`` needs ``distance_m`` and ``cause`` (and ``msg_type`` when ``msg_types``
    selects types; None keeps every row). Non-finite or negative distances and missing
    causes are dropped.
    Categorical columns (as the parquet tables are read) are counted on their codes: 0.04
    instead of 0.53 CPU s at 1.2 M rows."""
    if not bin_m > 0:
        raise ValueError(f"bin width {bin_m!r} m: must be > 0")
    d = receptions["distance_m"].to_numpy(dtype=float)
    keep = np.isfinite(d) & (d >= 0)
    if msg_types is not None and "msg_type" in receptions.columns:
        keep &= _type_mask(receptions["msg_type"], msg_types)
    if max_m is not None:
        keep &= d < max_m
    names, idx = _labels(receptions["cause"])
    keep &= idx >= 0            # a missing cause is not counted (as a groupby drops it)
    if not keep.any():
        return _empty_counts()
    k = np.floor(d[keep] / bin_m).astype(np.int64)
    # one integer per (bin, cause name): sorted, it orders by bin then name
    key = k * len(names) + idx[keep]
    span = int(key.max()) + 1
    if key.min() >= 0 and span <= 4 * len(key) + 1024:  # dense keys (the usual case): no sort
        n = np.bincount(key, minlength=span)
        uk = np.flatnonzero(n)
        n = n[uk]
    else:
        uk, n = np.unique(key, return_counts=True)
    kb = uk // len(names)
    return pd.DataFrame({"bin_lo_m": kb * bin_m, "bin_hi_m": (kb + 1) * bin_m,
                         "cause": names[uk % len(names)].astype(object),
                         "n": n.astype(np.int64)})


def cause_shares(counts: pd.DataFrame) -> pd.DataFrame:
    """Share of every cause per bin from (pooled) :func:`cause_counts`: ``distance_m`` (bin
    centre), ``bin_lo_m``, ``bin_hi_m``, ``n`` (receptions in the bin), then one column per
    cause of :data:`~sgcp_des.radio.types.CAUSES` in that order, then, sorted, any other cause
    name found (run directories written before the counterfactual chain say ``sinr``); the
    shares of a bin sum to 1."""
    if counts.empty:
        cols = ["distance_m", "bin_lo_m", "bin_hi_m", "n", *CAUSES]
        return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
    wide = counts.pivot_table(index=["bin_lo_m", "bin_hi_m"], columns="cause", values="n",
                              aggfunc="sum", fill_value=0)
    names = [*CAUSES, *sorted(set(map(str, wide.columns)) - set(CAUSES))]
    for c in names:
        if c not in wide.columns:
            wide[c] = 0
    wide = wide[names].reset_index().sort_values("bin_lo_m").reset_index(drop=True)
    n = wide[names].sum(axis=1).to_numpy(dtype=float)
    out = pd.DataFrame({"distance_m": 0.5 * (wide["bin_lo_m"] + wide["bin_hi_m"]),
                        "bin_lo_m": wide["bin_lo_m"], "bin_hi_m": wide["bin_hi_m"],
                        "n": n.astype(np.int64)})
    for c in names:
        out[c] = wide[c].to_numpy(dtype=float) / n
    return out


def _cause_columns(shares: pd.DataFrame) -> list[str]:
    return [c for c in shares.columns if c not in ("distance_m", "bin_lo_m", "bin_hi_m", "n")]


def cause_table_text(shares: pd.DataFrame, indent: str = "  ") -> list[str]:
    """Text table of :func:`cause_shares`: one line per bin, shares to 3 decimals."""
    names = _cause_columns(shares)
    head = f"{indent}{'distance m':>12} {'n':>9} " + " ".join(f"{c:>12}" for c in names)
    lines = [head]
    for row in shares.to_dict("records"):
        cells = " ".join(f"{row[c]:12.3f}" for c in names)
        lines.append(f"{indent}{row['bin_lo_m']:5.0f}-{row['bin_hi_m']:<6.0f} "
                     f"{int(row['n']):9d} {cells}")
    return lines


def plot_cause_shares(shares: pd.DataFrame, path: Path, title: str) -> None:
    """Stacked bars of the cause shares per distance bin (PNG at ``path``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    x = shares["distance_m"].to_numpy(dtype=float)
    width = float((shares["bin_hi_m"] - shares["bin_lo_m"]).min()) * 0.9 if len(x) else 1.0
    bottom = np.zeros(len(x))
    colours = {"ok": "#4caf50", "half_duplex": "#9e9e9e", "out_of_range": "#795548",
               "propagation": "#2196f3", "collision": "#f44336", "sci": "#ff9800"}
    for c in _cause_columns(shares):
        v = shares[c].to_numpy(dtype=float)
        ax.bar(x, v, width=width, bottom=bottom, label=c, color=colours.get(c))
        bottom += v
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("share of receptions")
    ax.set_ylim(0.0, 1.0)
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8, ncol=3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_cause_counts(run_dir: Path, bin_m: float = CAUSE_BIN_M) -> pd.DataFrame | None:
    """:func:`cause_counts` of one run directory's receptions table (None without one)."""
    rd = store.RunDir(run_dir)
    rec = rd.table("receptions", columns=["msg_type", "distance_m", "cause"])
    if rec is None or rec.empty:
        return None
    return cause_counts(rec, bin_m)


def sweep_cause_lines(sweep_dir: Path, rows: pd.DataFrame, fig_dir: Path,
                      bin_m: float = CAUSE_BIN_M) -> list[str]:
    """Per case of a sweep (``rows``: ``run_id`` and ``case`` of the runs to pool): the
    beacon loss-cause shares against distance pooled over seeds, as text lines, plus
    ``fig_dir/causes_<case>.png`` and ``fig_dir/causes_<case>.csv``. Empty when no run has a
    receptions table with beacons."""
    lines: list[str] = []
    cases = rows["case"].astype(str) if "case" in rows.columns else pd.Series(
        [""] * len(rows), index=rows.index)
    for case in sorted(cases.unique()):
        parts = []
        for rid in rows.loc[cases == case, "run_id"]:
            p = Path(sweep_dir) / "runs" / str(rid)
            if store.is_run_dir(p):
                c = run_cause_counts(p, bin_m)
                if c is not None and not c.empty:
                    parts.append(c)
        if not parts:
            continue
        shares = cause_shares(pd.concat(parts, ignore_index=True))
        label = case or "all runs"
        safe = case.replace("/", "_") or "all"
        store.atomic_write_text(fig_dir / f"causes_{safe}.csv",
                                shares.to_csv(index=False, float_format="%.6g"))
        plot_cause_shares(shares, fig_dir / f"causes_{safe}.png",
                          f"loss causes vs distance, {label}")
        total = int(shares["n"].sum())
        lines.append(f"Loss causes of beacon receptions vs distance, {label} ({total} "
                     f"receptions pooled over {len(parts)} runs, {bin_m:g} m bins; "
                     f"{fig_dir / f'causes_{safe}.png'}):")
        lines += cause_table_text(shares)
    return lines


def share_at(shares: pd.DataFrame, distance_m: float, cause: str) -> float:
    """Share of ``cause`` in the bin containing ``distance_m`` (NaN when no such bin)."""
    sel = (shares["bin_lo_m"] <= distance_m) & (distance_m < shares["bin_hi_m"])
    return float(shares.loc[sel, cause].iloc[0]) if sel.any() else math.nan
