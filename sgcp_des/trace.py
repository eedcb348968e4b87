"""Trace points and columnar sinks.

Components declare the record type of each trace point (a frozen dataclass) and emit either
single records (:meth:`Table.add`) or whole columns at once (:meth:`Table.extend`, the hot
path: the medium emits one call per slot with numpy arrays). A :class:`Table` keeps chunks of
column arrays, never a dict per row; :meth:`Table.frame` concatenates them into a tidy pandas
DataFrame. The run attaches sinks; components never open files.

A trace level switches the big tables off: a disabled table accepts calls and drops them.

**Streaming.** Once a table holds ``chunk_rows`` rows in memory, they are written as one row
group (an Arrow IPC record batch, :data:`SPILL_OPTIONS`) of a private spill file, category
columns as their int16 codes, and dropped, so the memory a long run needs for its traces stays
bounded by a chunk per table. :meth:`TraceSinks.write` converts the spill file row group by
row group into the output ``<name>.parquet`` (codes back to categories); :meth:`Table.frame`
reads it back whole, :meth:`Table.iter_columns` one row group at a time (the message metrics
are streaming aggregates over it). The spill folder is removed when the sinks are closed or
collected.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import weakref
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .trace_kernels import repeat_into

# ----------------------------------------------------------------------------- records


@dataclass(frozen=True, slots=True)
class TransmissionRecord:
    """One transport block sent (``transmissions.parquet``)."""

    t_us: int
    slot: int
    tx: int
    msg_id: int
    msg_type: str
    subch_first: int
    subch_count: int
    tb_bytes: int
    mcs: int
    retx: int


@dataclass(frozen=True, slots=True)
class ReceptionRecord:
    """One (TB, receiver) outcome (``receptions.parquet``)."""

    t_us: int
    slot: int
    tx: int
    rx: int
    msg_id: int
    msg_type: str
    distance_m: float
    sinr_db: float
    delivered: bool
    cause: str


@dataclass(frozen=True, slots=True)
class MessageRecord:
    """One (message, destination) outcome (``messages.parquet``)."""

    msg_id: int
    msg_type: str
    src: int
    dst: int
    bytes: int
    t_created_us: int
    t_delivered_us: float  # NaN if lost
    cycle: int
    late: bool
    deadline_us: int  # the packet's deadline (absolute simulated time, us)
    drop_cause: str  # "delivered", or why not (CATEGORIES["drop_cause"])


@dataclass(frozen=True, slots=True)
class ClusterRecord:
    """One (cycle, CAV) cluster view (``clusters.parquet``)."""

    cycle: int
    vehicle: int
    cluster: int
    leader: int
    role: str


@dataclass(frozen=True, slots=True)
class DetectionRecord:
    """One detection an ego holds at the deadline (``detections.parquet``)."""

    cycle: int
    ego: int
    x: float
    y: float
    yaw: float
    length: float
    width: float
    score: float
    source: str
    truth_id: int  # the vehicle the detection came from; -1 for a false positive


@dataclass(frozen=True, slots=True)
class GroundTruthRecord:
    """One vehicle per cycle (``ground_truth.parquet``)."""

    cycle: int
    vehicle: int
    x: float
    y: float
    yaw: float
    length: float
    width: float
    is_cav: bool


TABLES: dict[str, type] = {
    "transmissions": TransmissionRecord,
    "receptions": ReceptionRecord,
    "messages": MessageRecord,
    "clusters": ClusterRecord,
    "detections": DetectionRecord,
    "ground_truth": GroundTruthRecord,
}

#: which tables each trace level keeps
LEVELS: dict[str, frozenset[str]] = {
    "full": frozenset(TABLES),
    "messages": frozenset(TABLES) - {"receptions"},
    "summary": frozenset(),
}

#: the fixed category list of every categorical column, in this order in every run, so that
#: tables of several runs concatenate (``pandas.concat``) keeping their categories. A value
#: outside its list (a new message type) is appended after them.
CATEGORIES: dict[str, tuple[str, ...]] = {
    # the protocol's message types (sgcp_des.protocol.messages.MSG_TYPES)
    "msg_type": ("beacon", "join_request", "join_accept", "join_reject", "leave",
                 "cluster_update", "density_claim", "grant", "point_cloud", "detections",
                 "blind_spot_request", "upload_assignment"),
    # the medium's (TB, receiver) outcome (sgcp_des.radio.types.CAUSES)
    "cause": ("ok", "half_duplex", "out_of_range", "propagation", "collision", "sci"),
    # why a (message, destination) was not delivered (sgcp_des.radio.mac.DROP_CAUSES)
    "drop_cause": ("delivered", "deadline", "no_resource", "cr_limit", "node_left",
                   "end_of_run", "half_duplex", "out_of_range", "propagation", "collision",
                   "sci", "not_received"),
    "role": ("leader", "member", "single"),
    # where a held detection came from (own detector, early fusion, late fusion)
    "source": ("own", "early", "late"),
}
_CATEGORICAL = set(CATEGORIES)
#: storage types narrower than the Python defaults (the receptions table has millions of rows)
_NARROW = {"slot": np.int32, "tx": np.int32, "rx": np.int32, "subch_first": np.int16,
           "subch_count": np.int16, "mcs": np.int16, "retx": np.int16,
           "distance_m": np.float32, "sinr_db": np.float32}


#: Arrow IPC options of the private spill files, which only this module reads back: the
#: column buffers as they are, LZ4-compressed, with none of parquet's page encoding (measured on
#: a 1 Mi-row messages chunk: write 120 ms as LZ4 parquet without statistics -> 45 ms, reading
#: four columns back 33 -> 30-50 ms, file 6.4 -> 7.1 MB); the output files stay parquet
SPILL_OPTIONS = pa.ipc.IpcWriteOptions(compression="lz4")


class _SpillWriter:
    """One spill segment being written: an Arrow IPC file of record batches (row groups)."""

    def __init__(self, path: Path, schema: pa.Schema) -> None:
        self._sink = pa.OSFile(str(path), "wb")
        self._writer = pa.ipc.new_file(self._sink, schema, options=SPILL_OPTIONS)

    def write_table(self, tab: pa.Table) -> None:
        """Append ``tab`` as record batches."""
        self._writer.write_table(tab)

    def close(self) -> None:
        """Write the footer and close the file (it can be read then)."""
        self._writer.close()
        self._sink.close()


def _spilled_groups(path: Path, cols: list[str] | None = None) -> Iterator[pa.Table]:
    """The row groups (record batches) of a closed spill segment, as tables (``cols``: only
    these columns)."""
    with pa.OSFile(str(path), "rb") as src:
        opts = None
        if cols is not None:  # decompress only these columns (the footer is read twice)
            names = pa.ipc.open_file(src).schema.names
            opts = pa.ipc.IpcReadOptions(included_fields=sorted(names.index(c) for c in cols))
        reader = pa.ipc.open_file(src, options=opts)
        for g in range(reader.num_record_batches):
            batch = reader.get_batch(g)
            if cols is not None:
                batch = batch.select(cols)  # in the order asked for
            yield pa.Table.from_batches([batch])


class _Const:
    """A column chunk holding one value ``n`` times (a scalar given to :meth:`Table.extend`)."""

    __slots__ = ("value", "n")

    def __init__(self, value: np.ndarray | np.generic, n: int) -> None:
        self.value = value
        self.n = n

    def __len__(self) -> int:
        return self.n


class Repeated:
    """A column given per group of rows to :meth:`Table.extend`: ``values[g]`` on each of the
    next ``counts[g]`` rows, group after group (e.g. a message's fields on the rows of all its
    destinations). The table keeps it so, one value per group, and expands it
    (:meth:`expand`) only when the column is read or spilled: the rows' memory is not written
    (and its pages not touched) for values that repeat."""

    __slots__ = ("values", "counts", "n")

    def __init__(self, values: np.ndarray, counts: np.ndarray) -> None:
        values = np.asarray(values)
        counts = np.asarray(counts)
        if values.ndim != 1 or counts.shape != values.shape or counts.dtype.kind not in "iu":
            raise ValueError(f"Repeated: values {values.shape} and integer counts "
                             f"{counts.shape} ({counts.dtype}) must be 1-D of one length")
        self.values = values
        self.counts = counts
        self.n = int(counts.sum())

    def __len__(self) -> int:
        return self.n

    def expand(self, dtype: Any = None) -> np.ndarray:
        """The column row by row: ``np.repeat(values, counts).astype(dtype)`` (a new array;
        ``dtype`` None: the values' type; negative counts raise ``ValueError``). Numeric
        values with int64 counts are expanded by one compiled pass straight into the
        result (:func:`~sgcp_des.trace_kernels.repeat_into`), without ``np.repeat``'s
        element-by-element copy."""
        v = self.values
        dt = v.dtype if dtype is None else np.dtype(dtype)
        if self._compiled(dt):
            return self.expand_into(np.empty(self.n, dtype=dt))
        return np.repeat(v, self.counts).astype(dt, copy=False)

    def _compiled(self, dt: np.dtype) -> bool:
        """Whether :func:`~sgcp_des.trace_kernels.repeat_into` expands the values into an
        array of type ``dt`` (numeric values of that type, int64 counts)."""
        return (dt == self.values.dtype and dt.kind in "biuf" and dt.isnative
                and self.counts.dtype == np.int64)

    def expand_into(self, out: np.ndarray) -> np.ndarray:
        """:meth:`expand` written into ``out`` (1-D, :attr:`n` long, the type of the rows);
        returns ``out``."""
        if out.ndim != 1 or out.size != self.n:
            raise ValueError(f"Repeated: {self.n} rows into an array of shape {out.shape}")
        if not self._compiled(out.dtype) or not out.flags.c_contiguous:
            out[:] = self.expand(out.dtype)
        elif repeat_into(self.values, self.counts, out) < 0:
            raise ValueError("Repeated: negative counts")
        return out


class _Slice(Mapping[str, np.ndarray]):
    """A chunk of :meth:`Table.extend_chunks`: rows ``a .. b - 1`` of the arrays ``cols``
    (one per column), sliced when a column is read: a ColumnBuffer's write of thousands of
    commits makes one object per commit, not a dict of ten slices each."""

    __slots__ = ("cols", "a", "b")

    def __init__(self, cols: dict[str, np.ndarray], a: int, b: int) -> None:
        self.cols = cols
        self.a = a
        self.b = b

    def __getitem__(self, col: str) -> np.ndarray:
        return self.cols[col][self.a:self.b]

    def __iter__(self) -> Iterator[str]:
        return iter(self.cols)

    def __len__(self) -> int:
        return len(self.cols)


#: a chunk of a table: its column parts by name
_Chunk = Mapping[str, np.ndarray | _Const | Repeated]


class Table:
    """Columnar, chunked sink for one record type.

    String columns that name a category (``msg_type``, ``cause``, ``role``, ``source``) are
    stored as small integer codes with one vocabulary per table, so a row costs a few tens of
    bytes and :meth:`frame` builds categoricals without touching a Python string per row."""

    def __init__(self, name: str, record: type, enabled: bool = True,
                 chunk_rows: int | None = None, spill_dir: Any = None) -> None:
        self.name = name
        self.record = record
        self.enabled = enabled
        self.columns = [f.name for f in dataclasses.fields(record)]
        self._colset = frozenset(self.columns)
        self._rows: list[tuple] = []
        self._chunks: list[_Chunk] = []
        self._vocab: dict[str, dict[str, int]] = {
            c: {v: i for i, v in enumerate(CATEGORIES[c])} for c in self.columns
            if c in _CATEGORICAL}
        self.count = 0
        #: rows kept in memory before a row group is spilled (None: never spill)
        self.chunk_rows = chunk_rows
        self._spill_dir = spill_dir  # callable returning the spill folder (made on demand)
        self._mem_rows = 0
        self._segments: list[Path] = []
        self._writer: _SpillWriter | None = None
        #: per column, the array its constant and repeated chunks are expanded into when
        #: they spill (:meth:`_spill_buffer`)
        self._spill_bufs: dict[str, np.ndarray] = {}
        #: writers holding rows back (e.g. the MAC's message rows): called before rows are read
        self._pending: list[Callable[[], None]] = []

    def add_pending(self, write: Callable[[], None]) -> None:
        """Register ``write()``, which appends the rows a writer holds back; every read (and
        spill) of the table calls it first, so buffering never hides a row."""
        self._pending.append(write)

    def add(self, rec: Any) -> None:
        """Append one record (a tuple-like dataclass instance of :attr:`record`)."""
        if self.enabled:
            self._rows.append(dataclasses.astuple(rec) if not isinstance(rec, tuple) else rec)
            self.count += 1

    def add_values(self, *values: Any) -> None:
        """Append one row given as positional values in column order (cheapest path)."""
        if self.enabled:
            self._rows.append(values)
            self.count += 1

    def vocabulary(self, col: str) -> Mapping[str, int]:
        """The live vocabulary of category column ``col`` (name -> code; codes are only ever
        added, by :meth:`code_of` and :meth:`category_lut`), as a read-only view."""
        return MappingProxyType(self._vocab[col])

    def code_of(self, col: str, value: str) -> int:
        """The category code of ``value`` in column ``col`` (added to the vocabulary)."""
        vocab = self._vocab[col]
        return vocab.setdefault(str(value), len(vocab))

    def category_lut(self, col: str, names) -> np.ndarray:
        """Codes (int16) of ``names`` in column ``col``: index it with an array of positions
        into ``names`` to get codes without touching strings per row."""
        vocab = self._vocab[col]
        try:  # every name known (the usual case): plain lookups, nothing added
            return np.array([vocab[v] for v in names], dtype=np.int16)
        except (KeyError, TypeError):  # new names (or not strings): added in order
            return np.array([self.code_of(col, v) for v in names], dtype=np.int16)

    def known_codes(self, col: str, names) -> np.ndarray | None:
        """:meth:`category_lut` of ``names`` when every name is already in the vocabulary
        of ``col``, else None (nothing added)."""
        vocab = self._vocab[col]
        try:
            return np.array([vocab[v] for v in names], dtype=np.int16)
        except (KeyError, TypeError):
            return None

    def _codes(self, col: str, value: Any, n: int) -> np.ndarray | _Const:
        """Category codes (int16) of a scalar string, an array of strings, or an integer
        array that already holds codes (from :meth:`code_of` / :meth:`category_lut`)."""
        if not isinstance(value, np.ndarray):
            return _Const(np.int16(self.code_of(col, value)), n)
        if value.dtype.kind in "iu":
            return value.astype(np.int16, copy=False)
        if len(value) and (value == value[0]).all():
            return np.full(n, self.code_of(col, value[0]), dtype=np.int16)
        uniq, inv = np.unique(value.astype(str), return_inverse=True)
        lut = self.category_lut(col, uniq)
        return lut[inv.reshape(-1)]

    def _store(self, col: str, value: Any, n: int) -> np.ndarray | _Const | Repeated:
        if isinstance(value, Repeated):
            if len(value) != n:
                raise ValueError(f"{self.name}.{col}: {len(value)} repeated rows, not {n}")
            if col in self._vocab:  # codes are per row
                return self._codes(col, value.expand(), n)
            dt = _NARROW.get(col)
            return value if dt is None else Repeated(value.values.astype(dt), value.counts)
        if col in self._vocab:
            return self._codes(col, value, n)
        dt = _NARROW.get(col)
        if not isinstance(value, np.ndarray):  # one value for every row: expanded when read
            v = np.asarray(value)
            return _Const(v.astype(dt) if dt is not None else v, n)
        return value.astype(dt, copy=False) if dt is not None else value

    def extend(self, **columns: Any) -> None:
        """Append many rows given as equal-length arrays (or scalars broadcast to them, or
        :class:`Repeated` values of groups of rows)."""
        if not self.enabled:
            return
        n = None
        for v in columns.values():
            if isinstance(v, np.ndarray) and v.ndim == 1 or isinstance(v, Repeated):
                n = len(v)
                break
        if n is None or n == 0:
            return
        self._check_columns(columns)
        self._flush_rows()
        store = self._store
        self._append_chunk({c: store(c, columns[c], n) for c in self.columns}, n)

    def _check_columns(self, columns: dict[str, Any]) -> None:
        if not columns.keys() >= self._colset:
            missing = self._colset - set(columns)
            raise KeyError(f"{self.name}: missing columns {sorted(missing)}")

    def _append_chunk(self, chunk: _Chunk, n: int) -> None:
        """Keep ``chunk`` (``n`` rows, stored) and spill when the rows in memory reach
        ``chunk_rows``."""
        self._chunks.append(chunk)
        self.count += n
        self._mem_rows += n
        if self.chunk_rows is not None and self._mem_rows >= self.chunk_rows:
            self.spill()

    def extend_chunks(self, columns: dict[str, np.ndarray], sizes: list[int]) -> None:
        """:meth:`extend` once per part of the equal-length arrays ``columns`` (parts of
        ``sizes`` rows, in order; every column given, in its storage type, see
        :meth:`storage_dtype`): the same chunks and spills, one check of the columns."""
        if not self.enabled or not sizes:
            return
        self._check_columns(columns)
        self._flush_rows()
        cols = self.columns
        a = 0
        if all(self._stored_as_is(c, columns[c]) for c in cols):
            # the usual case (a ColumnBuffer's columns): :meth:`_store` would return each
            # slice itself, so the slices are the chunk (no per-part, per-column calls),
            # each taken when read (:class:`_Slice`)
            whole = {c: columns[c] for c in cols}
            for n in sizes:
                b = a + n
                self._append_chunk(_Slice(whole, a, b), n)
                a = b
            return
        store = self._store
        for n in sizes:
            b = a + n
            self._append_chunk({c: store(c, columns[c][a:b], n) for c in cols}, n)
            a = b

    def _stored_as_is(self, col: str, value: Any) -> bool:
        """Whether :meth:`_store` keeps a 1-D array slice of ``value`` for ``col`` as it is:
        category codes and narrow columns already in their storage type
        (:meth:`storage_dtype`, what :meth:`_store` casts them to), any other column any
        array (kept as given)."""
        if not isinstance(value, np.ndarray) or value.ndim != 1:
            return False
        return (col not in self._vocab and col not in _NARROW
                or value.dtype == self.storage_dtype(col))

    def _column(self, col: str, bufs: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """Column ``col`` of the chunks held in memory, as one array (the type numpy's
        concatenation gives; a constant chunk enters as a broadcast view, never expanded
        on its own; consecutive parts of one :meth:`extend_chunks` enter as one slice).
        ``bufs``: a concatenation or expansion is written into ``bufs[col]`` (see
        :func:`_buffer`) instead of a new array."""
        parts: list[np.ndarray | _Const | Repeated] = []
        run: dict[str, np.ndarray] | None = None  # a run of consecutive slices of one write:
        a = b = 0  # its arrays and rows, not added yet
        for ch in self._chunks:
            if type(ch) is _Slice:
                if ch.cols is run and ch.a == b:
                    b = ch.b
                    continue
                if run is not None:
                    parts.append(run[col][a:b])
                run, a, b = ch.cols, ch.a, ch.b
                continue
            if run is not None:
                parts.append(run[col][a:b])
                run = None
            parts.append(ch[col])
        if run is not None:
            parts.append(run[col][a:b])
        if len(parts) == 1 and not isinstance(parts[0], _Const):
            p = parts[0]
            if not isinstance(p, Repeated):
                return p
            return p.expand() if bufs is None else p.expand_into(
                _buffer(bufs, col, p.values.dtype, p.n))
        # the concatenation, written part by part into a new array or a kept buffer, each
        # part cast to the type numpy's concatenation gives (the parts' result type: every
        # cast is safe)
        dt = np.result_type(*(p.value.dtype if isinstance(p, _Const) else
                              p.values.dtype if isinstance(p, Repeated) else p.dtype
                              for p in parts))
        n = sum(len(p) for p in parts)
        out = np.empty(n, dtype=dt) if bufs is None else _buffer(bufs, col, dt, n)
        a = 0
        for q in parts:
            b = a + len(q)
            if isinstance(q, Repeated):
                q.expand_into(out[a:b])
            else:
                out[a:b] = q.value if isinstance(q, _Const) else q
            a = b
        return out

    def _flush_rows(self) -> None:
        for write in self._pending:
            write()
        if self._rows:
            cols = list(zip(*self._rows, strict=True))
            n = len(self._rows)
            self._chunks.append({c: self._store(c, np.asarray(v) if c not in self._vocab
                                                else np.asarray(v, dtype=object), n)
                                 for c, v in zip(self.columns, cols, strict=True)})
            self._rows = []
            self._mem_rows += n

    def spill(self) -> None:
        """Write the rows held in memory as one row group (record batch) of the spill file;
        drop them."""
        self._flush_rows()
        if not self._chunks or self._spill_dir is None:
            return
        # one record batch per chunk, each column cast to its spill type on its own: the
        # chunks are never concatenated in memory (a messages chunk of 2^20 rows is ~80 MB).
        # The constant and repeated chunks are expanded into the table's spill buffers
        # (:meth:`_spill_buffer`), kept from spill to spill: the cost of writing fresh
        # memory is its first touch (page faults, ~3 us a 4 KiB page on this VM, ~36 ms for
        # the six repeated int64 columns of a 2^20-row messages spill), not the copy
        cols = self.columns
        sizes = [len(ch[cols[0]]) for ch in self._chunks]
        bufs = {c: self._spill_buffer(c, sum(sizes)) for c in cols
                if any(isinstance(ch[c], (_Const, Repeated)) for ch in self._chunks)}
        batches = []
        a = 0
        for ch, n in zip(self._chunks, sizes, strict=True):
            b = a + n
            batches.append(pa.record_batch(
                [self._spill_array(c, ch[c], bufs[c][a:b] if c in bufs else None)
                 for c in cols], names=cols))
            a = b
        tab = pa.Table.from_batches(batches)
        if self._writer is None:  # a new segment (earlier ones were closed to be read)
            path = Path(self._spill_dir()) / f"{self.name}.{len(self._segments)}.arrow"
            self._segments.append(path)
            self._writer = _SpillWriter(path, tab.schema)
        self._writer.write_table(tab)  # (written out: the buffers are free again)
        del tab, batches
        self._chunks = []
        self._mem_rows = 0

    def _spill_buffer(self, col: str, rows: int) -> np.ndarray:
        """The spill buffer of column ``col`` (spill type), at least ``rows`` long: made on
        the first spill that needs it, longer when a spill does."""
        buf = self._spill_bufs.get(col)
        if buf is None or buf.size < rows:
            buf = self._spill_bufs[col] = np.empty(rows, dtype=self._spill_dtype(col))
        return buf

    def _spill_array(self, col: str, part: np.ndarray | _Const | Repeated,
                     out: np.ndarray | None = None) -> np.ndarray:
        """One chunk's column ``col`` in its spill type (a constant or repeated chunk
        expanded, into ``out`` when given: an array of the spill type and the chunk's
        length)."""
        dt = self._spill_dtype(col)
        if isinstance(part, _Const):
            if out is None:
                return np.full(part.n, part.value, dtype=dt)
            np.copyto(out, part.value, casting="unsafe")  # what np.full does
            return out
        if isinstance(part, Repeated):
            return part.expand(dt) if out is None else part.expand_into(out)
        return part.astype(dt, copy=False)

    def _spill_dtype(self, col: str) -> Any:
        """Storage type of a column in the spill files (one schema for every row group)."""
        if col in self._vocab:
            return np.int16
        return _NARROW.get(col, _dtype_of(self.record, col))

    def storage_dtype(self, col: str) -> np.dtype:
        """The type an integer, float or bool column given to :meth:`extend` in it is stored
        without a copy (category columns: their int16 codes)."""
        return np.dtype(self._spill_dtype(col))

    @property
    def rows_in_memory(self) -> int:
        """Rows held in memory (not spilled); the table spills once they reach
        ``chunk_rows``."""
        return self._mem_rows

    @property
    def spilled(self) -> bool:
        """Whether some rows live in spill files."""
        return bool(self._segments)

    def _row_groups(self) -> Iterable[pa.Table]:
        """Every spilled row group then the rows still in memory, as tables of codes."""
        self.spill()
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        yield from self._spilled(None)

    def _spilled(self, cols: list[str] | None) -> Iterator[pa.Table]:
        """The spilled rows as tables of at least ``chunk_rows`` rows (the last one maybe
        fewer), each made of the record batches of one or more spills (not concatenated)."""
        held: list[pa.Table] = []
        rows = 0
        for path in self._segments:
            for tab in _spilled_groups(path, cols):
                held.append(tab)
                rows += tab.num_rows
                if rows >= (self.chunk_rows or 0):
                    yield pa.concat_tables(held)
                    held, rows = [], 0
        if held:
            yield pa.concat_tables(held)

    def _categories(self, col: str) -> list[str]:
        vocab = self._vocab[col]
        return sorted(vocab, key=lambda v: vocab[v])

    def categories(self, col: str) -> list[str]:
        """Vocabulary of category column ``col``: the string of each code, in code order."""
        return self._categories(col)

    def iter_columns(self, cols: Iterable[str], reuse: bool = False
                     ) -> Iterator[dict[str, np.ndarray]]:
        """Every row in order, as column chunks ``{col: array}`` (category columns as their
        int16 codes, see :meth:`categories`): each spilled row group, then the rows held in
        memory. Memory is bounded by one chunk, so streaming aggregates over a table of any
        length cost what one row group does.

        ``reuse``: a chunk's arrays are valid only until the next chunk is asked for (the
        caller keeps none of them): the row groups read back, and the concatenated or
        expanded columns in memory, are written into buffers kept for the whole iteration
        instead of new arrays (the same values and types: the cost of new memory is its first
        touch, page faults, not the copy)."""
        cols = list(cols)
        self._flush_rows()
        if self._writer is not None:  # close the open segment so it can be read
            self._writer.close()
            self._writer = None
        # a read is usually the end of the run: the spill buffers go (memory), a later spill
        # makes them again
        self._spill_bufs = {}
        bufs: dict[str, np.ndarray] | None = {} if reuse else None
        for tab in self._spilled(cols):
            if bufs is None:
                yield {c: tab.column(c).to_numpy() for c in cols}
            else:
                yield {c: _read_into(bufs, c, tab.column(c)) for c in cols}
        if self._chunks:
            yield {c: self._column(c, bufs) for c in cols}

    def _to_output(self, tab: pa.Table) -> pa.Table:
        """Category codes of a spilled row group back to dictionary-encoded strings."""
        arrays = []
        for c in self.columns:
            a = tab.column(c)
            if c in self._vocab:
                cats = pa.array(self._categories(c), type=pa.string())
                a = pa.chunked_array([pa.DictionaryArray.from_arrays(ch, cats)
                                      for ch in a.chunks],
                                     type=pa.dictionary(pa.int16(), pa.string()))
            arrays.append(a)
        return pa.table(arrays, names=self.columns)

    def write_parquet(self, path: Path) -> None:
        """Write every row to ``path`` (``<name>.parquet``), row group by row group when
        spilled (memory bounded by one row group)."""
        if not self.spilled:
            self.frame().to_parquet(path, index=False)
            return
        writer = None
        try:
            for tab in self._row_groups():
                out = self._to_output(tab)
                if writer is None:
                    writer = pq.ParquetWriter(path, out.schema)
                writer.write_table(out, row_group_size=max(out.num_rows, 1))
        finally:
            if writer is not None:
                writer.close()

    def frame(self) -> pd.DataFrame:
        """All rows as a tidy DataFrame (categorical string columns)."""
        self._flush_rows()
        if self.spilled:
            parts = list(self._row_groups())
            tab = pa.concat_tables(parts)
            data = {}
            for c in self.columns:
                arr = tab.column(c).to_numpy()
                if c in self._vocab:
                    data[c] = pd.Categorical.from_codes(arr.astype(np.int16),
                                                        categories=self._categories(c))
                else:
                    data[c] = arr
            return pd.DataFrame(data)
        if not self._chunks:
            df = pd.DataFrame({c: pd.Series(dtype=_dtype_of(self.record, c))
                               for c in self.columns})
            for c in self._vocab:
                df[c] = pd.Categorical([], categories=self._categories(c))
            return df
        data = {}
        for c in self.columns:
            arr = self._column(c)
            if c in self._vocab:
                data[c] = pd.Categorical.from_codes(arr.astype(np.int16),
                                                    categories=self._categories(c))
            else:
                data[c] = arr
        if len(self._chunks) > 1 or any(isinstance(v, (_Const, Repeated))
                                        for v in self._chunks[0].values()):
            self._chunks = [{c: (np.asarray(data[c].codes) if c in self._vocab else data[c])
                             for c in self.columns}]
        return pd.DataFrame(data)


def _buffer(bufs: dict[str, np.ndarray], col: str, dtype: Any, n: int) -> np.ndarray:
    """The first ``n`` rows of the buffer ``bufs[col]`` of type ``dtype`` (a new, longer one
    when it is shorter or of another type)."""
    buf = bufs.get(col)
    if buf is None or buf.dtype != dtype or buf.size < n:
        buf = bufs[col] = np.empty(n, dtype=dtype)
    return buf[:n]


def _read_into(bufs: dict[str, np.ndarray], col: str, arr: pa.ChunkedArray) -> np.ndarray:
    """``arr.to_numpy()`` written into the buffer ``bufs[col]`` (:func:`_buffer`): each
    chunk's values (the spill's record batches, never with nulls) concatenated; ``arr``
    with nulls or no chunks goes through ``to_numpy`` itself."""
    if arr.null_count or not arr.num_chunks:
        return arr.to_numpy()
    parts = [ch.to_numpy(zero_copy_only=False) for ch in arr.chunks]
    out = _buffer(bufs, col, parts[0].dtype, len(arr))
    if any(p.dtype != out.dtype for p in parts):
        return arr.to_numpy()
    return np.concatenate(parts, out=out)


class ColumnBuffer:
    """Rows of a :class:`Table` held back in preallocated column buffers (in the table's
    storage types: category columns as int16 codes) and written to it by one
    :meth:`Table.extend_chunks` (a chunk per commit) per ``rows`` rows, before any read of
    the table (it is the table's pending writer, :meth:`Table.add_pending`), and as soon as
    the rows held would make the table spill, or when a :meth:`reserve` would not fit in the
    buffers; each :meth:`commit` becomes one chunk of the table, so that its chunks, spills
    and row groups are those of one extend per commit.

    A writer fills ``cols[c][pos:pos + n]`` (``pos`` from :meth:`reserve`) and then calls
    :meth:`commit` with how many rows it wrote. It must be the table's only writer besides
    :meth:`Table.extend` (which writes it first)."""

    def __init__(self, table: Table, rows: int = 1 << 16) -> None:
        self.table = table
        self.enabled = bool(table.enabled)
        self._dtypes = {c: table.storage_dtype(c) for c in table.columns}
        self._rows = int(rows)
        self._n = 0
        self._sizes: list[int] = []  # rows of each commit held
        self.cols: dict[str, np.ndarray] = {}
        self._size = 0  # length of the column buffers
        self._renew(self._rows if self.enabled else 0)
        if self.enabled:
            table.add_pending(self.write)

    def _renew(self, size: int) -> None:
        """New column buffers of ``size`` rows."""
        self.cols = {c: np.empty(size, dtype=dt) for c, dt in self._dtypes.items()}
        self._size = size

    def reserve(self, n: int) -> int:
        """Room for ``n`` more rows; returns the first row they go to. When the buffers are
        too short, the rows held go to the table first (the chunks of their commits, as
        they would later) instead of being copied into longer buffers."""
        n = int(n)
        if self._n + n > self._size:
            self.write()
            if n > self._size:
                self._renew(max(n, self._rows))
        return self._n

    def commit(self, n: int) -> None:
        """``n`` rows were written from the reserved position on."""
        if n <= 0:
            return
        self._n += int(n)
        self._sizes.append(int(n))
        t = self.table
        if self._n >= self._rows or (t.chunk_rows is not None
                                     and t.rows_in_memory + self._n >= t.chunk_rows):
            self.write()

    def write(self) -> None:
        """Write the rows held to the table, in order (one :meth:`Table.extend_chunks`,
        a chunk per commit). Until then :attr:`Table.count` does not include them."""
        n = self._n
        if n == 0:
            return
        sizes = self._sizes
        self._n, self._sizes = 0, []
        if 2 * n >= self._rows:  # hand the buffers over, start new ones
            cols = {c: a[:n] for c, a in self.cols.items()}
            self._renew(self._rows)
        else:  # a few rows (a read mid-run): copies, the buffers stay
            cols = {c: a[:n].copy() for c, a in self.cols.items()}
        self.table.extend_chunks(cols, sizes)


def _dtype_of(record: type, col: str) -> str:
    hint = {f.name: f.type for f in dataclasses.fields(record)}[col]
    return {"int": "int64", "float": "float64", "bool": "bool", "str": "object"}.get(
        str(hint), "object")


class TraceSinks:
    """The run's set of tables, filtered by trace level.

    ``chunk_rows``: rows a table keeps in memory before it spills a row group to a private
    temporary folder (module doc); None keeps everything in memory."""

    def __init__(self, level: str = "full", chunk_rows: int | None = 1 << 20) -> None:
        keep = LEVELS[level]
        self.level = level
        self._tmp: str | None = None
        self._cleanup: weakref.finalize | None = None
        self.tables = {name: Table(name, rec, name in keep, chunk_rows, self._spill_dir)
                       for name, rec in TABLES.items()}

    def _spill_dir(self) -> str:
        if self._tmp is None:
            self._tmp = tempfile.mkdtemp(prefix="sgcp-des-trace-")
            self._cleanup = weakref.finalize(self, shutil.rmtree, self._tmp, True)
        return self._tmp

    def close(self) -> None:
        """Remove the spill folder (the tables' spilled rows are gone afterwards)."""
        if self._cleanup is not None:
            for t in self.tables.values():
                if t._writer is not None:
                    t._writer.close()
                    t._writer = None
            self._cleanup()

    def __getitem__(self, name: str) -> Table:
        return self.tables[name]

    def frames(self) -> dict[str, pd.DataFrame]:
        """Every enabled table as a DataFrame."""
        return {n: t.frame() for n, t in self.tables.items() if t.enabled}

    def write(self, folder: Path, names: Iterable[str] | None = None) -> None:
        """Write enabled tables as ``<name>.parquet`` into ``folder``."""
        for name, t in self.tables.items():
            if t.enabled and (names is None or name in names):
                t.write_parquet(Path(folder) / f"{name}.parquet")
