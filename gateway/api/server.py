"""The HTTP server's own limits: what a client can make the gateway hold before any route runs.

uvicorn (httptools) bounds neither the request line and headers (a 32 MB header was read whole,
+250 MB resident) nor how long they may take (200 slowloris sockets stayed open), nor the
connections it accepts (1,100 idle ones used up the descriptors: EMFILE for the serial links and
a traceback per accept). `BoundedHttpProtocol` is uvicorn's httptools protocol with:

* **a connection cap** (`max_connections`, kept below the descriptor limit by
  `descriptor_budget`): past it a new connection gets a canned `503` and is closed at once,
  before anything is read; counted, logged at most once a second;
* **bounded headers**: more than `max_header_bytes` of request line and headers, or more than
  `max_headers` fields, is answered `431` and the connection closed, before the rest is read;
* **a request deadline** (`request_timeout_s`): from the moment the connection waits for a
  request (opened, or the previous response sent) its headers and body must have arrived within
  it; past it `408` (or, when nothing at all came, a plain close) - slowloris ends there.

The idle time between requests is uvicorn's own `timeout_keep_alive` (`idle_timeout_s`). The
WebSocket's message size is uvicorn's `ws_max_size` (`ws_max_message_bytes`): a /ws client sends
one small auth message and nothing else the gateway reads. `server_config` builds the one
`uvicorn.Config` that `pcc serve` and the tests run.
"""

from __future__ import annotations

import asyncio
import errno
import json
import resource
from dataclasses import dataclass
from typing import ClassVar

import httptools
import uvicorn
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from pcc.errors import UserError
from pcc.gateway.api.refusals import Refusals, ThrottledLog, log

# descriptors the gateway needs beyond its clients' connections: serial links, the database,
# the model, the listening socket, pipes, the event loop's own, with room to spare
FD_RESERVE = 128
MIN_CONNECTIONS = 16


@dataclass(frozen=True)
class ServerLimits:
    max_connections: int = 512
    max_header_bytes: int = 16 * 1024
    max_headers: int = 64
    request_timeout_s: float = 10.0

    @classmethod
    def of(cls, settings, *, max_connections: int | None = None) -> ServerLimits:
        return cls(max_connections=max_connections or settings.max_connections,
                   max_header_bytes=settings.max_header_bytes, max_headers=settings.max_headers,
                   request_timeout_s=settings.request_timeout_s)


class _Refused(Exception):
    """Raised in a parser callback to stop parsing a request that has been answered."""


def canned_response(status: int, detail: str, phrase: str) -> bytes:
    """A complete JSON error response that closes the connection (written without the app)."""
    body = json.dumps({"detail": detail}).encode()
    return (f"HTTP/1.1 {status} {phrase}\r\ncontent-type: application/json\r\ncontent-length: {len(body)}\r\n"
            f"connection: close\r\n\r\n").encode() + body


class BoundedHttpProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a connection cap, bounded headers and a request deadline.

    One instance per connection; `limits` and `refusals` are bound per server by `bound()`.
    """

    limits: ClassVar[ServerLimits] = ServerLimits()
    refusals: ClassVar[Refusals]

    @classmethod
    def bound(cls, limits: ServerLimits, refusals: Refusals) -> type[BoundedHttpProtocol]:
        return type(cls.__name__, (cls,), {"limits": limits, "refusals": refusals})

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._refused = False
        self._awaiting = True  # waiting for a request's headers
        self._pending_bytes = 0  # bytes received while waiting for them
        self._header_bytes = 0
        self._header_count = 0
        self._deadline: asyncio.TimerHandle | None = None

    # connection -----------------------------------------------------------------------------
    def connection_made(self, transport) -> None:  # type: ignore[override]
        cap = self.limits.max_connections
        if len(self.connections) >= cap:
            self.transport = transport
            self._refused = True
            self.refusals.connection(f"refusing connections: {cap} are open (max_connections)")
            transport.write(canned_response(503, f"the gateway serves at most {cap} connections at once; "
                                            "try again later", "Service Unavailable"))
            transport.close()
            return
        super().connection_made(transport)
        self._arm_deadline()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_deadline()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        self._unset_keepalive_if_required()
        if self._awaiting:
            self._pending_bytes += len(data)
        try:
            self.parser.feed_data(data)
        except httptools.HttpParserUpgrade:
            if self._should_upgrade():
                self.handle_websocket_upgrade()
            else:
                self._unsupported_upgrade_warning()
            return
        except httptools.HttpParserError:
            if not self._refused:  # not one of ours: malformed
                self._refuse(400, "bad_request", "this is not an HTTP/1.1 request")
            return
        if self._awaiting and self._pending_bytes > self.limits.max_header_bytes:
            self._refuse(431, "header_too_large", f"the request line and headers exceed "
                         f"{self.limits.max_header_bytes} bytes (max_header_bytes)")

    def handle_websocket_upgrade(self) -> None:
        self._disarm_deadline()
        super().handle_websocket_upgrade()

    # parser callbacks -----------------------------------------------------------------------
    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._header_bytes = 0
        self._header_count = 0

    def on_url(self, url: bytes) -> None:
        self._header_bytes += len(url)
        self._check_headers()
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._header_bytes += len(name) + len(value) + 4
        self._header_count += 1
        self._check_headers()
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._awaiting = False
        self._pending_bytes = 0
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        self._disarm_deadline()
        super().on_message_complete()

    def on_body(self, body: bytes) -> None:
        if not self._refused:
            super().on_body(body)

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing() and not self.pipeline:
            self._awaiting = True
            self._arm_deadline()

    # limits ---------------------------------------------------------------------------------
    def _check_headers(self) -> None:
        limits = self.limits
        if self._header_count > limits.max_headers:
            self._refuse(431, "too_many_headers", f"more than {limits.max_headers} header fields (max_headers)")
            raise _Refused()
        if self._header_bytes > limits.max_header_bytes:
            self._refuse(431, "header_too_large", f"the request line and headers exceed "
                         f"{limits.max_header_bytes} bytes (max_header_bytes)")
            raise _Refused()

    def _arm_deadline(self) -> None:
        self._disarm_deadline()
        self._deadline = self.loop.call_later(self.limits.request_timeout_s, self._deadline_passed)

    def _disarm_deadline(self) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None

    def _deadline_passed(self) -> None:
        self._deadline = None
        if self._refused or self.transport.is_closing():
            return
        if self._awaiting and self._pending_bytes == 0:  # nothing sent: an idle connection, just closed
            self.refusals.idle_closed += 1
            self._refused = True
            self.transport.close()
            return
        started = self.cycle is not None and self.cycle.response_started
        if self.cycle is not None and not self.cycle.response_complete:
            self.cycle.disconnected = True  # the app sees http.disconnect; its answer is dropped
            self.cycle.message_event.set()
        if started:
            self._refused = True
            self.transport.close()
        else:
            self._refuse(408, "request_timeout", f"the request did not arrive within "
                         f"{self.limits.request_timeout_s:g} s (request_timeout_s)")

    def _refuse(self, status: int, reason: str, detail: str) -> None:
        """Answer `status` without the app, count it, close the connection."""
        self._refused = True
        self._disarm_deadline()
        client = f"{self.client[0]}" if self.client else "a client"
        self.refusals.request(reason, f"{status} to {client}: {detail}")
        phrase = {400: "Bad Request", 408: "Request Timeout", 431: "Request Header Fields Too Large"}[status]
        self.transport.write(canned_response(status, detail, phrase))
        self.transport.close()


def fit_connections(max_connections: int, soft: int, hard: int, reserve: int = FD_RESERVE) -> tuple[int, int]:
    """(the soft descriptor limit to ask for, the connection cap that fits it): the soft limit is
    raised toward the hard one when `max_connections` needs it; the cap is lowered (never below
    MIN_CONNECTIONS, else UserError) when even the hard limit is too small. -1 means unlimited."""
    needed = max_connections + reserve
    unlimited = resource.RLIM_INFINITY
    if soft == unlimited or soft >= needed:
        return soft, max_connections
    target = needed if hard == unlimited else min(needed, hard)
    if target >= needed:
        return target, max_connections
    if target - reserve < MIN_CONNECTIONS:
        raise UserError(f"the descriptor limit ({target}, ulimit -n) leaves no room for client connections: "
                        f"raise it to at least {MIN_CONNECTIONS + reserve}")
    return target, target - reserve


def descriptor_budget(max_connections: int, reserve: int = FD_RESERVE) -> int:
    """`fit_connections` applied to this process: raises its soft RLIMIT_NOFILE where needed and
    returns the connection cap (one log line when it had to be lowered)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target, cap = fit_connections(max_connections, soft, hard, reserve)
    if target != soft:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        except (ValueError, OSError):
            target, cap = fit_connections(max_connections, soft, soft, reserve)
    if cap < max_connections:
        log.warning("max_connections %d lowered to %d: the descriptor limit is %d (ulimit -n)", max_connections,
                    cap, target)
    return cap


def quiet_accept_errors(loop: asyncio.AbstractEventLoop, throttle: ThrottledLog | None = None) -> None:
    """The loop's exception handler, with an accept() that ran out of descriptors logged as one
    line at most once a second instead of a traceback each time (asyncio retries after 1 s)."""
    throttle = throttle or ThrottledLog()

    def handler(loop, context) -> None:
        exc = context.get("exception")
        if isinstance(exc, OSError) and exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
            throttle.warning("accept", f"cannot accept a connection: {exc.strerror}")
            return
        loop.default_exception_handler(context)

    loop.set_exception_handler(handler)


def server_config(app, settings, *, max_connections: int | None = None, **overrides) -> uvicorn.Config:
    """The uvicorn configuration of the gateway's HTTP side: the bounded protocol and the limits
    uvicorn has options for. `overrides` (lifespan, ...) go to uvicorn.Config as they are."""
    protocol = BoundedHttpProtocol.bound(ServerLimits.of(settings, max_connections=max_connections),
                                         app.state.refusals)
    options = dict(log_level="warning", http=protocol, ws="auto",
                   ws_max_size=settings.ws_max_message_bytes, ws_max_queue=32, ws_per_message_deflate=False,
                   timeout_keep_alive=settings.idle_timeout_s, timeout_graceful_shutdown=3,
                   ssl_certfile=settings.ssl_certfile, ssl_keyfile=settings.ssl_keyfile)
    options.update(overrides)
    return uvicorn.Config(app, **options)
