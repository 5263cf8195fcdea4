"""End to end over loopback: `pcc emulate` (truth CSV) -> `pcc serve --mqtt-url` (shipped model) ->
a real mosquitto -> a real MQTT subscriber.

One run, in phases, to keep the suite short: discovery and the position rate; a zone created through
the API and its enter/exit events compared with the emulator's true path; the broker stopped for a
few seconds (the gateway keeps its 40 Hz, the publisher reconnects and delivers the events of the
outage to a subscriber whose session survived it); finally the gateway is killed and the broker publishes its `offline` last will.
"""

from __future__ import annotations

import json
import signal
import threading
import time

import httpx
import pytest

from pcc.gateway.service.gateway import find_default_model
from tests.support.accuracy import read_truth, score
from tests.support.broker import MOSQUITTO_HOW, Mosquitto, Recorder, mosquitto_binary, retained
from tests.support.procs import start_emulator, start_gateway, wait_for_position
from tests.support.require import require
from tests.support.zones import DWELL_S, QUADRANTS, matched, rule_events

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone

#: above this live error the shipped model does not fit the emulator (it needs `make model`)
MODEL_MAE_LIMIT_M = 0.5

GW = "e2e"
BASE = f"pcc/{GW}"
DISCOVERY = f"homeassistant/device/{GW}/config"
TOKEN = "mqtt-e2e"
# besides the quadrants (tests/support/zones.py), the plain polygon test on the left half: events
# whatever the model's accuracy, for the replay
RAW = {"name": "raw", "polygon": [[3.4, 1.8], [5.9, 1.8], [5.9, 5.8], [3.4, 5.8]], "margin_m": 0.0, "dwell_s": 0.0}


class _WsPositions(threading.Thread):
    """Every position the gateway streams on /ws, for replaying the rule on exactly what it saw."""

    def __init__(self, ws_url: str) -> None:
        super().__init__(daemon=True)
        self.url, self.positions, self.stop = ws_url, [], threading.Event()
        self.ready = threading.Event()

    def run(self) -> None:
        from websockets.sync.client import connect

        with connect(self.url, open_timeout=10) as ws:
            self.ready.set()
            while not self.stop.is_set():
                try:
                    m = json.loads(ws.recv(timeout=0.5))
                except TimeoutError:
                    continue
                if m.get("type") == "position":
                    self.positions.append(m)


def _position_rate(base: str, seconds: float) -> float:
    """Superframes the gateway turned into positions per second, from its own counter."""
    def published() -> tuple[int, float]:
        n = int(httpx.get(base + "/health", timeout=5).json()["positions"]["published"])
        return n, time.monotonic()

    n0, t0 = published()
    time.sleep(seconds)
    n1, t1 = published()
    return (n1 - n0) / (t1 - t0)


@pytest.fixture(scope="module")
def e2e(tmp_path_factory):
    require("mosquitto", mosquitto_binary() is not None, MOSQUITTO_HOW)
    model = find_default_model()
    require("shipped-model", model is not None, "models/pretrained/ (`make model`)")
    work = tmp_path_factory.mktemp("mqtt_e2e")
    broker = Mosquitto(work, persistent=True).start()
    config = work / "gateway.toml"
    config.write_text(f'[mqtt]\ngateway_id = "{GW}"\nreconnect_min_s = 0.2\nreconnect_max_s = 1.0\n')
    emu, urls = start_emulator(person="P1", seed=4, truth_out=work / "truth.csv")
    gw = None
    try:
        gw, base = start_gateway(urls, model, work, token=TOKEN,
                                 extra=["--config", str(config), "--mqtt-url", broker.url])
        wait_for_position(base, 60, poll_s=0.1)
        yield {"base": base, "broker": broker, "gw": gw, "work": work}
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()
        broker.stop()


