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

import numpy as np

from pcc.constants import FP_INDEX_SCALE  # FP_INDEX is 10.6 fixed point

PAD_FACTOR = 4  # the FFT of a window is taken on 4x its length, so the shift does not wrap the tail round


def align_reports(cir: np.ndarray, fp_index: np.ndarray, first_path_tap: int) -> np.ndarray:
    """(..., L, T) complex reports and their (..., L) FP_INDEX -> complex128, aligned (module
    docstring): first path moved onto `first_path_tap`, its phase zero, unit energy per link."""
    cir = np.asarray(cir)
    n_taps = cir.shape[-1]
    frac = (np.asarray(fp_index, np.float64) % FP_INDEX_SCALE) / FP_INDEX_SCALE
    k = np.fft.fftfreq(PAD_FACTOR * n_taps)
    spectrum = np.fft.fft(cir.astype(np.complex128), n=PAD_FACTOR * n_taps, axis=-1)
    x = np.fft.ifft(spectrum * np.exp(2j * np.pi * k * frac[..., None]), axis=-1)[..., :n_taps]
    first = x[..., first_path_tap]
    size = np.abs(first)
    x /= np.where(size > 0, first / np.where(size > 0, size, 1.0), 1.0)[..., None]
    energy = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.where(energy > 0, energy, 1.0)


def empty_room_background(aligned_empty: np.ndarray) -> np.ndarray:
    """(N, L, T) aligned reports of an empty room -> (L, T): their mean."""
    return np.asarray(aligned_empty).mean(axis=0)


def residual_magnitude(aligned: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(..., L, T) aligned reports -> float32 `|aligned - background|`: the person's own paths."""
    return np.abs(aligned - background).astype(np.float32)
