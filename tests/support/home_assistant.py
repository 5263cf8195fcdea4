"""A real Home Assistant for the tests: the PyPI release in `.venv-ha` (Python 3.13, `.ci/ha-venv.sh`),
headless on a free loopback port, with a configuration directory made here.

Nothing is faked inside it. `configuration.yaml` turns on what the test talks to (`http` on
loopback, `api`, `websocket_api`, `config`, `onboarding`); the owner is made through the
onboarding API, as a person's first visit would (`POST /api/onboarding/users`, then the auth code
for a token at `/auth/token`); the MQTT integration is added through its config flow on the REST
API (`/api/config/config_entries/flow`), pointed at the test's mosquitto. The states, the device
and entity registries and the state changes are read over the REST and WebSocket APIs, and a
button is pressed with the `button.press` service, as the frontend would.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import httpx

from tests.support.broker import free_port

REPO = Path(__file__).resolve().parents[2]
VENV = REPO / ".venv-ha"
HASS = VENV / "bin" / "hass"
HOW = "Home Assistant 2025.4.4 on Python 3.13 in .venv-ha: `make ha-venv` (.ci/ha-venv.sh; make test runs it)"
CLIENT_ID = "http://127.0.0.1/"  # the OAuth client id; any URL works for a token of our own

CONFIGURATION = """\
homeassistant:
  name: pcc-test
  latitude: 52.52
  longitude: 13.40
  elevation: 34
  unit_system: metric
  time_zone: UTC
  country: DE
  currency: EUR
  language: en
http:
  server_host: 127.0.0.1
  server_port: {port}
api:
websocket_api:
config:
onboarding:
logger:
  default: warning
