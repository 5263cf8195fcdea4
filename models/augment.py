"""Training-time augmentation of the network input: what a changed room and the receivers alter.

Applied to each batch of preprocessed inputs (N, L, taps) after sampling, independently for the two
frames of a pair, never at serving time. Every kind is a change the chart should not follow:

* ``gain``: every link's window times a random factor, 10^(g / 20) with g ~ N(0, GAIN_DB_SIGMA):
  node gains drifting with temperature and the level control's per-packet error (the simulator
  draws 0.5 dB per node and 0.12 dB per packet; one link sees two nodes).
* ``shift``: every link's window moved by -1, 0 or +1 tap (probabilities SHIFT_PROBS), the edge
  tap repeated: the leading-edge detector's FP_INDEX jitter, which moves the whole window.
* ``noise``: Gaussian noise of NOISE_SIGMA times each window's peak, then clipped at zero: the
  receiver's noise at a lower gain than the training day's.

Pure numpy on the preprocessed input (each kind commutes with the preprocessing up to the global
scale), seeded from the training seed, so a run is reproducible.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

AUGMENT_KINDS = ("gain", "shift", "noise")
GAIN_DB_SIGMA = 1.0
SHIFT_PROBS = (0.2, 0.6, 0.2)  # -1, 0, +1 tap
NOISE_SIGMA = 0.01


def parse_augment(text: str | Sequence[str] | None) -> list[str]:
    """`--augment gain,shift,noise` -> the kinds in canonical order; ValueError for an unknown one."""
    if text is None:
        return []
    items = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    unknown = [s for s in items if s not in AUGMENT_KINDS]
    if unknown:
        raise ValueError(f"unknown augmentation {', '.join(unknown)}: expected a comma-separated subset of {', '.join(AUGMENT_KINDS)}")
    return [k for k in AUGMENT_KINDS if k in items]


class Augmenter:
    """`augmenter(x)` -> an augmented float32 copy of the batch x (N, L, taps), values in [0, clip_max]."""

    def __init__(self, kinds: Sequence[str], *, seed: int = 0, clip_max: float = 1.0) -> None:
        self.kinds = parse_augment(kinds)
        self.rng = np.random.default_rng([int(seed), 0xA06])
        self.clip_max = float(clip_max)

    def __bool__(self) -> bool:
        return bool(self.kinds)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.array(x, dtype=np.float32)
        if not self.kinds:
            return x
        n, n_links, taps = x.shape
        if "shift" in self.kinds:
            shift = self.rng.choice((-1, 0, 1), size=(n, n_links, 1), p=SHIFT_PROBS)
            source = np.clip(np.arange(taps)[None, None, :] - shift, 0, taps - 1)
            x = np.take_along_axis(x, source, axis=2)
        if "gain" in self.kinds:
            x *= (10.0 ** (self.rng.normal(0.0, GAIN_DB_SIGMA, size=(n, n_links, 1)) / 20.0)).astype(np.float32)
        if "noise" in self.kinds:
            peak = x.max(axis=2, keepdims=True)
            x += (self.rng.standard_normal(x.shape) * NOISE_SIGMA).astype(np.float32) * peak
        return np.clip(x, 0.0, self.clip_max, out=x)
