"""The upload data plane shared by every method: grants, their byte capacity, and how points
are packed into messages and TBs (pure functions, no SimPy).

A **grant** (:class:`GrantSpec`) is ``subch_count`` contiguous subchannels starting at
``subch_first`` in every slot of ``[slot_start, slot_start + n_slots)``, used at MCS ``mcs``.
The MAC (:meth:`sgcp_des.radio.mac.Sidelink.send_on_grant`) puts one TB spanning all the
grant's subchannels in each slot it uses; a message never shares a TB with another message
(one MAC PDU per TB, no multiplexing of SDUs), so uploads are cut into messages that each
fill one TB (:func:`pack_points`).

What a grant carries (:func:`grant_plan`):

* TB size: TS 38.214 TBS of the grant's width at ``mcs`` (PSCCH REs taken from the first
  subchannel, :meth:`sgcp_des.radio.phy.Phy.n_re`);
* new TBs: ``n_slots`` minus the HARQ reserve (:func:`harq_reserve_slots`); the reserved
  slots carry retransmissions after a NACK;
* points: each TB carries one PointCloudSegment whose size is the message header plus
  ``14 B`` (cluster, segment index and count, cell-set header) plus ``4 B`` per cell it
  touches plus ``bytes_per_point`` per point (:mod:`sgcp_des.protocol.messages`); headers
  are paid only for the messages that are actually sent.

The MCS is the one the transmitter's link adaptation picks for the link at the grant's width
(:meth:`sgcp_des.radio.mac.Sidelink.link_mcs`, SINR estimate minus the BLER-target margin);
the planner (PPS, the baselines' schedulers) computes it when it plans, writes it into the
grant, and the MAC uses exactly that MCS, so the bytes the planner counted are the bytes the
MAC carries (tested in simulation).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.stats import nbinom

from .messages import CELL_COUNT_BYTES, CELL_ID_BYTES, CELLSET_HEADER_BYTES, ID_BYTES, SEG_BYTES

if TYPE_CHECKING:
    from ..radio.phy import Phy


@dataclass(frozen=True, slots=True)
class GrantSpec:
    """``subch_count`` contiguous subchannels from ``subch_first`` in each slot of
    ``[slot_start, slot_start + n_slots)`` at MCS ``mcs``."""

    slot_start: int
    n_slots: int
    subch_first: int
    subch_count: int
    mcs: int

    def resources(self) -> list[tuple[int, int, int]]:
        """``(slot, subch_first, subch_count)`` of every slot of the grant, in slot order."""
        return [(s, self.subch_first, self.subch_count)
                for s in range(self.slot_start, self.slot_start + self.n_slots)]


@dataclass(frozen=True, slots=True)
class UploadFormat:
    """Encoded size of a PointCloudSegment: ``header_bytes + fixed_bytes + per_cell_bytes x
    cells + bytes_per_point x points`` (the constants of
    :class:`~sgcp_des.protocol.messages.PointCloudSegment`)."""

    header_bytes: int = 40
    bytes_per_point: int = 16
    fixed_bytes: int = ID_BYTES + 2 * SEG_BYTES + CELLSET_HEADER_BYTES
    per_cell_bytes: int = CELL_ID_BYTES + CELL_COUNT_BYTES

    @classmethod
    def from_config(cls, protocol) -> UploadFormat:
        """From a :class:`~sgcp_des.config.ProtocolConfig`."""
        return cls(header_bytes=int(protocol.header_bytes),
                   bytes_per_point=int(protocol.bytes_per_point))

    def message_bytes(self, n_cells: int, n_points: int) -> int:
        """Bytes of a segment with ``n_cells`` cells and ``n_points`` points."""
        return (self.header_bytes + self.fixed_bytes + self.per_cell_bytes * int(n_cells)
                + self.bytes_per_point * int(n_points))


@functools.lru_cache(maxsize=64)  # pure and costly (~1.7 ms), asked per PDPG round and link
def harq_reserve_slots(n_slots: int, bler: float, quantile: float) -> int:
    """Slots of an ``n_slots`` grant kept for HARQ retransmissions: the smallest ``r`` such
    that the retransmissions needed by the ``n_slots - r`` new TBs stay within ``r`` with
    probability ``quantile``, each transmission failing independently with probability
    ``bler`` (the link-adaptation BLER target): the retransmissions of ``n`` TBs until success
    are negative binomial NB(n, 1 - bler). ``quantile = 0`` (or ``bler = 0``) reserves
    nothing. Example: 60 slots, BLER 0.1, quantile 0.99 -> 12 slots."""
    n = int(n_slots)
    if n <= 0 or quantile <= 0.0 or bler <= 0.0:
        return 0
    for r in range(n):
        if nbinom.cdf(r, n - r, 1.0 - bler) >= quantile:
            return r
    return n - 1


@dataclass(frozen=True, slots=True)
class GrantPlan:
    """What one grant carries for one link: ``mcs``, ``width`` (subchannels), ``tb_bytes``
    (payload of one TB), ``n_tbs`` (new TBs: window slots minus the HARQ reserve)."""

    mcs: int
    width: int
    tb_bytes: int
    n_tbs: int

    @property
    def bytes(self) -> int:
        """Bytes of the grant's new TBs (what the planner counts and the MAC fills)."""
        return int(self.tb_bytes) * int(self.n_tbs)


