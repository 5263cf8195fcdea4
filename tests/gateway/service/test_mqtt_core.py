"""The MQTT publisher's pure parts: throttle, outbox, discovery document, settings."""

from __future__ import annotations

import json

import pytest

from pcc.errors import UserError
from pcc.gateway.service.events import OccupancyEvent, ZoneEvent
from pcc.gateway.service.mqtt.discovery import ZoneRef, discovery_payload, discovery_topic
from pcc.gateway.service.mqtt.publisher import Outbox, Throttle
from pcc.gateway.service.mqtt.settings import MqttSettings, load_mqtt_settings
from pcc.gateway.service.mqtt.topics import Topics
from tests.support.gateway import position_event

TOPICS = Topics("pcc", "gw")


@pytest.mark.parametrize(("rate_hz", "expected"), [(2.0, 20), (5.0, 50), (1.0, 10), (40.0, 400)])
def test_throttle_keeps_the_rate_on_a_jittery_40hz_clock(rate_hz, expected):
    import numpy as np

    t = np.arange(400) / 40.0 + np.random.default_rng(0).uniform(-0.004, 0.004, 400)
    throttle = Throttle(rate_hz, 40.0)
    assert sum(throttle.due(float(x)) for x in t) == expected


def test_throttle_restarts_after_a_gap_or_a_clock_step_back():
    throttle = Throttle(2.0)
    assert throttle.due(100.0) and not throttle.due(100.2) and throttle.due(100.5)
    assert throttle.due(200.0)  # a gap: the next item is due at once
    assert throttle.due(50.0)  # the clock went back


def _pos(t, x=1.0, zones=(), present=True):
    return position_event(int(t * 40), t, x=x, zones=zones, present=present)


def test_outbox_occupancy_on_change_retained_and_positions_throttled():
    box = Outbox(TOPICS, position_rate_hz=2.0)
    box.connected = True
    box.set_zones([ZoneRef(1, "desk")])
    for i in range(40):
        box.on_event(_pos(1000 + i / 40, zones=[]))
    out = box.take()
    retained = [(o.topic, o.payload) for o in out if o.retain]
    assert retained == [("pcc/gw/zone/1/occupancy", "OFF"), ("pcc/gw/occupancy", "ON")]
    assert [o.topic for o in out if not o.retain] == ["pcc/gw/position"] * 2
    assert box.take() == []
    # unchanged state sends nothing; the position's `present` decides, not its coordinates
    box.on_event(_pos(1001.0, zones=[]))
    box.on_event(_pos(1001.025, present=False, zones=[]))
    assert [(o.topic, o.payload) for o in box.take() if o.retain] == [("pcc/gw/occupancy", "OFF")]
    box.on_event(OccupancyEvent(True, 1001.05))
    assert [(o.topic, o.payload) for o in box.take()] == [("pcc/gw/occupancy", "ON")]


def test_outbox_people_retained_on_change_and_zones_unknown_while_two_or_more():
    box = Outbox(TOPICS, position_rate_hz=2.0)
    box.connected = True
    box.set_zones([ZoneRef(1, "desk")])
    box.take()
    box.on_event(position_event(1, 1000.0, x=None, zones=[]))  # not counted: the people topic is left alone
    assert [o.topic for o in box.take() if o.retain] == ["pcc/gw/occupancy", "pcc/gw/zone/1/occupancy"]
    box.on_event(position_event(2, 1000.025, zones=[1], people=1))
    assert [(o.topic, o.payload) for o in box.take() if o.retain] == [("pcc/gw/people", "1"),
                                                                         ("pcc/gw/zone/1/occupancy", "ON")]
    box.on_event(position_event(3, 1000.05, zones=[1], people=1))
    assert [o for o in box.take() if o.retain] == []  # unchanged: nothing
    # two or more: the count says so, the zone's occupancy is unknown (Home Assistant's "None")
    box.on_event(position_event(4, 1000.075, x=None, zones=None, people=2))
    assert [(o.topic, o.payload) for o in box.take() if o.retain] == [("pcc/gw/people", "2"),
                                                                         ("pcc/gw/zone/1/occupancy", "None")]
    box.on_event(OccupancyEvent(True, 1000.1, people=1, people_score=0.4))
    assert [(o.topic, o.payload) for o in box.take() if o.retain] == [("pcc/gw/people", "1")]
    snapshot = [(o.topic, o.payload) for o in box.retained_snapshot()]
    assert ("pcc/gw/people", "1") in snapshot and ("pcc/gw/zone/1/occupancy", "None") in snapshot
    box.on_event(position_event(5, 1000.125, x=None, zones=[], people=None))  # the count lost its empty room
    assert ("pcc/gw/people", "None") in [(o.topic, o.payload) for o in box.take() if o.retain]


