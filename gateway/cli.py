"""`pcc serve` and `pcc demo` (docs/contract.md, "Command line").

Start-up happens before uvicorn takes over, so a mistake (no model, a model that does not fit the
mesh, an unreachable database, no node answering) ends the command with one clear line instead
of a server that listens but serves nothing.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import logging
import secrets
import signal
import sys
from pathlib import Path

import click

from pcc.errors import UserError
from pcc.gateway.event_loop import loop_factory, loop_name


def _simulated_mesh(settings):
    """The in-process emulated mesh on ephemeral loopback TCP ports; returns (mesh, node overrides)."""
    try:
        from pcc.firmware_protocol.emulator.mesh import EmulatedMesh
    except ImportError as exc:
        raise UserError(f"--simulate needs the emulated nodes (pcc.firmware_protocol.emulator.mesh), which are not available: {exc}") from exc
    mesh = EmulatedMesh(settings.simulate_scenario, settings.simulate_person, seed=settings.simulate_seed)
    urls = mesh.start_tcp("127.0.0.1", 0)
    nodes = [
        {"id": int(n.id), "role": str(n.role), "url": url, "x": float(n.x), "y": float(n.y), "z": float(n.z)}
        for n, url in zip(mesh.source.nodes, urls, strict=True)
    ]
    return mesh, nodes


def with_simulated_room(settings):
    """The settings with the simulated scenario's room where they give none: its floor
    (`room_polygon_m`), its walking zone (`walk_zone_m`) and its door's sweep
    (`presence_ignore_areas_m`). Resolved here, once, so that the service never asks the simulator."""
    from pcc.simulator import load_scenario

    scenario = load_scenario(settings.simulate_scenario)
    (x0, x1), (y0, y1) = scenario.zone.x_m, scenario.zone.y_m
    size_x, size_y = scenario.room.size_m[0], scenario.room.size_m[1]
    room = {
        "room_polygon_m": [[0.0, 0.0], [size_x, 0.0], [size_x, size_y], [0.0, size_y]],
        "walk_zone_m": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
        "presence_ignore_areas_m": [scenario.door.swept_area()] if scenario.door is not None else [],
    }
    given = {"room_polygon_m": bool(settings.room_polygon_m), "walk_zone_m": bool(settings.walk_zone_m),
             "presence_ignore_areas_m": settings.presence_ignore_areas_m is not None}  # [] means none, on purpose
    return settings.model_copy(update={k: v for k, v in room.items() if not given[k]})


class _QuietServer:
    """uvicorn's Server without its own signal capture: it re-raises SIGINT after serving, which
    would surface as a KeyboardInterrupt traceback from the lifespan; `run_gateway` handles the
    signals on the loop instead."""

    def __new__(cls, config):
        import uvicorn

        class Server(uvicorn.Server):
            @contextlib.contextmanager
            def capture_signals(self):
                yield

        return Server(config)


def run_gateway(settings, config_path: Path | None = None, node_urls: str | None = None, *,
                banner: str | None = None, mqtt=None) -> None:
    """Build the mesh, start the gateway, serve HTTP until SIGINT/SIGTERM."""
    from pcc.gateway.acquisition.settings import load_mesh_config
    from pcc.gateway.api.access import access_policy
    from pcc.gateway.api.app import create_app, listen_socket
    from pcc.gateway.api.server import descriptor_budget, quiet_accept_errors, server_config
    from pcc.gateway.contract import MeshSpec
    from pcc.gateway.service.gateway import Gateway

    emulated = None
    overrides: dict = {"node_urls": node_urls}
    if settings.simulate:
        if node_urls:
            raise UserError("--simulate and --node-urls exclude each other: the simulated mesh has its own nodes")
        emulated, nodes = _simulated_mesh(settings)
        settings = with_simulated_room(settings)
        # the simulated nodes' URLs win over PCC_NODE_URLS from the environment
        overrides = {"nodes": nodes, "node_urls": [n["url"] for n in nodes]}
    try:
        mesh_config = load_mesh_config(config_path, **overrides)
        mesh = MeshSpec.from_config(mesh_config)
        access_policy(settings)  # refuse an exposed gateway without tokens before anything starts
        max_connections = descriptor_budget(settings.max_connections)  # below the descriptor limit
        sock = listen_socket(settings.host, settings.port, send_buffer_bytes=settings.send_buffer_bytes)

        new_loop = loop_factory(settings.event_loop)

        def source_factory(sink):
            from pcc.gateway.acquisition.runner import Acquisition

            return Acquisition(mesh_config, on_epoch=sink.on_epoch, on_event=sink.on_event, loop_factory=new_loop)

        # The writer threads, the inference thread (a slow model) and the event loop hold the GIL
        # in turns; with Python's 5 ms default a woken thread can wait several intervals for it.
        sys.setswitchinterval(settings.gil_switch_interval_s)

        host, port = sock.getsockname()[:2]
        # what Home Assistant links to: the listen address as a browser elsewhere reaches it
        from pcc.gateway.service.identity import dashboard_url

        dashboard = dashboard_url(settings.host, port, tls=settings.ssl_certfile is not None)

        async def main() -> None:
            gateway = Gateway(settings, mesh, source_factory=source_factory, mqtt=mqtt, dashboard_url=dashboard)
            await gateway.start()
            try:
                app = create_app(settings, gateway=gateway)
                app.state.gateway = gateway  # started here, so uvicorn runs no lifespan of its own
                config = server_config(app, settings, max_connections=max_connections, lifespan="off")
                server = _QuietServer(config)
                loop = asyncio.get_running_loop()
                quiet_accept_errors(loop)
                for sig in (signal.SIGINT, signal.SIGTERM):  # stop serving, then stop the gateway
                    with contextlib.suppress(NotImplementedError, RuntimeError):
                        loop.add_signal_handler(sig, server.handle_exit, sig, None)
                url = f"{'https' if settings.ssl_certfile else 'http'}://{host}:{port}"
                click.echo(f"pcc gateway listening on {url} (dashboard {url}/, API docs {url}/docs)", err=True)
                t = gateway.estimator.transform
                click.echo(f"model {gateway.model.path} ({gateway.model.sha256[:12]}), "
                           f"{'calibrated from ' + t.source if t else 'uncalibrated'}, "
                           f"database {settings.database_url() if not settings.db_url else 'from --db'}, "
                           f"event loop {loop_name(loop)}", err=True)
                if gateway.mqtt is not None:
                    click.echo(f"mqtt {mqtt.redacted_url()}, topics {gateway.mqtt.topics.base}/... "
                               f"(gateway id {gateway.mqtt.settings.gateway_id})", err=True)
                if banner:
                    click.echo(banner, err=True)
                await server.serve(sockets=[sock])
            finally:
                await gateway.stop()

        with contextlib.suppress(KeyboardInterrupt), asyncio.Runner(loop_factory=new_loop) as runner:
            runner.run(main())
    finally:
        if emulated is not None:
            emulated.stop()


@click.command(name="serve")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="TOML file: the mesh (top level or [mesh]) and the service ([serve])")
@click.option("--simulate/--no-simulate", default=None, help="run the emulated mesh in-process")
@click.option("--node-urls", default=None, help="pyserial URLs of nodes 0, 1, ... in order, comma-separated")
@click.option("--model", "model_dir", type=click.Path(path_type=Path), default=None, help="model directory")
@click.option("--db", "db_url", default=None, help="SQLAlchemy URL (default: a SQLite file in the data directory)")
@click.option("--host", default=None, help="listen address (default 127.0.0.1)")
@click.option("--port", type=click.IntRange(0, 65535), default=None, help="listen port (default 8000; 0 = any free)")
@click.option("--data-dir", type=click.Path(file_okay=False, path_type=Path), default=None, help="default ./data")
@click.option("--person", "simulate_person", default=None, help="with --simulate: who walks (P0, P1, P2)")
@click.option("--seed", "simulate_seed", type=int, default=None, help="with --simulate: the walk's seed")
@click.option("--smoothing/--no-smoothing", default=None, help="constant-velocity Kalman filter on positions")
@click.option("--public-read", is_flag=True, default=None,
              help="beyond loopback, serve positions without a read token (default: PCC_READ_TOKEN needed)")
@click.option("--ssl-certfile", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="TLS certificate (PEM): serve https and wss")
@click.option("--ssl-keyfile", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="TLS private key (PEM), with --ssl-certfile")
@click.option("--mqtt-url", default=None, help="publish to this MQTT broker, mqtt://HOST:PORT (more in [mqtt]; docs/mqtt.md)")
def serve(config_path, simulate, node_urls, model_dir, db_url, host, port, data_dir, simulate_person,
          simulate_seed, smoothing, mqtt_url, public_read, ssl_certfile, ssl_keyfile) -> None:
    """The gateway: mesh -> positions on HTTP, SSE and WebSocket.

    Settings come from the config file, then PCC_* environment variables (PCC_API_TOKEN,
    PCC_READ_TOKEN, PCC_DB_URL, PCC_MODEL_DIR, PCC_NODE_URLS, ...), then these options: each wins
    over the one before. Beyond loopback every read needs PCC_READ_TOKEN or PCC_API_TOKEN unless
    --public-read (docs/api.md, "Access").
    """
    from pcc.gateway.service.settings import load_serve_settings

    _logging()
    settings = load_serve_settings(config_path, simulate=simulate, model_dir=model_dir, db_url=db_url, host=host,
                                   port=port, data_dir=data_dir, simulate_person=simulate_person,
                                   simulate_seed=simulate_seed, smoothing=smoothing, public_read=public_read,
                                   ssl_certfile=ssl_certfile, ssl_keyfile=ssl_keyfile)
    from pcc.gateway.service.mqtt.settings import load_mqtt_settings

    mqtt = load_mqtt_settings(config_path, url=mqtt_url)
    run_gateway(settings, config_path, node_urls, mqtt=mqtt if mqtt.enabled else None)


def missing_for_demo() -> list[str]:
    """What `pcc demo` needs that this checkout does not have yet, in words."""
    missing = []
    for module, what in (
        ("pcc.simulator", "the simulator (simulator/)"),
        ("pcc.firmware_protocol.emulator.mesh", "the emulated nodes (firmware_protocol/emulator/mesh.py)"),
        ("pcc.gateway.acquisition.runner", "the acquisition (gateway/acquisition/runner.py)"),
    ):
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            missing.append(what)
    from pcc.gateway.service.gateway import SHIPPED_MODEL_DIR, find_default_model

    if find_default_model() is None:
        missing.append(f"the shipped model ({SHIPPED_MODEL_DIR}/model.json and model.onnx; `make model` builds it)")
    return missing


@click.command(name="demo")
@click.option("--port", type=click.IntRange(0, 65535), default=8000, show_default=True)
@click.option("--person", default="P1", show_default=True, help="who walks in the simulated office")
def demo(port: int, person: str) -> None:
    """The gateway on the simulated mesh with the shipped model and its calibration, on
    http://127.0.0.1:8000, with a fresh API token (printed)."""
    import os

    from pcc.gateway.service.gateway import find_default_model
    from pcc.gateway.service.settings import load_serve_settings

    missing = missing_for_demo()
    if missing:
        raise UserError("the demo cannot run yet; missing: " + "; ".join(missing))
    _logging()
    token = os.environ.get("PCC_API_TOKEN") or secrets.token_urlsafe(18)
    os.environ["PCC_API_TOKEN"] = token
    settings = load_serve_settings(None, simulate=True, simulate_person=person, model_dir=find_default_model(),
                                   host="127.0.0.1", port=port,
                                   data_dir=Path(os.environ.get("PCC_DATA_DIR", "data/demo")))
    banner = (f"API token (for POST /calibrate and POST /model): {token}\n"
              f"  curl -H 'Authorization: Bearer {token}' -X POST http://127.0.0.1:{port}/calibrate ...\n"
              f"Ctrl-C stops.")
    run_gateway(settings, None, None, banner=banner)


def _logging() -> None:
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
