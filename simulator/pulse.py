"""The received DW1000 pulse and a lookup table that renders many paths quickly.

The pulse is a sum of raised-cosine components at the channel's 499.2 MHz symbol rate; the first
component is the line-of-sight pulse itself, later ones the ringing of antenna and front end that
every real DW1000 capture shows a few nanoseconds after the peak (fitted to the real captures,
`python -m pcc.simulator.calibration fit-pulse`). Time is measured in accumulator taps (1.0016 ns).
"""

from __future__ import annotations

import numpy as np

from pcc.simulator.config import Radio
from pcc.simulator.constants import TAP_PERIOD_NS


def raised_cosine(t_taps: np.ndarray, rate_per_tap: float, rolloff: float) -> np.ndarray:
    """Raised-cosine pulse with symbol rate `rate_per_tap` symbols per tap, unit peak at t = 0."""
    x = np.asarray(t_taps, dtype=float) * rate_per_tap
    s = np.sinc(x)
    if rolloff <= 0:
        return s
    denom = 1.0 - (2.0 * rolloff * x) ** 2
    near = np.abs(denom) < 1e-8
    c = np.cos(np.pi * rolloff * x) / np.where(near, 1.0, denom)
    c = np.where(near, np.pi / 4.0, c)
    return s * c


class Pulse:
    """p(t) for t in taps, and a table for rendering paths at arbitrary sub-tap positions."""

    #: sub-tap resolution of the table: 1/64 tap = 16 ps, well below the leading-edge jitter
    STEPS_PER_TAP = 64
    #: rendered support around each component, in taps (a component is below -45 dB beyond it)
    HALF_TAPS = 7

    def __init__(self, radio: Radio) -> None:
        self.rate_per_tap = radio.bandwidth_hz * TAP_PERIOD_NS * 1e-9
        self.rolloff = radio.pulse_rolloff
        self.delays_taps = np.array([c.delay_ns / TAP_PERIOD_NS for c in radio.pulse])
        self.amplitudes = np.array([c.amplitude for c in radio.pulse], dtype=float)
        q, h = self.STEPS_PER_TAP, self.HALF_TAPS
        self.lo_taps = int(np.floor(min(0.0, self.delays_taps.min()))) - h
        self.hi_taps = int(np.ceil(max(0.0, self.delays_taps.max()))) + h
        m = np.arange(self.lo_taps, self.hi_taps + 1)
        j = np.arange(q + 1)
        # table[j, i] = p(m_i - j / q): the value at tap offset m_i of a path at fraction j/q
        self.table = self(m[None, :] - j[:, None] / q)

    def __call__(self, t_taps: np.ndarray) -> np.ndarray:
        t = np.asarray(t_taps, dtype=float)
        out = np.zeros(t.shape)
        for d, a in zip(self.delays_taps, self.amplitudes, strict=True):
            out += a * raised_cosine(t - d, self.rate_per_tap, self.rolloff)
        return out

    def render(self, n_rows: int, width: int, row: np.ndarray, position: np.ndarray, amplitude: np.ndarray) -> np.ndarray:
        """Sum of paths into `n_rows` windows of `width` taps: path i adds amplitude[i] p(k - position[i])
        to window row[i]. Vectorised with a table lookup and one bincount per I/Q part."""
        q, lo, hi = self.STEPS_PER_TAP, self.lo_taps, self.hi_taps
        span = hi - lo + 1
        position = np.asarray(position, dtype=np.float64)
        keep = (position > -hi - 1) & (position < width - lo + 1)
        row, position, amplitude = row[keep], position[keep], amplitude[keep]
        base = np.floor(position)
        frac_idx = np.rint((position - base) * q).astype(np.intp)
        base = base.astype(np.intp)
        # the window, padded on both sides so that no path needs a bounds check
        pad = span + 2
        ext = width + 2 * pad
        values = self.table[frac_idx]  # (P, span)
        start = row.astype(np.intp) * ext + base + lo + pad
        flat = (start[:, None] + np.arange(span)[None, :]).ravel()
        w_re = (values * amplitude.real[:, None]).ravel()
        w_im = (values * amplitude.imag[:, None]).ravel()
        size = n_rows * ext
        re = np.bincount(flat, weights=w_re, minlength=size)
        im = np.bincount(flat, weights=w_im, minlength=size)
        out = np.empty((n_rows, width), dtype=np.complex64)
        out.real = re.reshape(n_rows, ext)[:, pad : pad + width]
        out.imag = im.reshape(n_rows, ext)[:, pad : pad + width]
        return out
