"""DW1000 conversions, checked against the real captures in ../shared/real-dw1000/."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcc.firmware_protocol.wire import dw1000 as d
from tests.support.real_dw1000 import LOS, NLOS
from tests.support.real_dw1000 import load_capture as _load


def test_fp_index_fixed_point():
    assert d.fp_index_to_taps(47847) == pytest.approx(747.609375)
    assert d.fp_tap(47847) == 747
    assert d.taps_to_fp_index(747.609375) == 47847
    assert d.taps_to_fp_index(d.fp_index_to_taps(np.arange(0, 65536, 97))).tolist() == list(range(0, 65536, 97))
    assert d.fp_tap(np.array([63, 64, 65535])).tolist() == [0, 1, 1023]


@pytest.mark.parametrize("name", [*LOS, NLOS])
def test_real_fp_ampl_are_the_taps_after_floor_fp_index(name):
    cir, num = _load(name)
    k = d.fp_tap(num["FP_INDEX"])
    assert np.all((k > 700) & (k < 800)), "FP_INDEX/64 is about 748 in these captures"
    ours = np.array([d.fp_amplitudes(c, kk) for c, kk in zip(cir, k, strict=True)])
    ref = np.stack([num["FP_AMPL1"], num["FP_AMPL2"], num["FP_AMPL3"]], axis=1)
    rel = np.abs(ours - ref) / np.maximum(ref, 1)
    if name in LOS:
        assert rel.max() < 0.01  # "within a fraction of a percent" on strong first paths
    else:  # weak NLOS first paths: the CSV's rounded magnitudes differ by a few counts
        assert np.median(rel) < 0.02 and np.all(np.abs(ours - ref) <= np.maximum(0.1 * ref, 20))
    # and the first path is not at some other offset: shifting by one tap breaks the match
    shifted = np.array([d.fp_amplitudes(c, kk + 1) for c, kk in zip(cir, k, strict=True)])
    assert np.median(np.abs(shifted - ref) / np.maximum(ref, 1)) > 5 * np.median(rel) + 0.01


def test_real_first_path_power_and_rxpacc_normalisation():
    powers = {}
    for name in [*LOS, NLOS]:
        cir, num = _load(name)
        n = d.rxpacc_corrected(num["RXPACC"], num["RXPACC"], d.sfd_correction(6800, 0))
        assert np.all(n == 118 - 5)
        p = d.first_path_power_dbm(num["FP_AMPL1"], num["FP_AMPL2"], num["FP_AMPL3"], n, prf_mhz=64)
        # normalising by N first and applying the formula with N = 1 must give the same dBm
        norm = d.normalise_cir(cir, n)
        k = d.fp_tap(num["FP_INDEX"])
        amps = np.array([[c[kk + 3], c[kk + 2], c[kk + 1]] for c, kk in zip(norm, k, strict=True)])
        p_norm = d.first_path_power_dbm(amps[:, 0], amps[:, 1], amps[:, 2], 1, prf_mhz=64)
        assert np.allclose(p, p_norm, atol=0.2 if name in LOS else 1.0)  # CSV magnitudes vs registers
        np.testing.assert_allclose(norm * n[:, None], cir, rtol=1e-5)
        powers[name] = float(np.median(p))
        # peak over STD_NOISE: 40-50 dB on line of sight, as the real captures' README says (shared/real-dw1000/README.md)
        snr_db = 20 * np.log10(cir.max(axis=1) / num["STD_NOISE"])
        if name in LOS:
            assert 38 < np.median(snr_db) < 52
    for name in LOS:
        assert -95 < powers[name] < -65
    assert powers[NLOS] < min(powers[n] for n in LOS) - 10


def test_power_formulas_of_user_manual_4_7():
    # 4.7.1: 10 log10((F1^2+F2^2+F3^2)/N^2) - A
    assert d.first_path_power_dbm(1000, 2000, 3000, 100, 64) == pytest.approx(
        10 * math.log10(14e6 / 1e4) - 121.74)
    assert d.first_path_power_dbm(1000, 2000, 3000, 100, 16) == pytest.approx(
        10 * math.log10(14e6 / 1e4) - 113.77)
    # 4.7.2: 10 log10(C * 2^17 / N^2) - A
    assert d.rx_power_dbm(1586, 113, 64) == pytest.approx(10 * math.log10(1586 * 2**17 / 113**2) - 121.74)
    with pytest.raises(ValueError, match="16 or 64"):
        d.rx_power_dbm(1, 1, 32)


def test_rxpacc_correction_only_when_not_saturated():
    assert d.rxpacc_corrected(118, 118, 5) == 113
    assert d.rxpacc_corrected(118, 130, 5) == 118
    assert d.rxpacc_corrected(np.array([118, 118]), np.array([118, 200]), 64).tolist() == [54, 118]
    assert d.sfd_correction(110, 0) == 64 and d.sfd_correction(850, 1) == 18


def test_timestamp_units():
    assert d.TIMESTAMP_UNIT_S == pytest.approx(15.65e-12, rel=1e-3)
    assert d.TAP_PERIOD_NS == pytest.approx(1.0016, rel=1e-4)
    assert d.s_to_timestamp(1.0) == round(1.0 / d.TIMESTAMP_UNIT_S)
