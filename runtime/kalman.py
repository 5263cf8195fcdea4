"""A constant-velocity Kalman filter in metres: the gateway's position smoothing, and the one the
smoothing experiment measures (`pcc.models.experiments.smoothing`).

Two knobs with physical meaning: `accel_sigma_mps2`, how hard a walker accelerates (about 1 m/s^2
for walking with turns), and `measurement_sigma_m`, the chart's error after calibration (about the
MAE, 0.2-0.3 m).
"""

from __future__ import annotations

import numpy as np


class ConstantVelocityKalman:
    """2-D constant-velocity Kalman filter; `update(t, z)` returns the filtered position.

    The textbook four-state filter (x, y, vx, vy) with white-acceleration noise per axis and a
    diagonal measurement noise never couples the axes: its covariance stays block-diagonal. So it
    runs as two independent (position, velocity) filters in scalar arithmetic, the same numbers
    (tests/gateway/service/test_positions.py compares them with the matrix form) at a small fraction
    of the cost of 4 x 4 numpy products once a frame.
    """

    def __init__(self, *, accel_sigma_mps2: float = 1.0, measurement_sigma_m: float = 0.25,
                 reset_after_s: float = 2.0) -> None:
        self.q = float(accel_sigma_mps2) ** 2
        self.r = float(measurement_sigma_m) ** 2
        self.reset_after_s = float(reset_after_s)
        self.reset()

    def reset(self) -> None:
        # per axis: [position, velocity, P_pp, P_pv, P_vv]; None until the first measurement
        self._axes: list[list[float]] | None = None
        self.t: float | None = None

    def update(self, t: float, z) -> np.ndarray:
        zx, zy = float(z[0]), float(z[1])
        if self._axes is None or self.t is None or not (0 < t - self.t <= self.reset_after_s):
            self._axes = [[zx, 0.0, self.r, 0.0, 1.0], [zy, 0.0, self.r, 0.0, 1.0]]
            self.t = t
            return np.array([zx, zy])
        dt = t - self.t
        self.t = t
        q, r = self.q, self.r
        q11, q12, q22 = q * dt**4 / 4, q * dt**3 / 2, q * dt**2
        out = []
        for axis, zi in zip(self._axes, (zx, zy), strict=True):
            p, v, a, b, c = axis
            # predict: x = F x, P = F P F^T + Q
            p += dt * v
            a, b, c = a + 2 * dt * b + dt * dt * c + q11, b + dt * c + q12, c + q22
            # update with the position measurement
            s = a + r
            k0, k1 = a / s, b / s
            innovation = zi - p
            axis[:] = [p + k0 * innovation, v + k1 * innovation, a - k0 * a, b - k0 * b, c - k1 * b]
            out.append(axis[0])
        return np.array(out)
