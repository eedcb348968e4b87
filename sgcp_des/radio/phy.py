"""NR sidelink PHY abstraction: numerology, MCS tables, TB size, decoding threshold, ESM,
SCI decoding and in-band emission.

Resource pool: one carrier of ``total_prbs`` PRBs (TS 38.101-1 Table 5.3.2-1) with ``K``
subchannels of ``subch_prbs`` PRBs, centred in the carrier (the spare PRBs split as guard on both
sides); a TB occupies ``L`` contiguous subchannels of one slot.

Decoding abstraction (WiLabV2Xsim, Todisco et al., IEEE Access 2021): a TB carrying ``TBS``
bits over bandwidth ``B = L * subch_bw`` during one slot ``T_slot`` has spectral efficiency
``eta = TBS / (B T_slot)`` bit/s/Hz and is decoded when its effective SINR satisfies
``SINR_eff >= gamma = 2^(eta / alpha) - 1`` (``alpha = 0.4`` by default, a Shannon-gap factor).
``threshold_model = "wilab"`` takes eta as WiLabV2Xsim's own code computes it
(:func:`wilab_spectral_efficiency`); ``"fixed"`` decodes every TB at ``SINR_eff >=
fixed_threshold_db`` (a peer's link-level curve for one packet format).
"""

from __future__ import annotations

import math
from bisect import bisect_left
from functools import lru_cache

import numpy as np
from scipy.special import gammaincinv

from .. import units
from ..config import PhyConfig

# ------------------------------------------------------------------------ MCS tables

#: TS 38.214 Table 5.1.3.1-1 (MCS index table 1, up to 64QAM): (Q_m, R x 1024) for
#: I_MCS = 0..28 (29..31 are reserved for retransmissions).
MCS_TABLE_QAM64: tuple[tuple[int, float], ...] = (
    (2, 120), (2, 157), (2, 193), (2, 251), (2, 308), (2, 379), (2, 449), (2, 526), (2, 602),
    (2, 679), (4, 340), (4, 378), (4, 434), (4, 490), (4, 553), (4, 616), (4, 658), (6, 438),
    (6, 466), (6, 517), (6, 567), (6, 616), (6, 666), (6, 719), (6, 772), (6, 822), (6, 873),
    (6, 910), (6, 948),
)

#: TS 38.214 Table 5.1.3.1-2 (MCS index table 2, up to 256QAM): (Q_m, R x 1024) for
#: I_MCS = 0..27 (28..31 are reserved).
MCS_TABLE_QAM256: tuple[tuple[int, float], ...] = (
    (2, 120), (2, 193), (2, 308), (2, 449), (2, 602), (4, 378), (4, 434), (4, 490), (4, 553),
    (4, 616), (4, 658), (6, 466), (6, 517), (6, 567), (6, 616), (6, 666), (6, 719), (6, 772),
    (6, 822), (6, 873), (8, 682.5), (8, 711), (8, 754), (8, 797), (8, 841), (8, 885),
    (8, 916.5), (8, 948),
)

MCS_TABLES = {"qam64": MCS_TABLE_QAM64, "qam256": MCS_TABLE_QAM256}

#: TS 38.214 Table 5.1.3.2-1: TBS for N_info <= 3824.
TBS_TABLE_SMALL = np.array([
    24, 32, 40, 48, 56, 64, 72, 80, 88, 96, 104, 112, 120, 128, 136, 144, 152, 160, 168, 176,
    184, 192, 208, 224, 240, 256, 272, 288, 304, 320, 336, 352, 368, 384, 408, 432, 456, 480,
    504, 528, 552, 576, 608, 640, 672, 704, 736, 768, 808, 848, 888, 928, 984, 1032, 1064,
    1128, 1160, 1192, 1224, 1256, 1288, 1320, 1352, 1416, 1480, 1544, 1608, 1672, 1736, 1800,
    1864, 1928, 2024, 2088, 2152, 2216, 2280, 2408, 2472, 2536, 2600, 2664, 2728, 2792, 2856,
    2976, 3104, 3240, 3368, 3496, 3624, 3752, 3824,
])

