"""Global BEV grid and vehicle boxes: the spatial primitives of the perception model.

Grid (SGCP paper Sec. III-A): the plane is tiled by square cells of side
``g = PerceptionConfig.grid_m`` (10 m) aligned with the global x-y axes. Cell ``(ix, iy)``
covers ``[ix g, (ix + 1) g) x [iy g, (iy + 1) g)``; its centre is ``((ix + 1/2) g, (iy + 1/2) g)``.

**Cell ids** are ``int64`` values packing both indices::

    cell_id = ix * 2**31 + (iy + 2**30)        ix in [-2**31, 2**31), iy in [-2**30, 2**30)

so ``ix = cell_id // 2**31`` and ``iy = cell_id % 2**31 - 2**30`` (floor semantics make this
valid for negative ``ix``). Sorting ids sorts cells lexicographically by ``(ix, iy)``, and set
operations on regions are plain sorted-``int64`` set operations (``np.union1d`` ...).

Regions: the sensing region ``G_i^sens`` of a vehicle is the set of cells whose *centre* lies
within ``R_sens`` (50 m) of the vehicle position; the requirement region ``G_i^req`` uses
``R_req`` (default 100 m, an assumption: the paper gives no value). A cluster's requirement
region ``G_S^req`` is the union over its members.

Boxes: :class:`Boxes` holds vehicles as arrays (centre x, y in m; heading in rad, math
convention 0 = +x, counter-clockwise; length, width, height in m), independent of the
mobility module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, reduce

import numpy as np
from numba import njit

from .box_kernels import corners

#: multiplier of ``ix`` in a packed cell id
_IX_MUL = np.int64(2**31)
#: offset added to ``iy`` so that it is non-negative in a packed cell id
_IY_OFF = np.int64(2**30)


def pack_cells(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
    """Packed ``int64`` cell ids of integer cell indices ``(ix, iy)`` (see module doc)."""
    return np.asarray(ix, dtype=np.int64) * _IX_MUL + (np.asarray(iy, dtype=np.int64) + _IY_OFF)


def unpack_cells(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integer cell indices ``(ix, iy)`` of packed cell ids."""
    c = np.asarray(cells, dtype=np.int64)
    return c // _IX_MUL, c % _IX_MUL - _IY_OFF


