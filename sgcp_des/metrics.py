"""Run metrics computed from the trace tables (``metrics.json``) and a printable summary.

Definitions (also in the README):
* ``prr.<d>``: packet reception ratio of broadcast status messages (``beacon``) at distance d,
  over the (TB, receiver) pairs whose distance lies in [d - 5 m, d + 5 m) (10 m bins);
  half-duplex losses count as losses, as in the 3GPP PRR definition (TR 37.885).
* ``overhead_mbps``: air payload (TB bytes, retransmissions included) of every transmission
  after warm-up, divided by the measured duration; total and by message type. This is the
  paper's "aggregate data volume transmitted over all V2V links divided by the duration".
* ``overhead_split_mbps``: the same air bytes split as the paper defines its overhead
  (:func:`overhead_split`): ``v2v_data`` (point clouds and detections between vehicles: the
  paper's "system communication overhead"), ``control`` (beacons, formation, PDPG claims,
  grants) and ``v2i`` (FullPerception's requests to and assignments from the RSU), each
  over the measured time; ``v2v_data`` is further split into ``point_cloud`` and
  ``detections``.
* ``latency_ms.<type>``: creation -> complete delivery of messages, percentiles.
* ``cbr_mean``: mean over radios and samples (every cycle) of the TS 38.215 CBR.
* Ratios: each is a count over one population divided by the size of that population, so it
  lies in [0, 1] (NaN, i.e. ``null`` in ``metrics.json``, when the population is empty):
  ``delivery_ratio.<type>``, ``late_ratio.{by_type,by_phase}.<name>`` and
  ``lost_ratio.{by_type,by_phase}.<name>`` over the (message, destination) rows of the
  messages table (late: delivered after the packet's deadline; lost: never delivered;
  ``delivery_ratio = 1 - lost_ratio``); ``deadline_miss_ratio`` over the items due at a cycle
  deadline, see :func:`deadline_ratios`.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
import pandas as pd

from .config import Scenario
from .metrics_kernels import latency_bins, tally_pass
from .protocol.ratios import deadline_ratios, ratio
from .trace import Table, TraceSinks

__all__ = ["RunView", "compute_metrics", "deadline_ratios", "late_lost_ratios", "prr_at",
           "ratio", "summary_lines", "transmission_metrics", "warm_up"]


class _Counters(Protocol):
    @property
    def stats(self) -> dict[str, Any]: ...


class RunView(Protocol):
    """What :func:`compute_metrics` reads of a finished run (the simulation driver)."""

    scenario: Scenario
    sinks: TraceSinks
    end_us: int
    warmup_us: int
    counters: dict[str, int]
    cbr_samples: list[float]

    @property
    def sidelink(self) -> _Counters: ...

PRR_DISTANCES_M = (50, 100, 200, 300)

#: protocol phase of each message type (for per-phase latency percentiles)
PHASES = {
    "beacon": "beacon",
    "join_request": "formation", "join_accept": "formation", "join_reject": "formation",
    "leave": "formation", "cluster_update": "formation",
    "density_claim": "pdpg", "grant": "grant",
    "blind_spot_request": "request", "upload_assignment": "grant",
    "point_cloud": "upload", "detections": "detections",
}


def prr_at(receptions: pd.DataFrame, distances=PRR_DISTANCES_M, half_bin_m: float = 5.0,
           msg_type: str = "beacon") -> dict[str, float]:
    """PRR of ``msg_type`` broadcasts in [d - half_bin, d + half_bin) for each distance d."""
    rx = receptions[receptions["msg_type"] == msg_type] if len(receptions) else receptions
    out: dict[str, float] = {}
    if len(rx) == 0:
        return out
    d = rx["distance_m"].to_numpy()
    ok = rx["delivered"].to_numpy().astype(bool)
    for dist in distances:
        m = (d >= dist - half_bin_m) & (d < dist + half_bin_m)
        if m.any():
            out[str(dist)] = float(ok[m].mean())
    return out


def _value_counts(col: pd.Series) -> dict[str, int]:
    """Occurrences of each value of the categorical column ``col``, most frequent first
    (ties in order of first appearance): ``col.astype(str).value_counts()`` computed on the
    category codes, without building a string per row."""
    if not isinstance(col.dtype, pd.CategoricalDtype):
        return {str(k): int(v) for k, v in col.astype(str).value_counts().items()}
    codes = np.asarray(col.cat.codes, dtype=np.int64)
    if codes.size and codes.min() < 0:  # missing values: keep the string path ("nan")
        return {str(k): int(v) for k, v in col.astype(str).value_counts().items()}
    cats = col.cat.categories
    present, first, counts = np.unique(codes, return_index=True, return_counts=True)
    order = np.argsort(first, kind="stable")  # order of first appearance
    present, counts = present[order], counts[order]
    order = np.argsort(-counts, kind="stable")  # most frequent first, ties kept
    return {str(cats[present[i]]): int(counts[i]) for i in order}


def percentiles_of_counts(values: np.ndarray, counts: np.ndarray,
                          q: tuple[float, ...] = (50, 90, 99)) -> list[float]:
    """``np.percentile(x, q)`` (method ``linear``) of the multiset ``x`` holding each of the
    ascending distinct ``values`` ``counts`` times, without materialising ``x``: the same
    virtual index ``(n - 1) q / 100`` and the same two-sided interpolation numpy uses, so the
    result is bit-identical (tested against numpy)."""
    n = int(counts.sum())
    cum = np.cumsum(counts)
    quant = np.true_divide(np.asarray(q, dtype=float), 100)
    virt = (n - 1) * quant
    out = []
    for v in virt:
        lo = int(np.floor(v))
        hi = min(lo + 1, n - 1)
        lo = min(lo, n - 1)  # at the top numpy takes the last value twice
        a = values[np.searchsorted(cum, lo, side="right")]
        b = values[np.searchsorted(cum, hi, side="right")]
        t = v - np.floor(v)
        d = b - a
        out.append(float(b - d * (1 - t)) if t >= 0.5 else float(a + d * t))
    return out


def _percentiles_of_counts(values: np.ndarray, counts: np.ndarray) -> dict[str, float]:
    """p50, p90, p99 and n of the multiset (``values``, ``counts``); empty when empty."""
    if values.size == 0:
        return {}
    p = percentiles_of_counts(values, counts)
    return {"p50": p[0], "p90": p[1], "p99": p[2], "n": int(counts.sum())}


#: a message type's latency parts merged into one beyond this many (MessageTally)
_MAX_PARTS = 64
#: widest value range (us) :func:`distinct_counts` counts by bins instead of sorting
_MAX_BINS = 1 << 22


def distinct_counts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(x, return_counts=True)`` of float values: by one bincount when they are
    whole numbers over a range of at most :data:`_MAX_BINS` (delivery latencies in us), by
    sorting otherwise; the same arrays either way (tested)."""
    if x.size:
        lo, hi = float(x.min()), float(x.max())
        if (math.isfinite(lo) and math.isfinite(hi) and hi - lo < _MAX_BINS
                and bool((x == np.floor(x)).all())):
            cnt = np.bincount((x - lo).astype(np.int64))
            nz = np.flatnonzero(cnt)
            return (nz + lo).astype(np.float64), cnt[nz].astype(np.int64)
    v, c = np.unique(x, return_counts=True)
    return v, c.astype(np.int64)


