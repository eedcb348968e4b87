"""Load the compiled protocol kernels before a run (numba, ``cache=True``): the coalition
terms and stability counts of Alg. 1, PPS's cell ranking and grant fit, the link
adaptation of the planning links, the upload packing and gathering, the unions of cell
ids, the placement of cell lists on a universe and the density codes. A run's CPU time
then holds no compilation or cache load (as :func:`sgcp_des.perception.warm.warm_up` does
for the perception kernels)."""

from __future__ import annotations

import numpy as np

from . import arrays, coalition_kernels, dataplane, messages, scheduling


def warm_up() -> None:
    """Call every protocol kernel once on a tiny input with the argument types of a run."""
    dens = np.array([0.0, 0.5, 2000.0])
    messages.DEFAULT_QUANTIZER.encode(dens)  # the density codes of beacons and claims,
    messages.DEFAULT_QUANTIZER.encode(messages.seal(dens))  # also of a read-only rho_hat
    rho = np.array([[0.0, 1.5, 0.25], [2.0, 0.0, 0.5]])
    mask = np.array([[True, True, False], [False, True, True]])
    cells = np.array([3, 7, 9], dtype=np.int64)
    members = np.array([1], dtype=np.int64)
    arrays.sorted_unique(np.arange(arrays.TABLE_MIN_SIZE, dtype=np.int64))
    arrays.positions(cells, np.arange(arrays.TABLE_MIN_SIZE, dtype=np.int64))
    arrays.values_at(cells, rho[0].copy(), members)
    flat, lens = np.array([3, 8, 9], dtype=np.int64), np.array([2, 1], dtype=np.int64)
    for universe in (cells, messages.seal(cells.copy())):  # a cell universe, also read-only
        arrays.place_rows(universe, flat, lens, rho[0].copy(), True)
        arrays.place_rows(universe, flat, lens, np.zeros(0), False)
    coalition_kernels.join_terms(0, members, np.array([0, 1], dtype=np.int64), rho, mask,
                                 mask, 1.0, 0.7)
    coalition_kernels.beta_counts(np.array([7, 8, 9], dtype=np.int64), cells, mask, members)
    idx, pts = scheduling._rank_cells(mask[0].copy(), rho[0].copy(), rho[1].copy(), 4.0)
    scheduling._fit_room(pts, 200, 8, 16, 4, 16, 1e6)
    scheduling._pps_front(members, members.copy(), rho, mask, mask[0].copy(), rho)
    scheduling._room_prefix(pts, int(pts.size), int(pts.sum()), 16, 1e6)
    dataplane.fit_counts(pts, 300, 4, dataplane.UploadFormat())
    dataplane.pack_pieces(pts, 300, 4, dataplane.UploadFormat())
    asked = cells[::-1].copy()
    counts, offsets, index = dataplane.points_by_cell(cells, asked)
    asked.flags.writeable = False  # a Grant's cells (messages hold read-only arrays)
    dataplane.points_by_cell(cells, asked)
    # one piece per cell holding all its points (pack_pieces' layout: cell position, first point)
    dataplane.gather_pieces(index, offsets, np.arange(counts.size, dtype=np.int64),
                            np.zeros(counts.size, dtype=np.int64), counts)
    dataplane.planned_links(rho, rho[0].copy(), np.zeros(2, dtype=bool), rho,
                            rho.astype(np.int64), 1, 0)