@dataclass(frozen=True)
class Grid:
    """The global square grid of side ``cell_m`` metres.

    The offset stencils used by :meth:`cells_within` are cached per radius on the instance
    (an immutable value cache; no state shared between instances).
    """

    cell_m: float = 10.0
    _stencils: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def from_config(cls, cfg) -> Grid:
        """The grid of a :class:`~sgcp_des.config.PerceptionConfig` (``grid_m``)."""
        return cls(float(cfg.grid_m))

    @property
    def cell_area_m2(self) -> float:
        """Area of one cell, m^2."""
        return float(self.cell_m) ** 2

    def index_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer cell indices ``(ix, iy)`` of points ``xy`` (..., 2) in m."""
        a = np.asarray(xy, dtype=float)
        ij = np.floor(a / self.cell_m).astype(np.int64)
        return ij[..., 0], ij[..., 1]

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Packed cell id of each point ``xy`` (..., 2) in m."""
        ix, iy = self.index_of(xy)
        return pack_cells(ix, iy)

    def centres(self, cells: np.ndarray) -> np.ndarray:
        """Centres (n, 2) in m of packed cell ids ``cells`` (n,)."""
        ix, iy = unpack_cells(cells)
        return np.stack([(ix + 0.5) * self.cell_m, (iy + 0.5) * self.cell_m], axis=-1)

    def _stencil(self, radius: float) -> np.ndarray:
        """Candidate integer offsets (k, 2) covering every cell whose centre can lie within
        ``radius`` of a point anywhere inside the origin cell (cached per radius)."""
        key = float(radius)
        st = self._stencils.get(key)
        if st is None:
            n = int(np.ceil(radius / self.cell_m)) + 1
            d = np.arange(-n, n + 1)
            dx, dy = np.meshgrid(d, d, indexing="ij")
            # nearest distance between the origin cell's area and the offset cell's centre
            gx = np.maximum(np.abs(dx) - 0.5, 0.0) * self.cell_m
            gy = np.maximum(np.abs(dy) - 0.5, 0.0) * self.cell_m
            keep = gx**2 + gy**2 <= radius**2 + 1e-9
            st = np.stack([dx[keep], dy[keep]], axis=-1).astype(np.int64)
            self._stencils[key] = st
        return st

    def cells_within(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """Sorted unique cell ids whose centre lies within ``radius`` m of point ``xy`` (2,).

        For several points ``xy`` (m, 2) the union of their regions is returned (the cluster
        requirement region ``G_S^req`` of members at ``xy``)."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        if len(pts) == 1:
            # one point: its cells come sorted and distinct from the stencil already
            return self.cells_within_many(pts, radius)[1]
        _, cells = self.cells_within_many(pts, radius)
        return np.unique(cells)

    def cells_within_many(self, xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """For each point ``xy[i]`` (m, 2), the cells whose centre is within ``radius`` m.

        Returns ``(owner, cells)`` flat arrays: ``cells[k]`` is within radius of
        ``xy[owner[k]]``; per owner the cells are sorted by id (the stencil is in
        lexicographic (dx, dy) order). One compiled pass over points x stencil with the
        arithmetic of the array form ``((ix + dx + 1/2) g - x)^2 + (...)^2 <= r^2``."""
        pts = np.ascontiguousarray(np.asarray(xy, dtype=float).reshape(-1, 2))
        st = self._stencil(radius)
        ix, iy = self.index_of(pts)
        return _stencil_cells(ix, iy, pts, st, float(self.cell_m), float(radius) ** 2)

    def sensing_region(self, xy: np.ndarray, r_sens_m: float) -> np.ndarray:
        """``G^sens``: cells whose centre is within ``R_sens`` of ``xy`` (union for many)."""
        return self.cells_within(xy, r_sens_m)

    def requirement_region(self, xy: np.ndarray, r_req_m: float) -> np.ndarray:
        """``G^req``: cells whose centre is within ``R_req`` of ``xy``; for the positions of a
        cluster's members (m, 2) the cluster requirement region ``G_S^req`` (their union)."""
        return self.cells_within(xy, r_req_m)

    def count_per_cell(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unique cell ids and the number of occurrences of each (e.g. points per cell)."""
        return count_cells(cells)

    def density(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points per cell as density: ``(cells, rho)`` with rho in points/m^2, given the cell
        id of each point (``rho_i,g = count / cell area``, paper Sec. III-A)."""
        u, c = self.count_per_cell(cells)
        return u, c / self.cell_area_m2


def count_cells(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(cells, return_counts=True)`` of packed cell ids: sorted distinct cells and
    how often each occurs. Cells of a frame lie in a small window of the grid, so they are
    counted in a table over that window (compiled) rather than sorted; ids spread wider fall
    back to the sort."""
    c = np.ascontiguousarray(cells, dtype=np.int64).ravel()
    out = _window_counts(c)
    if out is None:
        return np.unique(c, return_counts=True)
    return out


@njit(cache=True)
def _window_bounds(c):
    """Smallest and largest ``ix`` and ``iy`` of packed cells ``c`` (n >= 1)."""
    ix0 = ix1 = c[0] // _IX_MUL
    iy0 = iy1 = c[0] % _IX_MUL
    for k in range(1, c.size):
        ix = c[k] // _IX_MUL
        iy = c[k] % _IX_MUL
        ix0 = min(ix0, ix)
        ix1 = max(ix1, ix)
        iy0 = min(iy0, iy)
        iy1 = max(iy1, iy)
    return ix0, ix1, iy0, iy1


@njit(cache=True)
def _table_counts(c, ix0, iy0, nx, ny):
    """Distinct cells of ``c`` in id order and their counts, through an (nx, ny) table
    anchored at cell (ix0, iy0) (``iy`` offset by 2**30 as packed)."""
    table = np.zeros(nx * ny, dtype=np.int64)
    for k in range(c.size):
        table[(c[k] // _IX_MUL - ix0) * ny + (c[k] % _IX_MUL - iy0)] += 1
    m = 0
    for q in range(table.size):
        m += table[q] > 0
    cells = np.empty(m, dtype=np.int64)
    counts = np.empty(m, dtype=np.int64)
    j = 0
    for q in range(table.size):
        if table[q] > 0:
            cells[j] = (q // ny + ix0) * _IX_MUL + (q % ny + iy0)
            counts[j] = table[q]
            j += 1
    return cells, counts


@njit(cache=True)
def _table_unique(c, ix0, iy0, nx, ny):
    """Distinct values of ``c`` in increasing order through an (nx, ny) boolean table
    anchored at (ix0, iy0): :func:`_table_counts` without the counts, the table read once."""
    table = np.zeros(nx * ny, dtype=np.bool_)
    for k in range(c.size):
        table[(c[k] // _IX_MUL - ix0) * ny + (c[k] % _IX_MUL - iy0)] = True
    out = np.empty(c.size, dtype=np.int64)
    j = 0
    for q in range(table.size):
        if table[q]:
            out[j] = (q // ny + ix0) * _IX_MUL + (q % ny + iy0)
            j += 1
    return out[:j]


def _window(c: np.ndarray) -> tuple[int, int, int, int] | None:
    """``(ix0, iy0, nx, ny)`` of the table over the (ix, iy) window of int64 values ``c``
    (``c = ix 2**31 + iy``, floor division, so ``0 <= iy < 2**31`` and the table's order is
    the values' order) when it has at most ``4 n + 1024`` entries (Python ints: no
    overflow); None otherwise or for no values."""
    if len(c) == 0:
        return None
    ix0, ix1, iy0, iy1 = _window_bounds(c)
    nx, ny = int(ix1 - ix0) + 1, int(iy1 - iy0) + 1
    if nx * ny > 4 * len(c) + 1024:
        return None
    return int(ix0), int(iy0), nx, ny


def _window_counts(c: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`count_cells` through a table when the cells' window is at most about four
    times their number (None otherwise)."""
    w = _window(c)
    return None if w is None else _table_counts(c, *w)


def window_unique(c: np.ndarray) -> np.ndarray | None:
    """``np.unique(c)`` of contiguous 1-D int64 values ``c`` (any, not only cell ids)
    through a table over their window (:func:`_window`), a new array; None where the window
    is too wide (then sort). Values spanning 0 (e.g. -1 and 1) have ``iy`` near 0 and near
    2**31, so they always give None, after one compiled pass over them."""
    w = _window(c)
    return None if w is None else _table_unique(c, *w)


def region_union(*regions: np.ndarray) -> np.ndarray:
    """Sorted union of cell-id sets."""
    if not regions:
        return np.empty(0, dtype=np.int64)
    return reduce(np.union1d, regions).astype(np.int64)


def region_intersection(*regions: np.ndarray) -> np.ndarray:
    """Sorted intersection of cell-id sets."""
    if not regions:
        return np.empty(0, dtype=np.int64)
    return reduce(np.intersect1d, regions).astype(np.int64)


def lookup(cells: np.ndarray, values: np.ndarray, query: np.ndarray,
           fill: float = 0.0) -> np.ndarray:
    """Values of a sparse per-cell map ``(cells sorted, values)`` at ``query`` cells (``fill``
    where absent), e.g. rho_i,g over a region in which the vehicle saw nothing."""
    cells = np.asarray(cells, dtype=np.int64)
    q = np.asarray(query, dtype=np.int64)
    out = np.full(q.shape, fill, dtype=float)
    if len(cells) == 0:
        return out
    pos = np.clip(np.searchsorted(cells, q), 0, len(cells) - 1)
    hit = cells[pos] == q
    out[hit] = np.asarray(values, dtype=float)[pos[hit]]
    return out


@njit(cache=True)
def _stencil_cells(ix, iy, pts, st, cell_m, r2):
    """``(owner, cells)`` of :meth:`Grid.cells_within_many`: per point ``(ix, iy, x, y)``
    the stencil offsets whose cell centre is within ``sqrt(r2)`` m, packed."""
    m = ix.size
    owner = np.empty(m * st.shape[0], dtype=np.int64)
    cells = np.empty(m * st.shape[0], dtype=np.int64)
    n = 0
    for i in range(m):
        for q in range(st.shape[0]):
            cx = ix[i] + st[q, 0]
            cy = iy[i] + st[q, 1]
            ddx = (cx + 0.5) * cell_m - pts[i, 0]
            ddy = (cy + 0.5) * cell_m - pts[i, 1]
            if ddx * ddx + ddy * ddy <= r2:
                owner[n] = i
                cells[n] = cx * _IX_MUL + (cy + _IY_OFF)
                n += 1
    return owner[:n], cells[:n]


# ------------------------------------------------------------------------------ boxes


def box_corners(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                width: np.ndarray) -> np.ndarray:
    """Corners (n, 4, 2) in m of rotated rectangles, counter-clockwise: front-left
    (+L/2, +W/2), rear-left, rear-right, front-right in the box frame, rotated by ``yaw``
    (:func:`~sgcp_des.perception.box_kernels.corners`, the headings' cosines and sines
    numpy's)."""
    cols = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float))
                                 for a in (x, y, yaw, length, width)))
    b = np.ascontiguousarray(np.stack(cols, axis=-1).reshape(-1, 5))
    return corners(b, np.cos(b[:, 2]), np.sin(b[:, 2]))


