"""`POST /calibrate`, `GET /calibration` and `POST /calibration/{id}/activate`."""

from __future__ import annotations

from fastapi import APIRouter, Depends, status

from pcc.gateway.api.deps import BEARER, CalibratorDep
from pcc.gateway.api.schemas import (
    CalibrateRequest,
    CalibrateResponse,
    CalibrationOut,
    CalibrationRecord,
    ChartPoint,
    ErrorOut,
)
from pcc.gateway.service.pipeline.calibrator import CalibrationPoint

router = APIRouter(tags=["calibration"])


@router.post(
    "/calibrate",
    status_code=status.HTTP_201_CREATED,
    response_model=CalibrateResponse,
    dependencies=[Depends(BEARER)],
    responses={401: {"model": ErrorOut}, 413: {"model": ErrorOut},
               422: {"model": ErrorOut, "description": "too few or degenerate points, NaN, unknown intervals; the active transform stays"},
               503: {"model": ErrorOut, "description": "database unavailable: nothing stored, nothing applied"}},
)
async def calibrate(body: CalibrateRequest, calibrator: CalibratorDep) -> CalibrateResponse:
    """Fit chart -> metres from reference points and use it from the next superframe on.

    `affine` needs 3 non-collinear points, `similarity` 2 distinct ones. Points either carry the
    chart coordinates or a time interval in which the gateway averages its own chart positions.
    """
    points = [
        CalibrationPoint(x=p.x, y=p.y, chart=(p.chart[0], p.chart[1]))
        if isinstance(p, ChartPoint)
        else CalibrationPoint(x=p.x, y=p.y, t_start=p.t_start, t_end=p.t_end)
        for p in body.points
    ]
    record = await calibrator.calibrate(points, body.kind)
    return CalibrateResponse(id=record.id, kind=record.kind, matrix=record.matrix, rmse_m=record.rmse_m,
                             n_points=record.n_points, residuals_m=record.residuals_m)


@router.get("/calibration", response_model=CalibrationOut, responses={503: {"model": ErrorOut}})
async def get_calibration(calibrator: CalibratorDep) -> CalibrationOut:
    """The transform in use (from a calibration or from the model's training) and the history."""
    history = await calibrator.history()
    transform = calibrator.estimator.transform
    return CalibrationOut(
        active=transform.to_dict() if transform else None,
        history=[CalibrationRecord(**vars(c)) for c in history],
    )


@router.post("/calibration/{calibration_id}/activate", response_model=CalibrationRecord,
             dependencies=[Depends(BEARER)],
             responses={401: {"model": ErrorOut}, 404: {"model": ErrorOut},
                        422: {"model": ErrorOut, "description": "fitted for another model; nothing changed"},
                        503: {"model": ErrorOut, "description": "database unavailable; nothing changed"}})
async def activate_calibration(calibration_id: int, calibrator: CalibratorDep) -> CalibrationRecord:
    """Restore an earlier calibration of the model in use (from `GET /calibration`'s history)."""
    return CalibrationRecord(**vars(await calibrator.activate(calibration_id)))
