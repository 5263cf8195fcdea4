"""Chart -> metres: reference points in, a stored transform out, used from the next superframe.

A point carries its chart coordinates or a time interval in which the gateway averages its own
chart positions (`ChartHistory`). Nothing is applied that was not stored: a restart would lose it.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sqlalchemy.exc import SQLAlchemyError

from pcc.gateway.service.errors import InvalidRequest, NotFound, StorageUnavailable
from pcc.gateway.service.pipeline.calibration_checks import Box, check_fit, check_points
from pcc.gateway.service.pipeline.inference import LoadedModel
from pcc.gateway.service.pipeline.positions import PositionEstimator, Transform
from pcc.gateway.service.store import Store
from pcc.gateway.service.store.store import CalibrationData
from pcc.runtime.affine import CalibrationError, TransformFit, fit_transform


@dataclass(frozen=True)
class CalibrationPoint:
    x: float
    y: float
    chart: tuple[float, float] | None = None
    t_start: float | None = None
    t_end: float | None = None


class Calibrator:
    """Fits, stores and applies the transform; picks the right one when a model comes in."""

    def __init__(self, store: Store, estimator: PositionEstimator, model_sha256: Callable[[], str], *,
                 room: Box | None = None, max_condition: float = 100.0) -> None:
        self.store = store
        self.estimator = estimator
        self._model_sha256 = model_sha256
        self.room = room  # the floor's bounding box, metres (RoomPlan): what a transform is judged against
        self.max_condition = float(max_condition)
        self.active: CalibrationData | None = None

    def transform_for(self, model: LoadedModel) -> Transform | None:
        """Worker thread: the stored calibration of `model` (made active), else its training transform."""
        calibration = self.store.activate_calibration_for_model(model.sha256)
        self.active = calibration
        if calibration is not None:
            return Transform(np.asarray(calibration.matrix, dtype=np.float64), calibration.kind, "calibration",
                             calibration.id, calibration.rmse_m)
        if model.info.transform is not None:
            t = model.info.transform
            return Transform(np.asarray(t.matrix, dtype=np.float64), t.kind, "model", None, t.rmse_m)
        return None

    async def history(self) -> list[CalibrationData]:
        try:
            return await asyncio.to_thread(self.store.calibrations)
        except SQLAlchemyError as exc:
            raise StorageUnavailable.because("", exc) from exc

    async def calibrate(self, points: list[CalibrationPoint], kind: str) -> CalibrationData:
        """Fit chart -> metres from reference points; on any error the active transform stays."""
        chart = np.empty((len(points), 2))
        xy = np.empty((len(points), 2))
        stored_points = []
        for i, p in enumerate(points):
            uv, entry = self._chart_of(i, p)
            chart[i] = uv
            xy[i] = (p.x, p.y)
            stored_points.append(entry)
        try:  # off the loop: the scale check reads up to an hour of chart positions (~40 ms)
            fit = await asyncio.to_thread(self._checked_fit, chart, xy, kind)
        except CalibrationError as exc:
            raise InvalidRequest(str(exc)) from exc
        for entry, r in zip(stored_points, fit.residuals_m, strict=True):
            entry["residual_m"] = float(r)
        try:
            record = await asyncio.to_thread(
                self.store.add_calibration, kind=fit.kind, points=stored_points, matrix=fit.matrix.tolist(),
                residuals_m=[float(r) for r in fit.residuals_m], rmse_m=fit.rmse_m, model_hash=self._model_sha256(),
            )
        except SQLAlchemyError as exc:  # not stored, so not used: a restart would lose it
            raise StorageUnavailable.because("the calibration was not stored and not applied", exc) from exc
        self.active = record
        self.estimator.set_transform(Transform(fit.matrix, fit.kind, "calibration", record.id, fit.rmse_m))
        return record

    def _checked_fit(self, chart: np.ndarray, xy: np.ndarray, kind: str) -> TransformFit:
        check_points(chart, xy, kind, self.room)
        fit = fit_transform(chart, xy, kind)
        check_fit(fit, max_condition=self.max_condition, room=self.room, seen_chart=self.estimator.history.points())
        return fit

    async def activate(self, calibration_id: int) -> CalibrationData:
        """Restore an earlier calibration of the model in use: stored as active, applied from the next superframe."""
        if not 0 < calibration_id < 2**63:  # beyond any stored id (and SQLite's integers)
            raise NotFound(f"no calibration with id {calibration_id}")
        try:
            found = await asyncio.to_thread(self.store.calibration, calibration_id)
        except SQLAlchemyError as exc:
            raise StorageUnavailable.because("nothing was changed", exc) from exc
        if found is None:
            raise NotFound(f"no calibration with id {calibration_id}")
        if found.model_hash is not None and found.model_hash != self._model_sha256():
            raise InvalidRequest(f"calibration {calibration_id} was fitted for another model "
                                 f"(sha256 {found.model_hash[:12]}...); it does not fit the model in use")
        try:
            record = await asyncio.to_thread(self.store.activate_calibration, calibration_id)
        except SQLAlchemyError as exc:
            raise StorageUnavailable.because("nothing was changed", exc) from exc
        assert record is not None
        self.active = record
        self.estimator.set_transform(Transform(np.asarray(record.matrix, dtype=np.float64), record.kind, "calibration",
                                               record.id, record.rmse_m))
        return record

    def _chart_of(self, i: int, p: CalibrationPoint) -> tuple[np.ndarray, dict]:
        if p.chart is not None:
            uv = np.asarray(p.chart, dtype=np.float64)
            return uv, {"x": p.x, "y": p.y, "chart": [float(uv[0]), float(uv[1])]}
        assert p.t_start is not None and p.t_end is not None
        if not p.t_end >= p.t_start:
            raise InvalidRequest(f"point {i}: t_end ({p.t_end}) is before t_start ({p.t_start})")
        history = self.estimator.history
        uv, n = history.mean_between(p.t_start, p.t_end)
        if n == 0:
            span = history.span()
            have = f"the gateway holds chart positions from {span[0]:.3f} to {span[1]:.3f}" if span else \
                "the gateway has produced no chart positions yet"
            raise InvalidRequest(f"point {i}: no chart positions between t_start={p.t_start} and "
                                 f"t_end={p.t_end} ({have})")
        return uv, {"x": p.x, "y": p.y, "chart": [float(uv[0]), float(uv[1])], "t_start": p.t_start,
                    "t_end": p.t_end, "n_frames": n}

