"""Scenario configuration: frozen dataclasses, TOML loading, validation.

A scenario file is TOML with one table per section (``[sim]``, ``[channel]``, ``[phy]``,
``[mode2]``, ``[mac]``, ``[mobility]``, ``[traffic]``, ``[perception]``, ``[protocol]``).
Every field is declared with :func:`param`, which records its help text, unit and allowed
range; :func:`load_scenario` rejects unknown keys, wrong types and out-of-range values with a
:class:`ScenarioError` whose one-line message names the offending key.

Units are part of the field names (``_dbm``, ``_db``, ``_m``, ``_ms``, ``_us``, ``_mhz``,
``_ghz``, ``_kmh``, ``_bytes``); dimensionless fields say so in their help text.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import registry


class ScenarioError(ValueError):
    """Bad scenario input. ``str(err)`` is a single line naming the key or file."""


def param(
    default: Any,
    help: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[Any, ...] | None = None,
    lo_open: bool = False,
    check: typing.Callable[[str, list], list] | None = None,
) -> Any:
    """Declare a scenario field with a help text and an allowed range.

    ``lo``/``hi`` bound numeric values (inclusive; ``lo_open`` makes the lower bound strict),
    ``choices`` restricts strings, ``check(key, value)`` validates (and normalises) the elements
    of a list field. Every numeric field has both bounds, so that no scenario can ask for
    unbounded memory or time. Mutable defaults (lists) are copied per instance.
    """
    meta = {"help": help, "lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open,
            "check": check}
    if isinstance(default, list | dict):
        def copy(d: list | dict = default) -> list | dict:
            return type(d)(d)

        return field(default_factory=copy, metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------- input hygiene

#: longest string value, characters (paths, names)
MAX_STR = 4096
#: deepest nesting of tables and arrays accepted in a TOML input (a scenario needs 4)
MAX_DEPTH = 16
#: largest TOML input read, bytes
MAX_FILE_BYTES = 64 * 1024 * 1024
#: longest path shown in a message before it is shortened, characters
_SHOW_MAX = 160


def show(text: Any) -> str:
    """``text`` fit for a one-line message: control characters escaped, very long text
    shortened in the middle."""
    t = str(text)
    if not t.isprintable():
        t = t.encode("unicode_escape", "backslashreplace").decode("ascii")
    if len(t) > _SHOW_MAX:
        t = f"{t[:_SHOW_MAX // 2]}...{t[-_SHOW_MAX // 2:]}"
    return t


def show_value(value: Any) -> str:
    """``repr(value)`` for a message, bounded in length (huge integers are not printed)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    try:
        return show(repr(value))
    except (ValueError, RecursionError):
        return f"a {type(value).__name__}"