def grant_plan(phy, mcs: int, width: int, n_slots: int, reserve_slots: int) -> GrantPlan:
    """The :class:`GrantPlan` of a grant of ``width`` subchannels over ``n_slots`` slots at
    ``mcs`` with ``reserve_slots`` kept for HARQ (``phy``: a
    :class:`~sgcp_des.radio.phy.Phy`)."""
    w = int(width)
    tb = int(phy.tb_bytes(int(mcs), w)) if w >= 1 else 0
    return GrantPlan(int(mcs), w, tb, max(0, int(n_slots) - int(reserve_slots)))


def min_useful_mcs(phy, width: int, fmt: UploadFormat) -> int:
    """Lowest MCS whose TB of ``width`` subchannels holds a message with one point (with
    the default format and 10-PRB subchannels, one subchannel needs MCS 4 or more):
    planners admit no link below it."""
    need = fmt.message_bytes(1, 1)
    for m in range(phy.max_mcs + 1):
        if int(phy.tb_bytes(m, int(width))) >= need:
            return m
    return phy.max_mcs + 1


def pack_points(counts, tb_bytes: int, n_tbs: int, fmt: UploadFormat
                ) -> list[list[tuple[int, int, int]]]:
    """Cut the points of cells (``counts[i]`` points of the i-th cell, in priority order)
    into at most ``n_tbs`` messages of at most ``tb_bytes`` each, filling each message before
    starting the next (a cell may continue in the next message and costs its cell entry in
    both). Returns, per message, ``(cell position, first point, n points)`` pieces; points
    that do not fit are left out (the lowest-priority ones)."""
    msg, pos, start, k = pack_pieces(counts, tb_bytes, n_tbs, fmt)
    out: list[list[tuple[int, int, int]]] = [[] for _ in range(int(msg[-1]) + 1 if len(msg)
                                                                 else 0)]
    for j, c, a, n in zip(msg.tolist(), pos.tolist(), start.tolist(), k.tolist(),
                          strict=True):
        out[j].append((c, a, n))
    return out


