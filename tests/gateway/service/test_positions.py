"""Chart -> metres, the Kalman filter and the quality figure (pure numpy)."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.gateway.service.pipeline.positions import (
    ChartHistory,
    ConstantVelocityKalman,
    PositionEstimator,
    Transform,
)


def _update(est, seq, t, uv, n_fresh=14, degraded=False):
    return est.update(seq=seq, t=t, chart=np.asarray(uv, float), n_fresh=n_fresh, n_links=14, degraded=degraded,
                      t_report_mono=0.0, t_done_mono=0.001)


def test_kalman_reduces_noise_on_a_straight_walk():
    rng = np.random.default_rng(0)
    t = np.arange(400) / 40.0
    truth = np.column_stack([1.0 * t, 0.5 * t])  # 1.1 m/s
    meas = truth + rng.normal(0, 0.25, truth.shape)
    kf = ConstantVelocityKalman(accel_sigma_mps2=1.0, measurement_sigma_m=0.25)
    est = np.array([kf.update(ti, zi) for ti, zi in zip(t, meas, strict=True)])
    raw_err = np.linalg.norm(meas[40:] - truth[40:], axis=1).mean()
    kf_err = np.linalg.norm(est[40:] - truth[40:], axis=1).mean()
    assert kf_err < 0.5 * raw_err


def _matrix_kalman(t, meas, q, r, reset_after_s=2.0):
    """The textbook four-state filter in matrix form: the reference for the per-axis one."""
    x = P = t_prev = None
    out = []
    for ti, z in zip(t, meas, strict=True):
        if x is None or not (0 < ti - t_prev <= reset_after_s):
            x, P, t_prev = np.array([z[0], z[1], 0.0, 0.0]), np.diag([r, r, 1.0, 1.0]), ti
            out.append(z.copy())
            continue
        dt, t_prev = ti - t_prev, ti
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q11, q12, q22 = dt**4 / 4, dt**3 / 2, dt**2
        Q = q * np.array([[q11, 0, q12, 0], [0, q11, 0, q12], [q12, 0, q22, 0], [0, q12, 0, q22]])
        x, P = F @ x, F @ P @ F.T + Q
        K = P[:, :2] @ np.linalg.inv(P[:2, :2] + r * np.eye(2))
        x, P = x + K @ (z - x[:2]), P - K @ P[:2, :]
        out.append(x[:2].copy())
    return np.array(out)


def test_per_axis_kalman_equals_the_matrix_form():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.01, 0.05, 300))
    t[150:] += 3.0  # a gap longer than reset_after_s restarts both
    meas = np.cumsum(rng.normal(0, 0.05, (300, 2)), axis=0) + rng.normal(0, 0.2, (300, 2))
    kf = ConstantVelocityKalman(accel_sigma_mps2=0.8, measurement_sigma_m=0.3)
    got = np.array([kf.update(ti, zi) for ti, zi in zip(t, meas, strict=True)])
    np.testing.assert_allclose(got, _matrix_kalman(t, meas, 0.8**2, 0.3**2), rtol=1e-9, atol=1e-12)


def test_estimator_transform_quality_and_reset():
    est = PositionEstimator(smoothing=False)
    p = _update(est, 1, 0.0, (1.0, 2.0))
    assert not p.calibrated and p.x is None and p.quality == 1.0
    est.set_transform(Transform(np.array([[2.0, 0, 1], [0, 2.0, -1]]), "affine", "calibration", 1, 0.0))
    p = _update(est, 2, 0.025, (1.0, 2.0), n_fresh=7)
    assert p.calibrated and (p.x, p.y) == (3.0, 3.0) and p.quality == 0.5
    p = _update(est, 3, 0.05, (1.0, 2.0), degraded=True)
    assert p.quality == 0.5
    for i in range(4, 20):  # standing still for 0.4 s
        p = _update(est, i, i * 0.025, (1.0, 2.0))
    assert p.quality == 1.0
    p = _update(est, 20, 0.5, (3.0, 2.0))  # 4 m in under half a second: not a walker
    assert p.quality < 0.1
    rng = np.random.default_rng(1)  # a walker at 1 m/s seen through 0.3 m of chart noise: plausible
    est2 = PositionEstimator()
    est2.set_transform(Transform(np.array([[1.0, 0, 0], [0, 1.0, 0]]), "affine", "calibration", 1, 0.0))
    qs = [_update(est2, i, i / 40, (i / 40 + rng.normal(0, 0.3), rng.normal(0, 0.3))).quality for i in range(200)]
    assert np.median(qs) == 1.0
    assert est.history.mean_between(0.0, 0.03)[1] == 2


def test_chart_history_wraps():
    h = ChartHistory(capacity=10)
    for i in range(25):
        h.append(float(i), float(i), -float(i))
    mean, n = h.mean_between(20, 30)
    assert n == 5 and mean.tolist() == [22.0, -22.0]
    assert h.mean_between(0, 10)[1] == 0 and h.span() == (15.0, 24.0)


def test_the_position_served_is_the_mean_of_the_last_consecutive_superframes():
    est = PositionEstimator(average_frames=3)
    est.set_transform(Transform(np.array([[1.0, 0, 0], [0, 1.0, 0]]), "affine", "calibration", 1, 0.0))
    served = [_update(est, seq, seq / 40, (float(seq), -float(seq))) for seq in range(1, 6)]
    assert [p.x for p in served] == [1.0, 1.5, 2.0, 3.0, 4.0] and served[-1].y == -4.0
    assert (served[-1].u, served[-1].v) == (4.0, -4.0)  # the chart served is the same mean: x, y its transform
    kept, n = est.history.mean_between(5 / 40, 5 / 40)  # calibration intervals: the network's own output
    assert n == 1 and kept.tolist() == [5.0, -5.0]
    # a lost superframe (seq 6) starts the mean afresh; so does an absence
    assert _update(est, 7, 7 / 40, (7.0, 0.0)).x == 7.0
    assert _update(est, 8, 8 / 40, (8.0, 0.0)).x == 7.5
    est.absent(seq=9, t=9 / 40, n_fresh=14, degraded=False, t_report_mono=0.0, t_done_mono=0.0, t_emit_mono=0.0,
               presence_score=0.1)
    assert _update(est, 10, 10 / 40, (10.0, 0.0)).x == 10.0
    # a non-finite chart is served as it is and kept out of the mean
    assert not np.isfinite(_update(est, 11, 11 / 40, (np.nan, 0.0)).x)
    assert _update(est, 12, 12 / 40, (12.0, 0.0)).x == 12.0
    # the Kalman filter, when on, replaces the mean
    kf = PositionEstimator(average_frames=3, smoothing=True)
    kf.set_transform(Transform(np.array([[1.0, 0, 0], [0, 1.0, 0]]), "affine", "calibration", 1, 0.0))
    assert _update(kf, 1, 0.0, (1.0, 0.0)).x == pytest.approx(1.0) and _update(kf, 2, 0.025, (2.0, 0.0)).x != 1.5
    with pytest.raises(ValueError, match="at least 1"):
        PositionEstimator(average_frames=0)
