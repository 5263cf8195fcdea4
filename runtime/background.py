"""The person's own paths: each report aligned, and the day's empty room taken away in the complex domain.

Why (issue 12, bench/compare_background_subtraction.py): a drawn day jitters every clutter point
by centimetres, which redraws the carrier phase of every static multipath component at 4.5 GHz.
A magnitude `|static + person|` then changes at every tap where the person's echo meets static
paths, so a chart trained on one day does not hold on another. The complex difference
`|h - static|` is the person's own contribution (echoes, and the shadow they cast on the static
paths), whose size depends on where the person is, not on those phases.

Subtracting needs the reports aligned first, because two things differ from packet to packet even
in a static room (simulator/mesh.py renders both, as the DW1000 does):

* the sub-tap phase at which the accumulator samples the pulse: the window is cut at
  floor(FP_INDEX / 64) - first_path_tap, so the first path sits `frac(FP_INDEX / 64)` of a tap
  after `first_path_tap`; an FFT phase ramp moves it back onto the tap;
* the carrier phase (the nodes are not phase-locked): each report is turned so that its
  first-path tap is real and positive.

Each aligned report is scaled to unit energy per link (the receiver's level control and node gains
do not count). The day's background is the mean aligned report of an empty room; a frame's input
is then `|aligned - background|`. numpy only: the gateway can run it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcc.constants import FP_INDEX_SCALE  # FP_INDEX is 10.6 fixed point

PAD_FACTOR = 4  # the shift is defined as an FFT phase ramp on 4x the window, so it does not wrap the tail round
_SHIFT_SPECTRA: dict[tuple[int, int], np.ndarray] = {}  # (n_taps, n_fft) -> (FP_INDEX_SCALE, n_fft) spectra


def shift_spectra(n_taps: int, n_fft: int | None = None) -> np.ndarray:
    """(64, n_fft) spectra of the 64 fractional shifts FP_INDEX can report, computed once;
    `n_fft` (at least 2 * n_taps - 1) defaults to 2 * n_taps.

    The shift is the phase ramp `exp(2j pi frac k)` on the FFT of the window zero-padded to 4x
    its length, keeping the first `n_taps` outputs: a circular convolution on 4 * n_taps points of
    which only lags -(n_taps - 1) .. n_taps - 1 ever meet the window. Those lags alone, placed on
    2 * n_taps points, give the same outputs (to 1e-16; tests/models/test_background.py) from two
    transforms half as long, and the ramps' exponentials are not taken per frame: both were most of
    the gateway's cost per frame (issue 17)."""
    n_fft = 2 * n_taps if n_fft is None else int(n_fft)
    if n_fft < 2 * n_taps - 1:
        raise ValueError(f"the shift of a {n_taps}-tap window needs at least {2 * n_taps - 1} points, got {n_fft}")
    spectra = _SHIFT_SPECTRA.get((n_taps, n_fft))
    if spectra is None:
        frac = np.arange(FP_INDEX_SCALE) / FP_INDEX_SCALE
        ramps = np.exp(2j * np.pi * frac[:, None] * np.fft.fftfreq(PAD_FACTOR * n_taps)[None])
        impulse = np.fft.ifft(ramps, axis=-1)  # (64, 4T): the shift's kernel at every lag mod 4T
        lags = np.arange(-(n_taps - 1), n_taps)
        kernel = np.zeros((FP_INDEX_SCALE, n_fft), np.complex128)
        kernel[:, lags % n_fft] = impulse[:, lags % (PAD_FACTOR * n_taps)]
        spectra = _SHIFT_SPECTRA[(n_taps, n_fft)] = np.fft.fft(kernel, axis=-1)
    return spectra


