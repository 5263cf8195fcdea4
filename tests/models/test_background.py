"""runtime/background.py: reports aligned by FP_INDEX and first-path phase, and the complex
empty-room residual (what bench/compare_background_subtraction.py --mode complex feeds the chart)."""

from __future__ import annotations

import numpy as np

from pcc.runtime.background import BackgroundMean, align_reports, empty_room_background, residual_magnitude
from pcc.simulator import simulate_recording
from tests.support.real_dw1000 import LOS, load_capture

FIRST = 5


def _pulse(delay_taps: np.ndarray, n_taps: int = 90) -> np.ndarray:
    """A smooth pulse (Gaussian, 1.2 taps wide) at each of the given delays, summed."""
    k = np.arange(n_taps)
    return np.exp(-0.5 * ((k[None, :] - np.asarray(delay_taps)[:, None]) / 1.2) ** 2).sum(axis=0)


def test_a_report_seen_at_any_sub_tap_phase_and_carrier_phase_aligns_to_the_same_one():
    rng = np.random.default_rng(0)
    static = np.array([0.0, 7.3, 19.6])  # first path, then two echoes (taps after it)
    gains = np.array([1.0, 0.5 - 0.3j, 0.2 + 0.25j])
    reports, fp_index = [], []
    for frac in (0.0, 13 / 64, 32 / 64, 49 / 64):  # FP_INDEX has 6 fractional bits
        phase = np.exp(2j * np.pi * rng.random())
        k = np.arange(90)
        window = sum(g * np.exp(-0.5 * ((k - (FIRST + frac + d)) / 1.2) ** 2) for g, d in zip(gains, static, strict=True))
        reports.append(3.0 * phase * window)  # the level control scales it too
        fp_index.append(64 * (400 + frac))  # the window was cut at floor(FP_INDEX / 64) - FIRST
    x = align_reports(np.array(reports)[:, None, :], np.array(fp_index)[:, None], FIRST)
    assert x.shape == (4, 1, 90)
    np.testing.assert_allclose(np.linalg.norm(x, axis=-1), 1.0)
    assert np.allclose(x[..., FIRST].imag, 0.0) and (x[..., FIRST].real > 0).all()
    for other in x[1:]:
        np.testing.assert_allclose(other, x[0], atol=2e-3)  # the same report, whatever the phases


def test_in_an_empty_room_the_residual_is_small_and_a_person_stands_out():
    empty = simulate_recording("office", None, minutes=0.3, seed=3, pdr=False)
    walk = simulate_recording("office", "P1", minutes=0.3, seed=4, pdr=False)
    e = align_reports(empty.cir, empty.extras["fp_index"], FIRST)
    background = empty_room_background(e[:360])
    quiet = residual_magnitude(e[360:], background)
    person = residual_magnitude(align_reports(walk.cir, walk.extras["fp_index"], FIRST), background)
    assert quiet.dtype == np.float32
    share = lambda r: float(np.mean(np.sum(r.astype(np.float64) ** 2, axis=-1)))  # noqa: E731 - of unit energy
    assert share(quiet) < 0.03  # what is left of the room: the receiver's noise (about 1.7 %)
    assert share(person) > 2.5 * share(quiet)  # the walker's own paths (about 6 %)
    # unaligned, the same room would leave most of itself: the phases differ from report to report
    raw = empty.cir / np.linalg.norm(empty.cir, axis=-1, keepdims=True)
    assert share(np.abs(raw[360:] - raw[:360].mean(axis=0))) > 5 * share(quiet)