def pack_pieces(counts, tb_bytes: int, n_tbs: int, fmt: UploadFormat
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`pack_points` as arrays, one entry per piece in message order: ``(message,
    cell position, first point, n points)`` (int64 each)."""
    c = np.ascontiguousarray(np.asarray(counts, dtype=np.int64).reshape(-1))
    room0 = int(tb_bytes) - fmt.header_bytes - fmt.fixed_bytes
    return _pack(c, room0, int(fmt.per_cell_bytes), int(fmt.bytes_per_point),
                 max(0, int(n_tbs)))


@njit(cache=True)
def _pack(counts, room0, per_cell, bpp, n_tbs):
    """The greedy fill of :func:`pack_points` in one pass. A piece ends either where its
    cell ends or where its message is full, so there are at most ``len(counts) + n_tbs``."""
    cap = counts.shape[0] + n_tbs
    msg = np.empty(cap, dtype=np.int64)
    pos_out = np.empty(cap, dtype=np.int64)
    start_out = np.empty(cap, dtype=np.int64)
    k_out = np.empty(cap, dtype=np.int64)
    n = 0
    n_msgs = 0
    pos = 0
    start = 0
    n_cells = counts.shape[0]
    while n_msgs < n_tbs and pos < n_cells:
        room = room0
        first = n
        while pos < n_cells:
            left = counts[pos] - start
            if left <= 0:
                pos += 1
                start = 0
                continue
            k = min(left, (room - per_cell) // bpp)
            if k <= 0:
                break
            msg[n] = n_msgs
            pos_out[n] = pos
            start_out[n] = start
            k_out[n] = k
            n += 1
            room -= per_cell + k * bpp
            start += k
        if n == first:
            break  # not even one point fits a TB
        n_msgs += 1
    return msg[:n], pos_out[:n], start_out[:n], k_out[:n]


def fit_counts(counts, tb_bytes: int, n_tbs: int, fmt: UploadFormat) -> tuple[int, int]:
    """``(cells, points)`` :func:`pack_points` sends: how many of the cells (in order) get at
    least one point sent, and how many points."""
    c = np.ascontiguousarray(np.asarray(counts, dtype=np.int64).reshape(-1))
    cells, points = _fit(c, int(tb_bytes) - fmt.header_bytes - fmt.fixed_bytes,
                         int(fmt.per_cell_bytes), int(fmt.bytes_per_point), max(0, int(n_tbs)))
    return int(cells), int(points)


@njit(cache=True)
def _fit(counts, room0, per_cell, bpp, n_tbs):
    """:func:`fit_counts` of the arguments of :func:`_pack`."""
    _, pos, _, k = _pack(counts, room0, per_cell, bpp, n_tbs)
    if pos.shape[0] == 0:
        return 0, 0
    return pos[-1] + 1, k.sum()


@dataclass(frozen=True, slots=True)
class LinkBudget:
    """Per-vehicle link plans a leader uses in PPS: ``tb_bytes[n, w]`` and ``mcs[n, w]`` for
    a grant of ``w`` subchannels (column 0 unused; ``tb_bytes = 0`` marks an unknown link),
    ``n_tbs`` new TBs per grant, ``fmt`` the message format."""

    tb_bytes: np.ndarray
    mcs: np.ndarray
    n_tbs: int
    fmt: UploadFormat

    @property
    def max_width(self) -> int:
        """Widest grant planned."""
        return int(self.tb_bytes.shape[1]) - 1

    def plan(self, n: int, width: int) -> GrantPlan:
        """The :class:`GrantPlan` of vehicle ``n`` at ``width`` subchannels."""
        w = int(width)
        return GrantPlan(int(self.mcs[n, w]), w, int(self.tb_bytes[n, w]), int(self.n_tbs))

    def fit(self, n: int, width: int, counts) -> tuple[int, int]:
        """``(cells, points)`` of ``counts`` (cells in priority order) vehicle ``n`` sends at
        ``width`` (:func:`fit_counts`)."""
        return fit_counts(counts, int(self.tb_bytes[n, int(width)]), self.n_tbs, self.fmt)


def link_adaptation_table(phy: Phy) -> tuple[np.ndarray, np.ndarray]:
    """``(thr_db, tb_bytes)`` (n_mcs, K + 1) of ``phy``: the decoding threshold (dB) and the
    TB bytes of every MCS and width (column 0 unused), the tables :func:`planned_links`
    reads (:attr:`Phy.threshold_db_table`, :attr:`Phy.tb_bytes_table`)."""
    return (np.ascontiguousarray(phy.threshold_db_table),
            np.ascontiguousarray(phy.tb_bytes_table, dtype=np.int64))


@njit(cache=True)
def planned_links(sinr_db, margins_db, skip, thr_db, tb_table, top, default_mcs):
    """Link adaptation of every link k (row of ``sinr_db``, dB, column w: a TB of w
    subchannels; column 0 unused) at every width: ``(mcs, tb_bytes)`` (n, W + 1) int64.

    Per link and width, what :meth:`Phy.la_mcs` and :meth:`Phy.tb_bytes` give one call at a
    time: the highest MCS <= ``top`` whose threshold ``thr_db[m, w]`` is <= ``sinr - margin``
    (thresholds need not be monotone in MCS: scanned down; 0 when none is) and its TB bytes.
    A link stops at its first width whose SINR is not finite (no estimate: the rest keep
    ``default_mcs`` and 0 bytes); a row with ``skip[k]`` (the receiver itself) too."""
    n, w1 = sinr_db.shape
    mcs = np.full((n, w1), default_mcs, dtype=np.int64)
    tb = np.zeros((n, w1), dtype=np.int64)
    for k in range(n):
        if skip[k]:
            continue
        for w in range(1, w1):
            sinr = sinr_db[k, w]
            if not np.isfinite(sinr):
                break
            target = sinr - margins_db[w]
            m = top
            while m >= 0 and not thr_db[m, w] <= target:
                m -= 1
            if m < 0:
                m = 0
            mcs[k, w] = m
            tb[k, w] = tb_table[m, w]
    return mcs, tb


@njit(cache=True)
def points_by_cell(point_cell, cells):
    """The points of each cell of ``cells`` (any order, repeats allowed): ``(counts, offsets,
    index)`` with ``index[offsets[j]:offsets[j] + counts[j]]`` the indices of the points whose
    ``point_cell`` is ``cells[j]``, ascending. The same indices as ``order[lo[j]:hi[j]]`` of a
    stable ``argsort(point_cell)`` searched for ``cells[j]`` on both sides, without sorting
    the points (one binary search of each point among the distinct cells asked)."""
    k = cells.size
    uniq = np.unique(cells)
    nu = uniq.size
    n = point_cell.size
    which = np.full(n, -1, dtype=np.int64)
    per = np.zeros(nu + 1, dtype=np.int64)
    for i in range(n):
        u = np.searchsorted(uniq, point_cell[i])
        if u < nu and uniq[u] == point_cell[i]:
            which[i] = u
            per[u + 1] += 1
    for u in range(nu):
        per[u + 1] += per[u]  # per[u]: first point of distinct cell u in ``grouped``
    grouped = np.empty(per[nu], dtype=np.int64)
    fill = per[:nu].copy()
    for i in range(n):
        u = which[i]
        if u >= 0:
            grouped[fill[u]] = i
            fill[u] += 1
    counts = np.empty(k, dtype=np.int64)
    first = np.empty(k, dtype=np.int64)
    for j in range(k):
        u = np.searchsorted(uniq, cells[j])
        counts[j] = per[u + 1] - per[u]
        first[j] = per[u]
    offsets = np.zeros(k, dtype=np.int64)
    total = 0
    for j in range(k):
        offsets[j] = total
        total += counts[j]
    index = np.empty(total, dtype=np.int64)
    for j in range(k):
        index[offsets[j]:offsets[j] + counts[j]] = grouped[first[j]:first[j] + counts[j]]
    return counts, offsets, index


@njit(cache=True)
def gather_pieces(index, offsets, pos, start, k):
    """The points of pieces ``(cell pos[q], its points start[q] .. start[q] + k[q] - 1)`` in
    piece order (:func:`pack_pieces`'s pieces; ``index``, ``offsets``: :func:`points_by_cell`
    of the cells)."""
    out = np.empty(k.sum(), dtype=np.int64)
    o = 0
    for q in range(pos.size):
        a = offsets[pos[q]] + start[q]
        for t in range(k[q]):
            out[o] = index[a + t]
            o += 1
    return out