def test_outbox_events_survive_an_outage_positions_do_not():
    box = Outbox(TOPICS, position_rate_hz=2.0, buffer_size=3)
    box.set_zones([ZoneRef(1, "desk")])
    box.connected = True
    box.on_event(_pos(10.0))
    box.connected = False  # the queued position is stale by the time the broker returns
    for i in range(20):
        box.on_event(_pos(10.5 + i / 2))
    for t in (11.0, 12.0, 13.0, 14.0):
        box.on_event(ZoneEvent(1, "desk", "enter" if t % 2 else "exit", t))
    assert box.stats.positions_dropped_disconnected == 21
    assert box.stats.dropped_buffer == 1
    box.connected = True
    snapshot = box.retained_snapshot()
    assert [(o.topic, o.payload, o.retain) for o in snapshot] == [
        ("pcc/gw/occupancy", "ON", True), ("pcc/gw/zone/1/occupancy", "OFF", True)]
    events = [json.loads(o.payload)["t"] for o in box.take()]
    assert events == [12.0, 13.0, 14.0]


def test_outbox_zone_removal_clears_the_retained_state_and_asks_for_discovery():
    box = Outbox(TOPICS, position_rate_hz=2.0)
    box.set_zones([ZoneRef(1, "desk"), ZoneRef(2, "sofa")])
    box.take()
    box.discovery_dirty = False
    box.set_zones([ZoneRef(1, "desk")])
    assert box.discovery_dirty and box.removed_zones() == {2}
    assert [(o.topic, o.payload) for o in box.take()] == [("pcc/gw/zone/2/occupancy", "")]
    box.discovery_dirty = False
    box.set_zones([ZoneRef(1, "desk")])
    assert not box.discovery_dirty


def test_discovery_document():
    doc = discovery_payload(gateway_id="gw", topics=TOPICS, zones=[ZoneRef(4, "Sofa"), ZoneRef(2, "Desk")],
                            removed_zone_ids=[9, 2], sw_version="1.2", configuration_url="http://gw.local:8000/")
    assert discovery_topic("homeassistant", "gw") == "homeassistant/device/gw/config"
    c = doc["components"]
    assert list(c)[:6] == ["occupancy", "people", "x", "y", "quality", "zone_event"]
    assert list(c)[-3:] == ["zone_2", "zone_4", "zone_9"]
    assert {"links_up", "superframe_rate", "node_losses", "inference_latency", "mesh", "environment_change",
            "empty_room", "empty_room_problem", "capture", "capture_empty_room", "restart_acquisition"} <= set(c)
    assert c["people"]["platform"] == "sensor" and c["people"]["state_topic"] == "pcc/gw/people"
    assert c["people"]["state_class"] == "measurement" and c["people"]["unique_id"] == "pcc_gw_people"
    assert c["occupancy"]["device_class"] == "occupancy" and c["occupancy"]["state_topic"] == "pcc/gw/occupancy"
    assert c["zone_4"]["state_topic"] == "pcc/gw/zone/4/occupancy" and c["zone_4"]["name"] == "Sofa occupancy"
    assert c["zone_9"] == {"platform": "binary_sensor"}  # removed: platform only
    for axis in ("x", "y"):
        assert c[axis]["unit_of_measurement"] == "m" and "state_class" not in c[axis]  # no statistics of coordinates
        assert c[axis]["state_topic"] == "pcc/gw/position" and axis in c[axis]["value_template"]
        assert c[axis]["expire_after"] == 5 and c[axis]["availability_mode"] == "all"
        assert [a["topic"] for a in c[axis]["availability"]] == ["pcc/gw/status", "pcc/gw/position"]
    assert "state_class" not in c["quality"] and c["quality"]["entity_category"] == "diagnostic"
    assert c["zone_event"]["platform"] == "event" and "zone_name" in c["zone_event"]["value_template"]
    # every entity names its own QoS (a device-level qos is ignored by Home Assistant) and entity id
    for key, component in c.items():
        if key != "zone_9":
            assert "qos" in component and component["object_id"] == component["unique_id"], key
    assert "qos" not in doc
    assert c["capture_empty_room"]["command_topic"] == "pcc/gw/command/capture_empty_room"
    assert c["capture_empty_room"]["retain"] is False and c["restart_acquisition"]["device_class"] == "restart"
    assert c["mesh"]["device_class"] == "problem" and c["mesh"]["state_topic"] == "pcc/gw/diagnostics"
    assert doc["availability"] == [{"topic": "pcc/gw/status", "payload_available": "online",
                                    "payload_not_available": "offline"}]
    assert doc["origin"]["name"] == "pcc-gateway" and doc["device"]["sw_version"] == "1.2"
    assert doc["device"]["serial_number"] == "gw" and doc["device"]["configuration_url"] == "http://gw.local:8000/"
    json.dumps(doc)


