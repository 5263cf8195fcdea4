from __future__ import annotations

from pathlib import Path

import pytest

from tests.support.broker import MOSQUITTO_HOW, Mosquitto, mosquitto_binary
from tests.support.pg import TempPostgres
from tests.support.require import require


@pytest.fixture(scope="session")
def postgres_url():
    server = TempPostgres().start()
    if server.url is None:
        server.stop()
    require("postgresql", server.url is not None, f"a PostgreSQL server: {server.why_not}")
    yield server.url
    server.stop()


@pytest.fixture
def sqlite_url(tmp_path):
    return f"sqlite:///{tmp_path / 'gateway.db'}"


@pytest.fixture
def model_dir(tmp_path):
    from tests.support.gateway import make_model_dir

    return make_model_dir(tmp_path / "model")


@pytest.fixture
def make_server(tmp_path):
    """Start live gateways (real uvicorn, real SQLite file); all are stopped at the end."""
    from pcc.gateway.api.app import create_app
    from pcc.gateway.service.settings import ServeSettings
    from tests.support.gateway import MESH, LiveServer

    servers = []

    def _make(model: Path | None = None, *, mesh=MESH, db: str | None = None, **settings):
        # Hand-fed epochs (helpers.epoch_at) are synthetic noise, not a room: the occupancy detector
        # would learn them as an empty room after a few static seconds. Its own tests turn it on.
        defaults = dict(data_dir=tmp_path, db_url=db or f"sqlite:///{tmp_path / 'gateway.db'}",
                        model_dir=model, health_interval_s=0.2, position_log_flush_s=0.2, presence_detection=False)
        defaults.update(settings)
        s = ServeSettings(**defaults)
        server = LiveServer(create_app(s, mesh)).start()
        servers.append(server)
        return server

    yield _make
    for server in servers:
        server.stop()


@pytest.fixture
def mosquitto(tmp_path):
    """A fresh broker on a free loopback port; skipped (reason `missing: mosquitto ...`) without it."""
    require("mosquitto", mosquitto_binary() is not None, MOSQUITTO_HOW)
    broker = Mosquitto(tmp_path).start()
    yield broker
    broker.stop()
