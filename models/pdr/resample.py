"""Foot velocity -> body velocity -> the CIR superframe times.

A foot stops for half of each stride and then swings at two to four times walking speed, so its
velocity is not the walker's. Where it rests is a point of the walker's path, though: at
mid-stance the body passes over the stance foot. So the body's path is a smooth curve through
the footholds (the foot's mean position in each zero-velocity interval, at its mid-time), and
its derivative is the body velocity. (One stride's moving average of the foot's displacement,
tried first, was further off: 1.35 % against 0.86 % median error over 10 s windows.) That is then
read at the superframe times, shifted by the offset between the IMU's clock and the gateway's
(t_gateway = t_imu + time_offset_s).

The offset, when not given, is found by cross-correlating two movement energies, one on each
clock: the walker's PDR speed (IMU clock) and how fast the CIRs change (gateway clock; a moving
body changes every link's channel, a standing one does not). Only the IMU and the CIRs are used,
never the recording's reference positions: `pcc pdr` is part of the label-free path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.ndimage import uniform_filter1d

from pcc.errors import UserError
from pcc.models.pdr.constants import MIN_FOOTHOLDS, OFFSET_SEARCH_S, STAND_MARGIN_S, STAND_MIN_S


def footholds(t_s: np.ndarray, foot_xy_m: np.ndarray, zupts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where and when the foot rested: one knot per zero-velocity interval (two for a long stand).

    At mid-stance the body passes over the resting foot, so these are points of the body's path
    (offset by half a step width) at known times.
    """
    t_k: list[float] = []
    p_k: list[np.ndarray] = []
    last = len(t_s) - 1
    for start, end in np.asarray(zupts, dtype=np.int64).reshape(-1, 2):
        end = min(int(end), last)
        start = max(int(start), 0)
        if end <= start:
            continue
        p = foot_xy_m[start:end + 1].mean(axis=0)
        t0, t1 = float(t_s[start]), float(t_s[end])
        if t1 - t0 > STAND_MIN_S:  # standing: the body rests too, from shortly after arrival
            t_k += [t0 + STAND_MARGIN_S, t1 - STAND_MARGIN_S]
            p_k += [p, p]
        else:
            t_k.append(0.5 * (t0 + t1))
            p_k.append(p)
    return np.asarray(t_k), np.asarray(p_k).reshape(-1, 2)


def body_velocity(t_s: np.ndarray, foot_xy_m: np.ndarray, zupts: np.ndarray) -> np.ndarray:
    """The body's velocity at each sample: the derivative of a shape-preserving curve through the footholds.

    Outside the first and last foothold the velocity at that foothold is held.
    """
    t_k, p_k = footholds(t_s, foot_xy_m, zupts)
    if len(t_k) < MIN_FOOTHOLDS:
        raise UserError(f"only {len(t_k)} foot rests found; PDR needs a walk of at least {MIN_FOOTHOLDS} strides")
    curve = PchipInterpolator(t_k, p_k, axis=0, extrapolate=False)
    return curve(np.clip(t_s, t_k[0], t_k[-1]), 1)


def resample_to_frames(
    t_imu_s: np.ndarray, velocity_mps: np.ndarray, t_frames_s: np.ndarray, time_offset_s: float,
    *, covered_s: tuple[float, float] | None = None, tolerance_s: float = 0.05,
) -> np.ndarray:
    """Velocity at each superframe; NaN for frames outside `covered_s` (IMU clock, default the data's span).

    Inside the covered span but before the filter's first or after its last state (the samples
    before the foot first rests), the nearest velocity is held.
    """
    t_query = t_frames_s - time_offset_s
    lo, hi = covered_s if covered_s is not None else (t_imu_s[0], t_imu_s[-1])
    out = np.empty((len(t_frames_s), 2))
    for axis in range(2):
        out[:, axis] = np.interp(t_query, t_imu_s, velocity_mps[:, axis])
    outside = (t_query < lo - tolerance_s) | (t_query > hi + tolerance_s)
    out[outside] = np.nan
    return out