def test_outbox_says_none_while_presence_is_not_known():
    """Learning: the room and its zones are `None` (Home Assistant: unknown), never a guess."""
    box = Outbox(TOPICS, position_rate_hz=2.0)
    box.connected = True
    box.set_zones([ZoneRef(1, "desk")])
    # connected before the first position: the previous run's retained states are replaced at once
    retained = {o.topic: o.payload for o in box.retained_snapshot()}
    assert retained == {"pcc/gw/occupancy": "None", "pcc/gw/zone/1/occupancy": "None"}
    box.on_event(_pos(10.0, x=None, present=None))
    assert [o for o in box.take() if o.retain] == []  # still not known: no new state
    box.on_event(_pos(10.5, x=None, present=False))
    assert {o.topic: o.payload for o in box.take() if o.retain} == {"pcc/gw/occupancy": "OFF",
                                                                    "pcc/gw/zone/1/occupancy": "OFF"}
    box.on_event(_pos(11.0, present=True, zones=[1]))
    assert {o.topic: o.payload for o in box.take() if o.retain} == {"pcc/gw/occupancy": "ON",
                                                                    "pcc/gw/zone/1/occupancy": "ON"}


def test_outbox_diagnostics_on_a_state_change_at_once_else_every_interval():
    from pcc.gateway.service.events import HealthEvent

    box = Outbox(TOPICS, position_rate_hz=2.0, diagnostics_interval_s=10.0)
    box.connected = True
    health = _health(t=100.0)
    box.on_event(HealthEvent(health))
    first = [json.loads(o.payload) for o in box.take() if o.topic == "pcc/gw/diagnostics"]
    assert first and first[0]["links_up"] == 2 and first[0]["mesh_degraded"] is False and first[0]["presence"] == "known"
    box.on_event(HealthEvent(_health(t=101.0)))
    assert box.take() == []  # the same states a second later: not yet
    refused = _health(t=101.5, capture={"state": "refused", "t": 101.4, "seconds": 5.0, "reason": "not an empty room: x",
                                        "variation": 4.0, "motion": 5.0})
    box.on_event(HealthEvent(refused))
    out = [json.loads(o.payload) for o in box.take() if o.topic == "pcc/gw/diagnostics"]
    assert out[0]["capture"] == "refused" and out[0]["capture_reason"] == "not an empty room: x"
    box.on_event(HealthEvent(_health(t=112.0, age=200, capture=refused.occupancy.capture.model_dump())))
    out = [json.loads(o.payload) for o in box.take() if o.topic == "pcc/gw/diagnostics"]
    assert out[0]["mesh_degraded"] is True and out[0]["mesh_problem"] == "1 of 2 links down"


def _health(*, t: float, age: int = 0, capture: dict | None = None):
    from pcc.gateway.contract import LinkHealth
    from pcc.gateway.service.health import GatewayHealth

    links = [LinkHealth(link=name, tx=0, rx=1, reports=10, reports_per_s=40.0, missing=0, late=0, duplicate=0,
                        age_frames=a, last_seen=t) for name, a in (("0-1", 0), ("0-2", age))]
    return GatewayHealth.model_validate({
        "t": t, "running": True, "nodes": [], "links": [lk.model_dump() for lk in links], "superframe": None,
        "positions": {"rate_hz": 40.0, "published": 10, "seq": 1},
        "inference": {"submitted": 1, "processed": 1, "skipped": 0, "errors": 0, "last_error": None,
                      "nonfinite_charts": 0, "latency_ms_p50": None, "latency_ms_p99": None, "from_emit_ms_p50": None,
                      "from_emit_ms_p99": None, "compute_ms_p50": 0.5, "compute_ms_p99": None, "threads": 1},
        "model": None, "calibration": None, "clients": {"subscribers": 0, "dropped_messages": 0},
        "position_log": {}, "mesh_events": {},
        "occupancy": {"present": False, "t": t, "since": None, "presence_score": 0.5, "background": "known",
                      "rebaselines": 0, "capture": capture},
        "environment_change": {"score": 0.01, "threshold": 0.2, "warning": False, "message": None},
    })


