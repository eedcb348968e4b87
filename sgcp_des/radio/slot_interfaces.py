"""What the medium needs from its neighbours, as typed interfaces (no ``getattr`` probes).

* :class:`MeanGains` -- the gain model (:class:`~sgcp_des.radio.channel.GainModel`): radio
  slots, mean gains and distances, mobility updates;
* :class:`SensingSink` -- the Mode 2 sensing database
  (:class:`~sgcp_des.radio.mode2.SensingDatabase`): the sensed values of every resolved
  block of slots;
* :class:`~sgcp_des.radio.types.SlotListener` -- the MAC (``on_slot`` per resolved slot);
* :class:`PerSlotSensing` -- an adapter for a recorder that takes one slot at a time with
  the S-RSSI in float64 dBm (test doubles, debugging); the medium gives it the exact slot
  totals (float64) instead of the float32 S-RSSI the database keeps.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from .types import TB


class MeanGains(Protocol):
    """Mean channel gains of the radios present (path loss, shadowing, antennas; no fading).

    Arrays are indexed by radio index, ``capacity x capacity``; the medium reads them at
    every resolved block and never writes them."""

    @property
    def capacity(self) -> int:
        """Size of the radio-indexed arrays (grows as radios are added)."""
        ...

    @property
    def mean_gain_lin(self) -> np.ndarray:
        """Mean gain from radio i to radio j, linear (float64)."""
        ...

    @property
    def distance_m(self) -> np.ndarray:
        """Distance between radios i and j, m (float64)."""
        ...

    def add(self, idx: int, xy: np.ndarray, height_m: float) -> None:
        """Place radio ``idx`` at ``xy`` (m) with its antenna ``height_m`` (m) above ground."""
        ...

    def remove(self, idx: int) -> None:
        """Forget radio ``idx``."""
        ...

    def update(self, idx: np.ndarray, xy: np.ndarray) -> None:
        """Move radios ``idx`` to ``xy`` (m) and refresh their gains."""
        ...


class SensingSink(Protocol):
    """Who keeps what every radio sensed (Mode 2 sensing, CBR, S-RSSI)."""

    def record_batch(self, slots: np.ndarray, tbs: Sequence[TB], tb_slot: np.ndarray,
                     cols: np.ndarray, rsrp_dbm: np.ndarray, sci_ok: np.ndarray,
                     rssi_dbm: np.ndarray, rssi_linear: bool = False,
                     fields: np.ndarray | None = None) -> None:
        """Sensed values of the distinct ascending ``slots`` (B,) of one resolved block,
        whatever their span: ``tbs[i]`` sent in ``slots[tb_slot[i]]``; ``cols`` (m,) the radio
        indices of the columns; ``rsrp_dbm`` (n, m) the PSSCH-RSRP per RE (dBm; NaN at the
        TB's slot's transmitters, and, for this batch sink, NaN wherever ``sci_ok`` is False:
        the slot kernel computes it only where the SCI was decoded, all that Mode 2 sensing
        reads; the per-slot recorder gets every value); ``sci_ok`` (n, m) decoded SCI;
        ``rssi_dbm`` (B, m, K) the S-RSSI (the medium passes float32 mW with ``rssi_linear=True``;
        NaN where the radio transmits); ``fields`` (n, >= 7) int64, when given, the TBs'
        ``tx, subch_first, subch_count, packet.priority, slot, rri_slots, reserved_next`` in
        its first seven columns (the medium passes its per-TB rows, which begin with them)."""
        ...


class SlotRecorder(Protocol):
    """A recorder of one slot at a time, with capacity-wide radio-indexed arrays."""

    def record(self, slot: int, tbs: Sequence[TB], rsrp_dbm: np.ndarray, sci_ok: np.ndarray,
               rssi_dbm: np.ndarray) -> None:
        """``rsrp_dbm`` / ``sci_ok`` (len(tbs), capacity), ``rssi_dbm`` (capacity, K) dBm;
        NaN (False) for absent and transmitting radios."""
        ...


class PerSlotSensing:
    """Hands a :class:`SlotRecorder` the sensed values slot by slot, S-RSSI in float64 dBm
    ``10 log10(total + N)`` from the exact slot totals (the medium computes those totals only
    for this adapter)."""

    def __init__(self, recorder: SlotRecorder) -> None:
        self.recorder = recorder

    def record_totals(self, slots: np.ndarray, tbs: Sequence[TB], tb0: np.ndarray,
                      cols: np.ndarray, cap: int, rsrp_dbm: np.ndarray, sci_ok: np.ndarray,
                      total_mw: np.ndarray, rssi_mw32: np.ndarray, noise_mw: float) -> None:
        """Slot b holds TBs ``tb0[b] .. tb0[b+1]-1``; ``total_mw`` (B, m, K) the power of
        every TB of the slot per column and subchannel (mW, no noise), ``rssi_mw32`` the
        float32 S-RSSI (only its NaNs, the transmitting columns, are used); ``noise_mw`` the
        thermal noise per subchannel."""
        K = total_mw.shape[2]
        with np.errstate(divide="ignore"):
            rssi = np.where(np.isnan(rssi_mw32), np.nan, 10.0 * np.log10(total_mw + noise_mw))
        for b in range(slots.size):
            a, z = int(tb0[b]), int(tb0[b + 1])
            rsrp_f = np.full((z - a, cap), np.nan)
            rsrp_f[:, cols] = rsrp_dbm[a:z]
            sci_f = np.zeros((z - a, cap), dtype=bool)
            sci_f[:, cols] = sci_ok[a:z]
            rssi_f = np.full((cap, K), np.nan)
            rssi_f[cols] = rssi[b]
            self.recorder.record(int(slots[b]), tbs[a:z], rsrp_f, sci_f, rssi_f)
