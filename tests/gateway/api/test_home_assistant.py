"""A real Home Assistant against the gateway, as a user would set it up (issue 31).

Home Assistant 2025.4.4 from PyPI (.venv-ha, Python 3.13) with its MQTT integration on a real
mosquitto; `pcc emulate` and `pcc serve --mqtt-url` (the shipped model) as subprocesses, the
gateway id left to the gateway (made once, kept in the data directory). In phases, one Home
Assistant start for all of them:

1. an empty room (`pcc emulate --person none`), no empty room known: Home Assistant shows the
   occupancy unknown, then off once learnt, never on; the position sensors unavailable. The
   "Capture empty room" button pressed in Home Assistant captures it (done, kept in the data
   directory). Device and entity registries: ids, names, categories, the device's info. SIGKILL:
   unavailable at once (the broker's last will).
2. the walker (`pcc emulate --person P1`, truth CSV), the same data directory: the same device
   (identity kept), the room known at once (on within seconds, no learning), zones made over HTTP
   appear and follow the walk (against the truth), diagnostics; the button pressed with the walker
   in the room: refused, the kept empty room unchanged. SIGTERM: unavailable.
"""

from __future__ import annotations

import hashlib
import json
import re
import signal
import time

import httpx
import numpy as np
import pytest
from shapely.geometry import Polygon

from pcc import __version__
from pcc.gateway.service.gateway import find_default_model
from tests.support.accuracy import read_truth
from tests.support.broker import MOSQUITTO_HOW, Mosquitto, Recorder, mosquitto_binary
from tests.support.home_assistant import HOW, HomeAssistant, available
from tests.support.procs import start_emulator, start_gateway, wait_for_position
from tests.support.require import require

pytestmark = pytest.mark.realtime  # Home Assistant's and the gateway's clocks, availability deadlines: run alone

TOKEN = "ha-test"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
LEFT_HALF = [[3.4, 1.8], [5.9, 1.8], [5.9, 5.8], [3.4, 5.8]]  # of the office's walking zone (x 3.4-8.4, y 1.8-5.8)
#: availability after a kill: the broker publishes the last will when the socket closes
UNAVAILABLE_WITHIN_S = 3.0


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    require("mosquitto", mosquitto_binary() is not None, MOSQUITTO_HOW)
    require("homeassistant", available(), HOW)
    model = find_default_model()
    require("shipped-model", model is not None, "models/pretrained/ (`make model`)")
    work = tmp_path_factory.mktemp("home_assistant")
    broker = Mosquitto(work).start()
    ha = HomeAssistant(work)
    recorder = None
    try:
        ha.start()
        ha.add_mqtt(broker.port)
        recorder = Recorder(broker.port)
        config = work / "gateway.toml"
        config.write_text("[mqtt]\nreconnect_min_s = 0.2\nreconnect_max_s = 1.0\ndiagnostics_interval_s = 2\n")
        yield {"ha": ha, "broker": broker, "recorder": recorder, "work": work, "model": model, "config": config,
               "data": work / "data", "shared": {}}
    finally:
        if recorder is not None:
            recorder.close()
        ha.stop()
        broker.stop()


def _gateway(world, urls):
    return start_gateway(urls, world["model"], world["data"], token=TOKEN,
                         extra=["--config", str(world["config"]), "--mqtt-url", world["broker"].url])


