"""What makes a calibration absurd, checked before anything is stored or applied (pure numpy).

`pcc.runtime.affine` fits whatever it is given whenever the chart points span two directions;
these checks refuse what would fit and still be nonsense, each with the point or the figure
that shows why (the 422's text):

* values: non-finite, chart coordinates beyond `CHART_ABS_MAX` (a network's output is of the
  order of metres; 1e308 overflows the fit), room points far outside the room;
* room points: two at the same place (`DUPLICATE_M`), all on one line (`COLLINEAR_M`, for an
  affine fit, which then maps the plane onto that line);
* chart spread at float noise: points that differ by less than `MIN_CHART_SPREAD` chart units,
  or by less than `RELATIVE_SPREAD` of their own size (a person who never moved);
* the fit: the condition number of its linear part (the ratio of its largest to its smallest
  scale) above `max_condition`: near-singular, one direction of the chart all but lost;
* the scale for the room: the chart positions the gateway has seen (their 2nd to 98th
  percentile box), mapped through the new transform, must not span more than
  `ROOM_SCALE_FACTOR` times the room's diagonal.
"""

from __future__ import annotations

import numpy as np

from pcc.runtime.affine import CalibrationError, TransformFit

CHART_ABS_MAX = 1e6
MIN_CHART_SPREAD = 1e-6  # chart units: the networks' float32 charts are of the order of metres
RELATIVE_SPREAD = 1e-6
DUPLICATE_M = 0.01
COLLINEAR_M = 0.05  # RMS distance of the room points from their best line
ROOM_MARGIN = 0.5  # room points may lie this fraction of the room's diagonal outside its box
ROOM_SCALE_FACTOR = 10.0
Box = tuple[float, float, float, float]  # min x, min y, max x, max y in metres


def _diagonal(box: Box) -> float:
    return float(np.hypot(box[2] - box[0], box[3] - box[1]))


def check_points(chart: np.ndarray, xy: np.ndarray, kind: str, room: Box | None) -> None:
    """Refuse reference points that no sane transform can come from (CalibrationError)."""
    for i, (uv, p) in enumerate(zip(chart, xy, strict=True)):
        if not (np.isfinite(uv).all() and np.isfinite(p).all()):
            raise CalibrationError(f"point {i}: NaN or infinite values")
        if np.abs(uv).max() > CHART_ABS_MAX:
            raise CalibrationError(f"point {i}: chart coordinates {uv.tolist()} are beyond +-{CHART_ABS_MAX:g}: "
                                   "no model draws a chart that large")
    if room is not None:
        margin = ROOM_MARGIN * _diagonal(room)
        for i, (x, y) in enumerate(xy):
            if not (room[0] - margin <= x <= room[2] + margin and room[1] - margin <= y <= room[3] + margin):
                raise CalibrationError(
                    f"point {i}: ({x:g}, {y:g}) m lies far outside the room (x {room[0]:g} to {room[2]:g}, "
                    f"y {room[1]:g} to {room[3]:g} m): a typing or unit mistake?")
    _check_room_points(xy, kind)
    _check_chart_spread(chart, kind)


def _check_room_points(xy: np.ndarray, kind: str) -> None:
    if len(xy) >= 2:
        gaps = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
        gaps[np.tril_indices(len(xy))] = np.inf
        i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
        if gaps[i, j] < DUPLICATE_M:
            raise CalibrationError(f"points {i} and {j} are at the same room position ({xy[i, 0]:g}, {xy[i, 1]:g}) m: "
                                   "each reference point needs a place of its own")
    if kind == "affine" and len(xy) >= 3:
        spread = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
        off_line_m = float(spread[1] / np.sqrt(len(xy)))
        if off_line_m < COLLINEAR_M:
            raise CalibrationError(f"the room points are collinear (on average {off_line_m * 100:.2g} cm off one line): "
                                   "an affine fit needs 3 room points not on one line")


def _check_chart_spread(chart: np.ndarray, kind: str) -> None:
    """Refuse chart points whose spread is float noise, absolutely or next to their own size.

    `pcc.runtime.affine` judges degeneracy relative to the points' own spread, so three points that
    differ only by float rounding (a person who never moved) would pass and give a wild fit.
    """
    if len(chart) < 2:
        return  # the fit reports too few points itself
    spread = np.linalg.svd(chart - chart.mean(axis=0), compute_uv=False)
    size = max(float(np.abs(chart).max()), float(spread[0]))
    needed = float(spread[1] if kind == "affine" and len(chart) >= 3 else spread[0])
    if needed <= MIN_CHART_SPREAD or needed <= RELATIVE_SPREAD * size:
        what = "an affine fit needs 3 points not on one line" if kind == "affine" else "a similarity fit needs 2 distinct points"
        raise CalibrationError(f"the chart points are collinear or coincide (spread {needed:.3g} against coordinates "
                               f"of size {size:.3g}): {what}")


def condition_number(matrix: np.ndarray) -> float:
    """Largest over smallest scale of the transform's linear part (inf when singular)."""
    s = np.linalg.svd(np.asarray(matrix, dtype=np.float64)[:, :2], compute_uv=False)
    return float(s[0] / s[1]) if s[1] > 0 else float("inf")


def check_fit(fit: TransformFit, *, max_condition: float, room: Box | None,
              seen_chart: np.ndarray | None = None) -> None:
    """Refuse a fitted transform that is near-singular or maps the seen chart beyond the room."""
    if not (np.isfinite(fit.matrix).all() and np.isfinite(fit.rmse_m)):
        raise CalibrationError("the fit produced a non-finite transform; the reference points are degenerate")
    cond = condition_number(fit.matrix)
    if not cond <= max_condition:
        raise CalibrationError(f"the fit is near-singular: condition number {cond:.3g} (at most {max_condition:g}, "
                               "calibration_max_condition): one direction of the chart is all but lost")
    if room is None or seen_chart is None or len(seen_chart) < 2:
        return
    lo, hi = np.percentile(seen_chart, [2, 98], axis=0)
    corners = np.array([[lo[0], lo[1], 1.0], [hi[0], lo[1], 1.0], [lo[0], hi[1], 1.0], [hi[0], hi[1], 1.0]])
    mapped = corners @ fit.matrix.T
    span_m = float(np.linalg.norm(mapped.max(axis=0) - mapped.min(axis=0)))
    room_m = _diagonal(room)
    if span_m > ROOM_SCALE_FACTOR * room_m:
        raise CalibrationError(f"implausible scale for the room: the chart positions seen so far would span "
                               f"{span_m:.3g} m, the room is {room_m:.3g} m across (at most {ROOM_SCALE_FACTOR:g} times)")