def link_change(cir: np.ndarray) -> np.ndarray:
    """Mean |d|CIR|| over taps between consecutive frames, per link: (N-1, L) for N frames."""
    mag = np.abs(cir).astype(np.float32)
    return np.abs(np.diff(mag, axis=0)).mean(axis=2)


def activity_from_change(change: np.ndarray, rate_hz: float, *, smooth_s: float = 0.5) -> np.ndarray:
    """Per-link normalised channel change, averaged over links and smoothed; one value per frame."""
    change = np.vstack([change[:1], change])
    scale = np.median(change, axis=0)
    scale[scale <= 0] = 1.0
    act = (change / scale).mean(axis=1)
    return uniform_filter1d(act, size=max(1, int(round(smooth_s * rate_hz))), mode="nearest")


def cir_activity(cir: np.ndarray, rate_hz: float, *, smooth_s: float = 0.5) -> np.ndarray:
    """How fast the channel changes at each superframe (a moving body changes every link)."""
    return activity_from_change(link_change(cir), rate_hz, smooth_s=smooth_s)


@dataclass(frozen=True)
class OffsetEstimate:
    time_offset_s: float
    correlation: float  # Pearson correlation at the best lag
    source: str  # "given", "cir", "start times"


def coarse_offset(t_imu_s: np.ndarray, t_frames_s: np.ndarray) -> float:
    """0 when both clocks overlap (both Unix time); else assume both started together."""
    overlap = min(t_imu_s[-1], t_frames_s[-1]) - max(t_imu_s[0], t_frames_s[0])
    return 0.0 if overlap > 0 else float(t_frames_s[0] - t_imu_s[0])


def estimate_offset(
    t_imu_s: np.ndarray, signal_imu: np.ndarray, t_frames_s: np.ndarray, reference: np.ndarray,
    *, source: str, search_s: float = OFFSET_SEARCH_S, smooth_s: float = 1.0,
) -> OffsetEstimate:
    """Best lag between a PDR signal (IMU clock) and a signal on the frame clock: the lag of the
    highest Pearson correlation over +-`search_s` around the coarse offset, refined by a parabola."""
    coarse = coarse_offset(t_imu_s, t_frames_s)
    rate_frames = 1.0 / float(np.median(np.diff(t_frames_s)))
    step = 1.0 / rate_frames
    lags = np.arange(-search_s, search_s + 0.5 * step, step)
    imu_rate = 1.0 / float(np.median(np.diff(t_imu_s)))
    sig = uniform_filter1d(np.asarray(signal_imu, dtype=np.float64), size=max(1, int(round(smooth_s * imu_rate))),
                           mode="nearest")
    ref = np.asarray(reference, dtype=np.float64)
    corr = np.full(len(lags), np.nan)
    for i, lag in enumerate(lags):
        tq = t_frames_s - coarse - lag
        inside = (tq >= t_imu_s[0]) & (tq <= t_imu_s[-1])
        if inside.sum() < 10 * rate_frames:
            continue
        b = ref[inside]
        a = np.interp(tq[inside], t_imu_s, sig)
        if a.std() < 1e-9 or b.std() < 1e-12:
            continue
        corr[i] = float(np.corrcoef(a, b)[0, 1])
    if not np.isfinite(corr).any():
        return OffsetEstimate(coarse, float("nan"), "start times")
    best = int(np.nanargmax(corr))
    lag = lags[best]
    if 0 < best < len(lags) - 1 and np.isfinite(corr[best - 1]) and np.isfinite(corr[best + 1]):
        c0, c1, c2 = corr[best - 1], corr[best], corr[best + 1]
        denom = c0 - 2 * c1 + c2
        if denom < 0:
            lag += 0.5 * (c0 - c2) / denom * step
    return OffsetEstimate(coarse + float(lag), float(corr[best]), source)
