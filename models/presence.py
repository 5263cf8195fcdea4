"""Is anyone in the room? An occupancy detector from the CIRs alone (numpy only; the gateway runs it).

A body in the room changes the multipath of several links: their level-normalised magnitude
profiles move away from the empty room's. The detector keeps that empty-room background (the mean
and spread of every tap of every link, averaged over `window_frames` superframes) and scores each
superframe by how far the recent average lies from it, in units of the background's own spread:

    z2[l, k]  = ((m[l, k] - mean[l, k]) / sd[l, k]) ** 2        m: the mean of the last window
    score     = median over links of (mean over taps of z2)       ~0.8 in an empty room

The median over links lets one link disturbed by something else (a door swinging on its path)
pass, while a person, who shadows or reflects on several links at once, moves it. Each link's
profile is divided by its own energy first, so the receiver's per-packet level control and a
node's gain drift do not count as presence.

States follow the score with hysteresis: occupied once the score stays above `enter_score` for
`enter_hold_s`, empty once it stays below `exit_score` for `exit_hold_s` (no flapping around one
threshold). The background is kept up to date while the room is empty (an exponential average
with time constant `adapt_tau_s`), and re-learnt when the room has been static (no change between
windows `motion_lag_s` apart) for `rebaseline_after_s` while the score says occupied: a moved
chair or a door left open stops reading as a person after that long. The price, documented in
docs/presence.md: a person who stays perfectly still for that long is taken for furniture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.preprocessing import link_unit_energy
from pcc.constants import SUPERFRAME_RATE_HZ

SD_FLOOR = 1e-4  # of a level-normalised tap: keeps a tap that never varied from dividing by zero


@dataclass(frozen=True)
class PresenceSettings:
    """The detector's constants (stored in model.json's `presence` section when fitted offline)."""

    window_frames: int = 12  # superframes averaged before scoring (0.3 s at 40 Hz)
    enter_score: float = 1.5  # median z2 above which the room counts as occupied ...
    enter_hold_s: float = 0.1  # ... once it stayed above that long
    exit_score: float = 1.2  # below which it counts as empty ...
    exit_hold_s: float = 0.15  # ... once it stayed below that long
    adapt_tau_s: float = 60.0  # background time constant while the room is empty
    motion_lag_s: float = 2.0  # windows this far apart are compared for motion
    motion_score: float = 3.0  # median z2 of the window difference above which the room moves
    rebaseline_after_s: float = 5.0  # static this long while "occupied": learn that as empty

    def to_dict(self) -> dict:
        return dict(vars(self))


def normalised_magnitudes(cir: np.ndarray) -> np.ndarray:
    """(..., L, T) complex -> float32 magnitudes with each link's window of unit energy."""
    return link_unit_energy(np.abs(cir))


def windowed_means(mag: np.ndarray, window_frames: int) -> np.ndarray:
    """(N, L, T) -> (N - w + 1, L, T): the mean of every run of `window_frames` frames."""
    cs = np.cumsum(mag, axis=0, dtype=np.float64)
    cs = np.concatenate([np.zeros((1,) + mag.shape[1:]), cs])
    return ((cs[window_frames:] - cs[:-window_frames]) / window_frames).astype(np.float32)


