"""What the gateway refused and why: counted for `GET /health` and `/metrics`, logged at most once a second.

Every limit a client can run into (`pcc.gateway.api.server`, `.browser`, `.limits`, `.access`)
counts its refusals here under one reason, so an operator sees an attack as numbers rather than
as a log that grows by a traceback per connection. The log is throttled per reason: the first
refusal is logged at once, later ones at most once a second with how many there were.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field

from pcc.gateway.service.health import RefusalsHealth

log = logging.getLogger("pcc.gateway.api")

# reasons for refused requests (labels of pcc_requests_rejected_total): one name each, kept stable
REQUEST_REASONS = (
    "header_too_large",  # 431: the request line and headers past max_header_bytes
    "too_many_headers",  # 431: more than max_headers header fields
    "request_timeout",  # 408: the request did not arrive within request_timeout_s
    "bad_request",  # 400: not HTTP
    "body_too_large",  # 413: past max_body_bytes
    "host",  # 400: a Host header that is not one of the gateway's names (DNS rebinding)
    "origin",  # 403: a foreign Origin on /ws or on a change
    "content_type",  # 415: a change with a body type a cross-site form can send
    "url_token",  # 400: a token in the URL
    "read_token_on_write",  # 403: the read token sent to a route that changes things
    "ws_message_too_large",  # 1009: a WebSocket message past ws_max_message_bytes
    "ws_auth_timeout",  # 1008: no auth message within ws_auth_timeout_s
)
SUBSCRIBER_KINDS = ("ws", "sse")


@dataclass
class ThrottledLog:
    """One warning line per reason at most every `interval_s`, saying how many it stands for."""

    interval_s: float = 1.0
    _last: dict[str, float] = field(default_factory=dict)
    _since: Counter = field(default_factory=Counter)

    def warning(self, reason: str, message: str, now: float | None = None) -> bool:
        now = time.monotonic() if now is None else now
        self._since[reason] += 1
        last = self._last.get(reason)
        if last is not None and now - last < self.interval_s:
            return False
        n = self._since.pop(reason)
        self._last[reason] = now
        log.warning("%s%s", message, f" ({n} since the last line)" if last is not None and n > 1 else "")
        return True


@dataclass
class Refusals:
    """The counters, shared by the server's protocol, the middlewares and the routes (one event loop)."""

    connections: int = 0
    idle_closed: int = 0
    subscribers: Counter = field(default_factory=Counter)
    requests: Counter = field(default_factory=Counter)
    log: ThrottledLog = field(default_factory=ThrottledLog)

    def connection(self, message: str) -> None:
        self.connections += 1
        self.log.warning("connections", message)

    def subscriber(self, kind: str, message: str) -> None:
        self.subscribers[kind] += 1
        self.log.warning(f"subscriber:{kind}", message)

    def request(self, reason: str, message: str) -> None:
        assert reason in REQUEST_REASONS, reason
        self.requests[reason] += 1
        self.log.warning(reason, message)

    def health(self) -> RefusalsHealth:
        return RefusalsHealth(connections=self.connections, idle_closed=self.idle_closed,
                              subscribers={k: self.subscribers[k] for k in SUBSCRIBER_KINDS},
                              requests={r: self.requests[r] for r in REQUEST_REASONS})


def refusals_of(app) -> Refusals:
    """The app's counters (made by `create_app`)."""
    return app.state.refusals
