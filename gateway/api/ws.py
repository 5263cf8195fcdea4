"""`WS /ws`: every position, zone events and a health message at least once a second, as JSON text.

Each connection reads from its own bounded queue (`pcc.gateway.service.bus`): when this client is slow its
oldest messages are dropped; the pipeline and the other clients never wait for it. At most
`ws_max_clients` at once (counted from the handshake, the auth wait included): the next one is
closed with 1013 and a reason that points at MQTT.
"""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from pcc.gateway.api.access import WS_MESSAGE_TOO_BIG, websocket_first_message_auth
from pcc.gateway.api.limits import ClientSlots
from pcc.gateway.service.events import CLIENT_TOPICS, Topic

router = APIRouter(tags=["position"])
TRY_AGAIN_LATER = 1013


@router.websocket("/ws")
async def ws(websocket: WebSocket) -> None:
    slots: ClientSlots = websocket.app.state.client_slots
    await websocket.accept()
    refused = slots.take("ws")
    if refused is not None:
        await websocket.close(code=TRY_AGAIN_LATER, reason=refused)
        return
    try:
        await _serve(websocket)
    finally:
        slots.release("ws")


async def _serve(websocket: WebSocket) -> None:
    gateway = getattr(websocket.app.state, "gateway", None)
    if not await websocket_first_message_auth(websocket, websocket.app.state.access,
                                              timeout_s=websocket.app.state.settings.ws_auth_timeout_s,
                                              refusals=websocket.app.state.refusals):
        return
    if gateway is None or not gateway.running:
        await websocket.close(code=TRY_AGAIN_LATER, reason="the gateway is starting or stopping")
        return
    sub = gateway.bus.subscribe(CLIENT_TOPICS, label="ws")

    async def reader() -> None:  # processes the client's close (and ignores anything it sends)
        with contextlib.suppress(WebSocketDisconnect, RuntimeError):
            while (message := await websocket.receive())["type"] != "websocket.disconnect":
                pass
            if message.get("code") == WS_MESSAGE_TOO_BIG:
                websocket.app.state.refusals.request("ws_message_too_large",
                                                     "1009: a WebSocket message past ws_max_message_bytes")

    async def sender() -> None:
        with contextlib.suppress(WebSocketDisconnect, RuntimeError, OSError):
            latest_health = gateway.bus.latest.get(Topic.HEALTH)
            if latest_health is not None:
                await websocket.send_text(latest_health.json)
            while True:
                await websocket.send_text((await sub.get()).json)

    # two tasks per connection (not per message): whichever ends first (the client closed, or a
    # send failed) ends the other
    reading = asyncio.create_task(reader())
    sending = asyncio.create_task(sender())
    try:
        await asyncio.wait({reading, sending}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        gateway.bus.unsubscribe(sub)
        for task in (reading, sending):
            task.cancel()
        for task in (reading, sending):
            with contextlib.suppress(BaseException):
                await task
        with contextlib.suppress(Exception):  # a stalled client cannot even take the close frame
            await asyncio.wait_for(websocket.close(), timeout=1.0)