def align_reports(cir: np.ndarray, fp_index: np.ndarray, first_path_tap: int) -> np.ndarray:
    """(..., L, T) complex reports and their (..., L) FP_INDEX -> complex128, aligned (module
    docstring): first path moved onto `first_path_tap`, its phase zero, unit energy per link.
    Few numpy calls on purpose: the gateway runs this on every frame."""
    cir = np.asarray(cir)
    n_taps = cir.shape[-1]
    spectra = shift_spectra(n_taps)
    frac_index = np.rint(fp_index).astype(np.int64) % FP_INDEX_SCALE  # the register is an integer (10.6)
    spectrum = np.fft.fft(cir.astype(np.complex128, copy=False), n=spectra.shape[-1], axis=-1)
    spectrum *= spectra[frac_index]
    x = np.fft.ifft(spectrum, axis=-1)[..., :n_taps]
    # one factor per report: the first path's phase turned to zero, and the energy to one
    first = x[..., first_path_tap]
    size = np.abs(first)
    pairs = x.view(np.float64)  # (re, im) interleaved: the energy in one product
    energy = np.sqrt(np.einsum("...i,...i->...", pairs, pairs))
    if (size > 0).all():  # every report has a first path (and so energy): nearly every frame
        factor = first.conj()
        factor /= size * energy
    else:  # a zero or NaN report: left unturned and unscaled (a NaN one stays NaN)
        turn = np.where(size > 0, first.conj() / np.where(size > 0, size, 1.0), 1.0)
        factor = turn / np.where(energy > 0, energy, 1.0)
    x *= factor[..., None]
    return x


@dataclass(frozen=True)
class AlignedReports:
    """One superframe's `align_reports`, computed once and handed to every consumer of that
    superframe (the presence detector aligns it; the chart's preprocessing and the chart's
    empty-room learning subtract from it): an alignment is two FFTs a link, the dearest numpy
    step of a superframe. `reports` (L, T) complex128, in the order of the links it was given;
    a consumer aligned on another first-path tap cannot use it (`for_tap`)."""

    reports: np.ndarray
    first_path_tap: int

    def for_tap(self, first_path_tap: int | None) -> np.ndarray | None:
        """The reports, if they were aligned onto `first_path_tap` (else None: align them anew)."""
        return self.reports if first_path_tap is not None and int(first_path_tap) == self.first_path_tap else None


def empty_room_background(aligned_empty: np.ndarray) -> np.ndarray:
    """(N, L, T) aligned reports of an empty room -> (L, T): their mean."""
    return np.asarray(aligned_empty).mean(axis=0)


class BackgroundMean:
    """The mean aligned report per link, summed chunk by chunk or frame by frame: a recording
    streamed by `pcc train --empty-room`, or the gateway's empty-room frames. A lost or non-finite
    report is no sample of the room."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self.total = np.zeros(shape, np.complex128)
        self.counts = np.zeros(shape[0], np.int64)

    def add(self, aligned: np.ndarray, usable: np.ndarray | None = None) -> None:
        """(N, L, T) or (L, T) aligned reports, `usable` (N, L) or (L,) True for a fresh report."""
        aligned = np.asarray(aligned)
        if aligned.ndim == 2:
            aligned = aligned[None]
            usable = None if usable is None else np.asarray(usable)[None]
        ok = np.isfinite(aligned).all(axis=-1)
        if usable is not None:
            ok &= np.asarray(usable, bool)
        if len(aligned) == 1 and ok.all():  # one whole frame (the gateway's case): the same sum, 5 numpy calls fewer
            self.total += aligned[0]
            self.counts += 1
            return
        self.total += np.where(ok[..., None], aligned, 0).sum(axis=0)
        self.counts += ok.sum(axis=0)

    def mean(self) -> np.ndarray:
        """(L, T) complex128; NaN on a link without a sample (refused by `check_background`)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.counts[:, None] > 0, self.total / np.maximum(self.counts, 1)[:, None], np.nan)


class BackgroundError(ValueError):
    """A background that cannot be subtracted: wrong shape, or a link with no sample."""


def check_background(background: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """`background` as complex128 of `shape` (L, T); BackgroundError naming what is wrong."""
    b = np.asarray(background)
    if b.shape != tuple(shape):
        raise BackgroundError(f"an empty-room background must have shape {tuple(shape)} (links x taps), got {b.shape}")
    bad = ~np.isfinite(b).all(axis=-1)
    if bad.any():
        raise BackgroundError(f"the empty-room background has no usable report on link(s) {np.flatnonzero(bad).tolist()}")
    return b.astype(np.complex128)


def residual_magnitude(aligned: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(..., L, T) aligned reports -> float32 `|aligned - background|`: the person's own paths."""
    return np.abs(aligned - background).astype(np.float32)
