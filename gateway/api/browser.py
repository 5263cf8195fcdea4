"""Loopback is not a trust boundary for browsers: the Host and Origin checks.

A web page the user visits runs on the user's machine, so it can reach a gateway listening on
127.0.0.1 too. Three ways it could use that, each closed here, with or without an API token:

* **DNS rebinding**: the page's own name is made to resolve to 127.0.0.1 (or the gateway's LAN
  address); the browser then treats the gateway as that page's origin and lets it read
  `/positions`. The request still carries the page's name in `Host`, so only names the gateway is
  known by pass: IP literals (a page at an IP address is that address's origin, nobody else's),
  `localhost` and `*.localhost` (browsers resolve those to loopback themselves), this machine's
  host name (and `<name>.local`), the listen address, and the `allowed_hosts` setting. 400 else.
* **Cross-site WebSocket hijacking**: a WebSocket is not bound by CORS, so any page could open
  `/ws` and read live positions. The browser always says whose page it is in `Origin`: `/ws`
  refuses an `Origin` that is neither the gateway's own nor in `cors_origins` (403 at the
  handshake). A client that is not a browser sends no `Origin` and is not affected.
* **Cross-site changes**: a form or a no-cors `fetch` may POST anywhere without a preflight.
  A change (POST, PUT, PATCH, DELETE) with a foreign `Origin` gets 403; one with a body type
  such a page can send without a preflight (a form's, `text/plain`) gets 415: the routes take
  JSON or nothing.

Starlette's TrustedHostMiddleware checks names only (no "any IP literal") and answers in plain
text without counting; this middleware answers `{"detail": ...}` and counts each refusal by
reason (`pcc.gateway.api.refusals`).
"""

from __future__ import annotations

import ipaddress
import json
import socket
from dataclasses import dataclass
from urllib.parse import urlsplit

from pcc.gateway.api.refusals import Refusals

MUTATING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
WS_FORBIDDEN = 1008
JSON_TYPES = ("application/json",)
DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}


def split_host(value: str) -> tuple[str, int | None]:
    """`Host` (or an origin's netloc) -> (lower-case name without brackets, port or None)."""
    value = value.strip().lower()
    if value.startswith("["):  # [::1]:8000
        name, _, rest = value[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    elif value.count(":") == 1:
        name, _, port = value.partition(":")
    else:  # a bare IPv6 address, or no port
        name, port = value, ""
    try:
        return name.rstrip("."), int(port) if port else None
    except ValueError:
        return name.rstrip("."), -1


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


def machine_names() -> list[str]:
    """This machine's own host name and its mDNS form."""
    name = socket.gethostname().strip().lower().rstrip(".")
    return [name, f"{name.split('.')[0]}.local"] if name else []


@dataclass(frozen=True)
class HostRule:
    """Which `Host` names a request may carry (DNS rebinding)."""

    names: frozenset[str]
    suffixes: tuple[str, ...] = ()
    any_name: bool = False

    @classmethod
    def of(cls, allowed: list[str], listen_host: str = "") -> HostRule:
        names = {n.strip().lower().rstrip(".") for n in [*allowed, listen_host, *machine_names()] if n.strip()}
        suffixes = tuple(n[1:] for n in names if n.startswith("*."))
        return cls(frozenset(n for n in names if not n.startswith("*")), suffixes, "*" in names)

    def allows(self, host_header: str | None) -> bool:
        if host_header is None or self.any_name:
            return True  # no Host: HTTP/1.0, not a browser
        name, port = split_host(host_header)
        if port == -1 or not name:
            return False
        if _is_ip(name) or name == "localhost" or name.endswith(".localhost") or name in self.names:
            return True
        return any(name.endswith(suffix) for suffix in self.suffixes)


def same_origin(origin: str, host_header: str | None, scheme: str) -> bool:
    """Whether `Origin` names the gateway itself, as the request's `Host` and scheme do."""
    if not host_header:
        return False
    parts = urlsplit(origin.strip().lower())
    if not parts.scheme or not parts.netloc:
        return False  # "null" (a sandboxed page, a file) and anything unparsable
    o_name, o_port = split_host(parts.netloc)
    h_name, h_port = split_host(host_header)
    web_scheme = {"ws": "http", "wss": "https"}.get(scheme, scheme)
    if parts.scheme != web_scheme:
        return False
    default = DEFAULT_PORTS.get(web_scheme)
    return o_name == h_name and (o_port or default) == (h_port or default)


def _header(scope: dict, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


class BrowserGuard:
    """ASGI middleware: the Host allow-list on everything, the Origin check on /ws and on changes,
    JSON-or-nothing bodies on changes."""

    def __init__(self, app, *, hosts: HostRule, origins: list[str], refusals: Refusals) -> None:
        self.app = app
        self.hosts = hosts
        self.origins = frozenset(o.strip().lower().rstrip("/") for o in origins)
        self.refusals = refusals

    async def __call__(self, scope, receive, send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        refusal = self.refusal(scope)
        if refusal is None:
            await self.app(scope, receive, send)
            return
        status, reason, detail = refusal
        self.refusals.request(reason, f"{status}: {detail}")
        if kind == "websocket":
            await send({"type": "websocket.close", "code": WS_FORBIDDEN, "reason": detail[:120]})
            return
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})

    def refusal(self, scope) -> tuple[int, str, str] | None:
        """(status, reason, detail) when the request is refused, else None."""
        host = _header(scope, b"host")
        if not self.hosts.allows(host):
            return (400, "host", f"Host {host[:100]!r} is not a name of this gateway (allowed_hosts): "
                                 "a page whose name was made to point here (DNS rebinding) gets nothing")
        websocket = scope["type"] == "websocket"
        if not websocket and scope["method"] not in MUTATING_METHODS:
            return None
        origin = _header(scope, b"origin")
        if origin is not None and not self._origin_ok(origin, host, scope):
            what = "/ws" if websocket else "changes"
            return (403, "origin", f"{what} refuse pages of another site (Origin {origin[:100]!r}); "
                                   "list it in cors_origins to allow it")
        if websocket:
            return None
        content_type = _header(scope, b"content-type")
        if content_type is not None:
            media = content_type.split(";", 1)[0].strip().lower()
            if media not in JSON_TYPES and not media.endswith("+json"):
                return (415, "content_type", f"changes take application/json or no body, not {media[:60]!r} "
                                             "(what a cross-site form sends)")
        return None

    def _origin_ok(self, origin: str, host: str | None, scope) -> bool:
        return origin.strip().lower().rstrip("/") in self.origins or same_origin(origin, host, scope.get("scheme", "http"))
