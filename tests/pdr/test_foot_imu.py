"""The simulated foot IMU: physics (gravity, rest, kinematics), datasheet noise, determinism."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcc.simulator.foot_imu import GRAVITY_MPS2, ImuSpec, simulate_foot_imu
from tests.support.walks import sim_walk, still_walk


@pytest.fixture(scope="module")
def walk():
    return sim_walk(30.0)


def test_shapes_rate_and_clock(walk):
    _, person, w = walk
    imu = simulate_foot_imu(w, person, rate_hz=100.0, seed=4, clock_offset_s=2.5)
    assert imu.acc_mps2.shape == imu.gyr_dps.shape == (len(imu.t_s), 3)
    assert np.allclose(np.diff(imu.t_s), 0.01)
    assert imu.t_s[0] == pytest.approx(w.t_s[0] + 2.5)
    assert len(imu.t_s) == pytest.approx((w.t_s[-1] - w.t_s[0]) * 100, abs=1)


def test_flat_foot_reads_gravity_in_the_mounting_frame(walk):
    """At rest, specific force = mount^T (0, 0, g): the random mounting shows only through gravity."""
    _, person, w = walk
    imu = simulate_foot_imu(w, person, seed=1)
    flat = imu.flat_stance
    assert 0.15 < flat.mean() < 0.6
    expected = imu.mount_matrix.T @ np.array([0.0, 0.0, GRAVITY_MPS2])
    measured = np.median(imu.acc_mps2[flat], axis=0)
    assert np.linalg.norm(measured - expected) < 0.02 * GRAVITY_MPS2  # scale errors, biases: < 2 %
    assert np.median(np.linalg.norm(imu.gyr_dps[flat], axis=1)) < 1.0
    # and the mounting really is random: two seeds, two orientations
    other = simulate_foot_imu(w, person, seed=2)
    angle = (Rotation.from_matrix(imu.mount_matrix).inv() * Rotation.from_matrix(other.mount_matrix)).magnitude()
    assert np.rad2deg(angle) > 5.0


def test_foot_kinematics_follow_the_walk(walk):
    _, person, w = walk
    imu = simulate_foot_imu(w, person, seed=1)
    foot = imu.true_position_m
    # between the first and the last rest (the foot is then under the body), both walk as far,
    # once the body's path is taken at about a stride's spacing (the walker wanders within a stride)
    rest = np.flatnonzero(imu.flat_stance)
    a, b = rest[0], rest[-1]
    inside = (w.t_s >= imu.t_s[a]) & (w.t_s <= imu.t_s[b])
    body_path = np.sum(np.linalg.norm(np.diff(w.position[inside][::40], axis=0), axis=1))
    foot_path = np.sum(np.linalg.norm(np.diff(foot[a:b + 1:10, :2], axis=0), axis=1))
    assert foot_path == pytest.approx(body_path, rel=0.05)
    assert np.linalg.norm(foot[b, :2] - foot[a, :2]) == pytest.approx(
        np.linalg.norm(w.position[inside][-1] - w.position[inside][0]), abs=0.3)
    # the foot stays within a stride of the body, rests on the floor level and lifts in swing
    body_at_imu = np.column_stack([np.interp(imu.t_s, w.t_s, w.position[:, i]) for i in range(2)])
    assert np.max(np.linalg.norm(foot[:, :2] - body_at_imu, axis=1)) < 1.0
    z_flat = foot[imu.flat_stance, 2]
    assert np.ptp(z_flat) < 1e-6
    assert foot[:, 2].max() - z_flat[0] > 0.05
    # swing: the foot moves at two to five times the body's speed
    speed = np.linalg.norm(imu.true_velocity_mps[:, :2], axis=1)
    assert 2.0 < np.percentile(speed, 99) / np.mean(np.linalg.norm(w.velocity, axis=1)) < 6.0
    # the gyro sees the foot's pitch: hundreds of deg/s, within the ADIS16470's range
    g99 = np.percentile(np.linalg.norm(imu.gyr_dps, axis=1), 99)
    assert 200.0 < g99 < ImuSpec().gyr_range_dps


def test_strapdown_integration_of_an_error_free_sensor_recovers_the_foot_velocity(walk):
    """Accelerations and rates are the derivatives of the foot motion: integrate them back."""
    _, person, w = walk
    spec = ImuSpec(gyr_noise_density_dps_rthz=0, gyr_bias_instability_dph=0, gyr_turn_on_bias_dps=0,
                   acc_noise_density_ug_rthz=0, acc_bias_instability_ug=0, acc_turn_on_bias_mg=0,
                   scale_error_sigma=0, cross_axis_sigma_rad=0)
    imu = simulate_foot_imu(w, person, seed=5, spec=spec, rate_hz=400.0)
    dt = 1.0 / imu.rate_hz
    start = int(np.argmax(imu.flat_stance))
    stop = start + int(8.0 * imu.rate_hz)
    rot = Rotation.from_matrix(imu.mount_matrix)  # sensor -> foot; at flat rest foot frame = yaw only
    heading = Rotation.from_matrix(np.eye(3))
    # initial foot yaw from the true motion direction is unknown to the IMU: compare speeds
    r = heading * rot
    v = np.zeros(3)
    speeds = []
    for i in range(start, stop):
        w_rad = np.deg2rad(imu.gyr_dps[i])
        r_next = r * Rotation.from_rotvec(w_rad * dt)
        a = 0.5 * (r.apply(imu.acc_mps2[i]) + r_next.apply(imu.acc_mps2[i])) - [0, 0, GRAVITY_MPS2]
        v = v + a * dt
        r = r_next
        speeds.append(np.linalg.norm(v))
    true = np.linalg.norm(imu.true_velocity_mps[start + 1:stop + 1], axis=1)
    assert np.max(np.abs(np.asarray(speeds) - true)) < 0.1


def test_noise_matches_the_datasheet():
    """Standing still, the scatter is the noise density over the bandwidth: ADIS16470 figures."""
    spec = ImuSpec()
    imu = simulate_foot_imu(still_walk(20.0), None, seed=7, rate_hz=200.0, spec=spec)
    gyr_std = np.std(imu.gyr_dps - imu.gyr_dps.mean(axis=0), axis=0)
    acc_std = np.std(imu.acc_mps2 - imu.acc_mps2.mean(axis=0), axis=0)
    expected_gyr = spec.gyr_noise_density_dps_rthz * np.sqrt(200.0)
    expected_acc = spec.acc_noise_density_ug_rthz * 9.80665e-6 * np.sqrt(200.0)
    assert np.allclose(gyr_std, expected_gyr, rtol=0.1)
    assert np.allclose(acc_std, expected_acc, rtol=0.1)
    assert np.linalg.norm(imu.acc_mps2.mean(axis=0)) == pytest.approx(GRAVITY_MPS2, rel=0.01)


def test_same_seed_same_samples_and_bad_walks_refused(walk):
    _, person, w = walk
    a = simulate_foot_imu(w, person, seed=9)
    b = simulate_foot_imu(w, person, seed=9)
    assert np.array_equal(a.acc_mps2, b.acc_mps2) and np.array_equal(a.gyr_dps, b.gyr_dps)
    with pytest.raises(ValueError, match="too short"):
        simulate_foot_imu(still_walk(1.0), None)
    with pytest.raises(ValueError, match="rate_hz"):
        simulate_foot_imu(w, person, rate_hz=5.0)
