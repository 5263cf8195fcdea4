"""App factory: a FastAPI app built from configuration, so every test builds its own.

The lifespan starts the `Gateway` (database migrations, model load and warm-up, acquisition) and
stops it; a failure at start (no model, a model that does not fit the mesh, a database that is
not there) ends start-up with that message instead of serving a half-working gateway.
"""

from __future__ import annotations

import contextlib
import socket

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from prometheus_client import CollectorRegistry

from pcc import __version__
from pcc.gateway.api import calibration, dashboard, health, model, occupancy, position, ws, zones
from pcc.gateway.api.access import AccessMiddleware, access_policy
from pcc.gateway.api.browser import BrowserGuard, HostRule
from pcc.gateway.api.errors import install_error_handlers
from pcc.gateway.api.limits import BodySizeLimit, ClientSlots
from pcc.gateway.api.metrics import GatewayCollector
from pcc.gateway.api.refusals import Refusals
from pcc.gateway.contract import MeshSpec
from pcc.gateway.service.gateway import Gateway
from pcc.gateway.service.settings import ServeSettings

API_DESCRIPTION = """Positions of a person from passive channel charting on a DW1000 UWB mesh.

`GET /position` (JSON, or SSE with `Accept: text/event-stream`), `WS /ws` (positions and health),
`POST /calibrate`, `GET /calibration`, `GET /health`, `GET /metrics`, zones (`/zones`, `/occupancy`). Mutating endpoints need
`Authorization: Bearer <token>` when the gateway runs with `PCC_API_TOKEN`; beyond loopback every
read needs `PCC_READ_TOKEN` or the API token (unless `--public-read`), `/metrics` excepted."""


def create_app(settings: ServeSettings, mesh: MeshSpec | None = None, *, gateway: Gateway | None = None) -> FastAPI:
    """Build the app around `gateway` (built and started by the caller: `pcc serve`), or around a
    gateway for `mesh` that the lifespan builds, starts and stops (fed by hand: the tests)."""
    if (gateway is None) == (mesh is None):
        raise ValueError("create_app needs a started gateway or the mesh to build one for, not both")

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        gw = gateway or Gateway(settings, mesh)
        own = gateway is None
        if own:
            await gw.start()
        app.state.gateway = gw
        try:
            yield
        finally:
            app.state.gateway = None
            if own:
                await gw.stop()

    # the API description's page from files shipped with fastapi-offline, not from a CDN: a script
    # fetched from elsewhere would run with this origin's rights (positions, the tab's token)
    app = FastAPIOffline(title="pcc-gateway", version=__version__, description=API_DESCRIPTION, lifespan=lifespan)
    app.state.settings = settings
    app.state.gateway = None
    refusals = Refusals()
    app.state.refusals = refusals
    app.state.client_slots = ClientSlots({"ws": settings.ws_max_clients, "sse": settings.sse_max_clients}, refusals)
    registry = CollectorRegistry(auto_describe=True)
    registry.register(GatewayCollector(app))
    app.state.metrics_registry = registry
    for module in (position, ws, calibration, health, model, zones, occupancy, dashboard):
        app.include_router(module.router)
    install_error_handlers(app)
    _document_websocket_messages(app)
    app.mount("/static", StaticFiles(directory=dashboard.STATIC_DIR), name="static")
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes, refusals=refusals)
    policy = access_policy(settings)
    app.state.access = policy
    app.add_middleware(AccessMiddleware, policy=policy, refusals=refusals)
    # before the tokens: a cross-site request is refused whether or not it carries one
    app.add_middleware(BrowserGuard, hosts=HostRule.of(settings.allowed_hosts, settings.host),
                       origins=list(settings.cors_origins), refusals=refusals)
    if settings.cors_origins:  # outermost: a preflight carries no token; closed (no CORS headers) by default
        app.add_middleware(CORSMiddleware, allow_origins=list(settings.cors_origins), allow_credentials=False,
                           allow_methods=["GET", "POST", "PUT", "DELETE"], allow_headers=["Authorization", "Content-Type"])
    return app


def _document_websocket_messages(app: FastAPI) -> None:
    """Add the /ws message models to the OpenAPI components (FastAPI lists only HTTP routes')."""
    from fastapi.openapi.utils import get_openapi

    from pcc.gateway.api.schemas import PositionOut
    from pcc.gateway.service.health import HealthMessage

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for message_model in (HealthMessage, PositionOut):
                model_schema = message_model.model_json_schema(ref_template="#/components/schemas/{model}")
                components.update(model_schema.pop("$defs", {}))
                components.setdefault(message_model.__name__, model_schema)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def listen_socket(host: str, port: int, *, send_buffer_bytes: int = 65536) -> socket.socket:
    """The server's listening socket, with a bounded kernel send buffer.

    Linux gives accepted connections the listener's SO_SNDBUF. Left to autotuning, the kernel
    would buffer up to 4 MB for a client that stopped reading (minutes of stale positions at
    40 Hz) before the server noticed; bounded, that client's own queue starts dropping its oldest
    messages after a few seconds' worth, and it gets fresh ones when it reads again.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if send_buffer_bytes > 0:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, int(send_buffer_bytes))
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        from pcc.errors import UserError

        raise UserError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
    sock.listen(2048)
    sock.set_inheritable(True)
    return sock
