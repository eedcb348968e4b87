"""Data types shared by the radio layers (the contract between MAC and medium).

The medium (``medium.py``) owns the slot clock and the physics; the MAC (``mac.py``) owns
queues, segmentation, HARQ and resource choice (``mode2.py``); the upper layers (protocol
agents, traffic generators) only see :class:`Packet` and the :class:`Sidelink` facade in
``mac.py``. Radio indices are small integers assigned by the medium; ``BROADCAST`` is the
destination of a broadcast packet.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

BROADCAST = -1


def read_only(a: np.ndarray) -> np.ndarray:
    """``a`` itself, no longer writable: an array shared with readers that must not change
    it (numba compiles a separate, read-only specialisation for it)."""
    a.flags.writeable = False
    return a


#: loss causes, in the order the medium tests them
#: reception outcomes, a counterfactual chain: the first that applies (see
#: :func:`sgcp_des.radio.physics.loss_cause`)
CAUSES = ("ok", "half_duplex", "out_of_range", "propagation", "collision", "sci")


@dataclass(slots=True, eq=False)
class Packet:
    """An upper-layer message handed to the MAC (one row of ``messages.parquet`` per
    destination). ``size_bytes`` is the encoded size on the air (headers included)."""

    msg_id: int
    msg_type: str
    src: int
    dst: int
    size_bytes: int
    t_created_us: int
    deadline_us: int
    payload: Any = None
    cycle: int = -1
    priority: int = 2  # ETSI/3GPP priority level 1 (highest) .. 8, for CR limits


@dataclass(slots=True, eq=False)
class TB:
    """One transport block on the air: ``subch_count`` contiguous subchannels of one slot."""

    tx: int
    slot: int
    subch_first: int
    subch_count: int
    mcs: int
    tb_bytes: int  # payload bytes this TB carries (its segment of the packet)
    packet: Packet
    seg: int = 0  # segment index within the packet
    n_seg: int = 1
    retx: int = 0  # 0 = first transmission, k = k-th retransmission
    rri_slots: int = 0  # reservation period announced in the SCI (0 = no reservation)
    reserved_next: bool = False  # SCI reserves the same resource at slot + rri_slots
    #: further resources of the same TB the SCI announces (TS 38.212 SCI format 1-A time and
    #: frequency resource assignment: up to two, later slots within 32 slots): absolute slots
    #: and first subchannels, ``subch_count`` wide
    rtx_slots: tuple[int, ...] = ()
    rtx_first: tuple[int, ...] = ()
    power_dbm: float = float("nan")  # filled by the medium
    tb_id: int = -1  # filled by the medium


@dataclass(slots=True)
class SlotOutcome:
    """What the medium computed for one slot, in array form (no object per pair).

    ``tb_index[j]``, ``rx[j]``: the j-th evaluated (TB, receiver) pair; ``sinr_db[j]`` its
    effective SINR; ``delivered[j]``; ``cause[j]`` an index into :data:`CAUSES`.
    """

    slot: int
    tbs: list[TB]
    tb_index: np.ndarray
    rx: np.ndarray
    sinr_db: np.ndarray
    delivered: np.ndarray
    cause: np.ndarray
    distance_m: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(slots=True)
class BlockOutcome:
    """What the medium computed for a block of slots resolved together, the arrays of all
    its slots in one (slot ``b`` holds TBs ``tb0[b] .. tb0[b+1]-1`` of ``tbs`` and pairs
    ``bounds[b] .. bounds[b+1]-1``; ``pair_tb[j]`` is the TB of pair j in the block,
    ``tb_index[j]`` its index in its slot; the other pair arrays as in
    :class:`SlotOutcome`). :meth:`outcome` is slot ``b`` as a :class:`SlotOutcome`."""

    slots: np.ndarray  # (B,) int64, ascending
    tbs: list[TB]
    tb0: np.ndarray  # (B+1,) int64
    bounds: np.ndarray  # (B+1,) int64
    pair_tb: np.ndarray
    tb_index: np.ndarray
    rx: np.ndarray
    sinr_db: np.ndarray
    delivered: np.ndarray
    cause: np.ndarray
    distance_m: np.ndarray

    def outcome(self, b: int) -> SlotOutcome:
        """Slot ``b`` of the block (its pair arrays are slices of the block's)."""
        p0, p1 = int(self.bounds[b]), int(self.bounds[b + 1])
        return SlotOutcome(slot=int(self.slots[b]),
                           tbs=self.tbs[int(self.tb0[b]):int(self.tb0[b + 1])],
                           tb_index=self.tb_index[p0:p1], rx=self.rx[p0:p1],
                           sinr_db=self.sinr_db[p0:p1], delivered=self.delivered[p0:p1],
                           cause=self.cause[p0:p1], distance_m=self.distance_m[p0:p1])


class SlotListener(Protocol):
    """Who the medium tells about a resolved slot (the MAC stack)."""

    def on_slot(self, outcome: SlotOutcome) -> None:
        """Called once per busy slot at its end, after the trace and sensing updates."""


class BlockListener(SlotListener, Protocol):
    """A :class:`SlotListener` that takes a whole resolved block at once: the medium calls
    :meth:`on_block` instead of :meth:`on_slot` per slot of the block (in slot order, the
    same as the calls it replaces)."""

    def on_block(self, block: BlockOutcome) -> None:
        """Called once per resolved block, after the trace and sensing updates."""


class MediumPort(Protocol):
    """What the MAC needs of the medium (:class:`~sgcp_des.radio.medium.Medium`, or a test
    double implementing the same methods). Radio indices come from the shared
    :class:`~sgcp_des.radio.registry.RadioRegistry` the MAC passes at construction."""

    def add_radio(self, node_id: int, xy: Any, height_m: float,
                  listening: bool = True) -> int:
        """Add a radio at ``xy`` (m), antenna ``height_m`` (m); returns its radio index."""
        ...

    def remove_radio(self, idx: int) -> None:
        """Remove radio ``idx`` (its TBs not yet on the air are dropped)."""
        ...

    def update_positions(self, idx_array: np.ndarray, xy_array: np.ndarray) -> None:
        """Move radios ``idx_array`` to ``xy_array`` (n, 2), m."""
        ...

    def set_listening(self, idx: int, listening: bool) -> None:
        """Whether radio ``idx`` decodes broadcasts."""
        ...

    def submit(self, tb: TB, urgent: bool = True) -> Any:
        """Put ``tb`` on the air; ``urgent = False``: no process awaits its outcome (the
        medium may resolve it later, in a batch)."""
        ...

    def flush(self) -> Any:
        """Resolve every slot that has ended."""
        ...

    def expedite(self) -> None:
        """Resolve the pending lazy slots at their ends from now on (a listener appeared)."""
        ...

    def link_sinr_db(self, tx_idx: int, rx_idx: int) -> float:
        """Last effective SINR (dB) measured on the link; NaN if never measured."""
        ...

    def link_mean_sinr_db(self, tx_idx: int, rx_idx: int, n_subch: int) -> float:
        """Mean SINR (dB) of a TB of ``n_subch`` subchannels on the link (link adaptation)."""
        ...

    def link_mean_sinr_db_widths(self, tx_idx: int, rx_idx: int, max_width: int,
                                 min_width: int = 1) -> list[float]:
        """:meth:`link_mean_sinr_db` of every width ``min_width .. max_width``."""
        ...

    def link_mean_sinr_db_many(self, tx_idx: Sequence[int], rx_idx: int, max_width: int,
                               out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`link_mean_sinr_db_widths` (widths ``1 .. max_width``) of every link
        ``tx_idx[k] -> rx_idx``, one row each, into ``out`` if given (rows without an
        estimate, NaN in a new array: unknown link, absent radio or a negative index)."""
        ...

    def link_interference_mw(self, tx_idx: int, rx_idx: int) -> float:
        """EWMA of the interference plus noise per subchannel (mW) on the link; NaN if never
        measured."""
        ...

    def tb_power_dbm(self, n_subch: int) -> float:
        """Total transmit power (dBm) of a TB on ``n_subch`` subchannels."""
        ...

    def counters(self) -> dict[str, int]:
        """The medium's counters (TBs, busy slots, pairs evaluated, ...)."""
        ...
