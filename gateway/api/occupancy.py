"""`POST /occupancy/background`: measure the empty room (`GET /occupancy` is with the zones).

The detector learns the empty room by itself the first time the room stays static (and keeps it
up to date while empty), but an installer who can keep the room empty for a few seconds gives it
a better start: `POST /occupancy/background` measures the empty room over the next `seconds`.
By default it answers at once (202, `background: "capturing"`); `GET /health` `occupancy.capture`
says how it ended. With `"wait": true` it answers when the capture is over: 200 when the room
was taken as the empty room, 409 naming what moved when the frames were not those of an empty,
still room (the old background stays, nothing is written). A second capture while one runs: 409.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Response, status
from pydantic import BaseModel, ConfigDict, Field

from pcc.gateway.api.deps import BEARER, GatewayDep
from pcc.gateway.api.schemas import ErrorOut
from pcc.gateway.service.errors import Conflict
from pcc.gateway.service.health import OccupancyHealth

router = APIRouter(tags=["occupancy"])

#: beyond the capture's own seconds: superframes arrive late or not at all (a mesh that stalled)
WAIT_MARGIN_S = 10.0


class BackgroundRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    seconds: float = Field(10.0, ge=1.0, le=120.0, description="how long the room stays empty from now")
    wait: bool = Field(False, description="answer when the capture is over (200, or 409 when refused) instead of at once")


@router.post("/occupancy/background", status_code=status.HTTP_202_ACCEPTED, response_model=OccupancyHealth,
             dependencies=[Depends(BEARER)],
             responses={200: {"model": OccupancyHealth, "description": "wait: the capture is the empty room now"},
                        401: {"model": ErrorOut},
                        409: {"model": ErrorOut, "description": "a capture is running, or (wait) this one was refused: "
                                                                "the room was not empty and still; nothing was changed"},
                        503: {"model": ErrorOut}})
async def capture_background(body: BackgroundRequest, gateway: GatewayDep, response: Response) -> OccupancyHealth:
    """Measure the empty room over the next `seconds` (nobody may be in it meanwhile)."""
    if not gateway.settings.presence_detection:
        raise Conflict("presence detection is off (presence_detection = false): no empty room to measure")
    done = gateway.room.capture_background(body.seconds)
    if not body.wait:
        return OccupancyHealth(**gateway.room.occupancy())
    finished = await asyncio.to_thread(done.wait, body.seconds + WAIT_MARGIN_S)
    capture = gateway.room.capture
    if not finished or capture is None:
        raise Conflict(f"the capture did not end within {body.seconds + WAIT_MARGIN_S:g} s: are superframes arriving?")
    if capture.state == "refused":
        raise Conflict(f"empty-room capture refused, the old background stays: {capture.reason}")
    response.status_code = status.HTTP_200_OK
    return OccupancyHealth(**gateway.room.occupancy())
