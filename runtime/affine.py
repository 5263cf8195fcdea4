"""Chart -> metres: least-squares affine and similarity fits (numpy only).

A channel chart is a faithful picture of the room only up to an unknown rotation, reflection,
scale, shear and offset, because the PDR distances it was trained on carry no frame of reference.
A handful of reference points with known positions (K = 20 in the paper) pins that frame down.
Training stores the fitted transform in `model.json`; the gateway refits it from `POST /calibrate`
with this same code, so both agree to the last bit.

The transform is a 2 x 3 matrix ``M`` acting on homogeneous chart coordinates::

    [x, y] = M @ [u, v, 1]

* ``affine``: six free parameters, needs >= 3 non-collinear points. Absorbs any shear the
  network introduced, which is why it is the default.
* ``similarity``: rotation (or reflection), one isotropic scale and an offset, four parameters,
  needs >= 2 distinct points. Use it when the reference points are few or nearly collinear; a
  reflection is allowed because a chart's handedness is arbitrary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

TransformKind = Literal["affine", "similarity"]
TRANSFORM_KINDS: tuple[str, ...] = ("affine", "similarity")

# Relative size of the smallest singular value of the centred chart points below which they count
# as collinear (affine) or coincident (similarity): the fit would amplify noise without bound.
_DEGENERATE_RTOL = 1e-6


class CalibrationError(ValueError):
    """The reference points cannot determine the transform: too few, degenerate, NaN, bad shape."""


@dataclass(frozen=True)
class TransformFit:
    """A fitted chart -> metres transform and how well it reproduces its own reference points."""

    kind: TransformKind
    matrix: np.ndarray  # (2, 3) float64, [x, y] = matrix @ [u, v, 1]
    rmse_m: float  # root mean square of `residuals_m`
    residuals_m: np.ndarray  # (n,) Euclidean error of each reference point after the fit, metres
    n_points: int

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "matrix": self.matrix.tolist(),
            "rmse_m": float(self.rmse_m),
            "n_points": int(self.n_points),
        }


def _validate(chart: np.ndarray, xy: np.ndarray, minimum: int, kind: str) -> tuple[np.ndarray, np.ndarray]:
    chart = np.asarray(chart, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64)
    if chart.ndim != 2 or chart.shape[1] != 2:
        raise CalibrationError(f"chart points must have shape (n, 2), got {chart.shape}")
    if xy.shape != chart.shape:
        raise CalibrationError(f"positions must match the chart points' shape {chart.shape}, got {xy.shape}")
    if not (np.isfinite(chart).all() and np.isfinite(xy).all()):
        bad = np.flatnonzero(~(np.isfinite(chart).all(axis=1) & np.isfinite(xy).all(axis=1)))
        raise CalibrationError(f"reference points contain NaN or infinite values (point indices {bad.tolist()[:10]})")
    if len(chart) < minimum:
        raise CalibrationError(f"a {kind} fit needs at least {minimum} reference points, got {len(chart)}")
    return chart, xy


def _spread(points: np.ndarray) -> np.ndarray:
    """Singular values of the centred points: how far they span each direction."""
    return np.linalg.svd(points - points.mean(axis=0), compute_uv=False)


def _finish(kind: TransformKind, matrix: np.ndarray, chart: np.ndarray, xy: np.ndarray) -> TransformFit:
    residuals = np.linalg.norm(apply(matrix, chart) - xy, axis=1)
    return TransformFit(
        kind=kind,
        matrix=matrix,
        rmse_m=float(np.sqrt(np.mean(residuals**2))),
        residuals_m=residuals,
        n_points=len(chart),
    )


def fit_affine(chart: np.ndarray, xy: np.ndarray) -> TransformFit:
    """Least-squares affine map from chart points (n, 2) to positions in metres (n, 2)."""
    chart, xy = _validate(chart, xy, 3, "affine")
    s = _spread(chart)
    if s[0] == 0 or s[1] <= _DEGENERATE_RTOL * s[0]:
        raise CalibrationError("the chart points are collinear (or all equal): an affine fit needs 3 points not on one line")
    design = np.column_stack([chart, np.ones(len(chart))])
    solution, *_ = np.linalg.lstsq(design, xy, rcond=None)  # (3, 2)
    return _finish("affine", solution.T.copy(), chart, xy)


def fit_similarity(chart: np.ndarray, xy: np.ndarray) -> TransformFit:
    """Least-squares similarity (rotation or reflection, isotropic scale, offset), Umeyama's method."""
    chart, xy = _validate(chart, xy, 2, "similarity")
    s = _spread(chart)
    if s[0] == 0:
        raise CalibrationError("the chart points all coincide: a similarity fit needs 2 distinct points")
    mu_c, mu_x = chart.mean(axis=0), xy.mean(axis=0)
    c0, x0 = chart - mu_c, xy - mu_x
    u, sing, vt = np.linalg.svd(x0.T @ c0)  # cross-covariance, positions x chart
    rotation = u @ vt  # proper or improper: a chart's handedness is arbitrary
    scale = sing.sum() / np.sum(c0**2)
    linear = scale * rotation
    matrix = np.column_stack([linear, mu_x - linear @ mu_c])
    return _finish("similarity", matrix, chart, xy)


def fit_transform(chart: np.ndarray, xy: np.ndarray, kind: str = "affine") -> TransformFit:
    """Fit the transform named by `kind` ("affine" or "similarity")."""
    if kind == "affine":
        return fit_affine(chart, xy)
    if kind == "similarity":
        return fit_similarity(chart, xy)
    raise CalibrationError(f"unknown transform kind {kind!r}; expected one of {', '.join(TRANSFORM_KINDS)}")


def apply(matrix: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """Map chart coordinates (..., 2) to metres with a 2 x 3 transform matrix."""
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape != (2, 3):
        raise CalibrationError(f"transform matrix must be 2 x 3, got {matrix.shape}")
    chart = np.asarray(chart, dtype=np.float64)
    return chart @ matrix[:, :2].T + matrix[:, 2]