"""


def available() -> bool:
    return HASS.exists()


@dataclass
class StateChange:
    entity_id: str
    state: str | None  # None: the entity was removed
    attributes: dict
    t_mono: float


class HomeAssistant:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.config = folder / "ha-config"
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None
        self.token: str | None = None
        self.started_s: float | None = None
        self.changes: list[StateChange] = []
        self._lock = threading.Lock()
        self._events: threading.Thread | None = None
        self._stop_events = threading.Event()

    # ----- life cycle ------------------------------------------------------------------------
    def start(self, timeout_s: float = 180.0) -> HomeAssistant:
        self.config.mkdir(parents=True, exist_ok=True)
        (self.config / "configuration.yaml").write_text(CONFIGURATION.format(port=self.port))
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("VIRTUAL_ENV", None)
        t0 = time.monotonic()
        self._log = (self.folder / "hass.stdout").open("w")
        # --skip-pip: every requirement is installed already; nothing is fetched while testing
        self.proc = subprocess.Popen([str(HASS), "-c", str(self.config), "--skip-pip"], stdout=self._log,
                                     stderr=subprocess.STDOUT, env=env, start_new_session=True)
        deadline = t0 + timeout_s
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"Home Assistant exited ({self.proc.returncode}): {self.log()[-3000:]}")
            try:
                if httpx.get(self.base + "/api/onboarding", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise TimeoutError(f"Home Assistant did not answer within {timeout_s:g} s: {self.log()[-3000:]}")
            time.sleep(0.25)
        self.started_s = time.monotonic() - t0
        self._onboard()
        return self

    def _onboard(self) -> None:
        """The owner, as the onboarding page makes it, and a token for them."""
        r = httpx.post(self.base + "/api/onboarding/users", json={
            "client_id": CLIENT_ID, "name": "Test", "username": "test", "password": "pcc-test-password",
            "language": "en"}, timeout=30)
        r.raise_for_status()
        r = httpx.post(self.base + "/auth/token", data={"grant_type": "authorization_code", "code": r.json()["auth_code"],
                                                        "client_id": CLIENT_ID}, timeout=30)
        r.raise_for_status()
        self.token = r.json()["access_token"]

    def add_mqtt(self, port: int) -> dict:
        """The MQTT integration through its config flow, as Settings > Devices > Add would."""
        flow = self._post("/api/config/config_entries/flow", {"handler": "mqtt", "show_advanced_options": False})
        assert flow["type"] == "form" and flow["step_id"] == "broker", flow
        done = self._post(f"/api/config/config_entries/flow/{flow['flow_id']}", {"broker": "127.0.0.1", "port": port})
        assert done["type"] == "create_entry" and done["result"]["state"] == "loaded", done
        return done

    def stop(self) -> None:
        self._stop_events.set()
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        if self._events is not None:
            self._events.join(5)
        if getattr(self, "_log", None):
            self._log.close()

    def log(self) -> str:
        path = self.config / "home-assistant.log"
        text = path.read_text(errors="replace") if path.exists() else ""
        out = self.folder / "hass.stdout"
        return text + (out.read_text(errors="replace") if out.exists() else "")

    # ----- REST -------------------------------------------------------------------------------
    @property
    def _headers(self) -> dict:
        return {"Authorization": f"Bearer {self.token}"}

    def _post(self, path: str, body: dict) -> dict:
        r = httpx.post(self.base + path, json=body, headers=self._headers, timeout=30)
        assert r.status_code < 300, (path, r.status_code, r.text)
        return r.json()

    def states(self) -> dict[str, dict]:
        r = httpx.get(self.base + "/api/states", headers=self._headers, timeout=30)
        r.raise_for_status()
        return {s["entity_id"]: s for s in r.json()}

    def state(self, entity_id: str) -> dict | None:
        r = httpx.get(f"{self.base}/api/states/{entity_id}", headers=self._headers, timeout=30)
        return None if r.status_code == 404 else r.json()

    def press(self, entity_id: str) -> None:
        self._post("/api/services/button/press", {"entity_id": entity_id})

    def wait_state(self, entity_id: str, predicate, timeout_s: float = 20.0) -> dict:
        deadline = time.monotonic() + timeout_s
        last = None
        while time.monotonic() < deadline:
            last = self.state(entity_id)
            if last is not None and predicate(last):
                return last
            time.sleep(0.1)
        raise AssertionError(f"{entity_id} did not reach the state within {timeout_s:g} s; last: {last}")

    # ----- WebSocket ------------------------------------------------------------------------------
    @contextlib.contextmanager
    def _ws(self):
        from websockets.sync.client import connect

        with connect(f"ws://127.0.0.1:{self.port}/api/websocket", open_timeout=10, max_size=2**24) as ws:
            assert json.loads(ws.recv(10))["type"] == "auth_required"
            ws.send(json.dumps({"type": "auth", "access_token": self.token}))
            assert json.loads(ws.recv(10))["type"] == "auth_ok"
            yield ws

    def ws_call(self, message_type: str, **fields) -> list | dict:
        """One WebSocket command (`config/device_registry/list`, ...) and its result."""
        with self._ws() as ws:
            ws.send(json.dumps({"id": 1, "type": message_type, **fields}))
            while True:
                reply = json.loads(ws.recv(30))
                if reply.get("id") == 1 and reply.get("type") == "result":
                    assert reply["success"], reply
                    return reply["result"]

    def record_state_changes(self, prefix: str) -> None:
        """From now on keep every state change of the entities whose id contains `prefix`, as Home
        Assistant's own event bus announces them (the history a user would see)."""
        ready = threading.Event()

        def run() -> None:
            with self._ws() as ws:
                ws.send(json.dumps({"id": 1, "type": "subscribe_events", "event_type": "state_changed"}))
                ready.set()
                while not self._stop_events.is_set():
                    try:
                        m = json.loads(ws.recv(0.5))
                    except TimeoutError:
                        continue
                    except Exception:  # Home Assistant stopping
                        return
                    if m.get("type") != "event":
                        continue
                    data = m["event"]["data"]
                    if prefix not in data["entity_id"]:
                        continue
                    new = data.get("new_state")
                    with self._lock:
                        self.changes.append(StateChange(data["entity_id"], None if new is None else new["state"],
                                                        {} if new is None else new["attributes"], time.monotonic()))

        self._events = threading.Thread(target=run, daemon=True, name="ha-state-changes")
        self._events.start()
        assert ready.wait(15), "could not subscribe to Home Assistant's state changes"

    def history(self, entity_id: str) -> list[StateChange]:
        with self._lock:
            return [c for c in self.changes if c.entity_id == entity_id]