def test_the_gateway_id_is_made_once_and_kept(tmp_path, monkeypatch):
    from pcc.gateway.service import identity

    made = identity.stable_gateway_id(tmp_path / "a")
    assert len(made) == 10 and (tmp_path / "a" / "gateway_id").read_text().strip() == made
    monkeypatch.setattr(identity.socket, "gethostname", lambda: "Renamed Host")  # renaming the host changes nothing
    assert identity.stable_gateway_id(tmp_path / "a") == made
    assert identity.stable_gateway_id(tmp_path / "a", "office") == "office"  # configured wins
    # a data directory from before ids were kept: the id it had then, the host name
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "pcc.db").write_bytes(b"")
    assert identity.stable_gateway_id(tmp_path / "old") == "renamed_host"
    assert identity.stable_gateway_id(tmp_path / "old") == "renamed_host"
    assert identity.dashboard_url("127.0.0.1", 8000) == "http://127.0.0.1:8000/"
    assert identity.dashboard_url("0.0.0.0", 8443, tls=True).startswith("https://")


def test_settings_from_file_env_and_options(tmp_path, monkeypatch):
    f = tmp_path / "gw.toml"
    f.write_text('[mqtt]\nurl = "mqtt://broker.local:1884"\ntopic_prefix = "home/pcc"\nposition_rate_hz = 5\n'
                 'username = "u"\npassword = "s3cr3t-pw"\ngateway_id = "hall"\n')
    s = load_mqtt_settings(f)
    assert (s.host, s.port, s.topic_prefix, s.position_rate_hz, s.gateway_id) == ("broker.local", 1884, "home/pcc", 5, "hall")
    assert s.credentials() == ("u", "s3cr3t-pw") and s.effective_client_id() == "pcc-hall" and "s3cr3t" not in repr(s)
    monkeypatch.setenv("PCC_MQTT_POSITION_RATE_HZ", "40")
    assert load_mqtt_settings(f).position_rate_hz == 40
    assert load_mqtt_settings(f, url="mqtts://other:8883").use_tls
    assert load_mqtt_settings(None).enabled is False
    url_creds = MqttSettings(url="mqtt://me:s%40cret@h:1")
    assert url_creds.credentials() == ("me", "s@cret") and url_creds.redacted_url() == "mqtt://h:1"


@pytest.mark.parametrize(("body", "needle"), [
    ('topic_prefx = "x"', "topic_prefx: Extra inputs are not permitted"),
    ('url = "http://h:1"', "expected mqtt://HOST:PORT or mqtts://"),
    ('url = "mqtt://h:99999"', "expected mqtt://HOST:PORT"),
    ('topic_prefix = "a/#"', "no wildcards"),
    ('gateway_id = "a/b"', "one topic level"),
    ('position_rate_hz = 0', "position_rate_hz"),
    ('cert_file = "/nonexistent.pem"', "cert_file and key_file go together"),
    ('ca_file = "/nonexistent.pem"', "ca_file: /nonexistent.pem does not exist"),
])
def test_bad_settings_are_refused_naming_the_key(tmp_path, body, needle):
    f = tmp_path / "gw.toml"
    f.write_text(f"[mqtt]\n{body}\n")
    with pytest.raises(UserError) as exc:
        load_mqtt_settings(f)
    assert needle in str(exc.value) and str(exc.value).startswith("invalid mqtt settings: ")


def test_pcc_serve_refuses_a_bad_mqtt_url_in_one_line(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "pcc.cli", "serve", "--mqtt-url", "http://broker:1883",
                        "--data-dir", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        "error: invalid mqtt settings: url: Value error, 'http://broker:1883': expected mqtt://HOST:PORT or "
        "mqtts://HOST:PORT"]
