"""`POST /occupancy/background`: measure the empty room (`GET /occupancy` is with the zones).

The detector learns the empty room by itself the first time the room stays static (and keeps it
up to date while empty), but an installer who can keep the room empty for a few seconds gives it
a better start: `POST /occupancy/background` measures the empty room over the next `seconds`
(answered at once; the measurement is in use when `GET /health` says `background: "known"`).
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, status
from pydantic import BaseModel, ConfigDict, Field

from pcc.gateway.api.deps import BEARER, GatewayDep
from pcc.gateway.api.schemas import ErrorOut
from pcc.gateway.service.health import OccupancyHealth

router = APIRouter(tags=["occupancy"])


class BackgroundRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    seconds: float = Field(5.0, ge=1.0, le=120.0, description="how long the room stays empty from now")


@router.post("/occupancy/background", status_code=status.HTTP_202_ACCEPTED, response_model=OccupancyHealth,
             dependencies=[Depends(BEARER)], responses={401: {"model": ErrorOut}, 503: {"model": ErrorOut}})
async def capture_background(body: BackgroundRequest, gateway: GatewayDep) -> OccupancyHealth:
    """Measure the empty room over the next `seconds` (nobody may be in it meanwhile). Answers at
    once with `background: "capturing"`; `GET /health` `occupancy.background` turns "known" when
    the measurement is in use."""
    gateway.room.capture_background(body.seconds)
    return OccupancyHealth(**gateway.room.occupancy())
