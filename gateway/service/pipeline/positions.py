"""Chart -> metres, optional smoothing, a quality figure, and the chart history for calibration.

Pure numpy, no I/O: the inference thread calls `PositionEstimator.update` once per superframe.

By default the chart served, and so the position (the transform is affine: the mean of the
transformed charts is the transform of their mean), is the mean of the network's outputs of the
last `average_frames` consecutive superframes (3: 75 ms, a lag of 25 ms, a walker's 3 cm). The
chart's error is mostly independent from one frame to the next (a lively room's fan and
curtain, the receiver noise), so three frames cut the MAE on unseen days by a fifth
(docs/results.md, "Served positions: the mean of the last frames"); a missing superframe, an
absence or a new transform starts the mean afresh. The chart history (calibration intervals)
keeps each superframe's own output.

Smoothing (`smoothing`, off by default; it replaces the mean) is a constant-velocity Kalman
filter in metres (state x, y, vx, vy). Its two knobs have physical meaning: `accel_sigma_mps2`,
how hard a walker accelerates (about 1 m/s^2 for walking with turns), and `measurement_sigma_m`,
the chart's error after calibration (about the MAE, 0.2-0.3 m). It runs only once a transform
is known: in chart units those numbers mean nothing. Changing the transform resets it.

Quality, in [0, 1], is the product of
* the fraction of the model's links that were fresh in this superframe (missing links are filled
  with their training mean: the position then rests on less evidence),
* 0.5 when the acquisition marked the epoch degraded,
* a plausibility factor from the speed implied by the position's displacement over the last
  `speed_baseline_s` (0.5 s; frame to frame, the chart's own noise of a few decimetres would look
  like 10 m/s): 1 up to `max_speed_mps` (people do not run through offices), then decaying as
  exp(-excess/vmax). Skipped until 0.2 s of history exist;
* and, in the superframe pipeline, 1 - P(two or more people) while the count says one, rising back
  over 2 s after it fell from two (`pcc.runtime.people.PeopleState.one_person_confidence`, docs/people.md).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pcc.gateway.service.events import Position
from pcc.runtime.kalman import ConstantVelocityKalman


@dataclass(frozen=True)
class Transform:
    """The chart -> metres transform in use, and where it came from."""

    matrix: np.ndarray  # (2, 3)
    kind: str
    source: str  # "calibration" (POST /calibrate) or "model" (fitted at training)
    calibration_id: int | None = None
    rmse_m: float | None = None

    @cached_property
    def coefficients(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The matrix as Python floats, for the per-frame arithmetic."""
        (a, b, c), (d, e, f) = np.asarray(self.matrix, dtype=np.float64).tolist()
        return (a, b, c), (d, e, f)

    def to_dict(self) -> dict:
        return {
            "matrix": np.asarray(self.matrix).tolist(),
            "kind": self.kind,
            "source": self.source,
            "id": self.calibration_id,
            "rmse_m": self.rmse_m,
        }


class ChartHistory:
    """The last `capacity` chart positions with their times, for `POST /calibrate` intervals.

    Written by the inference thread, read by HTTP handlers: a lock guards the two arrays.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self._t = np.full(self.capacity, np.nan)
        self._uv = np.zeros((self.capacity, 2))
        self._n = 0
        self._lock = threading.Lock()

    def append(self, t: float, u: float, v: float) -> None:
        with self._lock:
            i = self._n % self.capacity
            self._t[i] = t
            self._uv[i] = (u, v)
            self._n += 1

    def span(self) -> tuple[float, float] | None:
        with self._lock:
            if self._n == 0:
                return None
            valid = self._t[~np.isnan(self._t)]
            return float(valid.min()), float(valid.max())

    def points(self) -> np.ndarray:
        """(n, 2) the chart positions held (a copy), for the calibration's scale check."""
        with self._lock:
            return self._uv[:min(self._n, self.capacity)].copy()

    def mean_between(self, t_start: float, t_end: float) -> tuple[np.ndarray, int]:
        """Mean chart position over [t_start, t_end] and how many superframes it averages."""
        with self._lock:
            sel = (self._t >= t_start) & (self._t <= t_end)
            n = int(sel.sum())
            if n == 0:
                return np.full(2, np.nan), 0
            return self._uv[sel].mean(axis=0), n


