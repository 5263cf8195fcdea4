"""The whole PDR chain on arrays: raw samples + superframe times -> velocity per superframe."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pcc.errors import UserError
from pcc.models.pdr import kalman
from pcc.models.pdr.alignment import Alignment, align, static_mask
from pcc.models.pdr.constants import MIN_DURATION_S
from pcc.models.pdr.io import ImuSamples
from pcc.models.pdr.resample import (
    OffsetEstimate,
    body_velocity,
    coarse_offset,
    estimate_offset,
    resample_to_frames,
)
from pcc.models.pdr.validation import ImuCheck, check_imu


@dataclass
class Section:
    """One gap-free stretch of samples, reconstructed on its own."""

    t_s: np.ndarray  # IMU clock, from the first sample with the foot flat
    foot_position_m: np.ndarray  # (n, 3) aligned world frame
    body_velocity_mps: np.ndarray  # (n, 2)
    zupts: np.ndarray  # (k, 2) start, end sample (into t_s) of each zero-velocity interval
    covered_s: tuple[float, float]  # first and last raw sample of the section (IMU clock)

    @property
    def n_zupts(self) -> int:
        return len(self.zupts)


@dataclass
class PdrResult:
    velocity_mps: np.ndarray  # (N, 2) float32 at the superframes; NaN where the IMU has no data
    check: ImuCheck
    alignment: Alignment
    offset: OffsetEstimate
    sections: list[Section] = field(default_factory=list)

    @property
    def frames_without_velocity(self) -> int:
        return int(np.isnan(self.velocity_mps[:, 0]).sum())

    @property
    def distance_m(self) -> float:
        total = 0.0
        for s in self.sections:
            total += float(np.sum(np.linalg.norm(np.diff(s.foot_position_m[:, :2], axis=0), axis=1)))
        return total


def _sections(t_s: np.ndarray, rate_hz: float, gaps_at: list[int]) -> list[slice]:
    bounds = [0, *[i + 1 for i in gaps_at], len(t_s)]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if b - a > 1 and t_s[b - 1] - t_s[a] >= MIN_DURATION_S:
            out.append(slice(a, b))
    return out


def reconstruct(imu: ImuSamples, rate_hz: float, alignment: Alignment, sl: slice,
                progress: Callable[[str], None]) -> Section | None:
    acc = alignment.apply(imu.acc_mps2[sl])
    gyr = alignment.apply(imu.gyr_dps[sl])
    t = imu.t_s[sl]
    rest = static_mask(imu.acc_mps2[sl], imu.gyr_dps[sl], rate_hz)
    if not rest.any():
        return None
    start = int(np.argmax(rest))  # the filter starts with the foot flat: identity orientation holds
    if kalman.first_call_in_process():
        progress("gaitmap RtsKalman: first call in this process, numba compiles its kernels (~20 s) ...")
    traj = kalman.run_rts_kalman(acc[start:], gyr[start:], rate_hz)
    t = t[start:]
    v = body_velocity(t, traj.position_m[:, :2], traj.zupts)
    return Section(t, traj.position_m, v, traj.zupts, (float(imu.t_s[sl][0]), float(imu.t_s[sl][-1])))


def estimate_velocity(
    imu: ImuSamples,
    t_frames_s: np.ndarray,
    *,
    time_offset_s: float | None = None,
    cir_activity: np.ndarray | None = None,
    allow_gaps: bool = False,
    progress: Callable[[str], None] = lambda _msg: None,
) -> PdrResult:
    """Raw foot IMU -> walker velocity (m/s) at each superframe, in the PDR's own heading frame.

    The frame is the levelled foot frame at the first rest: z up, x along the foot (forward or
    backward). It differs from the room frame by a rotation about z, which distances (what
    channel charting trains on) do not see.

    Parameters
    ----------
    imu : raw samples (s, m/s^2, deg/s), sensor frame.
    t_frames_s : the superframe times `t` of the recording (gateway clock).
    time_offset_s : t_gateway - t_imu; None: estimated by cross-correlating the PDR speed with
        `cir_activity` (how fast the channels change, per frame: `resample.cir_activity`), else
        from the start times. Never from reference positions: this path is label-free.
    allow_gaps : reconstruct each gap-free section on its own instead of refusing gaps.
    """
    check = check_imu(imu, allow_gaps=allow_gaps)
    rate = check.rate_hz
    progress(f"IMU: {len(imu)} samples, {rate:.1f} Hz, {check.duration_s:.1f} s; |acc| median "
             f"{check.acc_median_norm_mps2:.2f} m/s^2, gyro p99 {check.gyr_p99_dps:.0f} deg/s"
             + (f"; {len(check.gaps)} gap(s)" if check.gaps else ""))
    alignment = align(imu.acc_mps2, imu.gyr_dps, rate)
    tilt = np.rad2deg(np.arccos(np.clip(alignment.gravity_sensor[2], -1, 1)))
    progress(f"alignment: sensor z is {tilt:.1f} deg from up ({alignment.static_samples} resting samples); "
             f"PCA yaw {alignment.yaw_deg:.1f} deg ({100 * alignment.pca_explained:.0f}% of the horizontal "
             "rotation about the medio-lateral axis)")
    gap_index = [int(np.searchsorted(imu.t_s, g.t_start_s)) for g in check.gaps]
    sections = []
    for sl in _sections(imu.t_s, rate, gap_index):
        sec = reconstruct(imu, rate, alignment, sl, progress)
        if sec is not None:
            sections.append(sec)
    if not sections:
        raise UserError(f"{imu.source or 'IMU data'}: no gap-free section of {MIN_DURATION_S:.0f} s with the foot at rest")
    progress(f"PDR: {sum(s.n_zupts for s in sections)} zero-velocity intervals in {len(sections)} section(s)")

    t_all = np.concatenate([s.t_s for s in sections])
    v_all = np.concatenate([s.body_velocity_mps for s in sections])
    if time_offset_s is not None:
        offset = OffsetEstimate(float(time_offset_s), float("nan"), "given")
    else:
        speed = np.hypot(v_all[:, 0], v_all[:, 1])
        if cir_activity is not None and len(cir_activity) == len(t_frames_s):
            offset = estimate_offset(t_all, speed, t_frames_s, cir_activity, source="cir")
        else:
            offset = OffsetEstimate(coarse_offset(t_all, t_frames_s), float("nan"), "start times")
    velocity = np.full((len(t_frames_s), 2), np.nan)
    for s in sections:
        v = resample_to_frames(s.t_s, s.body_velocity_mps, t_frames_s, offset.time_offset_s, covered_s=s.covered_s)
        fill = np.isnan(velocity[:, 0]) & ~np.isnan(v[:, 0])
        velocity[fill] = v[fill]
    if np.isnan(velocity).all():
        raise UserError(
            f"the IMU data ({t_all[0]:.3f}-{t_all[-1]:.3f} s, offset {offset.time_offset_s:+.3f} s) does not "
            f"overlap the recording's superframes ({t_frames_s[0]:.3f}-{t_frames_s[-1]:.3f} s); "
            "check --time-offset-s"
        )
    return PdrResult(velocity.astype(np.float32), check, alignment, offset, sections)
