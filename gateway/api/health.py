"""`GET /health`, `GET /metrics` (Prometheus text) and `GET /mesh`."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from pcc.gateway.api.deps import GatewayDep
from pcc.gateway.api.refusals import refusals_of
from pcc.gateway.api.schemas import MeshOut
from pcc.gateway.service.health import GatewayHealth

router = APIRouter(tags=["health"])


@router.get("/health", response_model=GatewayHealth)
async def health(request: Request, gateway: GatewayDep) -> GatewayHealth:
    """Nodes (connected, last seen, frame counts, CRC errors), links (reports/s, missing),
    superframe rate, inference latency, the model in use; what was refused (`refused`)."""
    return gateway.health().model_copy(update={"refused": refusals_of(request.app).health()})


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
async def metrics(request: Request) -> Response:
    return Response(generate_latest(request.app.state.metrics_registry), media_type=CONTENT_TYPE_LATEST)


@router.get("/mesh", response_model=MeshOut)
async def mesh(gateway: GatewayDep) -> MeshOut:
    """The mesh layout, for the dashboard's room plan."""
    m, plan = gateway.mesh, gateway.room_plan
    return MeshOut(links=list(m.links), nodes=[dict(n) for n in m.nodes], window_taps=m.window_taps, rate_hz=m.rate_hz,
                   room=plan.outline(), walk_zone=plan.walk_zone_m,
                   presence_ignore_areas=[[[float(x), float(y)] for x, y in area] for area in plan.ignore_areas_m])