def test_on_real_dw1000_captures_the_fp_index_fraction_is_the_sub_tap_phase():
    """The alignment's premise, on the real chip: moving each capture's window by the fractional
    part of its FP_INDEX makes the windows of one static link alike (their spread falls to a half
    or less), where the fraction of another capture would make them less alike. (The captures hold
    magnitudes only, so the carrier-phase step cannot be checked on them.)"""
    for name in LOS:
        cir, reg = load_capture(name)
        start = reg["FP_INDEX"] // 64 - FIRST  # the window the gateway cuts
        windows = np.array([c[s: s + 30] for c, s in zip(cir / reg["RXPACC"][:, None], start, strict=True)])
        spread = lambda x: float(np.mean(np.sum((np.abs(x) - np.abs(x).mean(axis=0)) ** 2, axis=-1)))  # noqa: E731
        aligned = align_reports(windows, reg["FP_INDEX"], FIRST)
        shuffled = align_reports(windows, np.random.default_rng(0).permutation(reg["FP_INDEX"]), FIRST)
        raw = windows / np.linalg.norm(windows, axis=-1, keepdims=True)
        assert spread(aligned) < 0.6 * spread(raw), name
        assert spread(shuffled) > spread(aligned), name


def test_the_shift_on_twice_the_window_equals_its_definition_on_four_times():
    """align_reports computes the FFT phase ramp on the 4x zero-padded window (the definition the
    shipped model was trained with) as a circular convolution on 2x: the same numbers, any batch
    shape, zero and NaN reports included."""
    from pcc.constants import FP_INDEX_SCALE

    rng = np.random.default_rng(3)
    cir = (rng.normal(size=(6, 14, 90)) + 1j * rng.normal(size=(6, 14, 90))).astype(np.complex64)
    cir[1, 2] = 0
    cir[2, 7, 40] = np.nan
    fp = rng.integers(0, 64 * 1000, size=(6, 14)).astype(np.float64)
    k = np.fft.fftfreq(4 * 90)
    frac = (fp.astype(np.int64) % FP_INDEX_SCALE) / FP_INDEX_SCALE
    shifted = np.fft.ifft(np.fft.fft(cir.astype(np.complex128), n=4 * 90, axis=-1)
                          * np.exp(2j * np.pi * frac[..., None] * k), axis=-1)[..., :90]
    first = shifted[..., FIRST]
    with np.errstate(invalid="ignore", divide="ignore"):
        want = shifted * np.where(np.abs(first) > 0, first.conj() / np.abs(first), 1.0)[..., None]
        energy = np.linalg.norm(want, axis=-1)
        want = want / np.where(energy > 0, energy, 1.0)[..., None]
    with np.errstate(invalid="ignore"):
        got = align_reports(cir, fp, FIRST)
    assert np.array_equal(np.isnan(got), np.isnan(want))
    assert np.nanmax(np.abs(got - want)) < 1e-13
    assert not got[1, 2].any()
    one = align_reports(cir[0, 3], fp[0, 3], FIRST)  # a single report, as the gateway may align it
    assert np.abs(one - want[0, 3]).max() < 1e-13



def test_a_background_summed_frame_by_frame_is_the_one_summed_at_once():
    """The gateway adds one frame at a time (with a short cut for a whole frame), training adds
    chunks: the same counts, and the same sums to rounding, lost and non-finite reports left out."""
    rng = np.random.default_rng(5)
    aligned = rng.normal(size=(30, 4, 9)) + 1j * rng.normal(size=(30, 4, 9))
    aligned[3, 1, 2] = np.nan  # a non-finite report
    usable = np.ones((30, 4), bool)
    usable[7, 0] = usable[8] = False  # a lost report, a lost frame
    at_once, by_frame = BackgroundMean((4, 9)), BackgroundMean((4, 9))
    at_once.add(aligned, usable)
    expected = np.zeros((4, 9), complex)
    for frame, ok in zip(aligned, usable, strict=True):
        by_frame.add(frame, ok)
        expected += np.where((ok & np.isfinite(frame).all(-1))[:, None], frame, 0)  # the definition, in order
    assert list(at_once.counts) == list(by_frame.counts) == [28, 28, 29, 29]
    np.testing.assert_array_equal(by_frame.total, expected)
    np.testing.assert_allclose(at_once.total, expected, rtol=1e-13)
