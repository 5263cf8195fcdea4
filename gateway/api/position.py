"""`GET /position`: the latest position as JSON, or (Accept: text/event-stream) an SSE stream;
`GET /positions`: a span of the position log, downsampled, for the dashboard's history."""

from __future__ import annotations

import asyncio
import time

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response, StreamingResponse
from starlette.background import BackgroundTask

from pcc.gateway.api.deps import GatewayDep
from pcc.gateway.api.limits import ClientSlots
from pcc.gateway.api.schemas import ErrorOut, LoggedPosition, PositionLogOut, PositionOut
from pcc.gateway.service.bus import Subscription
from pcc.gateway.service.errors import InvalidRequest, NotReady
from pcc.gateway.service.events import STREAM_TOPICS

router = APIRouter(tags=["position"])

SSE_KEEPALIVE_S = 15.0


def _wants_sse(request: Request) -> bool:
    return "text/event-stream" in request.headers.get("accept", "").lower()


@router.get(
    "/position",
    response_model=PositionOut,
    responses={
        200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
              "description": "the latest position; with `Accept: text/event-stream`, one SSE event per superframe"},
        503: {"model": ErrorOut, "description": "no position yet; or, for SSE, sse_max_clients streams are open"},
    },
)
async def get_position(request: Request, gateway: GatewayDep) -> Response:
    if _wants_sse(request):
        slots: ClientSlots = request.app.state.client_slots
        refused = slots.take("sse")
        if refused is not None:
            raise HTTPException(503, refused, headers={"Retry-After": "10"})
        # the subscription and the slot are taken here, with the check, and given back by the
        # stream when it ends, or by the background task when the stream never started
        sub = gateway.bus.subscribe(STREAM_TOPICS, label="sse")

        def release() -> None:
            if not sub.closed:
                gateway.bus.unsubscribe(sub)
                slots.release("sse")

        return StreamingResponse(_sse(sub, release), media_type="text/event-stream", background=BackgroundTask(release),
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
    latest = gateway.latest
    if latest is None:
        raise NotReady("no position yet: the gateway has not produced its first superframe")
    return Response(latest.json, media_type="application/json")


@router.get("/positions", response_model=PositionLogOut,
            responses={422: {"model": ErrorOut}, 503: {"model": ErrorOut}})
async def logged_positions(
    gateway: GatewayDep,
    start: float | None = Query(None, description="Unix seconds (inclusive); default: an hour before end", allow_inf_nan=False),
    end: float | None = Query(None, description="Unix seconds (inclusive); default: now", allow_inf_nan=False),
    max_points: int = Query(2000, ge=1, le=20_000, description="at most this many, evenly spaced"),
) -> PositionLogOut:
    """The position log over [start, end], oldest first, with what the last second added."""
    end = time.time() if end is None else end
    start = end - 3600.0 if start is None else start
    if end < start:
        raise InvalidRequest(f"end ({end}) is before start ({start})")
    assert gateway.position_log is not None
    rows, total = await gateway.position_log.history(start, end, max_points)
    return PositionLogOut(start=start, end=end, total=total, positions=[
        LoggedPosition(t=r.t, x=r.x, y=r.y, calibrated=r.calibrated, quality=r.quality) for r in rows])


async def _sse(sub: Subscription, release):
    """One `data:` event per superframe position, zone event and occupancy change; a comment every 15 s keeps
    proxies from closing it."""
    try:
        yield "retry: 1000\n\n"
        while True:
            try:
                async with asyncio.timeout(SSE_KEEPALIVE_S):
                    event = await sub.get()
            except TimeoutError:
                yield ": keep-alive\n\n"
                continue
            yield f"data: {event.json}\n\n"
    finally:
        release()
