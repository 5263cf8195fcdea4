"""Every DW1000 register conversion the project needs, in one place.

Sources: DW1000 User Manual v2.12 (Decawave 2017), sections 4.7.1 (first-path power), 4.7.2
(receive power), 7.2.18 (RXPACC, RXPACC_NOSAT), 7.2.20 (RX_FQUAL: STD_NOISE, FP_AMPL2/3,
CIR_PWR), 7.2.22 (RX_TIME: FP_INDEX, FP_AMPL1), 7.2.47 (LDE_THRESH). The functions take plain
ints or numpy arrays (vectorised), so the gateway can convert a whole superframe at once.
"""

from __future__ import annotations

import numpy as np

FP_INDEX_FRACTION_BITS = 6  # FP_INDEX is unsigned 10.6 fixed point
FP_INDEX_SCALE = 1 << FP_INDEX_FRACTION_BITS
ACCUMULATOR_TAPS_64MHZ = 1016
ACCUMULATOR_TAPS_16MHZ = 992
CHIP_RATE_HZ = 499.2e6
TAP_PERIOD_NS = 1e9 / (2 * CHIP_RATE_HZ)  # 1.0016 ns: accumulator sample period
TIMESTAMP_UNIT_S = 1.0 / (128 * CHIP_RATE_HZ)  # 15.65 ps: RX_STAMP / TX_STAMP unit
TIMESTAMP_BITS = 40

# Constant A of user manual 4.7.1/4.7.2 (v2.12; older manuals gave 115.72 for 16 MHz).
A_DBM = {16: 113.77, 64: 121.74}

# RXPACC adjustment when RXPACC == RXPACC_NOSAT (user manual 7.2.18, table "RXPACC adjustments
# by SFD code"): the accumulator also summed the SFD symbols (all but the last two).
SFD_CORRECTION = {
    ("standard", 8): 5,  # 850 kbps and 6.8 Mbps, IEEE SFD
    ("standard", 64): 64,  # 110 kbps, IEEE SFD
    ("decawave", 8): 10,
    ("decawave", 16): 18,
    ("decawave", 64): 82,
}


def _a(prf_mhz: int) -> float:
    try:
        return A_DBM[int(prf_mhz)]
    except KeyError:
        raise ValueError(f"PRF {prf_mhz} MHz: the DW1000 supports 16 or 64") from None


def fp_index_to_taps(fp_index):
    """FP_INDEX register (10.6) -> first-path position in accumulator taps (float)."""
    return np.asarray(fp_index, dtype=np.float64) / FP_INDEX_SCALE


def taps_to_fp_index(taps):
    """First-path position in taps -> the FP_INDEX register value (rounded to 1/64 tap)."""
    v = np.rint(np.asarray(taps, dtype=np.float64) * FP_INDEX_SCALE)
    out = np.clip(v, 0, 0xFFFF).astype(np.uint16)
    return int(out) if out.ndim == 0 else out


def fp_tap(fp_index):
    """Integer accumulator tap of the first path, floor(FP_INDEX / 64): the tap the FP_AMPLs
    count from and the alignment tap of the dataset (docs/contract.md `first_path_tap`)."""
    v = np.asarray(fp_index).astype(np.int64) >> FP_INDEX_FRACTION_BITS
    return int(v) if v.ndim == 0 else v


def fp_amplitudes(cir, fp_tap_in_window: int) -> tuple[int, int, int]:
    """FP_AMPL1, FP_AMPL2, FP_AMPL3 as the chip computes them: the magnitudes of the
    accumulator taps at first-path tap + 3, + 2, + 1 (in the window's own indexing)."""
    c = np.asarray(cir)
    if c.ndim == 2 and c.shape[-1] == 2 and not np.iscomplexobj(c):
        mag = np.hypot(c[:, 0].astype(np.float64), c[:, 1].astype(np.float64))
    else:
        mag = np.abs(c.astype(np.complex128))
    k = int(fp_tap_in_window)
    vals = []
    for off in (3, 2, 1):
        j = k + off
        vals.append(int(min(round(float(mag[j])), 0xFFFF)) if 0 <= j < len(mag) else 0)
    return vals[0], vals[1], vals[2]