def _unavailable_after(ha, gw, sig: int, entity: str, within_s: float) -> None:
    """Signal the gateway; Home Assistant shows `entity` unavailable within `within_s`."""
    gw.proc.send_signal(sig)
    t_signal = time.monotonic()
    ha.wait_state(entity, lambda s: s["state"] == "unavailable", 10)
    assert time.monotonic() - t_signal <= within_s
    gw.proc.wait(15)
    gw.stop()


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_home_assistant_sees_an_honest_device(world):
    ha, recorder, data = world["ha"], world["recorder"], world["data"]
    print(f"Home Assistant answered after {ha.started_s:.1f} s")
    ha.record_state_changes("pcc_")

    # ----- 1. an empty room, nothing known yet ------------------------------------------------
    emu, urls = start_emulator(person="none", seed=3)
    gw = None
    try:
        t_gw = time.monotonic()
        gw, base = _gateway(world, urls)
        gid = (data / "gateway_id").read_text().strip()
        assert re.fullmatch(r"[0-9a-f]{10}", gid), gid
        e = {name: f"{platform}.pcc_{gid}_{name}" for platform, names in {
            "binary_sensor": ["occupancy", "mesh", "empty_room_problem"],
            "sensor": ["x", "y", "quality", "links_up", "superframe_rate", "node_losses", "inference_latency",
                       "environment_change", "empty_room", "capture"],
            "button": ["capture_empty_room", "restart_acquisition"], "event": ["zone_event"]}.items() for name in names}
        occupancy = e["occupancy"]
        first = ha.wait_state(occupancy, lambda s: s["state"] != "unavailable", 20)  # discovered, available
        t_entities = time.monotonic() - t_gw
        assert first["state"] in ("unknown", "off"), first  # not known yet: never a person
        assert ha.state(e["x"])["state"] == "unavailable" and ha.state(e["quality"])["state"] == "unavailable"
        ha.wait_state(occupancy, lambda s: s["state"] == "off", 40)  # learnt: empty
        assert ha.wait_state(e["empty_room"], lambda s: s["state"] == "known", 10)
        said = [c.state for c in ha.history(occupancy)]
        assert "on" not in said, said
        print(f"occupancy in Home Assistant over the empty start: {said}; entities {t_entities:.1f} s after start")

        # the button in Home Assistant: the command reaches the gateway, the capture is kept
        ha.press(e["capture_empty_room"])
        ha.wait_state(e["capture"], lambda s: s["state"] == "capturing", 10)
        ha.wait_state(e["capture"], lambda s: s["state"] == "done", 20)
        health = httpx.get(base + "/health").json()
        assert health["occupancy"]["capture"]["state"] == "done" and health["mqtt"]["commands"] == {"capture_empty_room": 1}
        assert (data / "empty_room.npz").is_file()
        kept = _sha(data / "empty_room.npz")

        # the device and its entities, as Home Assistant registered them
        devices = [d for d in ha.ws_call("config/device_registry/list") if ["mqtt", f"pcc_{gid}"] in d["identifiers"]]
        assert len(devices) == 1, devices
        device = devices[0]
        assert (device["manufacturer"], device["sw_version"], device["serial_number"]) == ("pcc-gateway", __version__, gid)
        assert device["configuration_url"] == base + "/" and device["name"] == f"PCC gateway {gid}"
        registry = {r["entity_id"]: r for r in ha.ws_call("config/entity_registry/list") if r["device_id"] == device["id"]}
        assert set(e.values()) <= set(registry), sorted(set(e.values()) - set(registry))
        assert registry[e["quality"]]["entity_category"] == "diagnostic"
        assert registry[e["links_up"]]["entity_category"] == "diagnostic"
        assert registry[e["capture_empty_room"]]["entity_category"] == "config"
        assert registry[occupancy]["entity_category"] is None and registry[e["x"]]["entity_category"] is None
        assert ha.state(e["x"])["attributes"].get("state_class") is None  # no statistics of coordinates
        assert ha.state(e["restart_acquisition"])["attributes"]["device_class"] == "restart"
        world["shared"].update(gid=gid, device_id=device["id"])

        # killed: the broker's last will, and every entity unavailable
        _unavailable_after(ha, gw, signal.SIGKILL, occupancy, UNAVAILABLE_WITHIN_S)
        assert ha.state(e["links_up"])["state"] == "unavailable"
        gw = None
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()

    # ----- 2. the walker, the room known -------------------------------------------------------
    emu, urls = start_emulator(person="P1", seed=4, truth_out=world["work"] / "truth.csv")
    gw = None
    try:
        t_start = time.monotonic()
        gw, base = _gateway(world, urls)
        assert (data / "gateway_id").read_text().strip() == gid  # the identity is kept
        ha.wait_state(occupancy, lambda s: s["state"] == "on", 30)
        t_on = time.monotonic() - t_start
        health = httpx.get(base + "/health").json()["occupancy"]
        assert health["background"] == "known" and health["relearns"] == 0, health  # bootstrapped, not learnt
        devices = [d for d in ha.ws_call("config/device_registry/list") if ["mqtt", f"pcc_{gid}"] in d["identifiers"]]
        assert [d["id"] for d in devices] == [world["shared"]["device_id"]]  # the same device, not a new one
        wait_for_position(base, 30, present=True)

        # zones over HTTP: Home Assistant gains them, and they follow the walk
        zone_ids = {}
        # the whole room as the gateway knows it (the nodes' outline grown by 1 m), less its rounding
        outline = Polygon(httpx.get(base + "/mesh").json()["room"]).buffer(-0.05).simplify(0.01)
        room = [list(xy) for xy in outline.exterior.coords[:-1]]
        for name, polygon, margin, dwell in (("room", room, 0.0, 0.5), ("left", LEFT_HALF, 0.2, 1.0)):
            r = httpx.post(base + "/zones", json={"name": name, "polygon": polygon, "margin_m": margin, "dwell_s": dwell},
                           headers=AUTH)
            assert r.status_code == 201, r.text
            zone_ids[name] = r.json()["id"]
        room_zone = f"binary_sensor.pcc_{gid}_zone_{zone_ids['room']}"
        state = ha.wait_state(room_zone, lambda s: s["state"] == "on", 15)
        assert state["attributes"]["friendly_name"] == f"PCC gateway {gid} room occupancy"
        event = ha.wait_state(e["zone_event"], lambda s: s["attributes"].get("event_type") == "enter", 15)
        assert event["attributes"]["zone_name"] in zone_ids and event["attributes"]["zone_id"] in zone_ids.values()

        time.sleep(6.0)  # more of the walk
        states = ha.states()
        gw_zones = httpx.get(base + "/occupancy").json()
        truth = read_truth(world["work"] / "truth.csv")
        assert len(truth) > 200 and np.isfinite(truth[-200:, 1:]).all()  # the walker is in the room throughout
        assert states[occupancy]["state"] == "on" and gw_zones["present"] is True
        for name, zid in zone_ids.items():  # Home Assistant shows what the gateway says
            ha_state = states[f"binary_sensor.pcc_{gid}_zone_{zid}"]["state"]
            assert ha_state == ("on" if gw_zones["zones"][str(zid)] else "off"), (name, ha_state, gw_zones)
        assert states[room_zone]["state"] == "on"  # and the truth: the walker is always in the room
        x, y = float(states[e["x"]]["state"]), float(states[e["y"]]["state"])
        assert -2.0 <= x <= 13.0 and -2.0 <= y <= 10.0, (x, y)
        assert states[e["x"]]["attributes"]["unit_of_measurement"] == "m"
        assert 0 <= float(states[e["quality"]]["state"]) <= 100
        assert states[e["links_up"]]["state"] == "14" and float(states[e["superframe_rate"]]["state"]) >= 30
        assert float(states[e["inference_latency"]]["state"]) > 0
        assert states[e["mesh"]]["state"] == "off", states[e["mesh"]]["attributes"]
        assert states[e["empty_room_problem"]]["state"] == "off", states[e["empty_room_problem"]]["attributes"]
        assert states[e["empty_room"]]["state"] == "known"
        after_start = [c.state for c in ha.history(occupancy) if c.t_mono >= t_start]
        assert "off" not in after_start, after_start  # the walker is seen from the start, and never lost
        print("what Home Assistant shows (entity, category, state, unit):")
        for r in sorted(registry.values(), key=lambda r: (r["entity_category"] or "", r["entity_id"])):
            st = states.get(r["entity_id"], {})
            print(f"  {r['entity_id']} | {r['entity_category'] or 'main'} | {st.get('state')} | "
                  f"{st.get('attributes', {}).get('unit_of_measurement', '')}")
        people = f"sensor.pcc_{gid}_people"
        world["shared"]["people"] = (states.get(people), truth)
        print(f"occupancy on {t_on:.1f} s after the restart; history since: {after_start}")

        # the button with the walker in the room: refused, and the kept empty room unchanged
        ha.press(e["capture_empty_room"])
        refused = ha.wait_state(e["capture"], lambda s: s["state"] == "refused", 20)
        assert "not an empty room" in refused["attributes"]["reason"], refused
        assert _sha(data / "empty_room.npz") == kept
        assert ha.state(occupancy)["state"] == "on"

        # "Restart acquisition": a new acquisition (its clock from zero), the superframes go on
        running_s = httpx.get(base + "/health").json()["superframe"]["running_s"]
        ha.press(e["restart_acquisition"])
        deadline = time.monotonic() + 20
        while True:
            h = httpx.get(base + "/health").json()
            if h["mqtt"]["commands"].get("restart_acquisition") == 1 and h["superframe"] is not None \
                    and h["superframe"]["running_s"] < running_s and h["superframe"]["rate_hz"] > 30:
                break
            assert time.monotonic() < deadline, h["superframe"]
            time.sleep(0.2)
        ha.wait_state(e["links_up"], lambda s: s["state"] == "14", 15)

        # a clean stop: `offline`, unavailable (the gateway's own shutdown comes first)
        _unavailable_after(ha, gw, signal.SIGTERM, occupancy, UNAVAILABLE_WITHIN_S + 3.0)
        gw = None
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()

    # what the gateway sent is what Home Assistant took: no discovery or template errors in its log
    problems = [line for line in ha.log().splitlines()
                if re.search(r"(ERROR|WARNING) \(\w+\) \[homeassistant\.components\.(mqtt|sensor|binary_sensor|button|event)",
                             line)]
    assert not problems, problems[:5]
    assert json.loads(recorder.on(f"homeassistant/device/{gid}/config")[-1].payload)["device"]["serial_number"] == gid


def test_home_assistant_shows_the_people_count(world):
    """The people count (issue 30) as Home Assistant shows it: one walker, so 1."""
    shared = world["shared"]
    if "people" not in shared:
        pytest.fail("the Home Assistant run above did not reach the walker, where the people count is read")
    state, truth = shared["people"]
    assert state is not None, "Home Assistant has no people sensor from the gateway's discovery"
    assert state["state"] == "1", state  # one walker, as the emulator's truth says
