"""What one client may make the gateway hold: a request body (ASGI middleware, refused before it
is read into memory) and a place among the stream subscribers (`ClientSlots`)."""

from __future__ import annotations

import json
from collections import Counter

from pcc.gateway.api.refusals import Refusals

# a subscriber cap's refusal says where fan-out to many clients belongs (a WebSocket close reason
# is at most 123 bytes)
FANOUT_HINT = "subscribe over MQTT for broker-scale fan-out"


class _TooLarge(Exception):
    pass


class BodySizeLimit:
    """413 for a request whose declared or actual body exceeds `max_bytes`."""

    def __init__(self, app, max_bytes: int, refusals: Refusals | None = None) -> None:
        self.app = app
        self.max_bytes = int(max_bytes)
        self.refusals = refusals

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    return await self._reply(send, 400, "Content-Length is not a number")
                if declared > self.max_bytes:
                    return await self._reply(send, 413, f"request body of {declared} bytes exceeds the {self.max_bytes}-byte limit")
        seen = 0
        started = replied = False

        async def limited_receive():
            # A streamed body without Content-Length is counted as it arrives; past the limit
            # the 413 goes out at once and whatever the app answers afterwards is dropped.
            nonlocal seen, replied
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    if not started and not replied:
                        replied = True
                        await self._reply(send, 413, f"request body exceeds the {self.max_bytes}-byte limit")
                    raise _TooLarge()
            return message

        async def tracking_send(message):
            nonlocal started
            if replied:
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except _TooLarge:
            pass

    async def _reply(self, send, status: int, detail: str) -> None:
        if self.refusals is not None and status == 413:
            self.refusals.request("body_too_large", f"413: {detail}")
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


class ClientSlots:
    """At most `caps[kind]` streams of each kind ("ws", "sse") at once; refusals are counted.

    On the event loop only: `take` and `release` are synchronous, so checking and taking a slot
    cannot interleave with another client's.
    """

    def __init__(self, caps: dict[str, int], refusals: Refusals) -> None:
        self.caps = dict(caps)
        self.used: Counter[str] = Counter()
        self.refusals = refusals

    def take(self, kind: str) -> str | None:
        """None when a slot was taken (release it later), else the refusal's text."""
        cap = self.caps[kind]
        if self.used[kind] >= cap:
            what = {"ws": "WebSocket clients", "sse": "SSE streams"}[kind]
            reason = f"{cap} {what} at most; {FANOUT_HINT}"
            self.refusals.subscriber(kind, f"refusing a subscriber: {reason}")
            return reason
        self.used[kind] += 1
        return None

    def release(self, kind: str) -> None:
        self.used[kind] = max(0, self.used[kind] - 1)
