"""The chart -> metres fits recover known transforms and refuse what cannot determine one."""

import numpy as np
import pytest

from pcc.runtime.affine import CalibrationError, apply, fit_affine, fit_similarity, fit_transform


def _random_points(n, seed=0):
    return np.random.default_rng(seed).uniform(-3, 3, size=(n, 2))


def test_affine_recovers_a_known_shear_exactly():
    matrix = np.array([[1.5, 0.3, 2.0], [-0.2, 0.8, -1.0]])
    chart = _random_points(20)
    fit = fit_affine(chart, apply(matrix, chart))
    np.testing.assert_allclose(fit.matrix, matrix, atol=1e-10)
    assert fit.rmse_m < 1e-10 and fit.n_points == 20 and fit.residuals_m.shape == (20,)


def test_similarity_recovers_rotation_scale_and_reflection():
    angle = 0.7
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    reflect = np.diag([1.0, -1.0])
    linear = 2.5 * rot @ reflect
    matrix = np.column_stack([linear, [0.5, -4.0]])
    chart = _random_points(5, seed=1)
    fit = fit_similarity(chart, apply(matrix, chart))
    np.testing.assert_allclose(fit.matrix, matrix, atol=1e-10)


def test_similarity_with_two_points_and_noisy_affine_rmse():
    fit = fit_similarity([[0, 0], [1, 0]], [[1, 1], [1, 3]])
    np.testing.assert_allclose(apply(fit.matrix, [[0.5, 0]]), [[1, 2]], atol=1e-12)
    rng = np.random.default_rng(2)
    chart = _random_points(200, seed=3)
    xy = chart + rng.normal(0, 0.1, chart.shape)
    fit = fit_transform(chart, xy, "affine")
    assert 0.1 < fit.rmse_m < 0.17  # sqrt(2) * 0.1 minus the fitted degrees of freedom


@pytest.mark.parametrize(
    ("chart", "xy", "kind", "message"),
    [
        ([[0, 0], [1, 1]], [[0, 0], [1, 1]], "affine", "at least 3"),
        ([[0, 0], [1, 1], [2, 2]], [[0, 0], [1, 1], [2, 3]], "affine", "collinear"),
        ([[1, 1], [1, 1]], [[0, 0], [1, 1]], "similarity", "coincide"),
        ([[0, 0]], [[0, 0]], "similarity", "at least 2"),
        ([[0, 0], [1, np.nan], [0, 1]], [[0, 0], [1, 1], [0, 1]], "affine", "NaN"),
        ([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 1]], "affine", "match"),
        ([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 1], [0, 1]], "projective", "unknown transform kind"),
    ],
)
def test_bad_reference_points_raise_a_clear_calibration_error(chart, xy, kind, message):
    with pytest.raises(CalibrationError, match=message):
        fit_transform(np.array(chart, float), np.array(xy, float), kind)
    assert issubclass(CalibrationError, ValueError)
