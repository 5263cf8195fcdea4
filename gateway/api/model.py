"""`GET /model` and `POST /model`: the model in use, the registry, hot swap."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from pcc.gateway.api.deps import BEARER, ModelsDep
from pcc.gateway.api.schemas import ErrorOut, ModelOut, ModelSwapRequest
from pcc.gateway.service.pipeline.model_manager import ModelManager

router = APIRouter(tags=["model"])


async def _model_out(models: ModelManager) -> ModelOut:
    registry = await models.registry()
    assert models.current is not None
    return ModelOut(active=models.current.describe(), registry=registry)


@router.get("/model", response_model=ModelOut, responses={503: {"model": ErrorOut}})
async def get_model(models: ModelsDep) -> ModelOut:
    return await _model_out(models)


@router.post("/model", response_model=ModelOut, dependencies=[Depends(BEARER)],
             responses={401: {"model": ErrorOut}, 422: {"model": ErrorOut, "description": "model refused; the old one keeps serving"},
                        503: {"model": ErrorOut, "description": "database unavailable; the old one keeps serving"}})
async def swap_model(body: ModelSwapRequest, models: ModelsDep) -> ModelOut:
    """Load another model directory, check it against the mesh, warm it up, serve it from the next
    superframe. A model that fails any check is refused and the current one keeps serving."""
    await models.swap(body.path)
    return await _model_out(models)