def _merge_counts(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Distinct values (ascending) and summed counts of several (values, counts) parts."""
    if len(parts) == 1:
        return parts[0]
    v, inv = np.unique(np.concatenate([p[0] for p in parts]), return_inverse=True)
    cnt = np.zeros(v.size, dtype=np.int64)
    np.add.at(cnt, inv.reshape(-1), np.concatenate([p[1] for p in parts]))
    return v, cnt


def _padded(counts: np.ndarray, k: int) -> np.ndarray:
    """Per-type int64 counts extended with zeros to ``k`` types (as they are if as long)."""
    if counts.size >= k:
        return counts
    return np.concatenate([counts, np.zeros(k - counts.size, dtype=np.int64)])


def _creation_times(t_created_us: np.ndarray) -> np.ndarray:
    """Creation times as the kernels take them: int64 (the table's type) as they are, any
    other type as float64 (what numpy converts either to when it subtracts them from the
    float64 delivery times, so the latencies are the same floats)."""
    t = np.asarray(t_created_us)
    return t if t.dtype == np.int64 else t.astype(np.float64)


def _kernel_inputs(codes: np.ndarray, t_delivered_us: Any, late: Any, t_created_us: Any
                   ) -> tuple[np.ndarray, int, np.ndarray, np.ndarray, np.ndarray]:
    """A chunk's columns as the tally kernels take them (codes int16 or int64, delivery
    times float64, flags bool, creation times per :func:`_creation_times`, none: an empty
    int64 array) and the greatest code, checked first: the kernels do no bounds check, so
    a negative code or a column of another length raises ``ValueError`` and codes that are
    not integers ``TypeError``."""
    if codes.ndim != 1:
        raise ValueError(f"message-type codes must be 1-D, not of shape {codes.shape}")
    if codes.dtype.kind not in "iu":
        raise TypeError(f"message-type codes must be integers, not {codes.dtype}")
    cmin, cmax = int(codes.min()), int(codes.max())
    if cmin < 0:
        raise ValueError(f"message-type codes must be >= 0 (got {cmin})")
    if codes.dtype != np.int16:  # the tables' codes are int16: one compiled signature
        codes = codes.astype(np.int64)
    t_del = np.asarray(t_delivered_us, dtype=np.float64)
    late_b = np.asarray(late, dtype=np.bool_)
    t_cre = (_creation_times(t_created_us) if t_created_us is not None
             else np.zeros(0, dtype=np.int64))
    for name, v in (("t_delivered_us", t_del), ("late", late_b)) + (
            (("t_created_us", t_cre),) if t_created_us is not None else ()):
        if v.shape != codes.shape:
            raise ValueError(f"{name} has shape {v.shape}, the codes {codes.shape}")
    return codes, cmax, t_del, late_b, t_cre


def warm_up() -> None:
    """Load (or compile) the message-tally kernels for the messages table's column types
    (int16 codes, float64 delivery times, bool flags, int64 creation times), so the end of a
    run does not."""
    tally = MessageTally()
    tally.add(np.zeros(2, dtype=np.int16), np.array([1.0, np.nan]), np.zeros(2, dtype=bool),
              np.zeros(2, dtype=np.int64))


class MessageTally:
    """Streaming aggregates of the messages table, chunk by chunk (:meth:`add`), for the
    message metrics (:meth:`metrics`): rows, lost and late rows per message type and the
    distribution of the delivery latency (us, as distinct values with counts, so percentiles
    stay exact) per type. Memory grows with the number of distinct latencies, not rows."""

    def __init__(self) -> None:
        self.rows = np.zeros(0, dtype=np.int64)
        self.lost = np.zeros(0, dtype=np.int64)
        self.late = np.zeros(0, dtype=np.int64)
        self._lat: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}

    def add(self, codes: np.ndarray, t_delivered_us: np.ndarray, late: np.ndarray,
            t_created_us: np.ndarray | None = None) -> None:
        """One chunk: message-type codes (integers >= 0), delivery times (us, NaN: lost), the
        ``late`` flags and, for latencies, the creation times (us), all of one length
        (``ValueError`` otherwise, ``TypeError`` for codes that are not integers: the kernels
        do no bounds check).

        The counts and each type's latency range come from one compiled pass
        (:func:`~sgcp_des.metrics_kernels.tally_pass`), the latency counts of the types whose
        latencies are whole numbers from a second
        (:func:`~sgcp_des.metrics_kernels.latency_bins`, one flat array of at most
        :data:`_MAX_BINS` counts, as wide as :func:`distinct_counts`' bincount): the values
        and counts :func:`distinct_counts` gives, without a dozen numpy passes and
        temporaries per chunk. Types with fractions, non-finite or wider latencies, or that
        do not fit in the flat array, go through :func:`distinct_counts` itself."""
        codes = np.asarray(codes)
        if codes.size == 0:
            return
        codes, cmax, t_del, late_b, t_cre = _kernel_inputs(codes, t_delivered_us, late,
                                                           t_created_us)
        k = max(cmax + 1, self.rows.size)
        lat_on = t_created_us is not None
        rows, lost, late_n, lo, hi, whole = tally_pass(codes, t_del, late_b, t_cre, k, lat_on)
        for name, add in (("rows", rows), ("lost", lost), ("late", late_n)):
            setattr(self, name, _padded(getattr(self, name), k) + add)
        if not lat_on:
            return
        delivered = rows - lost
        binned = np.full(k, -1, dtype=np.int64)  # offset of each binned type's counts
        width = 0
        slow = []
        for c in np.flatnonzero(delivered).tolist():
            # distinct_counts' condition for its bincount, on the type's latencies; the flat
            # array stays within _MAX_BINS counts (peak memory of one distinct_counts)
            span = int(hi[c] - lo[c]) + 1 if whole[c] and hi[c] - lo[c] < _MAX_BINS else 0
            if span and width + span <= _MAX_BINS:
                binned[c] = width
                width += span
            else:
                slow.append(c)
        if width:  # its counts freed (on return) before distinct_counts' own bincount
            self._add_bins(latency_bins(codes, t_del, t_cre, lo, binned, width), binned, lo, hi)
        if slow:  # the same values and counts by distinct_counts (bincount or sorting)
            ok_all = ~np.isnan(t_del)
            for c in slow:
                ok = (codes == c) & ok_all
                self._add_part(c, distinct_counts(t_del[ok] - t_cre[ok]))

    def _add_bins(self, cnt: np.ndarray, offset: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray) -> None:
        """The latency parts of the binned types (``offset[c] >= 0``) from the flat counts
        ``cnt`` of :func:`~sgcp_des.metrics_kernels.latency_bins` (copies: ``cnt`` is not
        kept)."""
        for c in np.flatnonzero(offset >= 0).tolist():
            part = cnt[offset[c]:offset[c] + int(hi[c] - lo[c]) + 1]
            nz = np.flatnonzero(part)
            self._add_part(c, ((nz + lo[c]).astype(np.float64), part[nz]))

    def _add_part(self, code: int, part: tuple[np.ndarray, np.ndarray]) -> None:
        """Distinct latencies (us) of delivered rows of type ``code`` and their counts."""
        if not part[0].size:
            return
        parts = self._lat.setdefault(int(code), [])
        parts.append(part)
        if len(parts) > _MAX_PARTS:  # memory bounded by the distinct latencies
            parts[:] = [_merge_counts(parts)]

    def _latency(self, members: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Distinct latencies (ms, ascending) and their counts over the types ``members``."""
        parts = [p for c in members for p in self._lat.get(c, [])]
        if not parts:
            return np.zeros(0), np.zeros(0, dtype=np.int64)
        v, cnt = _merge_counts(parts)
        return v / 1000.0, cnt

    def _groups(self, categories: list[str]) -> list[tuple[str, str, list[int]]]:
        """(``by_type`` / ``by_phase``, name, member codes) of every type and phase present,
        each sorted by name."""
        present = [c for c in range(self.rows.size) if self.rows[c] > 0]
        by_type = sorted(present, key=lambda c: categories[c])
        phases: dict[str, list[int]] = {}
        for c in present:
            phases.setdefault(PHASES.get(categories[c], "other"), []).append(c)
        return ([("by_type", categories[c], [c]) for c in by_type]
                + [("by_phase", p, phases[p]) for p in sorted(phases)])

    def late_lost(self, categories: list[str]) -> dict[str, Any]:
        """``late_ratio`` and ``lost_ratio`` by type and phase (:func:`late_lost_ratios`)."""
        out: dict[str, Any] = {"late_ratio": {"by_type": {}, "by_phase": {}},
                               "lost_ratio": {"by_type": {}, "by_phase": {}}}
        for where, name, members in self._groups(categories):
            n = int(self.rows[members].sum())
            out["late_ratio"][where][name] = ratio(int(self.late[members].sum()), n)
            out["lost_ratio"][where][name] = ratio(int(self.lost[members].sum()), n)
        return out

    def metrics(self, categories: list[str]) -> dict[str, Any]:
        """``latency_ms``, ``delivery_ratio``, the late/lost ratios and ``phase_latency_ms``
        (module doc) from the chunks added; ``categories[c]`` names type code ``c``."""
        present = [c for c in range(self.rows.size) if self.rows[c] > 0]
        m: dict[str, Any] = {
            "latency_ms": {categories[c]: _percentiles_of_counts(*self._latency([c]))
                           for c in present},
            "delivery_ratio": {categories[c]: ratio(int(self.rows[c] - self.lost[c]),
                                                    int(self.rows[c])) for c in present}}
        m.update(self.late_lost(categories))
        if int(self.rows.sum() - self.lost.sum()) > 0:
            phases = [(p, mem) for w, p, mem in self._groups(categories) if w == "by_phase"]
            m["phase_latency_ms"] = {p: _percentiles_of_counts(*self._latency(mem))
                                     for p, mem in phases
                                     if int(self.rows[mem].sum() - self.lost[mem].sum())}
        return m


def late_lost_ratios(msg: pd.DataFrame) -> dict[str, Any]:
    """``late_ratio`` and ``lost_ratio`` by message type and by protocol phase over the
    (message, destination) rows of the messages table: lost = never delivered, late =
    delivered after the packet's deadline; each share of the rows of its type/phase."""
    types = msg["msg_type"]
    if not isinstance(types.dtype, pd.CategoricalDtype) or bool(
            (np.asarray(types.cat.codes) < 0).any()):
        types = pd.Series(pd.Categorical(types.astype(str)))
    tally = MessageTally()
    tally.add(np.asarray(types.cat.codes), msg["t_delivered_us"].to_numpy(dtype=float),
              msg["late"].to_numpy().astype(bool))
    return tally.late_lost([str(c) for c in types.cat.categories])


#: message types of vehicle <-> RSU traffic (FullPerception), reported apart from V2V data
V2I_TYPES = ("blind_spot_request", "upload_assignment")


def overhead_split(tb_bytes: np.ndarray, msg_type: np.ndarray, dur_s: float
                   ) -> dict[str, float]:
    """Air bytes (TBs, retransmissions included) per second, Mbps, split into the paper's
    V2V data overhead (point clouds + detections), control and V2I traffic."""
    b = np.asarray(tb_bytes, dtype=float)
    t = np.asarray(msg_type).astype(str)
    return _split_of_sums(float(b[t == "point_cloud"].sum()), float(b[t == "detections"].sum()),
                          float(b[np.isin(t, V2I_TYPES)].sum()), float(b.sum()), dur_s)


def _split_of_sums(pc_bytes: float, det_bytes: float, v2i_bytes: float, total_bytes: float,
                   dur_s: float) -> dict[str, float]:
    """:func:`overhead_split` from the byte sums of point clouds, detections, V2I types and
    all TBs."""
    mbps = 8.0 / max(float(dur_s), 1e-9) / 1e6
    pc, det, v2i, total = (pc_bytes * mbps, det_bytes * mbps, v2i_bytes * mbps,
                           total_bytes * mbps)
    return {"v2v_data": pc + det, "point_cloud": pc, "detections": det,
            "control": total - pc - det - v2i, "v2i": v2i}


def transmission_metrics(table: Table, dur_s: float) -> dict[str, Any]:
    """``overhead_mbps`` (total and by message type), ``tbs_per_s`` and
    ``overhead_split_mbps`` of a transmissions :class:`~sgcp_des.trace.Table`, from its
    type codes and TB sizes streamed chunk by chunk (no DataFrame): the values the pandas
    formulation ``frame().groupby("msg_type", observed=True)["tb_bytes"].sum() * 8 / dur_s /
    1e6`` and :func:`overhead_split` give (tested). TB sizes are whole bytes, so their sums
    are exact in any order (float64 below 2**53)."""
    cnt = np.zeros(0, dtype=np.int64)
    byt = np.zeros(0, dtype=np.int64)
    for ch in table.iter_columns(("msg_type", "tb_bytes"), reuse=True):
        codes = ch["msg_type"].astype(np.intp)
        if not codes.size:
            continue
        tb = ch["tb_bytes"]
        if tb.dtype.kind not in "iu":  # whole bytes: the int64 sums below would truncate
            raise TypeError(f"tb_bytes must be integers, not {tb.dtype}")
        k = max(int(codes.max()) + 1, cnt.size)
        c = np.bincount(codes, minlength=k)
        b = np.bincount(codes, weights=tb, minlength=k)
        cnt = _padded(cnt, k) + c
        byt = _padded(byt, k) + b.astype(np.int64)
    cats = [str(c) for c in table.categories("msg_type")]
    present = np.flatnonzero(cnt)  # observed types, in category (code) order
    by_type = byt[present] * 8 / dur_s / 1e6
    sums = {cats[c]: int(byt[c]) for c in present.tolist()}
    return {"overhead_mbps": {"total": float(np.sum(by_type)),
                              "by_type": {cats[c]: float(v) for c, v in
                                          zip(present.tolist(), by_type, strict=True)}},
            "tbs_per_s": int(cnt.sum()) / dur_s,
            "overhead_split_mbps": _split_of_sums(
                float(sums.get("point_cloud", 0)), float(sums.get("detections", 0)),
                float(sum(sums.get(t, 0) for t in V2I_TYPES)), float(byt.sum()), dur_s)}


def message_metrics(table: Table) -> dict[str, Any]:
    """The message metrics of a messages :class:`~sgcp_des.trace.Table`, streamed chunk by
    chunk (:meth:`~sgcp_des.trace.Table.iter_columns`: memory bounded by one row group, the
    table is never held whole)."""
    tally = MessageTally()
    for ch in table.iter_columns(("msg_type", "t_delivered_us", "late", "t_created_us"),
                                 reuse=True):
        tally.add(ch["msg_type"], ch["t_delivered_us"], ch["late"], ch["t_created_us"])
    return tally.metrics([str(c) for c in table.categories("msg_type")])


class ReceptionTally:
    """Streaming aggregates of the receptions table for ``prr`` and ``reception_causes``:
    per PRR bin the (TB, receiver) pairs of beacons and those delivered, per cause its count
    and first row. :meth:`metrics` equals :func:`prr_at` and :func:`_value_counts` on the
    whole table (tested), without ever holding it."""

    def __init__(self, distances=PRR_DISTANCES_M, half_bin_m: float = 5.0) -> None:
        self.distances = tuple(distances)
        self.half_bin_m = half_bin_m
        self.pairs = [0] * len(self.distances)
        self.delivered = [0] * len(self.distances)
        self.rows = 0
        self._cause_count: dict[int, int] = {}
        self._cause_first: dict[int, int] = {}

    def add(self, is_beacon: np.ndarray, distance_m: np.ndarray, delivered: np.ndarray,
            cause: np.ndarray) -> None:
        """One chunk: beacon flags, distances (m), delivery flags and cause codes."""
        n = len(cause)
        if n == 0:
            return
        d = distance_m[is_beacon]
        ok = delivered[is_beacon].astype(bool)
        for i, dist in enumerate(self.distances):
            m = (d >= dist - self.half_bin_m) & (d < dist + self.half_bin_m)
            self.pairs[i] += int(m.sum())
            self.delivered[i] += int(ok[m].sum())
        present, first, counts = np.unique(np.asarray(cause, dtype=np.int64),
                                           return_index=True, return_counts=True)
        for c, f, k in zip(present.tolist(), first.tolist(), counts.tolist(), strict=True):
            self._cause_first.setdefault(c, self.rows + f)
            self._cause_count[c] = self._cause_count.get(c, 0) + k
        self.rows += n

    def metrics(self, causes: list[str]) -> dict[str, Any]:
        """``prr`` (bins with pairs) and, when any row was added, ``reception_causes``
        (most frequent first, ties in order of first appearance); ``causes[c]`` names
        cause code ``c``."""
        out: dict[str, Any] = {"prr": {str(dist): self.delivered[i] / self.pairs[i]
                                       for i, dist in enumerate(self.distances)
                                       if self.pairs[i]}}
        if self.rows:
            order = sorted(self._cause_count,
                           key=lambda c: (-self._cause_count[c], self._cause_first[c]))
            out["reception_causes"] = {causes[c]: self._cause_count[c] for c in order}
        return out


def reception_metrics(table: Any) -> dict[str, Any]:
    """``prr`` and ``reception_causes`` of a receptions :class:`~sgcp_des.trace.Table`,
    streamed chunk by chunk (the biggest table is never held whole)."""
    tally = ReceptionTally()
    beacon: int | None = None
    for ch in table.iter_columns(("msg_type", "distance_m", "delivered", "cause"),
                                 reuse=True):
        if beacon is None:
            types = table.categories("msg_type")
            beacon = types.index("beacon") if "beacon" in types else -1
        tally.add(ch["msg_type"] == beacon, ch["distance_m"], ch["delivered"], ch["cause"])
    return tally.metrics([str(c) for c in table.categories("cause")])


def compute_metrics(sim: RunView) -> dict[str, Any]:
    """Radio-level metrics of a finished run from its trace tables and counters."""
    sinks = sim.sinks
    dur_s = max(1e-9, (sim.end_us - sim.warmup_us) / 1e6)
    m: dict[str, Any] = {"method": sim.scenario.sim.method, "seed": sim.scenario.sim.seed,
                         "measured_s": dur_s}
    if sinks["transmissions"].enabled:
        m.update(transmission_metrics(sinks["transmissions"], dur_s))
    if sinks["receptions"].enabled:
        m.update(reception_metrics(sinks["receptions"]))
    if sinks["messages"].enabled:
        m.update(message_metrics(sinks["messages"]))
    cbr = sim.cbr_samples
    if cbr:
        m["cbr_mean"] = float(np.mean(cbr))
    m["radio"] = {k: (float(v) if isinstance(v, float) else int(v))
                  for k, v in sim.sidelink.stats.items() if isinstance(v, int | float)}
    m["counters"] = dict(sim.counters)
    return m


def _fmt(v: Any, spec: str) -> str:
    """``v`` formatted with ``spec``; ``n/a`` for a metric without a population (``null`` in
    metrics.json, NaN in memory) or a missing one."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, spec)


def summary_lines(m: dict[str, Any]) -> list[str]:
    """Human-readable lines of the key metrics of one run (metrics.json as written, where a
    ratio over an empty population is ``null``)."""
    lines = [f"method {m.get('method')}  seed {m.get('seed')}  measured "
             f"{_fmt(m.get('measured_s', 0), '.1f')} s  real-time factor "
             f"{_fmt(m.get('rtf'), '.2f')}"]
    if "map_03" in m:
        lines.append(f"mAP@0.3/0.5/0.7: {_fmt(m['map_03'], '.3f')} / "
                     f"{_fmt(m['map_05'], '.3f')} / {_fmt(m['map_07'], '.3f')}")
    ov = m.get("overhead_mbps")
    if ov:
        parts = ", ".join(f"{k} {_fmt(v, '.2f')}" for k, v in sorted(
            ov["by_type"].items(), key=lambda kv: -(kv[1] or 0.0)))
        lines.append(f"overhead: {_fmt(ov['total'], '.2f')} Mbps ({parts})")
    if m.get("prr"):
        lines.append("PRR: " + ", ".join(f"{d} m {_fmt(v, '.3f')}" for d, v in m["prr"].items()))
    if "cbr_mean" in m:
        lines.append(f"channel busy ratio: {_fmt(m['cbr_mean'], '.3f')}")
    if "deadline_miss_ratio" in m:
        lines.append(f"deadline miss ratio: {_fmt(m['deadline_miss_ratio'], '.3f')}")
    cl = m.get("cluster")
    if cl:
        lines.append("clusters: " + ", ".join(f"{k} {v:.3g}" for k, v in cl.items()
                                               if isinstance(v, int | float)))
    return lines
