"""Dependencies shared by the routers: the service's parts, each by itself, and the bearer scheme.

A router asks for the part it works with (`CalibratorDep`, `ModelsDep`, ...) rather than reaching
into the gateway; every one of them answers 503 while the gateway is starting or stopping. The
tokens themselves are checked for every request by `pcc.gateway.api.access.AccessMiddleware` (reads
and changes alike); `BEARER` only tells `/docs` which endpoints take a token.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPBearer

from pcc.gateway.service.gateway import Gateway
from pcc.gateway.service.pipeline.calibrator import Calibrator
from pcc.gateway.service.pipeline.model_manager import ModelManager
from pcc.gateway.service.zones.service import ZoneService

BEARER = HTTPBearer(auto_error=False, description="PCC_API_TOKEN (changes) or PCC_READ_TOKEN (reads); see docs/api.md")


def get_gateway(request: Request) -> Gateway:
    gateway = getattr(request.app.state, "gateway", None)
    if gateway is None or not gateway.running:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, "the gateway is starting or stopping")
    return gateway


GatewayDep = Annotated[Gateway, Depends(get_gateway)]


def get_calibrator(gateway: GatewayDep) -> Calibrator:
    assert gateway.calibrator is not None
    return gateway.calibrator


def get_models(gateway: GatewayDep) -> ModelManager:
    assert gateway.models is not None
    return gateway.models


def get_zones(gateway: GatewayDep) -> ZoneService:
    assert gateway.zones is not None
    return gateway.zones


CalibratorDep = Annotated[Calibrator, Depends(get_calibrator)]
ModelsDep = Annotated[ModelManager, Depends(get_models)]
ZonesDep = Annotated[ZoneService, Depends(get_zones)]