@dataclass(frozen=True)
class Boxes:
    """Vehicles as arrays (one row each): the contract between mobility and perception.

    ``ids`` int64; ``x, y`` box centre (m); ``heading`` (rad, 0 = +x, CCW); ``length``,
    ``width``, ``height`` (m); ``is_cav`` bool."""

    ids: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    is_cav: np.ndarray

    @classmethod
    def from_arrays(cls, ids, x, y, heading, length, width, height=1.5,
                    is_cav=False) -> Boxes:
        """Build from array-likes; scalars broadcast (``height`` in m, default 1.5)."""
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        n = len(ids)

        def f(a, dt=float):
            return np.broadcast_to(np.asarray(a, dtype=dt), (n,)).copy()

        return cls(ids, f(x), f(y), f(heading), f(length), f(width), f(height), f(is_cav, bool))

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, idx: np.ndarray) -> Boxes:
        """Rows ``idx`` (index array or boolean mask)."""
        return Boxes(*(getattr(self, k)[idx] for k in
                       ("ids", "x", "y", "heading", "length", "width", "height", "is_cav")))

    @property
    def xy(self) -> np.ndarray:
        """Centres (n, 2), m."""
        return np.stack([self.x, self.y], axis=-1)

    def corners(self) -> np.ndarray:
        """Corners (n, 4, 2) in m (see :func:`box_corners`)."""
        return box_corners(self.x, self.y, self.heading, self.length, self.width)

    def bev(self) -> np.ndarray:
        """(n, 5) array ``x, y, yaw, length, width`` for the BEV IoU functions."""
        return np.stack([self.x, self.y, self.heading, self.length, self.width], axis=-1)

    @cached_property
    def id_order(self) -> tuple[np.ndarray, np.ndarray]:
        """``(order, sorted_ids)``: the rows in increasing id (stable) and the ids so sorted
        (int64, contiguous). Computed once per instance: a cycle's truth boxes are asked by
        every CAV's detector and scan (the arrays are treated as immutable)."""
        order = np.argsort(self.ids, kind="stable")
        return order, np.ascontiguousarray(self.ids[order], dtype=np.int64)

    @cached_property
    def heading_trig(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cos, sin)`` of the headings (numpy's, once per instance)."""
        return np.cos(self.heading), np.sin(self.heading)

    def index_of(self, ids: np.ndarray) -> np.ndarray:
        """Row index of each vehicle id in ``ids`` (-1 where unknown)."""
        order, sid = self.id_order
        q = np.asarray(ids, dtype=np.int64)
        if len(sid) == 0:
            return np.full(q.shape, -1, dtype=np.int64)
        pos = np.clip(np.searchsorted(sid, q), 0, len(sid) - 1)
        return np.where(sid[pos] == q, order[pos], -1).astype(np.int64)


def warm_up() -> None:
    """Load (or compile, the first time) the grid kernels for their argument types."""
    g = Grid(10.0)
    g.cells_within(np.array([1.0, 2.0]), 15.0)
    count_cells(g.cells_within(np.array([[1.0, 2.0], [30.0, 2.0]]), 15.0))
    window_unique(np.array([3, 7, 9], dtype=np.int64))