def test_mqtt_end_to_end(e2e):
    base, broker, work = e2e["base"], e2e["broker"], e2e["work"]
    rec = Recorder(broker.port, session="e2e-recorder")  # its session outlives the broker's restart
    try:
        # discovery (retained, so a subscriber that comes late still gets it) and availability
        doc = json.loads(rec.wait_for(DISCOVERY).payload)
        assert {"occupancy", "x", "y", "quality", "zone_event"} <= set(doc["components"])
        assert retained(broker.port, f"{BASE}/status") == "online"

        stream = _WsPositions(base.replace("http", "ws") + "/ws")
        stream.start()
        assert stream.ready.wait(10)
        # zones through the API: discovery gains their binary_sensors
        zones = []
        for body in [*QUADRANTS, RAW]:
            r = httpx.post(base + "/zones", json=body, headers={"Authorization": f"Bearer {TOKEN}"})
            assert r.status_code == 201, r.text
            zones.append(r.json())
        ids = [z["id"] for z in zones]
        t_zones = time.time()  # every zone is in the gateway's tracker from here on
        rec.wait_for(DISCOVERY, lambda m: {f"zone_{i}" for i in ids} <= set(json.loads(m.payload)["components"]), 10)
        zone_id = ids[0]
        t_zone = time.time()

        # positions at the default 2 Hz, each a position object with x/y in metres
        n0, t0 = len(rec.on(f"{BASE}/position")), time.monotonic()
        time.sleep(5.0)
        sent = rec.on(f"{BASE}/position")[n0:]
        rate = len(sent) / (time.monotonic() - t0)
        assert 1.6 <= rate <= 2.4, rate
        last = json.loads(sent[-1].payload)
        assert last["calibrated"] and isinstance(last["x"], float) and "zones" in last
        assert retained(broker.port, f"{BASE}/occupancy") == "ON"

        # the broker goes away for 5 s: the gateway keeps 40 Hz, the publisher counts what it drops
        rate_before = _position_rate(base, 2.0)
        broker.stop()
        t_down_wall = time.time()
        rate_during = _position_rate(base, 5.0)
        health = httpx.get(base + "/health").json()
        print(f"positions/s with the broker: {rate_before:.2f}, while it was away: {rate_during:.2f}")
        assert rate_during >= 38.5 or rate_during >= rate_before - 0.5, (rate_before, rate_during)
        assert health["mqtt"]["connected"] is False and health["mqtt"]["dropped"]["disconnected"] >= 5
        broker.start()
        deadline = time.monotonic() + 10
        while not httpx.get(base + "/health").json()["mqtt"]["connected"]:
            assert time.monotonic() < deadline, "the publisher did not reconnect"
            time.sleep(0.1)
        # caught up: positions flow again (tests/gateway/api/test_mqtt_broker.py shows the retained states
        # re-sent to a broker that lost them)
        n_positions = len(rec.on(f"{BASE}/position"))
        deadline = time.monotonic() + 10
        while len(rec.on(f"{BASE}/position")) <= n_positions:
            assert time.monotonic() < deadline, "no position after the broker came back"
            time.sleep(0.1)
        assert retained(broker.port, f"{BASE}/status") == "online"
        assert retained(broker.port, f"{BASE}/zone/{zone_id}/occupancy") in ("ON", "OFF")
        assert json.loads(retained(broker.port, DISCOVERY))["components"][f"zone_{zone_id}"]["platform"] == "binary_sensor"
        time.sleep(14.0)  # more of the walk, for the events
        t_end = time.time()

        stream.stop.set()
        stream.join(5)
        window = (t_zone + DWELL_S + 0.5, t_end - 2.0)
        stored = [e for z in ids for e in httpx.get(f"{base}/zones/{z}/events", params={"start": t_zone}).json()]
        got = sorted((e["zone"], e["event"], e["t"]) for e in stored if window[0] <= e["t"] <= window[1])
        # the events of the outage and after it reached the broker once it was back
        mqtt_events = {(e["zone"], e["event"], e["t"]) for e in (json.loads(m.payload) for m in rec.on(f"{BASE}/event"))}
        # (the last second's events may still be on their way when the recorder is read)
        assert {(e["zone"], e["event"], e["t"]) for e in stored if t_down_wall <= e["t"] <= t_end - 1.0} <= mqtt_events

        # the rule replayed on the positions the gateway streamed gives the events it stored
        seen = [(p["t"], (p["x"], p["y"]) if p.get("present", True) and p["x"] is not None else None)
                for p in stream.positions]
        replay = rule_events(seen, zones, t_zones, *window)
        print(f"zone events: gateway {len(got)}, the rule on its positions {len(replay)}, "
              f"matched {matched(replay, got, 0.3)}")
        assert len(replay) >= 2, "the plain-test zone should see the walk cross its edge"
        assert matched(replay, got, 0.3) >= 0.9 * len(replay) and matched(got, replay, 0.3) >= 0.9 * len(got)

        # killed without a goodbye: the broker publishes the last will
        e2e["gw"].proc.send_signal(signal.SIGKILL)
        e2e["gw"].proc.wait(10)
        rec.wait_for(f"{BASE}/status", lambda m: m.payload == "offline", timeout_s=60)
        assert retained(broker.port, f"{BASE}/status") == "offline"

        # and against the emulator's true path, as far as the model's accuracy allows
        truth_path = read_truth(work / "truth.csv")
        quadrants = zones[:len(QUADRANTS)]
        got = [e for e in got if e[0] in {z["id"] for z in quadrants}]
        truth = rule_events([(t, (x, y)) for t, x, y in truth_path], quadrants, t_zones, *window)
        live = score([p for p in stream.positions if p["x"] is not None and p["t"] >= t_zones], truth_path)
        found, real = matched(truth, got, 1.5), matched(got, truth, 1.5)
        print(f"live MAE {live['mae_m']} m; truth {[(z, e, round(t - t_zone, 1)) for z, e, t in truth]}; "
              f"found {found} of {len(truth)} true events, {real} of {len(got)} real")
        if live["mae_m"] > MODEL_MAE_LIMIT_M:
            pytest.xfail(f"the shipped model's live MAE on this emulator is {live['mae_m']} m "
                         f"(> {MODEL_MAE_LIMIT_M} m): it does not fit the simulator any more; retrain (make model)")
        assert len(truth) >= 3, "the walk should cross the quadrants' edges a few times in 30 s"
        # the shipped model's error (MAE about 0.2 m) against a 0.3 m margin: a short visit close
        # to an edge can go unnoticed, so not every true event is found, and a stretch of a second
        # near an edge can read as the neighbouring quadrant. Over the 16 drawn-day recordings of
        # bench/compare_served_mean.py (552 true events) the served positions find 88 % of the true
        # events and 92 % of theirs are real; here about 7 events in 30 s, of which one unlucky
        # stretch makes two unreal: at least 60 % real and half found (a broken chain gives none)
        assert found >= 0.5 * len(truth) and real >= 0.6 * len(got)
    finally:
        rec.close()