def median_of_links(per_link: np.ndarray) -> np.ndarray | float:
    """The median over the last axis; for one superframe's few links a sort is ~10x np.median."""
    if per_link.ndim > 1:
        return np.median(per_link, axis=-1)
    ordered = np.sort(per_link)
    n = len(ordered)
    return float(ordered[n // 2]) if n % 2 else float(0.5 * (ordered[n // 2 - 1] + ordered[n // 2]))


@dataclass
class Background:
    """The empty room: mean and spread of each tap's windowed, level-normalised magnitude."""

    mean: np.ndarray  # (L, T) float32
    var: np.ndarray  # (L, T) float32

    @classmethod
    def fit(cls, cir: np.ndarray, window_frames: int) -> Background:
        """From (N, L, T) CIRs of an empty room (N well above `window_frames`)."""
        m = windowed_means(normalised_magnitudes(cir), window_frames)
        if len(m) < 2:
            raise ValueError(f"an empty-room background needs more than {window_frames} superframes, got {len(cir)}")
        return cls(mean=m.mean(axis=0), var=np.maximum(m.var(axis=0), SD_FLOOR**2))

    def score(self, m: np.ndarray) -> np.ndarray:
        """Median over links of the mean z2 over taps, for (..., L, T) windowed means."""
        d = m - self.mean
        return median_of_links(np.einsum("...t,...t->...", d, d / self.var) / d.shape[-1])

    def save(self, path) -> None:
        np.savez(path, mean=self.mean, var=self.var)

    @classmethod
    def load(cls, path) -> Background:
        with np.load(path) as data:
            return cls(mean=np.asarray(data["mean"], np.float32), var=np.asarray(data["var"], np.float32))


@dataclass(frozen=True)
class PresenceState:
    present: bool
    score: float  # the detection statistic over `enter_score`: above 1 is above the entry threshold
    changed: bool  # this superframe changed `present`


class PresenceDetector:
    """Streaming: `update(cir, usable_mask)` once per superframe, in order."""

    def __init__(self, background: Background | None, settings: PresenceSettings | None = None, *,
                 rate_hz: float = SUPERFRAME_RATE_HZ, present: bool = False,
                 shape: tuple[int, int] | None = None) -> None:
        """`background` None: no empty room known yet. The detector then says occupied (the safe
        answer) and learns the room once it has been static for `rebaseline_after_s`, with the
        spread of each tap estimated from the receiver noise (half the mean square change between
        consecutive superframes, over the window)."""
        self.settings = s = settings or PresenceSettings()
        if background is None and shape is None:
            raise ValueError("a detector without a background needs the (links, taps) shape")
        n_links, n_taps = background.mean.shape if background is not None else shape
        self.learning = background is None
        if background is None:
            background = Background(np.zeros((n_links, n_taps), np.float32), np.ones((n_links, n_taps), np.float32))
            present = True
        self.background = Background(background.mean.copy(), background.var.copy())
        self.rate_hz = float(rate_hz)
        self._previous: np.ndarray | None = None
        self._noise_var = np.zeros((n_links, n_taps), np.float64)
        self._noise_n = 0
        self._frames = np.zeros((s.window_frames, n_links, n_taps), np.float32)
        self._sum = np.zeros((n_links, n_taps), np.float64)
        self._window_mean = np.zeros((n_links, n_taps), np.float32)  # reused each superframe
        self._n = 0
        self._lag_frames = max(1, round(s.motion_lag_s * rate_hz))
        self._history = np.zeros((self._lag_frames, n_links, n_taps), np.float32)  # past windowed means
        self._alpha = 1.0 / max(1.0, s.adapt_tau_s * rate_hz)
        self.present = present
        self.score = 0.0
        self._above_s = 0.0
        self._below_s = 0.0
        self._static_s = 0.0
        self._static_sum: np.ndarray | float = 0.0  # windowed means of the current static run
        self._static_n = 0
        self.rebaselines = 0
        self.background_age_s = 0.0  # since the background was last (re)learnt from scratch

    def set_background(self, background: Background) -> None:
        """An empty room measured on purpose (the installer left the room): use it from now on."""
        self.background = Background(background.mean.copy(), background.var.copy())
        self.learning = False
        self.background_age_s = 0.0
        self._static_s, self._static_sum, self._static_n = 0.0, 0.0, 0

    def update(self, cir: np.ndarray, usable_mask: np.ndarray | None = None) -> PresenceState:
        return self.update_magnitudes(normalised_magnitudes(cir), usable_mask)

    def update_magnitudes(self, mag: np.ndarray, usable_mask: np.ndarray | None = None) -> PresenceState:
        """The same, from `normalised_magnitudes(cir)` (computed once for several consumers)."""
        s = self.settings
        if usable_mask is not None and np.count_nonzero(usable_mask) < len(usable_mask):
            mag = np.where(np.asarray(usable_mask)[:, None], mag, self.background.mean)  # a lost link: no evidence
        if self.learning:
            self._track_noise(mag)
        slot = self._n % s.window_frames
        self._sum += mag - self._frames[slot]
        self._frames[slot] = mag
        self._n += 1
        dt = 1.0 / self.rate_hz
        self.background_age_s += dt
        if self._n < s.window_frames:
            return PresenceState(self.present, self.score / s.enter_score, False)
        m = np.divide(self._sum, s.window_frames, out=self._window_mean, casting="same_kind")
        score = float(self.background.score(m))
        self.score = score
        hslot = self._n % self._lag_frames
        # the motion test only matters while someone is there (the static-room check), so it is
        # computed after the entry/exit decision and only then; the window mean seen `lag` ago
        # is still in `_history[hslot]` until it is overwritten below
        compare_motion = self._n >= s.window_frames + self._lag_frames
        changed = self._step(score, m, dt, self._history[hslot] if compare_motion else None)
        self._history[hslot] = m
        return PresenceState(self.present, score / s.enter_score, changed)

    def _moving(self, m: np.ndarray, lagged: np.ndarray | None) -> bool:
        """Has the room changed between the window `motion_lag_s` ago and this one?"""
        if lagged is None:
            return True
        d = m - lagged
        motion = median_of_links(np.einsum("lt,lt->l", d, d / self.background.var) / d.shape[-1])
        return motion > self.settings.motion_score

    def _track_noise(self, mag: np.ndarray) -> None:
        """Until a background exists: the spread of a window's mean from the receiver noise."""
        if self._previous is not None:
            self._noise_n += 1
            w = 1.0 / min(self._noise_n, self.rate_hz * 10.0)
            self._noise_var += w * (0.5 * (mag - self._previous) ** 2 - self._noise_var)
            var = np.maximum(self._noise_var / self.settings.window_frames, SD_FLOOR**2)
            self.background.var[:] = var
        self._previous = mag

    def _step(self, score: float, m: np.ndarray, dt: float, lagged: np.ndarray | None) -> bool:
        s = self.settings
        self._above_s = self._above_s + dt if score > s.enter_score else 0.0
        self._below_s = self._below_s + dt if score < s.exit_score else 0.0
        was = self.present
        if not self.present and self._above_s >= s.enter_hold_s:
            self.present = True
        elif self.present and self._below_s >= s.exit_hold_s:
            self.present = False
        if not self.present:
            bg = self.background
            bg.mean += self._alpha * (m - bg.mean)
            bg.var += self._alpha * ((m - bg.mean) ** 2 - bg.var)
            np.maximum(bg.var, SD_FLOOR**2, out=bg.var)
            self._static_s = 0.0
        else:
            if self._moving(m, lagged):
                self._static_s, self._static_sum, self._static_n = 0.0, 0.0, 0
            else:
                self._static_s += dt
                self._static_sum = self._static_sum + m
                self._static_n += 1
            if self._static_s >= s.rebaseline_after_s:  # a changed room, not a person: learn it
                self.background.mean[:] = self._static_sum / self._static_n  # the static run's mean
                self._static_sum, self._static_n = 0.0, 0
                self.learning = False
                self.present = False
                self._static_s = self._above_s = 0.0
                self.rebaselines += 1
                self.background_age_s = 0.0
        return self.present != was


def detect(cir: np.ndarray, background: Background | None, settings: PresenceSettings | None = None, *,
           rate_hz: float = SUPERFRAME_RATE_HZ, usable_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Offline: run the streaming detector over (N, L, T) CIRs -> (present (N,) bool, score (N,))."""
    det = PresenceDetector(background, settings, rate_hz=rate_hz, shape=cir.shape[1:])
    present = np.zeros(len(cir), bool)
    score = np.zeros(len(cir), np.float32)
    for i in range(len(cir)):
        st = det.update(cir[i], None if usable_mask is None else usable_mask[i])
        present[i], score[i] = st.present, st.score
    return present, score


def transitions(present: np.ndarray) -> np.ndarray:
    """Indices i where present[i] differs from present[i - 1]."""
    p = np.asarray(present, bool)
    return np.flatnonzero(p[1:] != p[:-1]) + 1


def presence_metrics(truth: np.ndarray, predicted: np.ndarray, rate_hz: float = SUPERFRAME_RATE_HZ,
                     warmup_s: float = 1.0) -> dict:
    """Seconds right (the majority state of each second, as a person would judge it), and for each
    true entry or exit the delay until the detector said the same (None when it never did before
    the next true change), plus how often the detector changed its mind (flaps). The first
    `warmup_s` are left out: the detector's first window is not full before then."""
    skip = int(round(warmup_s * rate_hz))
    truth = np.asarray(truth, bool)[skip:]
    predicted = np.asarray(predicted, bool)[skip:]
    per_s = int(round(rate_hz))
    n_s = len(truth) // per_s
    t_sec = truth[: n_s * per_s].reshape(n_s, per_s).mean(axis=1) >= 0.5
    p_sec = predicted[: n_s * per_s].reshape(n_s, per_s).mean(axis=1) >= 0.5
    changes = transitions(truth)
    bounds = list(changes) + [len(truth)]
    delays = []
    for i, start in enumerate(changes):
        target = truth[start]
        hit = np.flatnonzero(predicted[start: bounds[i + 1]] == target)
        delays.append(None if len(hit) == 0 else float(hit[0] / rate_hz))
    return {
        "seconds": int(n_s),
        "seconds_right": float(np.mean(t_sec == p_sec)) if n_s else float("nan"),
        "true_changes": int(len(changes)),
        "detected_changes": int(len(transitions(predicted))),
        "delays_s": delays,
        "max_delay_s": max((d for d in delays if d is not None), default=None),
        "missed_changes": int(sum(d is None for d in delays)),
    }
