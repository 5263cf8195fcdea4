"""Foot -> body velocity, superframe resampling and the clock-offset estimate, on synthetic signals."""

import h5py
import numpy as np
import pytest

from pcc.errors import UserError
from pcc.models.pdr.resample import (
    body_velocity,
    cir_activity,
    estimate_offset,
    footholds,
    resample_to_frames,
)
from pcc.models.pdr_cli import _cir_activity_chunked


def stepping_foot(rate_hz=200.0, seconds=12.0, speed=1.2, stride_s=1.1, stand=(5.0, 7.0)):
    """A foot that rests for 60 % of each stride and swings to the next foothold; the body walks at `speed`."""
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    body = np.where(t < stand[0], speed * t, np.where(t < stand[1], speed * stand[0], speed * (t - (stand[1] - stand[0]))))
    foot = np.empty_like(t)
    zupts = []
    hold = 0.0
    i = 0
    while i < len(t):
        # rest around the body's position now, then swing one stride ahead
        rest_n = int(0.6 * stride_s * rate_hz)
        if stand[0] <= t[i] < stand[1]:
            rest_n = int((stand[1] - t[i]) * rate_hz) + rest_n
        mid = min(i + rest_n // 2, len(t) - 1)
        hold = body[mid]
        j = min(i + rest_n, len(t))
        foot[i:j] = hold
        zupts.append((i, j - 1))
        swing_n = int(0.4 * stride_s * rate_hz)
        k = min(j + swing_n, len(t))
        nxt = body[min(k + rest_n // 2, len(t) - 1)]
        tau = np.linspace(0, 1, swing_n, endpoint=False)[: k - j]
        foot[j:k] = hold + (nxt - hold) * (3 * tau**2 - 2 * tau**3)
        i = k
    xy = np.column_stack([foot, np.zeros_like(foot)])
    return t, xy, np.asarray(zupts), body


def test_footholds_and_body_velocity_follow_the_body_and_rest_while_standing():
    t, foot, zupts, body = stepping_foot()
    t_k, p_k = footholds(t, foot, zupts)
    assert np.all(np.diff(t_k) > 0) and p_k.shape == (len(t_k), 2)
    v = body_velocity(t, foot, zupts)
    walking = (t > 1.5) & (t < 4.0)
    assert np.median(v[walking, 0]) == pytest.approx(1.2, rel=0.1)
    standing = (t > 6.3) & (t < 6.9)
    assert np.abs(v[standing]).max() < 0.05
    # displacement integrates to the body's within a stride
    disp = np.sum(v[:, 0]) / 200.0
    assert disp == pytest.approx(body[-1] - body[0], abs=0.8)
    with pytest.raises(UserError, match="foot rests"):
        body_velocity(t, foot, zupts[:2])


def test_resampling_marks_frames_outside_the_imu_data():
    t_imu = np.arange(0, 10, 0.005)
    v = np.column_stack([np.sin(t_imu), np.cos(t_imu)])
    t_frames = 100.0 + np.arange(-2.0, 12.0, 0.025)
    out = resample_to_frames(t_imu, v, t_frames, time_offset_s=100.0)
    inside = (t_frames - 100.0 >= 0) & (t_frames - 100.0 <= t_imu[-1])
    assert np.allclose(out[inside, 0], np.sin(t_frames[inside] - 100.0), atol=1e-4)
    far = (t_frames - 100.0 < -0.05) | (t_frames - 100.0 > t_imu[-1] + 0.05)
    assert np.isnan(out[far]).all() and np.isfinite(out[~far]).all()


@pytest.mark.parametrize("true_offset_s", [-3.7, -0.4, 0.0, 1.234, 4.5])
def test_offset_from_movement_energy_on_simulated_offsets(true_offset_s):
    """PDR speed at 200 Hz on the IMU clock against channel activity at 40 Hz on the gateway
    clock, shifted by a known offset: the movement energies of both find it back."""
    rng = np.random.default_rng(0)
    t_frames = 1.7e9 + np.arange(0, 120, 0.025)
    # a speed profile with stops; the channel activity follows it, scaled, offset and noisy
    speed = np.clip(np.convolve(rng.normal(1, 1.0, len(t_frames)), np.ones(80) / 80, mode="same"), 0, None)
    activity = 0.8 + 2.5 * speed + rng.normal(0, 0.3, len(speed))
    t_imu = np.arange(t_frames[0], t_frames[-1], 0.005) - true_offset_s  # t_gateway = t_imu + offset
    speed_imu = np.interp(t_imu + true_offset_s, t_frames, speed) + rng.normal(0, 0.05, len(t_imu))
    est = estimate_offset(t_imu, speed_imu, t_frames, activity, source="cir")
    assert est.time_offset_s == pytest.approx(true_offset_s, abs=0.03) and est.correlation > 0.6
    # an IMU clock that starts at 0 (not Unix time): coarse offset from the start times, then refined
    t_rel = t_imu - t_imu[0] + 0.5  # the IMU started 0.5 s into its own clock
    est = estimate_offset(t_rel, speed_imu, t_frames, activity, source="cir")
    assert est.time_offset_s + t_rel[0] == pytest.approx(t_imu[0] + true_offset_s, abs=0.03)


def test_chunked_cir_activity_equals_the_whole_array(tmp_path):
    rng = np.random.default_rng(1)
    cir = (rng.normal(size=(53, 3, 90)) + 1j * rng.normal(size=(53, 3, 90))).astype(np.complex64)
    path = tmp_path / "c.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("cir", data=cir)
    with h5py.File(path) as f:
        chunked = _cir_activity_chunked(f, 40.0, chunk=7)
    assert np.allclose(chunked, cir_activity(cir, 40.0), rtol=1e-5)
