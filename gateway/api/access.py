"""Who may read and who may change things: two tokens, the listen address, a failed-attempt limit.

Where a person is in their home is personal data. The rules (docs/api.md, "Access"):

* `PCC_API_TOKEN` changes things (POST, PUT, PATCH, DELETE); `PCC_READ_TOKEN` reads (positions,
  health, calibration, zones, history: every GET and the WebSocket). The API token reads too.
* On a loopback listen address reads are open (the machine's own users) and changes need the API
  token when one is set (docs/contract.md). On any other address every read needs one of the tokens
  unless the operator passes `--public-read`, and changes need the API token (none set: changes
  are refused over the network).
* Excepted: `/metrics` (Prometheus scrapers; aggregate counters and latencies, no position),
  the dashboard page and its static files (no data: the page asks for a token), and the API
  description (`/docs`, `/openapi.json`).
* A token travels in `Authorization: Bearer <token>`; the WebSocket also takes it as its first
  message, `{"type": "auth", "token": ...}` (browsers cannot set headers on a WebSocket). A token
  in a URL's query is refused, never used: URLs end up in access logs.
* Tokens are compared in constant time (`hmac.compare_digest`) and never logged.
* Wrong tokens are counted per client address; after `max_failures` within `window_s` that
  address gets 429 (with Retry-After) until its oldest failure leaves the window, right token or not.
  Beside it a global budget: after `max_failures_global` wrong tokens from all addresses together
  within `window_s` (many addresses guessing at once), only addresses that showed a right token
  within the last hour still have their tokens checked; the others get 429 until the window clears.
* The read token sent to a route that changes things is a 403 ("needs the API token"), not a wrong
  token: its holder knows a real token, so it is not counted and cannot lock their reads out.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from pcc.errors import UserError
from pcc.gateway.api.refusals import Refusals

EXEMPT_PATHS = frozenset({"/", "/metrics", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json",
                          "/favicon.ico"})
EXEMPT_PREFIXES = ("/static/", "/static-offline-docs/")
MUTATING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
URL_TOKEN_PARAMS = ("token", "access_token", "api_token", "read_token")
WS_AUTH_TIMEOUT_S = 5.0
WS_POLICY_VIOLATION = 1008
WS_MESSAGE_TOO_BIG = 1009
TRUSTED_FOR_S = 3600.0  # an address that showed a right token this recently is spared the global budget


class Scope(Enum):
    OPEN = "open"
    READ = "read"
    WRITE = "write"


def is_loopback_host(host: str) -> bool:
    """Whether a listen address reaches only this machine (`localhost`, 127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def scope_of(method: str, path: str) -> Scope:
    if method.upper() in MUTATING_METHODS:
        return Scope.WRITE
    if path in EXEMPT_PATHS or path.startswith(EXEMPT_PREFIXES):
        return Scope.OPEN
    return Scope.READ


def url_has_token(query_string: bytes | str) -> bool:
    """A token-like parameter in the query string (refused: URLs are logged)."""
    text = query_string.decode("latin-1") if isinstance(query_string, bytes) else query_string
    names = {part.split("=", 1)[0].lower() for part in text.split("&") if part}
    return any(name in names for name in URL_TOKEN_PARAMS)


def bearer_token(authorization: str | None) -> str | None:
    """The token of an `Authorization: Bearer <token>` header, else None."""
    if not authorization:
        return None
    scheme, _, token = authorization.strip().partition(" ")
    if scheme.lower() != "bearer":
        return None
    return token.strip() or None


def _same(presented: str, expected: str | None) -> bool:
    return bool(expected) and hmac.compare_digest(presented.encode(), expected.encode())


@dataclass
class FailedAttempts:
    """Wrong tokens per client address and from all of them together, in a sliding window;
    bounded memory (the oldest clients are forgotten first)."""

    max_failures: int = 10
    window_s: float = 60.0
    max_failures_global: int = 100
    max_clients: int = 10_000
    total: int = 0
    rejected_total: int = 0
    rejected_global: int = 0
    _by_client: OrderedDict[str, deque[float]] = field(default_factory=OrderedDict)
    _all: deque[float] = field(default_factory=deque)
    _trusted: OrderedDict[str, float] = field(default_factory=OrderedDict)

    def _recent(self, client: str, now: float) -> deque[float]:
        times = self._by_client.get(client)
        if times is None:
            return deque()
        while times and now - times[0] >= self.window_s:
            times.popleft()
        if not times:
            del self._by_client[client]
        return times

    def retry_after_s(self, client: str, now: float | None = None) -> float:
        """0 when the client may try; else the seconds until its oldest failure leaves the window
        (its own, or, for an address not trusted, the oldest of the global budget's)."""
        now = time.monotonic() if now is None else now
        times = self._recent(client, now)
        if len(times) >= self.max_failures:
            return max(0.0, self.window_s - (now - times[0]))
        while self._all and now - self._all[0] >= self.window_s:
            self._all.popleft()
        if len(self._all) >= self.max_failures_global and not self._is_trusted(client, now):
            self.rejected_global += 1
            return max(0.0, self.window_s - (now - self._all[0]))
        return 0.0

    def record(self, client: str, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self.total += 1
        times = self._by_client.setdefault(client, deque(maxlen=self.max_failures))
        times.append(now)
        self._by_client.move_to_end(client)
        while len(self._by_client) > self.max_clients:
            self._by_client.popitem(last=False)
        self._all.append(now)
        while len(self._all) > self.max_failures_global:
            self._all.popleft()

    def succeeded(self, client: str, now: float | None = None) -> None:
        """`client` showed a right token: the global budget spares it for TRUSTED_FOR_S."""
        self._trusted[client] = time.monotonic() if now is None else now
        self._trusted.move_to_end(client)
        while len(self._trusted) > self.max_clients:
            self._trusted.popitem(last=False)

    def _is_trusted(self, client: str, now: float) -> bool:
        seen = self._trusted.get(client)
        return seen is not None and now - seen < TRUSTED_FOR_S


@dataclass(frozen=True)
class Decision:
    status: int  # 0: allowed
    detail: str = ""
    retry_after_s: float = 0.0
    reason: str = ""  # a pcc.gateway.api.refusals reason to count, where the refusal is one

    @property
    def allowed(self) -> bool:
        return self.status == 0


ALLOWED = Decision(0)


@dataclass
class AccessPolicy:
    api_token: str | None = field(default=None, repr=False)
    read_token: str | None = field(default=None, repr=False)
    reads_need_token: bool = False
    network: bool = False  # listening beyond loopback
    attempts: FailedAttempts = field(default_factory=FailedAttempts)

    @classmethod
    def for_listen(cls, host: str, *, api_token: str | None, read_token: str | None, public_read: bool,
                   max_failures: int = 10, window_s: float = 60.0, max_failures_global: int = 100) -> AccessPolicy:
        """The policy for a gateway listening on `host`; UserError when it would serve positions to
        anyone on the network without the operator having said so."""
        network = not is_loopback_host(host)
        if network and not public_read and not (api_token or read_token):
            raise UserError(f"listening on {host} (not loopback) exposes positions: set PCC_READ_TOKEN "
                            "(and PCC_API_TOKEN to change things), or pass --public-read")
        return cls(api_token=api_token or None, read_token=read_token or None,
                   reads_need_token=network and not public_read, network=network,
                   attempts=FailedAttempts(max_failures=max_failures, window_s=window_s,
                                           max_failures_global=max_failures_global))

    def check(self, scope: Scope, token: str | None, client: str, *, now: float | None = None) -> Decision:
        """Whether a request of `scope` with `token` (None: none given) from `client` may proceed."""
        if scope is Scope.OPEN:
            return ALLOWED
        needed = self._needed(scope)
        if needed is None:
            return ALLOWED
        if not needed:
            return Decision(403, "changes over the network need PCC_API_TOKEN set on the gateway")
        wait = self.attempts.retry_after_s(client, now)
        if wait > 0:
            self.attempts.rejected_total += 1
            return Decision(429, "too many wrong tokens from this address; try again later", wait)
        if token is None:
            what = "the API token" if scope is Scope.WRITE else "a read token (PCC_READ_TOKEN) or the API token"
            return Decision(401, f"this endpoint needs `Authorization: Bearer <token>` with {what}")
        if any(_same(token, expected) for expected in needed):
            self.attempts.succeeded(client, now)
            return ALLOWED
        if scope is Scope.WRITE and self.read_token and _same(token, self.read_token):
            self.attempts.succeeded(client, now)  # a real token, on the wrong route: not a guess
            return Decision(403, "the read token cannot change things: this endpoint needs the API token "
                                 "(PCC_API_TOKEN)", reason="read_token_on_write")
        self.attempts.record(client, now)
        return Decision(401, "wrong token")

    def _needed(self, scope: Scope) -> list[str] | None:
        """The tokens that grant `scope`: None when nothing is needed, [] when nothing can grant it."""
        if scope is Scope.WRITE:
            if self.api_token:
                return [self.api_token]
            return [] if self.network else None
        if not self.reads_need_token:
            return None
        return [t for t in (self.read_token, self.api_token) if t]


def access_policy(settings) -> AccessPolicy:
    """The policy of a `ServeSettings`; UserError for an exposed gateway without tokens or bad TLS files."""
    tls = (settings.ssl_certfile, settings.ssl_keyfile)
    if any(tls) and not all(tls):
        raise UserError("--ssl-certfile and --ssl-keyfile go together")
    for path in filter(None, tls):
        if not Path(path).is_file():
            raise UserError(f"TLS file {path} does not exist")
    return AccessPolicy.for_listen(settings.host, api_token=settings.api_token, read_token=settings.read_token,
                                   public_read=settings.public_read, max_failures=settings.auth_max_failures,
                                   window_s=settings.auth_window_s,
                                   max_failures_global=settings.auth_max_failures_global)


def _client(scope: dict) -> str:
    client = scope.get("client")
    return str(client[0]) if client else "unknown"


def _header(scope: dict, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key.lower() == name:
            return value.decode("latin-1")
    return None


class AccessMiddleware:
    """ASGI middleware applying an `AccessPolicy` to every HTTP request and WebSocket handshake.

    A WebSocket without an Authorization header is let through marked `pcc_auth_pending` in its
    scope state: the `/ws` endpoint then reads the first message (`websocket_first_message_auth`).
    """

    def __init__(self, app, policy: AccessPolicy, refusals: Refusals | None = None) -> None:
        self.app = app
        self.policy = policy
        self.refusals = refusals

    async def __call__(self, scope, receive, send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        if url_has_token(scope.get("query_string", b"")):
            await self._refuse(kind, send, Decision(400, "tokens go in the Authorization header (or the "
                                                         "WebSocket's first message), never in a URL",
                                                    reason="url_token"))
            return
        token = bearer_token(_header(scope, b"authorization"))
        if kind == "websocket":
            decision = self.policy.check(Scope.READ, token, _client(scope))
            if not decision.allowed and token is None and decision.status == 401:
                scope.setdefault("state", {})["pcc_auth_pending"] = True
                await self.app(scope, receive, send)
                return
        else:
            decision = self.policy.check(scope_of(scope["method"], scope["path"]), token, _client(scope))
        if decision.allowed:
            await self.app(scope, receive, send)
        else:
            await self._refuse(kind, send, decision)

    async def _refuse(self, kind: str, send, decision: Decision) -> None:
        if decision.reason and self.refusals is not None:
            self.refusals.request(decision.reason, f"{decision.status}: {decision.detail}")
        if kind == "websocket":  # refuse the handshake (HTTP 403 to the client)
            await send({"type": "websocket.close", "code": WS_POLICY_VIOLATION, "reason": decision.detail[:120]})
            return
        headers = [(b"content-type", b"application/json")]
        if decision.status == 401:
            headers.append((b"www-authenticate", b"Bearer"))
        if decision.retry_after_s > 0:
            headers.append((b"retry-after", str(int(decision.retry_after_s) + 1).encode()))
        body = json.dumps({"detail": decision.detail}).encode()
        await send({"type": "http.response.start", "status": decision.status, "headers": headers})
        await send({"type": "http.response.body", "body": body})


async def websocket_first_message_auth(websocket, policy: AccessPolicy, *, timeout_s: float = WS_AUTH_TIMEOUT_S,
                                       refusals: Refusals | None = None) -> bool:
    """For a WebSocket accepted without a header token: the first message must be
    `{"type": "auth", "token": ...}` within `timeout_s`. True when it is good (then `{"type": "auth",
    "ok": true}` is sent); else the socket is closed with 1008 and False is returned. The message's
    size is bounded by the server (`ws_max_message_bytes`: a larger one closes it with 1009)."""
    import asyncio

    from starlette.websockets import WebSocketDisconnect

    state = websocket.scope.get("state", {})
    if not state.get("pcc_auth_pending"):
        return True
    client = _client(websocket.scope)
    token = None
    try:
        text = await asyncio.wait_for(websocket.receive_text(), timeout=timeout_s)
        message = json.loads(text)
        if isinstance(message, dict) and message.get("type") == "auth" and isinstance(message.get("token"), str):
            token = message["token"]
    except TimeoutError:
        if refusals is not None:
            refusals.request("ws_auth_timeout", f"1008 to {client}: no auth message within {timeout_s:g} s")
    except WebSocketDisconnect as exc:
        if exc.code == WS_MESSAGE_TOO_BIG and refusals is not None:
            refusals.request("ws_message_too_large", f"1009 to {client}: a message past ws_max_message_bytes")
        return False
    except (ValueError, KeyError, RuntimeError):
        token = None
    decision = policy.check(Scope.READ, token, client) if token is not None else Decision(
        401, 'send {"type": "auth", "token": ...} first, or the Authorization header')
    if decision.allowed:
        await websocket.send_text(json.dumps({"type": "auth", "ok": True}))
        return True
    import contextlib

    with contextlib.suppress(Exception):
        await websocket.close(code=WS_POLICY_VIOLATION, reason=decision.detail[:120])
    return False