#: Slot structure assumed for the PSSCH (normal CP): 14 symbols, the first is the AGC
#: symbol (a copy of the second, TS 38.211 8.4.1.1.2) and the last the guard (TX/RX switch),
#: leaving N_symb^sh = 12 (TS 38.214 8.1.3.2 with sl-LengthSymbols = 14). No PSFCH symbols
#: are configured (sl-PSFCH-Period = 0); with PSFCH three more symbols would go.
SYMBOLS_PER_SLOT = 14
AGC_SYMBOLS = 1
GUARD_SYMBOLS = 1

#: PRBs of the PSCCH in the first subchannel (sl-FreqResourcePSCCH, 10 PRBs default).
PSCCH_PRBS = 10

#: TS 38.101-1 Table 6.4.2.1-1: EVM limits per modulation order Q_m (pi/2-BPSK excluded).
EVM_BY_QM = {2: 0.175, 4: 0.125, 6: 0.08, 8: 0.035}

#: EESM beta per Q_m. QPSK and 16QAM: mid-rate values (1.6 and 5.5) of the calibrated EESM
#: table widely reproduced from the 3GPP RAN1 OFDM evaluations (Ericsson, R1-031303, 2003:
#: QPSK 1.49-1.69 and 16QAM 3.36-7.68 over R = 1/3..4/5). 64QAM and 256QAM: the 16QAM
#: value scaled by the ratio of the normalized minimum
#: squared distances 6/(M-1) of the constellations (0.4 / 0.0952 = 4.2 and 0.0952 / 0.0235 =
#: 4.05) -- an approximation, stated as such, in the range reported for 64QAM in the
#: literature (about 10-30).
EESM_BETA_BY_QM = {2: 1.6, 4: 5.5, 6: 23.1, 8: 93.6}


def tbs_bits(n_re: int, qm: int, r: float, layers: int = 1) -> int:
    """Transport block size of TS 38.214 5.1.3.2 (steps 2-4), bits (TB CRC excluded).

    ``n_re``: resource elements available to the TB (already capped at 156 per PRB); ``qm``:
    modulation order; ``r``: target code rate (R x 1024 / 1024); ``layers``: v.
    Base graph: LDPC BG2 when ``R <= 1/4`` (code blocks of at most 3816 bits), else BG1 (8424).
    """
    n_info = n_re * r * qm * layers
    if n_info <= 0:
        return 0
    if n_info <= 3824:
        n = max(3, int(np.floor(np.log2(n_info))) - 6)
        n_info_q = max(24, (1 << n) * int(np.floor(n_info / (1 << n))))
        return int(TBS_TABLE_SMALL[np.searchsorted(TBS_TABLE_SMALL, n_info_q)])
    n = int(np.floor(np.log2(n_info - 24))) - 5
    # round half away from zero as the spec intends (numbers here are positive)
    n_info_q = max(3840, (1 << n) * int(np.floor((n_info - 24) / (1 << n) + 0.5)))
    if r <= 0.25:
        c = int(np.ceil((n_info_q + 24) / 3816))
        return 8 * c * int(np.ceil((n_info_q + 24) / (8 * c))) - 24
    if n_info_q > 8424:
        c = int(np.ceil((n_info_q + 24) / 8424))
        return 8 * c * int(np.ceil((n_info_q + 24) / (8 * c))) - 24
    return 8 * int(np.ceil((n_info_q + 24) / 8)) - 24


def wilab_spectral_efficiency(tbs: np.ndarray | float, n_re: np.ndarray | float,
                              slot_s: float, scs_hz: float) -> np.ndarray | float:
    """Spectral efficiency of WiLabV2Xsim's NR decoding threshold, bit/s/Hz.

    ``findRBsBeaconSINRmin_5G.m`` (WiLabV2Xsim, after Todisco et al., IEEE Access 2021):
    effective code rate ``CR = TBS / (N_RE Q_m)`` over the TB's ``N_RE`` data REs, then
    ``eta = 12 x 14 x Q_m x CR / (T_slot x B_RB)`` with ``B_RB = 12 x SCS`` (one PRB): every
    one of the 168 REs of a PRB counted at the data REs' bit load, over one PRB's bandwidth
    and slot (``T_slot B_RB = 180`` at every numerology). ``Q_m`` cancels:
    ``eta = 168 TBS / (N_RE T_slot 12 SCS)``. ``tbs`` in bits; ``n_re`` > 0.
    """
    per_prb = SYMBOLS_PER_SLOT * 12
    return per_prb * np.asarray(tbs, dtype=float) / (np.asarray(n_re, dtype=float)
                                                      * slot_s * 12.0 * scs_hz)


