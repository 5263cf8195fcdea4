"""Sensor-to-foot alignment: roll and pitch from gravity, yaw by PCA of the gyroscope.

The IMU sits on the foot in an unknown orientation. gaitmap's filter needs a good initial
orientation (its doc: "critical that this value is close to the actual orientation"), and the
velocity it returns is expressed in the frame that orientation defines. So, before filtering:

* gravity: while the foot is flat and still, the accelerometer reads +g along "up"; the median
  of those readings gives the rotation that brings the sensor's z axis up (roll and pitch);
* yaw: a walking foot turns mostly about its medio-lateral axis, so in the levelled frame the
  principal component of the gyroscope's horizontal part is that axis; rotating it onto y puts
  x along the foot (forward or backward: PCA has no sign, a 180 degree turn that the output
  frame's heading absorbs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d
from scipy.spatial.transform import Rotation

from pcc.errors import UserError
from pcc.models.pdr.constants import GRAVITY_MPS2, STATIC_ACC_DEV_MAX_MPS2, STATIC_GYR_MAX_DPS


@dataclass(frozen=True)
class Alignment:
    """The rotation from the sensor frame to the levelled, foot-aligned frame, and how it was found."""

    rotation: Rotation  # sensor -> aligned
    gravity_sensor: np.ndarray  # (3,) unit vector, "up" in the sensor frame
    static_samples: int
    yaw_deg: float
    pca_explained: float  # share of horizontal gyro variance along the medio-lateral axis

    def apply(self, vectors: np.ndarray) -> np.ndarray:
        return self.rotation.apply(vectors)


def static_mask(acc_mps2: np.ndarray, gyr_dps: np.ndarray, rate_hz: float, *, window_s: float = 0.05) -> np.ndarray:
    """Samples where the foot rests: low rotation and |acc| ~ g throughout a short window."""
    still = (np.linalg.norm(gyr_dps, axis=1) < STATIC_GYR_MAX_DPS) & (
        np.abs(np.linalg.norm(acc_mps2, axis=1) - GRAVITY_MPS2) < STATIC_ACC_DEV_MAX_MPS2
    )
    width = max(1, int(round(window_s * rate_hz)))
    return minimum_filter1d(still.astype(np.uint8), size=width, mode="nearest").astype(bool)


def gravity_rotation(up_sensor: np.ndarray) -> Rotation:
    """The shortest rotation taking the measured 'up' onto +z."""
    up = up_sensor / np.linalg.norm(up_sensor)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up, z)
    s = np.linalg.norm(axis)
    c = float(np.dot(up, z))
    if s < 1e-12:
        return Rotation.identity() if c > 0 else Rotation.from_rotvec([np.pi, 0.0, 0.0])
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c))


def pca_yaw(gyr_levelled_dps: np.ndarray) -> tuple[float, float]:
    """Yaw (rad) that turns the main horizontal rotation axis onto y, and its explained share."""
    h = gyr_levelled_dps[:, :2]
    h = h - h.mean(axis=0)
    eigval, eigvec = np.linalg.eigh(h.T @ h)
    main = eigvec[:, np.argmax(eigval)]
    if main[1] < 0:  # PCA has no sign; pick one deterministically
        main = -main
    explained = float(eigval.max() / max(eigval.sum(), 1e-12))
    # rotate about z by yaw so that `main` lands on +y
    yaw = np.pi / 2 - np.arctan2(main[1], main[0])
    return float(yaw), explained


def align(acc_mps2: np.ndarray, gyr_dps: np.ndarray, rate_hz: float) -> Alignment:
    """Find the sensor-to-foot rotation from a walk (UserError if the foot never rests)."""
    mask = static_mask(acc_mps2, gyr_dps, rate_hz)
    n_static = int(mask.sum())
    if n_static < max(10, int(0.05 * rate_hz)):
        raise UserError(
            "no sample where the foot rests flat (gyro below "
            f"{STATIC_GYR_MAX_DPS:.0f} deg/s and |acc| within {STATIC_ACC_DEV_MAX_MPS2} m/s^2 of g): "
            "is the IMU on the foot?"
        )
    up = np.median(acc_mps2[mask], axis=0)
    r_grav = gravity_rotation(up)
    moving = ~mask
    gyr_level = r_grav.apply(gyr_dps[moving] if moving.sum() > 10 else gyr_dps)
    yaw, explained = pca_yaw(gyr_level)
    rot = Rotation.from_rotvec([0.0, 0.0, yaw]) * r_grav
    return Alignment(rot, up / np.linalg.norm(up), n_static, float(np.rad2deg(yaw)), explained)