class PositionEstimator:
    """Chart -> `Position`, one superframe at a time (state: the filter and the last raw position)."""

    def __init__(self, *, smoothing: bool = False, accel_sigma_mps2: float = 1.0,
                 measurement_sigma_m: float = 0.25, max_speed_mps: float = 2.5, speed_baseline_s: float = 0.5,
                 history_capacity: int = 40 * 3600, average_frames: int = 1) -> None:
        if int(average_frames) < 1:
            raise ValueError(f"average_frames must be at least 1, got {average_frames}")
        self.smoothing = bool(smoothing)
        self.average_frames = int(average_frames)
        # (seq, u, v): the network's charts of the last superframes, as many as the mean takes
        self._averaged: deque[tuple[int, float, float]] = deque(maxlen=self.average_frames)
        self.kalman = ConstantVelocityKalman(accel_sigma_mps2=accel_sigma_mps2, measurement_sigma_m=measurement_sigma_m)
        self.max_speed_mps = float(max_speed_mps)
        self.speed_baseline_s = float(speed_baseline_s)
        self.history = ChartHistory(history_capacity)
        self._transform: Transform | None = None
        self._recent_raw: deque[tuple[float, float, float]] = deque()
        self._reset_pending = False

    @property
    def transform(self) -> Transform | None:
        return self._transform

    def set_transform(self, transform: Transform | None) -> None:
        """Use `transform` from the next superframe on (reference swap; the filter restarts)."""
        self._transform = transform
        self._reset_pending = True

    def absent(self, *, seq: int, t: float, n_fresh: int, degraded: bool, t_report_mono: float, t_done_mono: float,
               t_emit_mono: float, presence_score: float | None, present: bool | None = False) -> Position:
        """Nobody in the room (`present` False), not known whether anyone is (None), or (`present`
        True) two or more people, whom no one position describes (docs/people.md): no position,
        and the next one starts the filter afresh."""
        self._reset_pending = True
        return Position(seq=int(seq), t=float(t), x=None, y=None, u=math.nan, v=math.nan,
                        calibrated=self._transform is not None, n_links=int(n_fresh), quality=0.0, degraded=bool(degraded),
                        latency_ms=(t_done_mono - t_report_mono) * 1e3, t_report_mono=float(t_report_mono),
                        t_emit_mono=float(t_emit_mono), present=present, presence_score=presence_score)

    def update(self, *, seq: int, t: float, chart: np.ndarray, n_fresh: int, n_links: int, degraded: bool,
               t_report_mono: float, t_done_mono: float, t_emit_mono: float | None = None) -> Position:
        u, v = float(chart[0]), float(chart[1])
        self.history.append(t, u, v)
        transform = self._transform
        if self._reset_pending:
            self._reset_pending = False
            self.kalman.reset()
            self._recent_raw.clear()
            self._averaged.clear()
        if self.average_frames > 1 and not self.smoothing and math.isfinite(u) and math.isfinite(v):
            u, v = self._mean_of_last(int(seq), u, v)
        quality = (n_fresh / max(1, n_links)) * (0.5 if degraded else 1.0)
        x = y = None
        if transform is not None:
            (a, b, c), (d, e, f) = transform.coefficients
            rx, ry = a * u + b * v + c, d * u + e * v + f  # pcc.runtime.affine.apply, for one point
            recent = self._recent_raw
            while recent and (t - recent[0][0] > self.speed_baseline_s or t < recent[0][0]):
                recent.popleft()
            if recent and t - recent[0][0] >= 0.2:
                speed = math.hypot(rx - recent[0][1], ry - recent[0][2]) / (t - recent[0][0])
                if speed > self.max_speed_mps:
                    quality *= math.exp(-(speed - self.max_speed_mps) / self.max_speed_mps)
            if math.isfinite(rx) and math.isfinite(ry):
                recent.append((t, rx, ry))
            if self.smoothing:
                rx, ry = (float(w) for w in self.kalman.update(t, (rx, ry)))
            x, y = rx, ry
        if not (math.isfinite(u) and math.isfinite(v)):
            quality = 0.0
        return Position(
            seq=int(seq), t=float(t), x=x, y=y, u=u, v=v, calibrated=transform is not None, n_links=int(n_fresh),
            quality=float(quality), degraded=bool(degraded),
            latency_ms=(t_done_mono - t_report_mono) * 1e3, t_report_mono=float(t_report_mono),
            t_emit_mono=float(t_report_mono if t_emit_mono is None else t_emit_mono),
        )

    def _mean_of_last(self, seq: int, u: float, v: float) -> tuple[float, float]:
        """The mean of this superframe's chart and those of the `average_frames` - 1 before it, of
        the ones that had one: a superframe seq skipped (lost, or nobody there) leaves only the
        frames since."""
        window = self._averaged
        if window and window[-1][0] != seq - 1:
            window.clear()
        window.append((seq, u, v))
        n = len(window)
        return sum(w[1] for w in window) / n, sum(w[2] for w in window) / n