def carrier_leakage_db(tx_power_dbm: float | None) -> float:
    """Carrier leakage relative to an allocated RB by output power (TS 38.101-1 Table
    6.4.2.2-1), dB: -28 above 10 dBm (also when the power is not given), -25 from 0 dBm,
    -20 from -30 dBm, -10 below."""
    if tx_power_dbm is None or tx_power_dbm > 10.0:
        return -28.0
    if tx_power_dbm >= 0.0:
        return -25.0
    if tx_power_dbm >= -30.0:
        return -20.0
    return -10.0


def group_sum(rows: np.ndarray, starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Sums of consecutive row groups: group i is rows ``starts[i] .. starts[i] + counts[i]
    - 1`` of ``rows`` (groups contiguous and in order, every count >= 1); shape (n_groups,
    ...). A reshape-and-sum when every group has the same size (much faster than
    ``np.add.reduceat`` along axis 0), else ``reduceat``."""
    c = np.asarray(counts)
    if c.size and c[0] * c.size == rows.shape[0] and (c == c[0]).all():
        return rows.reshape((c.size, int(c[0])) + rows.shape[1:]).sum(axis=1)
    return np.add.reduceat(rows, starts, axis=0)


class Phy:
    """Numerology, resource pool, MCS/TBS, decoding threshold, ESM, SCI and in-band emission.

    Attributes: ``slot_us`` (slot length, us), ``n_subch`` (K), ``subch_prbs``,
    ``scs_hz``, ``subch_bw_hz`` (PRBs x 12 x SCS, Hz), ``total_prbs`` (carrier N_RB),
    ``pool_offset_prb`` (first PRB of the pool in the carrier), ``max_mcs`` (highest valid
    index of the configured table).
    """

    def __init__(self, cfg: PhyConfig) -> None:
        self.cfg = cfg
        mu = cfg.numerology
        self.slot_us: int = units.slot_us(mu)
        self.slot_s: float = self.slot_us * 1e-6
        self.n_subch: int = int(cfg.subchannels)
        self.subch_prbs: int = int(cfg.subchannel_prbs)
        self.scs_hz: float = units.scs_khz(mu) * 1e3
        self.subch_bw_hz: float = self.subch_prbs * 12 * self.scs_hz
        self.total_prbs: int = units.prbs_in_bandwidth(cfg.bandwidth_mhz, mu)
        pool = self.n_subch * self.subch_prbs
        if pool > self.total_prbs:
            raise ValueError(f"pool of {pool} PRBs exceeds the carrier's {self.total_prbs}")
        self.pool_offset_prb: int = (self.total_prbs - pool) // 2
        self.sci_decoding: bool = bool(cfg.sci_decoding)
        self.sci_threshold_db: float = float(cfg.sci_threshold_db)
        self.alpha: float = float(cfg.alpha)
        table = MCS_TABLES[cfg.mcs_table]
        self._qm = np.array([q for q, _ in table], dtype=np.int64)
        self._rate = np.array([r for _, r in table], dtype=float) / 1024.0
        self.max_mcs: int = len(table) - 1
        self._beta = np.array([EESM_BETA_BY_QM[int(q)] for q in self._qm])
        # tables over (mcs, L) with L = 0..K (column 0 unused)
        K = self.n_subch
        self._tbs = np.zeros((len(table), K + 1), dtype=np.int64)
        for m in range(len(table)):
            for L in range(1, K + 1):
                self._tbs[m, L] = tbs_bits(self.n_re(L), int(self._qm[m]), float(self._rate[m]))
        self.threshold_model: str = str(cfg.threshold_model)
        self._eta = self._eta_table()
        if self.threshold_model == "fixed":
            self._thr_lin = np.full(self._eta.shape, 10.0 ** (cfg.fixed_threshold_db / 10.0))
        else:
            self._thr_lin = np.power(2.0, self._eta / self.alpha) - 1.0
        with np.errstate(divide="ignore"):
            self._thr_db = 10.0 * np.log10(self._thr_lin)
        # plain nested lists for the scalar fast paths (no numpy call per lookup)
        self._tbs_bytes_rows: list[list[int]] = (self._tbs // 8).tolist()
        self._thr_db_rows: list[list[float]] = self._thr_db.tolist()
        self._margin_cache: dict[int, float] = {}
        self._leak_cache = lru_cache(maxsize=4096)(self._inband_leak_uncached)
        self._profile_cache = lru_cache(maxsize=8192)(self._tb_profile_uncached)

    def _eta_table(self) -> np.ndarray:
        """(n_mcs, K + 1) spectral efficiency by (MCS, L) of ``threshold_model`` (column 0
        is zero; ``fixed`` keeps the ``nr_tbs`` value, which then sets no threshold)."""
        K = self.n_subch
        L = np.arange(K + 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.threshold_model == "wilab":
                n_re = np.array([self.n_re(int(x)) for x in L], dtype=float)
                eta = np.where(n_re > 0, wilab_spectral_efficiency(
                    self._tbs, np.where(n_re > 0, n_re, 1.0), self.slot_s, self.scs_hz), 0.0)
            else:
                bw = L * self.subch_bw_hz
                eta = np.where(bw > 0, self._tbs / (bw * self.slot_s), 0.0)
        return np.asarray(eta, dtype=float)

    # ------------------------------------------------------------------ resources
    @property
    def data_symbols(self) -> int:
        """PSSCH data symbols per slot: 14 - AGC - guard - DMRS symbols."""
        return SYMBOLS_PER_SLOT - AGC_SYMBOLS - GUARD_SYMBOLS - self.cfg.dmrs_symbols

    def n_re(self, n_subch: int) -> int:
        """Resource elements for PSSCH data in a TB of ``n_subch`` subchannels.

        ``N'_RE = 12 (N_symb^sh - N_DMRS)`` per PRB with ``N_symb^sh = 12`` (AGC and guard
        removed, no PSFCH) and each DMRS symbol taken whole (no data multiplexed with DMRS),
        capped at 156 (TS 38.214 5.1.3.2), times the PRBs, minus the PSCCH
        (``pscch_symbols x 10 PRBs x 12`` REs in the first subchannel). The 2nd-stage SCI
        REs are not subtracted (its size depends on beta_offset signalling; a few dozen REs).
        """
        per_prb = min(156, 12 * self.data_symbols)
        n = per_prb * self.subch_prbs * int(n_subch)
        n -= self.cfg.pscch_symbols * min(PSCCH_PRBS, self.subch_prbs) * 12
        return max(0, n)

    @property
    def qm_table(self) -> np.ndarray:
        """(n_mcs,) modulation order Q_m per MCS index of the configured table."""
        return self._qm

    @property
    def threshold_table_lin(self) -> np.ndarray:
        """(n_mcs, K + 1) decoding thresholds 2^(eta/alpha) - 1 (linear) by (MCS, L)."""
        return self._thr_lin

    def qm(self, mcs: int | np.ndarray) -> np.ndarray | int:
        """Modulation order Q_m of MCS index ``mcs`` (configured table)."""
        self._check_mcs(mcs)
        q = self._qm[mcs]
        return int(q) if np.ndim(q) == 0 else q

    def code_rate(self, mcs: int | np.ndarray) -> np.ndarray | float:
        """Target code rate R = (R x 1024) / 1024 of ``mcs``."""
        self._check_mcs(mcs)
        r = self._rate[mcs]
        return float(r) if np.ndim(r) == 0 else r

    def _check_mcs(self, mcs: int | np.ndarray) -> None:
        m = np.asarray(mcs)
        if np.any(m < 0) or np.any(m > self.max_mcs):
            raise ValueError(f"MCS {mcs} outside 0..{self.max_mcs} of table "
                             f"{self.cfg.mcs_table}")

    def _check_l(self, n_subch: int | np.ndarray) -> None:
        L = np.asarray(n_subch)
        if np.any(L < 1) or np.any(L > self.n_subch):
            raise ValueError(f"subchannel count {n_subch} outside 1..{self.n_subch}")

    def tb_bits(self, mcs: int | np.ndarray, n_subch: int | np.ndarray) -> np.ndarray | int:
        """TBS (bits of MAC payload, TB CRC excluded) for ``mcs`` on ``n_subch`` subchannels."""
        if type(mcs) is int and type(n_subch) is int:  # scalar fast path (hot in the MAC)
            if 0 <= mcs <= self.max_mcs and 1 <= n_subch <= self.n_subch:
                return self._tbs_bytes_rows[mcs][n_subch] * 8
        self._check_mcs(mcs)
        self._check_l(n_subch)
        t = self._tbs[mcs, n_subch]
        return int(t) if np.ndim(t) == 0 else t

    def tb_bytes(self, mcs: int | np.ndarray, n_subch: int | np.ndarray) -> np.ndarray | int:
        """MAC payload bytes of a TB (TBS / 8; TBS is a multiple of 8 by construction)."""
        if type(mcs) is int and type(n_subch) is int:  # scalar fast path (hot in the MAC)
            if 0 <= mcs <= self.max_mcs and 1 <= n_subch <= self.n_subch:
                return self._tbs_bytes_rows[mcs][n_subch]
        t = self.tb_bits(mcs, n_subch)
        return t // 8

    @property
    def tb_bytes_table(self) -> np.ndarray:
        """(n_mcs, K + 1) table of :meth:`tb_bytes` (column 0 is zero)."""
        return self._tbs // 8

    @property
    def threshold_db_table(self) -> np.ndarray:
        """(n_mcs, K + 1) table of :meth:`threshold_db` (column 0 unused), a copy."""
        return self._thr_db.copy()

    def min_subchannels(self, mcs: int, payload_bytes: int) -> int:
        """Fewest subchannels whose TB carries ``payload_bytes`` at ``mcs`` (K if none does)."""
        row = self._tbs_bytes_rows[int(mcs)]  # non-decreasing in L (more REs)
        L = bisect_left(row, int(payload_bytes), 1)
        return L if L <= self.n_subch else self.n_subch

    # ------------------------------------------------------------------ decoding threshold
    def spectral_efficiency(self, mcs: int | np.ndarray,
                            n_subch: int | np.ndarray) -> np.ndarray | float:
        """Spectral efficiency of the decoding threshold, bit/s/Hz: ``TBS / (L subch_bw
        T_slot)`` (``threshold_model = nr_tbs``) or :func:`wilab_spectral_efficiency`."""
        self._check_mcs(mcs)
        self._check_l(n_subch)
        e = self._eta[mcs, n_subch]
        return float(e) if np.ndim(e) == 0 else e

    def threshold_lin(self, mcs: int | np.ndarray, n_subch: int | np.ndarray) -> np.ndarray:
        """Decoding threshold gamma = 2^(eta/alpha) - 1 (linear SINR)."""
        self._check_mcs(mcs)
        self._check_l(n_subch)
        return self._thr_lin[mcs, n_subch]

    def threshold_db(self, mcs: int | np.ndarray, n_subch: int | np.ndarray) -> np.ndarray | float:
        """Decoding threshold in dB: 10 log10(2^(eta/alpha) - 1)."""
        self._check_mcs(mcs)
        self._check_l(n_subch)
        t = self._thr_db[mcs, n_subch]
        return float(t) if np.ndim(t) == 0 else t

    def la_margin_db(self, n_subch: int, rayleigh: bool = True) -> float:
        """Link-adaptation margin for a TB of ``n_subch`` subchannels, dB.

        ``la_margin_mode = fixed``: ``la_margin_db``. ``bler``: the margin that makes the
        first-transmission BLER equal ``la_bler_target`` (``p``) when the SINR of each of the
        ``L`` subchannels is the link's mean SINR times an independent ``Exp(1)`` Rayleigh
        fade and the effective SINR is their mean (``esm = mean``):
        ``P[(1/L) sum F_k < q] = p`` gives ``q = P^{-1}(L, p) / L`` (regularized lower
        incomplete gamma inverse) and ``margin = -10 log10(q)``; at ``L = 1`` this is
        ``-10 log10(-ln(1 - p))`` (9.78 dB for p = 0.1). With ``esm = eesm`` the same margin
        is used (EESM weighs deep fades more: the BLER is then somewhat above the target).
        Without fast fading (``rayleigh`` False) the SINR is its mean and the margin is 0.
        """
        cfg = self.cfg
        if cfg.la_margin_mode == "fixed":
            return float(cfg.la_margin_db)
        if not rayleigh:
            return 0.0
        L = int(n_subch)
        hit = self._margin_cache.get(L)
        if hit is None:
            q = float(gammaincinv(L, float(cfg.la_bler_target))) / L
            hit = self._margin_cache[L] = float(-10.0 * np.log10(q))
        return hit

    def la_mcs(self, sinr_db: float, margin_db: float, max_mcs: int, n_subch: int) -> int:
        """Link adaptation: the highest MCS <= ``max_mcs`` whose threshold on ``n_subch``
        subchannels is <= ``sinr_db - margin_db`` (0 when none is; NaN SINR gives 0)."""
        L = int(n_subch)
        if not 1 <= L <= self.n_subch:
            self._check_l(n_subch)
        top = min(int(max_mcs), self.max_mcs)
        if not math.isfinite(sinr_db):
            return 0 if math.isnan(sinr_db) or sinr_db < 0 else top
        target = sinr_db - margin_db
        rows = self._thr_db_rows
        for m in range(top, -1, -1):  # thresholds need not be monotone in MCS: scan down
            if rows[m][L] <= target:
                return m
        return 0

    # ------------------------------------------------------------------ ESM
    def esm_beta(self, mcs: int | np.ndarray) -> np.ndarray:
        """EESM beta of ``mcs`` (by modulation order, :data:`EESM_BETA_BY_QM`)."""
        self._check_mcs(mcs)
        return self._beta[mcs]

    def effective_sinr_lin(self, sinr_lin: np.ndarray, mcs: int | np.ndarray,
                           mask: np.ndarray | None = None) -> np.ndarray:
        """Effective SINR (linear) over the last axis (a TB's subchannels).

        ``esm = "mean"``: the linear mean ``sum(m SINR) / sum(m)``; ``esm = "eesm"``:
        ``-beta ln(sum(m exp(-SINR/beta)) / sum(m))`` with beta from :meth:`esm_beta`.
        ``mask`` (broadcastable to ``sinr_lin``) selects the subchannels that count;
        ``mcs`` broadcasts against ``sinr_lin.shape[:-1]``.
        """
        s = np.asarray(sinr_lin, dtype=float)
        m = np.ones_like(s) if mask is None else np.broadcast_to(mask, s.shape)
        cnt = m.sum(axis=-1)
        if self.cfg.esm == "mean":
            return np.where(m, s, 0.0).sum(axis=-1) / cnt
        beta = np.asarray(self.esm_beta(mcs), dtype=float)[..., None]
        acc = np.where(m, np.exp(-s / beta), 0.0).sum(axis=-1) / cnt
        with np.errstate(divide="ignore"):
            return -beta[..., 0] * np.log(acc)

    def effective_sinr_grouped(self, sinr_rows: np.ndarray, starts: np.ndarray,
                               counts: np.ndarray, mcs: np.ndarray) -> np.ndarray:
        """Effective SINR (linear) of several TBs whose per-subchannel SINRs are stacked.

        ``sinr_rows`` (rows, ...) holds TB i's ``counts[i]`` subchannels in rows
        ``starts[i] .. starts[i] + counts[i] - 1``; returns (n_tb, ...). Same mappings as
        :meth:`effective_sinr_lin`.
        """
        cnt = np.asarray(counts, dtype=float).reshape((-1,) + (1,) * (sinr_rows.ndim - 1))
        if self.cfg.esm == "mean":
            return group_sum(sinr_rows, starts, counts) / cnt
        beta_tb = np.asarray(self.esm_beta(mcs), dtype=float).reshape(cnt.shape)
        beta_rows = np.repeat(beta_tb, np.asarray(counts), axis=0)
        acc = group_sum(np.exp(-sinr_rows / beta_rows), starts, counts) / cnt
        with np.errstate(divide="ignore"):
            return -beta_tb * np.log(acc)

    def effective_sinr_db(self, sinr_lin: np.ndarray, mcs: int | np.ndarray) -> np.ndarray:
        """Effective SINR in dB of ``sinr_lin[..., L]`` (linear SINR per subchannel)."""
        with np.errstate(divide="ignore"):
            return 10.0 * np.log10(self.effective_sinr_lin(sinr_lin, mcs))

    # ------------------------------------------------------------------ SCI
    def sci_ok(self, sinr_db: np.ndarray | float) -> np.ndarray:
        """PSCCH (SCI stage 1) decoded: SINR on the TB's first subchannel >= threshold, or
        always True when SCI decoding is not modelled (``sci_decoding = false``)."""
        s = np.asarray(sinr_db, dtype=float)
        if not self.sci_decoding:
            return np.ones(s.shape, dtype=bool)
        return s >= self.sci_threshold_db

    def sci_abstraction_threshold_db(self, sci_bits: int = 60) -> float:
        """The same Shannon-gap abstraction applied to the PSCCH: ``sci_bits`` (SCI format 1-A
        of about 36 bits plus the 24-bit CRC) over 10 PRBs x ``pscch_symbols`` symbols, dB.
        About -5 dB at the defaults; the configured ``sci_threshold_db`` (-1 dB) is more
        conservative to account for the short polar code and PSCCH channel estimation."""
        bw = min(PSCCH_PRBS, self.subch_prbs) * 12 * self.scs_hz
        t = self.slot_s * self.cfg.pscch_symbols / SYMBOLS_PER_SLOT
        eta = sci_bits / (bw * t)
        return float(10.0 * np.log10(2.0 ** (eta / self.alpha) - 1.0))

    # ------------------------------------------------------------------ in-band emission
    def inband_rel_per_rb(self, first: int, count: int, qm: int = 2,
                          tx_power_dbm: float | None = None) -> np.ndarray:
        """In-band emission per carrier RB relative to the power of one allocated RB (linear),
        TS 38.101-1 6.4.2.3 (Table 6.4.2.3-1), for a TB on subchannels
        ``first .. first + count - 1``; allocated RBs hold 0.

        For a non-allocated RB at ``Delta_RB`` RBs from the allocation edge:

        * general: ``max{-25 - 10 log10(N_RB / L_CRB),
          20 log10(EVM) - 3 - 5 (|Delta_RB| - 1) / L_CRB,
          -57 + 10 log10(SCS / 15 kHz) - P_RB}`` dB, ``P_RB`` the power per allocated RB
          (dBm); the third (absolute-floor) term is dropped when ``tx_power_dbm`` is None (at
          vehicle powers it lies ~35 dB under the first);
        * IQ image: -28 dB (output power > 10 dBm) else -25 dB on the RBs mirroring the
          allocation about the carrier centre;
        * carrier leakage: on the RB(s) containing the carrier centre, -28 / -25 / -20 / -10
          dB for output power > 10 / >= 0 / >= -30 / below -30 dBm (Table 6.4.2.2-1), taken,
          like the general term, relative to an allocated RB (the common simulator reading,
          e.g. WiLabV2Xsim). The IQ-image and carrier-leakage levels are as quoted in the
          literature and open simulators; they were not checked against the specification
          text.

        The three contributions are added in linear power. ``EVM`` from
        :data:`EVM_BY_QM`; ``N_RB`` is the carrier's PRB count, ``L_CRB = count x subch_prbs``.
        """
        n_rb = self.total_prbs
        l_crb = count * self.subch_prbs
        start = self.pool_offset_prb + first * self.subch_prbs
        stop = start + l_crb - 1
        rb = np.arange(n_rb)
        delta = np.maximum(start - rb, rb - stop)  # <= 0 inside the allocation
        evm = EVM_BY_QM[int(qm)]
        gen = np.maximum(-25.0 - 10.0 * np.log10(n_rb / l_crb),
                         20.0 * np.log10(evm) - 3.0 - 5.0 * (np.abs(delta) - 1) / l_crb)
        high = tx_power_dbm is None or tx_power_dbm > 10.0
        if tx_power_dbm is not None:
            p_rb = tx_power_dbm - 10.0 * np.log10(l_crb)
            gen = np.maximum(gen, -57.0 + 10.0 * np.log10(self.scs_hz / 15e3) - p_rb)
        rel = np.power(10.0, gen / 10.0)
        image = n_rb - 1 - rb
        iq_db = -28.0 if high else -25.0
        rel = rel + np.where((image >= start) & (image <= stop), 10.0 ** (iq_db / 10.0), 0.0)
        cl_db = carrier_leakage_db(tx_power_dbm)
        dc = [n_rb // 2] if n_rb % 2 else [n_rb // 2 - 1, n_rb // 2]
        rel[dc] += 10.0 ** (cl_db / 10.0)
        rel[delta <= 0] = 0.0
        return rel

    def _inband_leak_uncached(self, first: int, count: int, qm: int,
                              tx_power_key: float | None) -> np.ndarray:
        rel = self.inband_rel_per_rb(first, count, qm, tx_power_key)
        p = self.subch_prbs
        pool = rel[self.pool_offset_prb: self.pool_offset_prb + self.n_subch * p]
        leak = pool.reshape(self.n_subch, p).sum(axis=1) / p
        leak[first: first + count] = 0.0
        leak.setflags(write=False)
        return leak

    def inband_leak_lin(self, first: int, count: int, qm: int = 2,
                        tx_power_dbm: float | None = None) -> np.ndarray:
        """(K,) power leaked into each subchannel by a TB on ``first .. first+count-1``,
        relative to the TB's in-band power per subchannel (linear; 0 on its own subchannels).

        Computed per RB by :meth:`inband_rel_per_rb` and summed over each subchannel's RBs:
        ``leak_k = sum_{r in k} rel_r / subch_prbs``. Read-only, cached.
        """
        key = None if tx_power_dbm is None else round(float(tx_power_dbm), 2)
        return self._leak_cache(int(first), int(count), int(qm), key)

    def tb_profile(self, first: int, count: int, qm: int, tx_power_dbm: float | None,
                   inband: bool) -> tuple[np.ndarray, np.ndarray]:
        """Cached ``(own, emission)`` rows (K,) of a TB: the bool mask of its subchannels and
        :meth:`emission_mask` (read-only arrays, shared between calls)."""
        key = None if tx_power_dbm is None else round(float(tx_power_dbm), 2)
        return self._profile_cache(int(first), int(count), int(qm), key, bool(inband))

    def _tb_profile_uncached(self, first: int, count: int, qm: int, key: float | None,
                             inband: bool) -> tuple[np.ndarray, np.ndarray]:
        own = np.zeros(self.n_subch, dtype=bool)
        own[first: first + count] = True
        emis = self.emission_mask(first, count, qm, key, inband)
        own.setflags(write=False)
        emis.setflags(write=False)
        return own, emis

    def emission_mask(self, first: int, count: int, qm: int = 2,
                      tx_power_dbm: float | None = None, inband: bool = True) -> np.ndarray:
        """(K,) received-power profile of a TB relative to its in-band power per subchannel:
        1 on its own subchannels plus the in-band leakage elsewhere (when ``inband``)."""
        own = np.zeros(self.n_subch)
        own[first: first + count] = 1.0
        if inband:
            return own + self.inband_leak_lin(first, count, qm, tx_power_dbm)
        return own
