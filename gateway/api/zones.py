"""`GET/POST /zones`, `PUT/DELETE /zones/{id}`, `GET /zones/{id}/events`, `GET /occupancy`.

Mutations need the API token; a refused zone (422: self-intersecting, degenerate, outside the room,
NaN, a duplicate name) is refused before anything is stored. The checks and the hysteresis are in
`pcc.gateway.service.zones.geometry`, the zone set of the running gateway in `pcc.gateway.service.zones.service`;
their refusals become status codes in `pcc.gateway.api.errors`.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query, Response, status

from pcc.gateway.api.deps import BEARER, GatewayDep, ZonesDep
from pcc.gateway.api.schemas import ErrorOut, OccupancyOut, ZoneEventOut, ZoneIn, ZoneOut
from pcc.gateway.service.zones.geometry import Zone
from pcc.gateway.service.zones.service import ZoneInput, ZoneService

router = APIRouter(tags=["zones"])

_MUTATION_ERRORS = {401: {"model": ErrorOut}, 404: {"model": ErrorOut}, 413: {"model": ErrorOut},
                    422: {"model": ErrorOut, "description": "the zone is refused; nothing was stored"},
                    503: {"model": ErrorOut, "description": "database unavailable; nothing was stored"}}


def _out(zones: ZoneService, zone: Zone) -> ZoneOut:
    return ZoneOut(**zone.to_dict(), occupied=zones.occupancy().get(zone.id, False))


def _input(body: ZoneIn) -> ZoneInput:
    return ZoneInput(body.name, body.polygon, body.margin_m, body.dwell_s)


@router.get("/zones", response_model=list[ZoneOut])
async def list_zones(zones: ZonesDep) -> list[ZoneOut]:
    return [_out(zones, z) for z in zones.zones()]


@router.post("/zones", status_code=status.HTTP_201_CREATED, response_model=ZoneOut,
             dependencies=[Depends(BEARER)], responses=_MUTATION_ERRORS)
async def create_zone(body: ZoneIn, zones: ZonesDep) -> ZoneOut:
    """A new zone; positions carry it in `zones` and its events start from the next superframe."""
    return _out(zones, await zones.create(_input(body)))


@router.put("/zones/{zone_id}", response_model=ZoneOut, dependencies=[Depends(BEARER)],
            responses=_MUTATION_ERRORS)
async def replace_zone(zone_id: int, body: ZoneIn, zones: ZonesDep) -> ZoneOut:
    """Replace a zone's name, polygon and hysteresis; its occupancy carries over."""
    return _out(zones, await zones.replace(zone_id, _input(body)))


@router.delete("/zones/{zone_id}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[Depends(BEARER)],
               responses=_MUTATION_ERRORS)
async def delete_zone(zone_id: int, zones: ZonesDep) -> Response:
    """The zone and its stored events."""
    await zones.delete(zone_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/zones/{zone_id}/events", response_model=list[ZoneEventOut],
            responses={404: {"model": ErrorOut}, 422: {"model": ErrorOut}, 503: {"model": ErrorOut}})
async def zone_events(zones: ZonesDep, zone_id: int,
                      start: float | None = Query(None, description="Unix seconds (inclusive)", allow_inf_nan=False),
                      end: float | None = Query(None, description="Unix seconds (inclusive)", allow_inf_nan=False),
                      ) -> list[dict]:
    """The zone's stored enter/exit events in [start, end], oldest first (at most 10,000)."""
    return await zones.events(zone_id, start, end)


@router.get("/occupancy", response_model=OccupancyOut)
async def occupancy(gateway: GatewayDep, zones: ZonesDep) -> OccupancyOut:
    latest = gateway.latest.position if gateway.latest is not None else None
    return OccupancyOut(present=latest.present if latest is not None else None, t=latest.t if latest else None,
                        presence_score=_rounded(latest.presence_score) if latest else None,
                        people=latest.people if latest else None,
                        people_score=_rounded(latest.people_score) if latest else None,
                        zones={str(k): v for k, v in zones.occupancy().items()})


def _rounded(score: float | None) -> float | None:
    return None if score is None else round(score, 3)  # as in the position message
