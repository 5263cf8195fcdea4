"""Checks that stop raw IMU data from going silently wrong through the filter.

A foot IMU during a walk has a signature that gives its units away: while the foot is flat the
accelerometer reads gravity (9.81 m/s^2, or 1 if it is in g), and each swing turns the foot at
several hundred deg/s (single digits if it is in rad/s). A gap in the stream would make the
filter integrate across missing motion, so it is reported, never interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcc.errors import UserError
from pcc.models.pdr.constants import (
    ACC_NORM_TOLERANCE,
    GAP_FACTOR,
    GRAVITY_MPS2,
    GYR_P99_MAX_DPS,
    GYR_UNITS,
    MAX_RATE_HZ,
    MIN_DURATION_S,
    MIN_RATE_HZ,
    WALKING_ACC_STD_MIN_MPS2,
    WALKING_GYR_P99_MIN_DPS,
)
from pcc.models.pdr.io import ImuSamples

RAD_TO_DEG = GYR_UNITS["rads"]


@dataclass(frozen=True)
class Gap:
    t_start_s: float  # last sample before the gap
    duration_s: float
    samples_missing: int


@dataclass(frozen=True)
class ImuCheck:
    """What validation measured; printed by `pcc pdr`."""

    rate_hz: float
    duration_s: float
    acc_median_norm_mps2: float
    gyr_p99_dps: float
    gaps: tuple[Gap, ...]


def find_gaps(t_s: np.ndarray, rate_hz: float) -> list[Gap]:
    dt = np.diff(t_s)
    nominal = 1.0 / rate_hz
    where = np.flatnonzero(dt > GAP_FACTOR * nominal)
    return [Gap(float(t_s[i]), float(dt[i]), int(round(dt[i] / nominal)) - 1) for i in where]


def check_imu(imu: ImuSamples, *, allow_gaps: bool = False) -> ImuCheck:
    """Raise UserError on anything that would make PDR silently wrong; else what was measured."""
    src = imu.source or "IMU data"
    t = imu.t_s
    if len(t) < 10:
        raise UserError(f"{src}: only {len(t)} samples")
    for name, arr in (("acc", imu.acc_mps2), ("gyr", imu.gyr_dps), ("t", t)):
        if not np.isfinite(arr).all():
            raise UserError(f"{src}: {name} holds NaN or infinite values (first at sample "
                            f"{int(np.argwhere(~np.isfinite(arr))[0, 0])})")
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.flatnonzero(dt <= 0)[0])
        raise UserError(f"{src}: timestamps do not increase at sample {i + 1} "
                        f"(t={t[i]:.6f} s then {t[i + 1]:.6f} s); sort the samples or fix the clock")
    rate = imu.rate_hz or float(1.0 / np.median(dt))
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise UserError(f"{src}: sample rate {rate:.1f} Hz outside {MIN_RATE_HZ:.0f}-{MAX_RATE_HZ:.0f} Hz; "
                        "is the time column in the unit its name states?")
    median_dt = float(np.median(dt))
    if abs(median_dt * rate - 1.0) > 0.05:
        raise UserError(f"{src}: timestamps are {1.0 / median_dt:.1f} Hz apart but the stated rate is {rate:.1f} Hz")
    duration = float(t[-1] - t[0])
    if duration < MIN_DURATION_S:
        raise UserError(f"{src}: {duration:.1f} s of data; PDR needs at least {MIN_DURATION_S:.0f} s of walking")

    acc_norm = np.linalg.norm(imu.acc_mps2, axis=1)
    gyr_norm = np.linalg.norm(imu.gyr_dps, axis=1)
    acc_median = float(np.median(acc_norm))
    gyr_p99 = float(np.percentile(gyr_norm, 99))
    if abs(acc_median / GRAVITY_MPS2 - 1.0) > ACC_NORM_TOLERANCE:
        hint = ""
        for unit, factor in (("g", 1.0 / GRAVITY_MPS2), ("mg", 1e3 / GRAVITY_MPS2)):
            if abs(acc_median / (GRAVITY_MPS2 * factor) - 1.0) <= ACC_NORM_TOLERANCE:
                hint = f"; it looks like the accelerometer is in {unit}, not m/s^2 (state it: acc_x_{unit})"
        raise UserError(f"{src}: the accelerometer's median magnitude is {acc_median:.4g}, but a foot IMU "
                        f"reads gravity ({GRAVITY_MPS2} m/s^2) most of the time{hint}")
    walking = float(np.std(acc_norm)) >= WALKING_ACC_STD_MIN_MPS2
    if not walking:
        raise UserError(f"{src}: the accelerometer barely varies (std {np.std(acc_norm):.2f} m/s^2): "
                        "no walking to reconstruct")
    if gyr_p99 < WALKING_GYR_P99_MIN_DPS:
        hint = ""
        if WALKING_GYR_P99_MIN_DPS <= gyr_p99 * RAD_TO_DEG <= GYR_P99_MAX_DPS:
            hint = (f"; it looks like the gyroscope is in rad/s, not deg/s ({gyr_p99:.3g} rad/s = "
                    f"{gyr_p99 * RAD_TO_DEG:.0f} deg/s; state it: gyr_x_rads)")
        raise UserError(f"{src}: the gyroscope's 99th percentile is {gyr_p99:.3g}, but a walking foot turns at "
                        f"hundreds of deg/s{hint}")
    if gyr_p99 > GYR_P99_MAX_DPS:
        raise UserError(f"{src}: the gyroscope's 99th percentile is {gyr_p99:.4g} deg/s, beyond any foot's "
                        "rotation; is it in mdeg/s or raw counts?")
    gaps = find_gaps(t, rate)
    if gaps and not allow_gaps:
        worst = max(gaps, key=lambda g: g.duration_s)
        raise UserError(
            f"{src}: the IMU stream has {len(gaps)} gap(s), {sum(g.samples_missing for g in gaps)} samples missing "
            f"in all; the first at t={gaps[0].t_start_s:.3f} s ({gaps[0].duration_s * 1e3:.0f} ms), the longest "
            f"{worst.duration_s * 1e3:.0f} ms at t={worst.t_start_s:.3f} s. PDR does not interpolate across "
            "gaps; pass --allow-gaps to reconstruct each gap-free section on its own"
        )
    return ImuCheck(rate, duration, acc_median, gyr_p99, tuple(gaps))