def sfd_correction(data_rate_kbps: int, sfd_mode: int, sfd_length: int | None = None) -> int:
    """Symbols to subtract from RXPACC when it equals RXPACC_NOSAT, for this configuration."""
    kind = "decawave" if sfd_mode else "standard"
    if sfd_length is None:
        sfd_length = 64 if data_rate_kbps == 110 else (8 if kind == "standard" or data_rate_kbps == 6800 else 16)
    return SFD_CORRECTION[(kind, sfd_length)]


def rxpacc_corrected(rxpacc, rxpacc_nosat, correction: int = 5):
    """The preamble symbol count N to use in power formulas and CIR normalisation.

    When RXPACC equals RXPACC_NOSAT the count includes SFD symbols and is reduced by
    `correction` (see `sfd_correction`); otherwise RXPACC saturated and is used as it is.
    """
    p = np.asarray(rxpacc, dtype=np.int64)
    ns = np.asarray(rxpacc_nosat, dtype=np.int64)
    out = np.where(p == ns, p - int(correction), p)
    out = np.maximum(out, 1)
    return int(out) if out.ndim == 0 else out


def first_path_power_dbm(fp_ampl1, fp_ampl2, fp_ampl3, n_preamble, prf_mhz: int = 64):
    """User manual 4.7.1: 10 log10((F1^2 + F2^2 + F3^2) / N^2) - A, in dBm."""
    f1, f2, f3 = (np.asarray(x, dtype=np.float64) for x in (fp_ampl1, fp_ampl2, fp_ampl3))
    n = np.asarray(n_preamble, dtype=np.float64)
    with np.errstate(divide="ignore"):
        v = 10 * np.log10((f1**2 + f2**2 + f3**2) / n**2) - _a(prf_mhz)
    return float(v) if v.ndim == 0 else v


def rx_power_dbm(cir_pwr, n_preamble, prf_mhz: int = 64):
    """User manual 4.7.2: 10 log10(C * 2^17 / N^2) - A, in dBm (C = CIR_PWR).

    The manual notes the estimate reads low above about -88 dBm (receiver non-linearity)."""
    c = np.asarray(cir_pwr, dtype=np.float64)
    n = np.asarray(n_preamble, dtype=np.float64)
    with np.errstate(divide="ignore"):
        v = 10 * np.log10(c * 2**17 / n**2) - _a(prf_mhz)
    return float(v) if v.ndim == 0 else v


def normalise_cir(cir, n_preamble):
    """Accumulator values divided by the preamble count, so captures with different RXPACC
    compare (the accumulator sums one CIR per preamble symbol)."""
    n = np.asarray(n_preamble, dtype=np.float64)
    c = np.asarray(cir)
    return (c / n[..., None]).astype(np.complex64 if np.iscomplexobj(c) else np.float32)


def cir_power_register(cir, fp_tap_in_window: int, n_taps: int = 16) -> int:
    """An emulator's stand-in for CIR_PWR: the sum of squared magnitudes over the strongest
    part of the channel, scaled like the chip (so that rx_power_dbm is plausible), 16 bits.

    The chip's exact window and scaling are not documented; 2^-17 makes rx_power_dbm's
    2^17 factor cancel, so rx_power_dbm >= first_path_power_dbm as on real captures."""
    c = np.asarray(cir)
    mag2 = np.abs(c.astype(np.complex128)) ** 2
    k = max(int(fp_tap_in_window), 0)
    s = float(mag2[k : k + n_taps].sum()) / 2**17
    return int(min(round(s), 0xFFFF))


def timestamp_to_s(ts):
    """40-bit RX_STAMP -> seconds since the chip's counter last wrapped (every 17.2 s)."""
    return np.asarray(ts, dtype=np.float64) * TIMESTAMP_UNIT_S


def s_to_timestamp(t_s: float) -> int:
    return int(round(t_s / TIMESTAMP_UNIT_S)) % (1 << TIMESTAMP_BITS)