def check_input_file(path: str | Path, what: str = "file") -> Path:
    """``path`` must name an existing regular file (symlinks to one are fine): FIFOs, devices,
    sockets and directories are refused without being opened (opening a FIFO blocks until a
    writer comes, reading a device may never end). Raises a one-line ScenarioError."""
    import stat

    p = Path(path)
    if str(path) == "":
        raise ScenarioError(f"{what}: empty path")
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ScenarioError(f"{show(p)}: no such file") from None
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise ScenarioError(f"{show(p)}: cannot read ({reason})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else
                "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise ScenarioError(f"{show(p)}: is {kind}, not a {what}")
    return p


def _as_finite(key: str, v: Any) -> float:
    """``v`` as a finite float (TOML integers of any size and floats; not booleans)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ScenarioError(f"{key}: expected a number, got {show_value(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise ScenarioError(f"{key}: {show_value(v)} out of range") from None
    if not math.isfinite(x):
        raise ScenarioError(f"{key}: expected a finite number, got {show_value(v)}")
    return x


def _finite(key: str, v: Any, lo: float, hi: float) -> float:
    x = _as_finite(key, v)
    if not lo <= x <= hi:
        raise ScenarioError(f"{key}: {show_value(v)} out of range (must be in [{lo}, {hi}])")
    return x


def _max_len(key: str, value: list, n: int) -> None:
    if len(value) > n:
        raise ScenarioError(f"{key}: {len(value)} elements, at most {n} allowed")


#: TS 38.331 SL-ResourceReservePeriod-r16: sl-ResourceReservePeriod1 (ms100 ... ms1000, in
#: steps of 100 ms; ms0 means "no reservation", which cannot project anything) or
#: sl-ResourceReservePeriod2 (1 ... 99 ms); sl-ResourceReservePeriodList holds 1 ... 16 of them
RESERVATION_PERIODS_MS: tuple[int, ...] = tuple(range(1, 100)) + tuple(range(100, 1001, 100))


def _reservation_periods(key: str, value: list) -> list:
    _max_len(key, value, 16)
    out = []
    for i, v in enumerate(value):
        x = _finite(f"{key}[{i}]", v, 1.0, 1000.0)
        if not x.is_integer() or int(x) not in RESERVATION_PERIODS_MS:
            raise ScenarioError(f"{key}[{i}]: {show_value(v)} is not a TS 38.331 "
                                "sl-ResourceReservePeriod (1-99 ms or 100, 200, ..., 1000 ms)")
        out.append(x)
    return out


#: slot types of a TDD pattern (5G-LENA's TddPattern strings; sidelink only in UL slots)
TDD_SLOT_TYPES = ("DL", "UL", "F", "S")


def _tdd_pattern(key: str, value: list) -> list:
    """``mode2.tdd_pattern``: empty, or 1..80 slot types of :data:`TDD_SLOT_TYPES` with at
    least one UL slot."""
    _max_len(key, value, 80)
    for i, v in enumerate(value):
        if v not in TDD_SLOT_TYPES:
            raise ScenarioError(f"{key}[{i}]: {show_value(v)} is not one of "
                                f"{', '.join(TDD_SLOT_TYPES)}")
    if value and "UL" not in value:
        raise ScenarioError(f"{key}: no UL slot (sidelink uses the UL slots)")
    return list(value)


def _sl_bitmap(key: str, value: list) -> list:
    """``mode2.sl_bitmap``: empty, or 1..160 bits (0/1, TS 38.331 sl-TimeResource: 10..160)
    with at least one 1."""
    _max_len(key, value, 160)
    for i, v in enumerate(value):
        if isinstance(v, bool) or v not in (0, 1):
            raise ScenarioError(f"{key}[{i}]: {show_value(v)} is not 0 or 1")
    if value and 1 not in value:
        raise ScenarioError(f"{key}: no slot in the pool (every bit is 0)")
    return [int(v) for v in value]


def _vtype_names(key: str, value: list) -> list:
    _max_len(key, value, 1000)
    for i, v in enumerate(value):
        if not isinstance(v, str) or not v or len(v) > 256 or not v.isprintable():
            raise ScenarioError(f"{key}[{i}]: expected a vType id (non-empty printable "
                                f"string), got {show_value(v)}")
    return list(value)


#: coordinates of positions and centres are bounded by this, m (a 2000 km square)
MAX_COORD_M = 1.0e6


def _xy_point(key: str, value: list) -> list:
    if len(value) not in (0, 2):
        raise ScenarioError(f"{key}: expected [x, y], got {show_value(value)}")
    return [_finite(f"{key}[{i}]", v, -MAX_COORD_M, MAX_COORD_M) for i, v in enumerate(value)]


def _positions(key: str, value: list) -> list:
    _max_len(key, value, 10000)
    out = []
    for i, p in enumerate(value):
        k = f"{key}[{i}]"
        if not isinstance(p, list) or len(p) not in (2, 4):
            raise ScenarioError(f"{k}: expected [x, y] or [x, y, heading_deg, speed_mps], got "
                                f"{show_value(p)}")
        row = [_finite(k, p[0], -MAX_COORD_M, MAX_COORD_M),
               _finite(k, p[1], -MAX_COORD_M, MAX_COORD_M)]
        if len(p) == 4:
            row += [_finite(f"{k} heading_deg", p[2], -360.0, 360.0),
                    _finite(f"{k} speed_mps", p[3], 0.0, 100.0)]
        out.append(row)
    return out


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class SimConfig:
    """Run control."""

    seed: int = param(1, "root seed of the run (numpy SeedSequence entropy)", lo=0, hi=2**63 - 1)
    duration_s: float = param(10.0, "simulated time measured after the warm-up, s", lo=0.0,
                              lo_open=True, hi=86400.0)
    warmup_s: float = param(0.0, "simulated time before statistics are collected, s", lo=0.0,
                            hi=3600.0)
    method: str = param("sgcp", "cooperation method: " + "; ".join(registry.help_lines()),
                        choices=registry.NAMES)
    ablation: str = param("none", "SGCP ablation: none | no_stability (beta = 1) | no_pps "
                          "(members upload everything) | no_early_fusion (clusters and PDPG "
                          "run, no uploads) | no_late_fusion | proximity (proximity-only "
                          "clustering)",
                          choices=("none", "no_stability", "no_pps", "no_early_fusion",
                                   "no_late_fusion", "proximity"))
    cycle_ms: float = param(100.0, "collaboration cycle T_c, ms", lo=10.0, hi=1000.0)
    trace_level: str = param("full", "full: every table; messages: no receptions table; "
                             "summary: metrics only", choices=("full", "messages", "summary"))
    report_range_m: float = param(300.0, "broadcast receptions are traced up to this "
                                  "distance, m", lo=0.0, lo_open=True, hi=10000.0)
    progress: bool = param(True, "show a progress bar on long runs")


@dataclass(frozen=True)
class ChannelConfig:
    """Propagation (paper Table I; TR 38.901 / TR 37.885 / WINNER+ B1)."""

    carrier_ghz: float = param(5.9, "carrier frequency f_c, GHz", lo=0.1, hi=100.0)
    pathloss: str = param("umi-los", "path-loss model: umi-los = 32.4 + 21 log10(d_3D) + "
                          "20 log10(f_c) (paper); highway-los (TR 37.885); winner-b1 "
                          "(WINNER+ B1 LOS)", choices=("umi-los", "highway-los", "winner-b1"))
    winner_effective_height: bool = param(True, "WINNER+ B1: use effective antenna heights "
                                          "h - 1 m in the breakpoint distance")
    shadowing_std_db: float = param(4.0, "log-normal shadowing standard deviation, dB",
                                    lo=0.0, hi=20.0)
    shadowing_decorr_m: float = param(10.0, "shadowing decorrelation distance, m "
                                      "(Gudmundson)", lo=0.0, lo_open=True, hi=1000.0)
    fast_fading: bool = param(True, "Rayleigh fading per link, subchannel and slot")
    noise_psd_dbm_hz: float = param(-174.0, "thermal noise PSD, dBm/Hz", lo=-200.0, hi=-100.0)
    noise_figure_db: float = param(9.0, "receiver noise figure, dB", lo=0.0, hi=30.0)
    tx_power_dbm: float = param(23.0, "transmit power over the occupied subchannels, dBm "
                                "(power_mode = total)", lo=-30.0, hi=40.0)
    power_mode: str = param("total", "total: tx_power_dbm spread over the TB's subchannels; "
                            "psd: tx_psd_dbm_per_mhz on each occupied MHz",
                            choices=("total", "psd"))
    tx_psd_dbm_per_mhz: float = param(13.0, "transmit PSD when power_mode = psd, dBm/MHz",
                                      lo=-40.0, hi=40.0)
    antenna_gain_tx_db: float = param(0.0, "transmit antenna gain, dBi", lo=-20.0, hi=20.0)
    antenna_gain_rx_db: float = param(0.0, "receive antenna gain, dBi", lo=-20.0, hi=20.0)
    antenna_height_m: float = param(1.5, "vehicle antenna height, m", lo=0.1, hi=50.0)
    rsu_antenna_height_m: float = param(5.0, "RSU antenna height, m", lo=0.1, hi=100.0)
    sensitivity_dbm: float = param(-200.0, "receiver sensitivity floor: a TB whose mean "
                                   "received power is below it is out_of_range, dBm",
                                   lo=-300.0, hi=0.0)
    cull_below_noise_db: float = param(20.0, "interferers whose mean received power is this "
                                       "far below the noise are skipped; 0 disables culling, dB",
                                       lo=0.0, hi=100.0)
    inband_emission: bool = param(True, "count TS 38.101-1 general in-band emission leakage "
                                  "into the other subchannels of a slot")
    building_blockage: bool = param(False, "links whose straight line crosses a building "
                                    "footprint of the scenario use the TR 38.901 UMi "
                                    "street-canyon NLOS path loss max(PL_LOS, 35.3 log10 d + "
                                    "22.4 + 21.3 log10 fc - 0.3 (h_UT - 1.5)); off: every link "
                                    "is LOS, as in the paper")


@dataclass(frozen=True)
class PhyConfig:
    """NR numerology, resource pool, MCS and decoding abstraction."""

    numerology: int = param(1, "NR numerology mu (SCS = 15 kHz * 2^mu)", lo=0, hi=3)
    bandwidth_mhz: float = param(40.0, "channel bandwidth, MHz", lo=1.0, hi=400.0)
    subchannels: int = param(10, "subchannels K in the resource pool", lo=1, hi=27)
    subchannel_prbs: int = param(10, "PRBs per subchannel", lo=10, hi=100)
    mcs_table: str = param("qam64", "TS 38.214 MCS table: qam64 (Table 5.1.3.1-1) or qam256 "
                           "(Table 5.1.3.1-2)", choices=("qam64", "qam256"))
    broadcast_mcs: int = param(11, "fixed MCS index of broadcast TBs", lo=0, hi=28)
    unicast_mcs_max: int = param(27, "highest MCS index link adaptation may pick", lo=0, hi=28)
    la_margin_db: float = param(9.8, "link-adaptation margin below the link's SINR estimate, "
                                "dB. Default: 10 % first-transmission BLER under Rayleigh "
                                "fading of the wanted signal around its mean SINR: "
                                "P[SINR < gamma] = 1 - exp(-gamma / SINR_mean) = 0.1 gives "
                                "gamma = -ln(0.9) SINR_mean, a margin of "
                                "-10 log10(-ln 0.9) = 9.78 dB. Used as is with la_margin_mode "
                                "= fixed; the bler mode derives the margin per TB width "
                                "instead (equal to this at one subchannel)",
                                lo=0.0, hi=30.0)
    la_margin_mode: str = param("bler", "bler: margin(L) = -10 log10(q_L) with q_L the "
                                "la_bler_target quantile of the mean of L independent Exp(1) "
                                "fades (Gamma(L, 1/L)), i.e. the first-transmission BLER "
                                "target under this medium's per-subchannel Rayleigh fading "
                                "(9.78 dB at L = 1, 2.2 dB at L = 10; 0 dB without fast "
                                "fading); fixed: la_margin_db for every L",
                                choices=("bler", "fixed"))
    la_bler_target: float = param(0.1, "first-transmission BLER target of the bler margin "
                                  "mode (0.1: the usual 10 % operating point of NR link "
                                  "adaptation, TS 38.214 CQI definition)", lo=0.001, hi=0.5)
    la_estimator: str = param("mean", "SINR estimate of unicast link adaptation: mean = mean "
                              "received power from the mean-gain cache over the EWMA of the "
                              "interference-plus-noise measured on the link; last = the "
                              "last measured (faded) SINR", choices=("mean", "last"))
    la_ewma_weight: float = param(0.2, "weight of the newest sample in the EWMA (linear, mW) of "
                                  "the link's measured interference plus noise (la_estimator "
                                  "= mean); 0.2 averages about the last 5-10 measurements",
                                  lo=0.01, hi=1.0)
    la_default_mcs: int = param(11, "unicast MCS before any SINR of the link is known",
                                lo=0, hi=28)
    alpha: float = param(0.4, "decoding abstraction: SINR >= 2^(eta/alpha) - 1 (WiLabV2Xsim)",
                         lo=0.05, hi=1.0)
    threshold_model: str = param("nr_tbs", "spectral efficiency eta of the decoding threshold "
                                 "2^(eta/alpha) - 1: nr_tbs = TBS / (L subchannel bandwidth x "
                                 "slot); wilab = WiLabV2Xsim's findRBsBeaconSINRmin_5G, "
                                 "12 x 14 REs per PRB carrying TBS / N_RE bits each over one "
                                 "PRB's bandwidth x slot (about 2x the nr_tbs eta: 6.3 dB "
                                 "instead of 1.6 dB for MCS 7 on 2 x 10 PRBs at 15 kHz); fixed "
                                 "= fixed_threshold_db for every MCS and width (a peer's "
                                 "link-level curve; not meant for link adaptation)",
                                 choices=("nr_tbs", "wilab", "fixed"))
    fixed_threshold_db: float = param(5.3, "decoding SINR threshold of every TB when "
                                      "threshold_model = fixed, dB (a link-level BLER curve's "
                                      "50 % point for one packet format; default: 190 B, QPSK "
                                      "r = 0.7 on 10 RBs, 3GPP R1-160284 as used by the UMH "
                                      "LTE-V2X Mode 4 model, 0.7 at 4 dB and 0.4 at 6 dB)",
                                      lo=-20.0, hi=40.0)
    esm: str = param("mean", "effective-SINR mapping over a TB's subchannels: mean (linear) or "
                     "eesm", choices=("mean", "eesm"))
    sci_threshold_db: float = param(-1.0, "PSCCH (SCI) decoding SINR threshold on the TB's "
                                    "first subchannel, dB. Default reasoning: the PHY's "
                                    "2^(eta/alpha) - 1 abstraction applied to a 60-bit SCI-1 "
                                    "(~36 bits + 24 CRC) on 10 PRBs x 3 symbols gives -5.1 dB "
                                    "(Phy.sci_abstraction_threshold_db); -1 dB keeps a 4 dB "
                                    "margin for the short polar code and PSCCH channel "
                                    "estimation, and stays below every data threshold of the "
                                    "default broadcast MCS, so SCI loss bites only at the edge",
                                    lo=-30.0, hi=30.0)
    sci_decoding: bool = param(True, "model SCI loss (a TB whose SCI is lost is not decoded "
                               "and not sensed)")
    pscch_symbols: int = param(3, "PSCCH symbols (TS 38.211: 2 or 3)", lo=2, hi=3)
    dmrs_symbols: int = param(3, "PSSCH DMRS symbols per slot", lo=2, hi=4)


def _thres_rsrp_list(key: str, value: list) -> list:
    """``sl-Thres-RSRP-List``: empty, or 64 thresholds (dBm), entry ``i = prio_RX + (prio_TX -
    1) 8`` (1-based, TS 38.214 8.1.4 step 3) at list position ``i - 1``."""
    if len(value) not in (0, 64):
        raise ScenarioError(f"{key}: {len(value)} elements, expected 0 or 64 (8 x 8 priority "
                            "pairs)")
    return [_finite(f"{key}[{i}]", v, -160.0, 0.0) for i, v in enumerate(value)]


#: TS 38.214 Table 8.1.4-1 / 8.1.4-2: T_proc,0 and T_proc,1 (slots) per SL numerology 0-3
T_PROC0_SLOTS = (1, 1, 2, 4)
T_PROC1_SLOTS = (3, 5, 9, 17)


def t_proc_slots(m2: Mode2Config, mu: int) -> tuple[int, int]:
    """``(T_proc,0, T_proc,1)`` in slots: the configured values, or TS 38.214 Tables
    8.1.4-1/2 for numerology ``mu`` where they are -1."""
    t0 = int(m2.t_proc0_slots) if m2.t_proc0_slots >= 0 else T_PROC0_SLOTS[int(mu)]
    t1 = int(m2.t_proc1_slots) if m2.t_proc1_slots >= 0 else T_PROC1_SLOTS[int(mu)]
    return t0, t1


@dataclass(frozen=True)
class Mode2Config:
    """Sidelink resource allocation Mode 2 (TS 38.214 8.1.4) and congestion control."""

    sensing: bool = param(True, "sensing-based selection (TS 38.214 8.1.4 steps 5-7); false: "
                          "S_A is every resource of the selection window, with no "
                          "unmonitored-slot or RSRP exclusion (the UE picks uniformly), as "
                          "5G-LENA's NrSlUeMac with EnableSensing = false (its default, and "
                          "that of its NR-V2X examples); also disables the s_rssi ranking")
    tdd_pattern: list = param([], "TDD pattern of the carrier, repeated: slot types DL, UL, F, "
                              "S (e.g. DL DL DL F UL UL UL UL UL UL, 5G-LENA's tddPattern); "
                              "sidelink only in UL slots (5G-LENA NrSlUeRrc::"
                              "GetPhysicalSlPool); empty: every slot can be sidelink",
                              check=_tdd_pattern)
    sl_bitmap: list = param([], "resource pool time bitmap (TS 38.331 sl-TimeResource, "
                            "5G-LENA slBitMap), repeated over the slots that can be sidelink "
                            "(the UL slots of tdd_pattern, or every slot): 1 = the slot is in "
                            "the pool; selections and retransmissions use pool slots only; "
                            "empty: every such slot", check=_sl_bitmap)
    sensing_window_ms: float = param(1100.0, "sensing window, ms", lo=100.0, hi=1100.0)
    t1_slots: int = param(2, "selection window start T1, slots (TS 38.214 8.1.4: "
                          "0 <= T1 <= T_proc,1)", lo=0, hi=32)
    t_proc0_slots: int = param(-1, "T_proc,0: the sensing window ends at n - T_proc,0, slots; "
                               "-1: TS 38.214 Table 8.1.4-1 for phy.numerology (1, 1, 2, 4 "
                               "slots for mu 0-3)", lo=-1, hi=64)
    t_proc1_slots: int = param(-1, "T_proc,1: upper bound of T1 and the re-evaluation lead T3, "
                               "slots; -1: TS 38.214 Table 8.1.4-2 for phy.numerology (3, 5, "
                               "9, 17 slots for mu 0-3)", lo=-1, hi=64)
    t2_ms: float = param(100.0, "selection window end T2 = min(t2_ms, packet delay budget), ms",
                         lo=1.0, hi=1000.0)
    rsrp_threshold_dbm: float = param(-128.0, "initial RSRP exclusion threshold, dBm",
                                      lo=-160.0, hi=0.0)
    rsrp_threshold_list: list = param([], "sl-Thres-RSRP-List: 64 RSRP thresholds (dBm) per "
                                      "(prio_RX, prio_TX), entry prio_RX + (prio_TX - 1) * 8 "
                                      "(1-based, TS 38.214 8.1.4 step 3); the MAC gives "
                                      "the TX priority of the packet to every selection, "
                                      "re-evaluation and pre-emption check; empty: "
                                      "rsrp_threshold_dbm for every pair",
                                      check=_thres_rsrp_list)
    rsrp_step_db: float = param(3.0, "threshold increment while too few candidates, dB",
                                lo=0.1, hi=20.0)
    min_candidate_ratio: float = param(0.2, "X: share of candidates that must remain",
                                       lo=0.01, hi=1.0)
    sensing_ranking: str = param("rsrp", "how the candidates left after the RSRP exclusion are "
                                 "narrowed before the uniform choice: rsrp = NR Mode 2 (TS "
                                 "38.214 8.1.4: uniform among all of S_A); s_rssi = LTE Mode 4 "
                                 "(TS 36.213 14.1.1.6 step 8: keep the min_candidate_ratio "
                                 "share of M_total with the lowest S-RSSI, averaged linearly "
                                 "over the monitored slots y - j P_step of the sensing window)",
                                 choices=("rsrp", "s_rssi"))
    reevaluation: bool = param(True, "re-evaluation (TS 38.214 8.1.4, TS 38.321 5.22.1.2): "
                               "selected resources not yet announced by an SCI are checked "
                               "again in slot m - T3 (T3 = T_proc,1) and reselected when they "
                               "left S_A; a Rel-16 UE always does it (WiLabV2Xsim's "
                               "resourceReEvaluation defaults to false: set false to match it)")
    preemption: bool = param(False, "pre-emption (TS 38.214 8.1.4, sl-PreemptionEnable): a "
                             "resource already announced by an SCI is reselected when, in "
                             "slot m - T3, a reservation of higher priority (prio_RX < "
                             "prio_TX) with RSRP above Th(prio_RX, prio_TX) overlaps it; off "
                             "by default as sl-PreemptionEnable is an optional field of TS "
                             "38.331 (absent: no pre-emption)")
    preemption_priority_threshold: int = param(0, "sl-PreemptionEnable level pl1 .. pl8: "
                                               "pre-emption only by reservations of priority "
                                               "value below it (prio_RX < level); 0 = "
                                               "'enabled' (any prio_RX < prio_TX)", lo=0, hi=8)
    reselection_min: int = param(5, "reselection counter lower bound (RRI 100 ms)", lo=1, hi=1500)
    reselection_max: int = param(15, "reselection counter upper bound (RRI 100 ms)", lo=1, hi=1500)
    p_keep: float = param(0.4, "probability of keeping the resource at counter expiry",
                          lo=0.0, hi=1.0)
    cbr_rssi_threshold_dbm: float = param(-94.0, "S-RSSI threshold for CBR (TS 38.215), dBm",
                                          lo=-150.0, hi=0.0)
    congestion_control: bool = param(False, "enforce ETSI TS 103 574 CR limits")
    cr_action: str = param("drop", "what the MAC does over the CR limit", choices=("drop",
                                                                                  "reduce_retx"))
    reservation_periods_ms: list = param([], "pool reservation periods (TS 38.331 "
                                         "sl-ResourceReservePeriodList) used to project "
                                         "unmonitored slots, ms; empty: the flow's own RRI for "
                                         "SB-SPS, traffic.beacon_period_ms for dynamic "
                                         "selection", check=_reservation_periods)


@dataclass(frozen=True)
class MacConfig:
    """MAC: HARQ and blind retransmissions."""

    harq_max_retx: int = param(3, "unicast HARQ retransmissions on NACK (NR sidelink allows up "
                               "to 32 transmissions of a TB; 3 keeps the residual loss of a "
                               "TB at the 10 % initial-BLER target near 1e-4, so a segmented "
                               "upload of ~10 TBs survives)", lo=0, hi=8)
    blind_retx: int = param(0, "broadcast blind retransmissions per TB, in further slots "
                            "within 32 slots of the first (TS 38.212 SCI 1-A time resource "
                            "assignment); the SCI of each transmission announces up to two "
                            "of the later ones (sl-MaxNumPerReserve = 3) and other radios' "
                            "sensing excludes them. 0 as WiLabV2Xsim "
                            "(cv2xNumberOfReplicasMax = 1: one transmission)", lo=0, hi=4)
    harq_feedback_slots: int = param(2, "PSFCH feedback delay, slots", lo=1, hi=16)
    resolve_batch_slots: int = param(64, "medium: busy slots whose outcome no process awaits "
                                     "(broadcasts to nodes without receive callbacks) are "
                                     "resolved together, at the latest this many slots after "
                                     "the first of them and always before anything reads or "
                                     "changes the radio state; a pure speed-up with identical "
                                     "results; 0 resolves every busy slot at its end", lo=0,
                                     hi=190)


@dataclass(frozen=True)
class MobilityConfig:
    """Where vehicles come from."""

    kind: str = param("highway", "highway (scripted multi-lane road), static (fixed "
                      "positions), sumo (libsumo), fcd (replay of SUMO FCD output)",
                      choices=("highway", "static", "sumo", "fcd"))
    # scripted highway
    road_length_m: float = param(2000.0, "highway length, m", lo=10.0, hi=50000.0)
    lanes_per_direction: int = param(3, "lanes per direction", lo=1, hi=10)
    lane_width_m: float = param(4.0, "lane width, m", lo=1.0, hi=10.0)
    density_per_km: float = param(100.0, "vehicles per km (both directions)", lo=0.1, hi=1000.0)
    speed_mean_kmh: float = param(70.0, "mean speed, km/h", lo=0.0, hi=300.0)
    speed_std_kmh: float = param(10.0, "speed standard deviation, km/h", lo=0.0, hi=100.0)
    wraparound: bool = param(True, "highway vehicles leaving one end re-enter at the other; "
                             "distances wrap too")
    wrap_distances: bool = param(True, "with wraparound: the radio measures distances around "
                                 "the ring (min(|dx|, L - |dx|)); false: vehicles still "
                                 "re-enter but distances are plain Euclidean, as on "
                                 "WiLabV2Xsim's highway (updatePosition.m wraps x modulo the "
                                 "road, computeDistance.m does not)")
    vehicle_length_m: float = param(4.5, "scripted vehicle length, m", lo=0.5, hi=30.0)
    vehicle_width_m: float = param(1.8, "scripted vehicle width, m", lo=0.5, hi=5.0)
    vehicle_height_m: float = param(1.5, "scripted vehicle height, m", lo=0.5, hi=6.0)
    min_gap_m: float = param(2.5, "scripted highway: minimum bumper-to-bumper gap between "
                             "vehicles of a lane at placement, m (SUMO's default minGap)",
                             lo=0.0, hi=100.0)
    # static layouts: list of [x_m, y_m] or [x_m, y_m, heading_deg, speed_mps]
    positions: list = param([], "static layout: [[x, y(, heading_deg, speed_mps)], ...] (m, "
                            "m, deg, m/s)", check=_positions)
    # SUMO
    network: str = param("intersection", "built-in generated network (intersection) when "
                         "neither sumocfg nor net is given")
    sumocfg: str = param("", ".sumocfg path, relative to the scenario file")
    net: str = param("", ".net.xml path, relative to the scenario file")
    routes: str = param("", "route/trip file(s), comma-separated, relative to the scenario")
    additional: str = param("", "additional file(s), comma-separated")
    fcd_file: str = param("", "FCD trace (.xml, .xml.gz, .csv, .parquet) when kind = fcd")
    step_s: float = param(0.1, "SUMO step length, s", lo=0.01, hi=1.0)
    cav_share: float = param(0.2, "CAV penetration rate (seeded choice)", lo=0.0, hi=1.0)
    cav_vtypes: list = param([], "vTypes that are CAVs (overrides cav_share when non-empty)",
                             check=_vtype_names)
    aoi_center: list = param([], "area of interest centre [x, y], m; default: busiest "
                             "signalized junction", check=_xy_point)
    aoi_radius_m: float = param(200.0, "area-of-interest radius, m (200 m holds ~100 "
                                "vehicles in the built-in network, see mobility/netgen.py)",
                                lo=1.0, hi=1.0e6)
    demand_period_s: float = param(0.6, "randomTrips insertion period of the built-in "
                                   "network, s (0.6 s: the densest stationary demand, "
                                   "tuned in mobility/netgen.py)", lo=0.05, hi=100.0)
    sumo_warmup_s: float = param(300.0, "SUMO time simulated before the radio starts, s "
                                 "(the built-in network reaches its stationary load in "
                                 "~300 s)", lo=0.0, hi=86400.0)
    sumo_state_cache: bool | str = param(False, "reuse SUMO's state after the warm-up from "
                                         "the tool's cache (keyed by every input; "
                                         "mobility/sumo_state.py): true, false, or \"auto\" "
                                         "(true unless SUMO writes outputs of its own besides "
                                         "its log, which then cover the warm-up too)",
                                         choices=("auto", True, False))
    buildings: bool | str = param(True, "built-in network: a building footprint in every "
                                  "inner block (LiDAR occluders); user networks: polygons of a "
                                  "type containing 'building' in the additional files are "
                                  "used; \"blocks\": as true, and a network without building "
                                  "polygons gets footprints from its city blocks "
                                  "(mobility/blocks.py)", choices=(True, False, "blocks"))
    demand_duration_s: float = param(3600.0, "built-in network: randomTrips generates "
                                     "departures over [0, demand_duration_s), s (runs "
                                     "longer than that see the traffic drain)", lo=10.0, hi=86400.0)


@dataclass(frozen=True)
class TrafficConfig:
    """Periodic status traffic (beacons / CAMs)."""

    beacon_bytes: int = param(300, "periodic message size, bytes", lo=10, hi=100000)
    beacon_period_ms: float = param(100.0, "periodic message interval (RRI), ms", lo=10.0,
                                    hi=1000.0)
    beacon_jitter: bool = param(True, "random first generation time within one period")
    beacon_senders: str = param("cav", "who has a radio and beacons with method = beacons: "
                                "cav (CAVs only) or all vehicles", choices=("cav", "all"))


@dataclass(frozen=True)
class PerceptionConfig:
    """Grid, LiDAR, utility f(rho) and the surrogate detector."""

    grid_m: float = param(10.0, "grid cell size, m", lo=1.0, hi=100.0)
    r_sens_m: float = param(50.0, "sensing radius R_sens, m", lo=1.0, hi=500.0)
    r_req_m: float = param(100.0, "requirement radius R_req, m (assumption: the paper gives "
                           "no value)", lo=1.0, hi=1000.0)
    lidar_channels: int = param(32, "LiDAR channels", lo=1, hi=256)
    lidar_upper_fov_deg: float = param(10.0, "upper vertical FOV, deg", lo=-90.0, hi=90.0)
    lidar_lower_fov_deg: float = param(-30.0, "lower vertical FOV, deg", lo=-90.0, hi=90.0)
    lidar_points_per_s: float = param(56000.0, "LiDAR points per second", lo=100.0, hi=1.0e7)
    lidar_rotation_hz: float = param(10.0, "LiDAR rotation frequency, Hz", lo=1.0, hi=100.0)
    lidar_range_m: float = param(50.0, "LiDAR range, m", lo=1.0, hi=500.0)
    lidar_height_m: float = param(1.9, "LiDAR mount height above ground, m", lo=0.1, hi=10.0)
    f_max: float = param(1.0, "utility ceiling f_max", lo=0.0, lo_open=True, hi=1000.0)
    rho_th: float = param(2.0, "saturation threshold rho_th, points/m^2", lo=0.0, lo_open=True,
                          hi=10000.0)
    epsilon: float = param(0.05, "f(rho_th) = (1 - epsilon) f_max", lo=1e-6, hi=0.5)
    detector: str = param("geometry", "surrogate detector: geometry (points, outline coverage, "
                          "viewpoints) or count (points only)", choices=("geometry", "count"))
    det_coverage_gain: float = param(3.8, "geometry detector: logit gain of outline coverage "
                                     "(0..1, centred at 1/2)", lo=0.0, hi=100.0)
    det_view_gain: float = param(6.5, "geometry detector: logit gain of the viewpoint spread "
                                 "(circular variance of the sensors' directions, 0..1)", lo=0.0,
                                 hi=100.0)
    det_unseen_sigma_rel: float = param(0.1, "geometry detector: box error std per metre of "
                                        "outline extent no point spans (centre, m/m; size, "
                                        "relative)", lo=0.0, hi=10.0)
    det_yaw_unseen_gain: float = param(1.0, "geometry detector: heading std grows by this "
                                       "factor times the unspanned share of the better-seen "
                                       "axis", lo=0.0, hi=100.0)
    det_range_gain: float = param(-5.0, "geometry detector: logit term det_range_gain x "
                                  "ln(max(range, 30 m) / 30 m), range = nearest sensor that hit "
                                  "the object (fitted to Waymo's by-range AP, README)",
                                  lo=-100.0, hi=100.0)
    det_range_sigma_rel: float = param(0.0, "geometry detector: box-centre error std per metre "
                                       "of range, added in quadrature (m/m; the by-range fit "
                                       "puts it at 0, README)", lo=0.0, hi=1.0)
    payload_encoding: str = param("raw", "upload point encoding: raw float32 xyz+intensity "
                                  "(16 B/pt), int16 fixed point (7 B/pt) or draco (DracoPy)",
                                  choices=("raw", "int16", "draco"))
    payload_precision_m: float = param(0.01, "position step of the int16 and draco encodings, "
                                       "m", lo=1e-4, hi=1.0)
    ground_removal: bool = param(False, "drop points near a fitted ground plane before upload")
    payload_ground_threshold_m: float = param(0.2, "ground removal height over the fitted "
                                              "plane, m", lo=0.0, hi=2.0)
    det_geo_n50: float = param(2.1, "geometry detector: points at which detection "
                               "probability is p_max/2 for coverage 1/2 and one viewpoint "
                               "(fitted to OPV2V, README)", lo=0.1, hi=100000.0)
    det_geo_slope: float = param(3.4, "geometry detector: steepness vs log point count "
                                 "(fitted)", lo=0.1, hi=100.0)
    det_geo_sigma0_m: float = param(0.27, "geometry detector: box-centre noise std at one "
                                    "point, m (fitted)", lo=0.0, hi=100.0)
    det_geo_sigma_min_m: float = param(0.08, "geometry detector: box-centre noise std floor, "
                                       "m (fitted)", lo=0.0, hi=100.0)
    det_geo_fp_per_frame: float = param(1.0, "geometry detector: mean false positives per "
                                        "detector pass (fitted)", lo=0.0, hi=1000.0)
    det_geo_fp_score_max: float = param(0.6, "geometry detector: false-positive scores are "
                                        "uniform in [0.05, this] (fitted)", lo=0.05, hi=1.0)
    det_n50: float = param(8.0, "object point count at which detection probability is 0.5",
                           lo=0.1, hi=100000.0)
    det_slope: float = param(1.5, "steepness of detection probability vs log point count",
                             lo=0.1, hi=100.0)
    det_pmax: float = param(0.98, "detection probability ceiling", lo=0.0, hi=1.0)
    det_sigma0_m: float = param(0.8, "box-centre noise std at one point, m", lo=0.0, hi=100.0)
    det_sigma_min_m: float = param(0.12, "box-centre noise std floor, m", lo=0.0, hi=100.0)
    det_yaw_sigma0_deg: float = param(15.0, "heading noise std at one point, deg", lo=0.0, hi=180.0)
    det_size_sigma_rel: float = param(0.1, "relative size noise std at one point", lo=0.0, hi=10.0)
    det_fp_per_frame: float = param(0.3, "mean false positives per frame", lo=0.0, hi=1000.0)
    det_min_points: int = param(1, "objects with fewer points are never detected", lo=1, hi=1000000)
    late_fusion_iou: float = param(0.1, "BEV IoU above which late-fusion boxes merge", lo=0.0,
                                   hi=1.0)
    lidar_dropoff_rate: float = param(0.0, "share of LiDAR returns dropped at random (CARLA "
                                      "dropoff_general_rate; CARLA's default 0.45, off here so "
                                      "densities match the geometric figures)", lo=0.0, hi=0.99)
    lidar_random_phase: bool = param(True, "random azimuth phase per frame (a spinning sensor "
                                     "is not synchronised with the cycle)")
    building_height_m: float = param(15.0, "height of building polygons, m (assumption: "
                                     "4-5 storey blocks)", lo=0.1, hi=1000.0)
    det_yaw_sigma_min_deg: float = param(1.0, "heading noise std floor, deg", lo=0.0, hi=180.0)
    det_size_sigma_min_rel: float = param(0.02, "relative size noise std floor", lo=0.0, hi=10.0)
    det_score_sigma: float = param(0.3, "score noise std in logit units", lo=0.0, hi=100.0)
    det_fp_score_max: float = param(0.3, "false-positive scores are uniform in "
                                    "[0.05, det_fp_score_max]", lo=0.05, hi=1.0)
    eval_ranking: str = param("global", "AP ranking of detections: global (all cycles and egos) "
                              "or per_frame (OpenCOOD's default)", choices=("global", "per_frame"))
    eval_visible_only: bool = param(False, "ground truth only vehicles with >= 1 LiDAR point in "
                                    "any CAV's frame of the cycle (OPV2V labelling)")
    calibration_frames: int = param(60, "scenes generated by sgcp-des calibrate", lo=1, hi=100000)
    calibration_metric: str = param("ap03", "accuracy per density bin fitted by calibrate: "
                                    "ap03 (AP@0.3, the paper's) or recall03",
                                    choices=("ap03", "recall03"))


@dataclass(frozen=True)
class ProtocolConfig:
    """SGCP protocol parameters (paper Table I and Sec. V)."""

    n_max: int = param(4, "maximum cluster size N_max", lo=1, hi=64)
    t_stab_ms: float = param(500.0, "stability window T_stab, ms", lo=0.0, hi=100000.0)
    alpha: float = param(0.7, "leader election weight alpha", lo=0.0, hi=1.0)
    neighbour_factor: float = param(2.0, "neighbouring clusters within factor * R_sens",
                                    lo=0.1, hi=100.0)
    neighbour_timeout_cycles: int = param(5, "a CAV not heard (any message) for this many "
                                          "cycles is dropped from neighbour tables and "
                                          "clusters; SB-SPS half-duplex collisions last until "
                                          "reselection (5-15 periods), so 1-2 would break "
                                          "clusters on every such collision", lo=1, hi=100)
    comm_range_m: float = param(100.0, "communication range used for neighbour tables, m",
                                lo=1.0, hi=10000.0)
    budget_subchannels: int = param(3, "PPS budget B_h: subchannels a leader may grant per "
                                    "cycle (paper Alg. 3; its value is not in Table I: 3 = "
                                    "N_max - 1, one subchannel for each member of a full "
                                    "cluster as Alg. 3 assigns them; budget left when fewer "
                                    "members are scheduled widens their grants)", lo=1,
                                    hi=100)
    baseline_phases: int = param(2, "RS / MUG / FullPerception: the upload window is split "
                                 "into this many equal runs of slots; a link uses one "
                                 "subchannel in every slot of its phase, a CAV may transmit "
                                 "in one phase and receive in another (slot-level half-"
                                 "duplex, paper eq. half_duplex); 2 is the least that lets a "
                                 "CAV both upload and receive in one window (our choice)",
                                 lo=1, hi=30)
    pdpg_max_rounds: int = param(4, "maximum PDPG rounds per cycle", lo=1, hi=32)
    formation_max_iterations: int = param(8, "maximum formation iterations per trigger",
                                          lo=1, hi=64)
    motion_deviation_m: float = param(10.0, "re-form when a member deviates from its "
                                      "predicted position by more, m", lo=0.0, hi=10000.0)
    bytes_per_point: int = param(16, "point-cloud payload per point, bytes", lo=1, hi=4096)
    header_bytes: int = param(40, "message header bytes", lo=0, hi=10000)
    det_bytes_per_object: int = param(35, "detection message bytes per object", lo=1, hi=10000)
    harq_reserve_quantile: float = param(0.99, "slots of each upload grant kept for HARQ "
                                         "retransmissions: enough for this quantile of the "
                                         "retransmissions its new TBs need at the link-"
                                         "adaptation BLER target phy.la_bler_target "
                                         "(negative binomial; 60 slots at 10 %: 12 kept); 0 "
                                         "keeps none (our choice, the paper has no HARQ "
                                         "model)", lo=0.0, hi=0.9999)
    n_bit_flop: float = param(5000.0, "n_bit: floating-point operations per input bit "
                              "(with f_flops and detector_base_ms: a 5 600-point frame costs "
                              "8.6 ms, a 20 000-point fused frame 17.8 ms, around PointPillars' "
                              "16 ms per frame, Lang et al. CVPR 2019)", lo=0.0, hi=1.0e9)
    f_flops: float = param(1.0e12, "f_i: leader compute capacity, FLOPS", lo=1.0, hi=1.0e18)
    detector_base_ms: float = param(5.0, "fixed detector run time per pass, ms", lo=0.0, hi=10000.0)
    density_q_min_pts_m2: float = param(0.01, "lowest non-zero code of the 8-bit log density "
                                        "quantiser in beacons/claims (one point per 10 m "
                                        "cell), points/m^2", lo=0.0, lo_open=True, hi=1.0e6)
    density_q_max_pts_m2: float = param(1000.0, "highest code of the density quantiser "
                                        "(a whole LiDAR frame in one 10 m cell is 56), "
                                        "points/m^2", lo=0.0, lo_open=True, hi=1.0e6)
    formation_min_gain: float = param(1e-9, "a formation move must raise Phi(C) by more "
                                      "than this (float guard of the potential rule), "
                                      "utility units", lo=0.0, hi=1000.0)
    loss_injection: float = param(0.0, "probability that a receiver discards a completely "
                                  "received protocol message of any type (beacons, control, "
                                  "uploads, detections), on top of the radio's own losses; "
                                  "one seeded stream per receiver (loss/<vid>); for "
                                  "robustness studies, 0 = off", lo=0.0, hi=1.0)
    # phase windows inside the cycle (ms from cycle start)
    t_beacon_ms: float = param(20.0, "beacons and formation messages by this time, ms", lo=0.0,
                               hi=1000.0)
    t_join_ms: float = param(28.0, "leaders answer JoinRequests at this time, ms", lo=0.0,
                             hi=1000.0)
    t_formation_ms: float = param(40.0, "formation handshake (accept, leave, update) ends, ms",
                                  lo=0.0, hi=1000.0)
    t_claims_ms: float = param(35.0, "PDPG DensityClaim rounds end, ms", lo=0.0, hi=1000.0)
    t_grant_ms: float = param(40.0, "grants sent by this time; the upload window starts "
                              "here, ms", lo=0.0, hi=1000.0)
    t_upload_ms: float = param(70.0, "upload window [t_grant, t_upload) ends, ms (the paper "
                               "gives only T_c = 100 ms; 30 ms of window leave T_cp of a "
                               "20 000-point fused frame, 17.8 ms, plus the detection "
                               "broadcast before t_deadline)", lo=0.0, hi=1000.0)
    t_deadline_ms: float = param(100.0, "detections must arrive by this time, ms", lo=0.0,
                                 hi=1000.0)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario: one instance per run, never mutated."""

    name: str = param("scenario", "scenario name")
    sim: SimConfig = field(default_factory=SimConfig)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    phy: PhyConfig = field(default_factory=PhyConfig)
    mode2: Mode2Config = field(default_factory=Mode2Config)
    mac: MacConfig = field(default_factory=MacConfig)
    mobility: MobilityConfig = field(default_factory=MobilityConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    base_dir: str = param("", "folder of the scenario file (relative paths resolve here)")

    def replace(self, **sections: Any) -> Scenario:
        """A copy with whole sections or top-level fields replaced."""
        return dataclasses.replace(self, **sections)

    def resolve_path(self, rel: str) -> Path:
        """``rel`` resolved against the scenario file's folder."""
        p = Path(rel)
        if not p.is_absolute() and self.base_dir:
            p = Path(self.base_dir) / p
        return p


_HINTS = typing.get_type_hints(Scenario)
SECTIONS: dict[str, type] = {k: v for k, v in _HINTS.items()
                             if isinstance(v, type) and dataclasses.is_dataclass(v)}


# --------------------------------------------------------------------------- validation


def _check_type(key: str, hint: Any, value: Any) -> Any:
    """Coerce ``value`` to the type ``hint`` (bool, int, float, str, list); ScenarioError."""
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: expected true/false, got {show_value(value)}")
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ScenarioError(f"{key}: expected an integer, got {show_value(value)}")
    elif hint is float:
        value = _as_finite(key, value)
    elif hint is str:
        _check_str(key, value)
    elif (hint is list or typing.get_origin(hint) is list) and not isinstance(value, list):
        raise ScenarioError(f"{key}: expected a list, got {show_value(value)}")
    return value


def _check_str(key: str, value: Any) -> None:
    if not isinstance(value, str):
        raise ScenarioError(f"{key}: expected a string, got {show_value(value)}")
    if len(value) > MAX_STR:
        raise ScenarioError(f"{key}: string of {len(value)} characters, at most {MAX_STR}")
    if not value.isprintable():
        raise ScenarioError(f"{key}: control characters (newline, tab, ...) are not "
                            f"allowed, got {show_value(value)}")


def _check_range(key: str, meta: typing.Mapping[str, Any], value: Any) -> None:
    """The field's bounds (``lo``, ``lo_open``, ``hi``) and ``choices``."""
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        op = ">" if meta.get("lo_open") else ">="
        raise ScenarioError(f"{key}: {show_value(value)} out of range (must be {op} {lo})")
    if hi is not None and value > hi:
        raise ScenarioError(f"{key}: {show_value(value)} out of range (must be <= {hi})")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ScenarioError(f"{key}: {show_value(value)} is not one of "
                            f"{', '.join(map(str, choices))}")


def _check_value(key: str, f: dataclasses.Field, hint: Any, value: Any) -> Any:
    """Coerce ``value`` to the field's type and check its range; raise ScenarioError."""
    value = _check_type(key, hint, value)
    _check_range(key, f.metadata, value)
    check = f.metadata.get("check")
    if check is not None:
        value = check(key, value)
    return value


def _unknown(key: str, known: typing.Iterable[str], part: str | None = None) -> ScenarioError:
    """``key: unknown key`` with the known names closest to ``part`` (default: the last
    component of ``key``) as a hint."""
    import difflib

    last = key.rsplit(".", 1)[-1] if part is None else part
    close = difflib.get_close_matches(last, list(known), n=2, cutoff=0.7)
    hint = f" (did you mean {' or '.join(close)}?)" if close else ""
    return ScenarioError(f"{show(key)}: unknown key{hint}")


def _build_section(name: str, cls: type, table: Any) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(f"{name}: expected a table, got {show_value(table)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        if key not in fields:
            raise _unknown(f"{name}.{key}", fields)
        kwargs[key] = _check_value(f"{name}.{key}", fields[key], hints[key], value)
    obj = cls(**kwargs)
    _cross_check(name, obj)
    return obj


def _cross_check(name: str, obj: Any) -> None:
    """Constraints between fields of one section."""
    if isinstance(obj, Mode2Config) and obj.reselection_min > obj.reselection_max:
        raise ScenarioError(f"{name}.reselection_min: larger than reselection_max")
    if isinstance(obj, PerceptionConfig) and obj.lidar_lower_fov_deg >= obj.lidar_upper_fov_deg:
        raise ScenarioError(f"{name}.lidar_lower_fov_deg: must be below lidar_upper_fov_deg")
    if isinstance(obj, ProtocolConfig):
        seq = ["t_beacon_ms", "t_claims_ms", "t_grant_ms", "t_upload_ms", "t_deadline_ms"]
        vals = [getattr(obj, k) for k in seq]
        for a, b, va, vb in zip(seq, seq[1:], vals, vals[1:], strict=False):
            if vb < va:
                raise ScenarioError(f"{name}.{b}: must not be earlier than {a} ({va} ms)")


def _phy_cross_check(sc: Scenario) -> None:
    """The resource pool must fit in the bandwidth."""
    from .units import prbs_in_bandwidth  # local import keeps config importable first

    total = prbs_in_bandwidth(sc.phy.bandwidth_mhz, sc.phy.numerology)
    need = sc.phy.subchannels * sc.phy.subchannel_prbs
    if need > total:
        raise ScenarioError(
            f"phy.subchannels: {sc.phy.subchannels} x {sc.phy.subchannel_prbs} PRBs need {need} "
            f"PRBs, {sc.phy.bandwidth_mhz} MHz at mu={sc.phy.numerology} has {total}")
    _, t_proc1 = t_proc_slots(sc.mode2, sc.phy.numerology)
    if sc.mode2.t1_slots > t_proc1:
        raise ScenarioError(f"mode2.t1_slots: {sc.mode2.t1_slots} exceeds T_proc,1 = {t_proc1} "
                            "slots (TS 38.214 8.1.4: 0 <= T1 <= T_proc,1)")
    if sc.protocol.t_deadline_ms > sc.sim.cycle_ms:
        raise ScenarioError("protocol.t_deadline_ms: later than sim.cycle_ms")


def scenario_from_dict(data: dict[str, Any], base_dir: str = "") -> Scenario:
    """Build and validate a :class:`Scenario` from a nested dict (TOML layout)."""
    if not isinstance(data, dict):
        raise ScenarioError("scenario: expected a table")
    kwargs: dict[str, Any] = {}
    top = {f.name: f for f in dataclasses.fields(Scenario)}
    for key, value in data.items():
        if key in SECTIONS:
            kwargs[key] = _build_section(key, SECTIONS[key], value)
        elif key in top and key != "base_dir":
            kwargs[key] = _check_value(key, top[key], _HINTS[key], value)
        else:
            raise _unknown(str(key), [k for k in top if k != "base_dir"])
    kwargs["base_dir"] = base_dir
    sc = Scenario(**kwargs)
    _phy_cross_check(sc)
    return sc


def _toml_loads(text: str, where: str) -> dict[str, Any]:
    """``tomllib.loads`` with every failure as a one-line ScenarioError naming ``where``, and
    the parsed data checked: no dates or times, nesting at most :data:`MAX_DEPTH`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: invalid TOML ({show(exc)})") from None
    except RecursionError:
        raise ScenarioError(f"{where}: nested too deeply") from None
    except ValueError as exc:  # e.g. integers beyond Python's 4300-digit conversion limit
        raise ScenarioError(f"{where}: invalid TOML ({show(str(exc).splitlines()[0])})") \
            from None
    check_plain(data, where)
    return data


def check_plain(data: Any, where: str) -> None:
    """Raise ScenarioError when ``data`` (parsed TOML) holds a date/time anywhere or nests
    deeper than :data:`MAX_DEPTH`; the message names the key. Iterative (no recursion)."""
    import datetime as dt

    stack: list[tuple[str, Any, int]] = [("", data, 0)]
    while stack:
        key, node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(f"{where}: {show(key)}: nested deeper than {MAX_DEPTH} levels")
        if isinstance(node, dt.date | dt.time):
            raise ScenarioError(f"{where}: {show(key)}: TOML dates and times are not scenario "
                                "values (quote it to make a string)")
        if isinstance(node, dict):
            stack += [(f"{key}.{k}" if key else str(k), v, depth + 1) for k, v in node.items()]
        elif isinstance(node, list):
            stack += [(f"{key}[{i}]", v, depth + 1) for i, v in enumerate(node)]


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``section.key=value`` (value in TOML syntax; bare words are strings)."""
    if any(c in text for c in "\n\r\x00"):
        # TOML would read the rest as further lines and drop them silently
        raise ScenarioError(f"--set {show(text)}: line breaks are not allowed; give one "
                            "section.key=value per --set")
    if "=" not in text:
        raise ScenarioError(f"--set {show(text)}: expected section.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ScenarioError(f"--set {show(text)}: expected section.key=value")
    if len(raw) > MAX_STR:
        raise ScenarioError(f"--set {show(key)}: value of {len(raw)} characters, at most "
                            f"{MAX_STR}")
    try:
        value = _toml_loads(f"v = {raw}", f"--set {key}")["v"]
    except ScenarioError as exc:
        if "nested" in str(exc):
            raise
        value = raw.strip()  # not a TOML value (or a date): the text itself, as a string
    return key, value


def apply_overrides(data: dict[str, Any], overrides: list[str] | dict[str, Any]) -> dict:
    """Return a deep copy of ``data`` with ``section.key`` overrides applied."""
    import copy

    out = copy.deepcopy(data)
    items = overrides.items() if isinstance(overrides, dict) else map(parse_override, overrides)
    for key, value in items:
        parts = key.split(".")
        if len(parts) == 1:
            out[parts[0]] = value
            continue
        if len(parts) != 2:
            raise ScenarioError(f"{show(key)}: unknown key (expected section.key)")
        if parts[0] not in SECTIONS:
            raise _unknown(key, list(SECTIONS), part=parts[0])
        out.setdefault(parts[0], {})
        if not isinstance(out[parts[0]], dict):
            raise ScenarioError(f"{parts[0]}: expected a table")
        out[parts[0]][parts[1]] = value
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file (a regular file of UTF-8 text); errors name the file."""
    p = check_input_file(path, "TOML file")
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{show(p)}: cannot read ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"{show(p)}: larger than {MAX_FILE_BYTES // 2**20} MiB")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{show(p)}: not UTF-8 text (byte {exc.start}); TOML files must "
                            "be UTF-8") from None
    return _toml_loads(text, show(p))


def load_scenario(path: str | Path | None = None,
                  overrides: list[str] | dict[str, Any] | None = None) -> Scenario:
    """Load a scenario TOML file (or the defaults when ``path`` is None) with overrides."""
    data: dict[str, Any] = {}
    base = ""
    if path is not None:
        data = read_toml(path)
        base = str(Path(path).resolve().parent)
    if overrides:
        data = apply_overrides(data, overrides)
    return scenario_from_dict(data, base_dir=base)


def scenario_to_dict(sc: Any) -> dict[str, Any]:
    """The resolved scenario as plain JSON-able data (for ``run.json`` and hashing)."""
    return dataclasses.asdict(sc)


def describe(cls: type = Scenario, prefix: str = "") -> list[tuple[str, Any, str]]:
    """(key, default, help) for every field, for ``--help`` style listings."""
    rows = []
    for f in dataclasses.fields(cls):
        hint = typing.get_type_hints(cls)[f.name]
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            rows += describe(hint, f"{f.name}.")
        elif f.name != "base_dir":
            default = f.default_factory() if callable(f.default_factory) else f.default
            rows.append((prefix + f.name, default, f.metadata.get("help", "")))
    return rows

