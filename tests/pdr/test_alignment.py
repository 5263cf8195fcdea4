"""Gravity and PCA alignment recover the random mounting of the simulated foot IMU."""

import numpy as np
import pytest

from pcc.errors import UserError
from pcc.models.pdr.alignment import align, gravity_rotation
from pcc.simulator.foot_imu import simulate_foot_imu
from tests.support.walks import sim_walk


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_alignment_levels_the_sensor_and_puts_the_pitch_axis_on_y(seed):
    _, person, w = sim_walk(15.0, seed=seed)
    imu = simulate_foot_imu(w, person, seed=seed)
    a = align(imu.acc_mps2, imu.gyr_dps, imu.rate_hz)
    # sensor -> aligned, composed with foot -> sensor: a rotation about z only (or a half turn about z)
    foot_to_aligned = a.rotation.as_matrix() @ imu.mount_matrix.T
    up = foot_to_aligned @ np.array([0.0, 0.0, 1.0])
    assert np.rad2deg(np.arccos(np.clip(up[2], -1, 1))) < 1.5
    lateral = foot_to_aligned @ np.array([0.0, 1.0, 0.0])  # the foot's pitch axis
    assert abs(lateral[1]) > np.cos(np.deg2rad(10.0))
    assert a.pca_explained > 0.8


def test_gravity_rotation_edge_cases_and_no_rest():
    for up in ([0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0.3, -0.2, 0.9]):
        r = gravity_rotation(np.asarray(up))
        assert np.allclose(r.apply(np.asarray(up) / np.linalg.norm(up)), [0, 0, 1], atol=1e-9)
    n = 2000
    rng = np.random.default_rng(0)
    with pytest.raises(UserError, match="no sample where the foot rests"):
        align(rng.normal(0, 5, (n, 3)) + [0, 0, 9.81], rng.normal(0, 200, (n, 3)), 200.0)
