"""Home Assistant device discovery: one retained message that describes the gateway and its entities.

Device-based discovery (Home Assistant 2024.11 and later): `homeassistant/device/<id>/config`
names the device, the software that made the message (`origin`) and its components, each a
mapping under `components` with its platform and a `unique_id`:

* `occupancy` - binary_sensor (device_class occupancy) on `<prefix>/<id>/occupancy`: ON, OFF, or
  `None` (Home Assistant: unknown) while the presence detector does not know yet;
* `people` - sensor on `<prefix>/<id>/people`: how many people are in the room, 0, 1 or 2 (two or
  more); `None` (unknown) while the gateway has no empty room yet (docs/people.md);
* `zone_<zone id>` - one binary_sensor per zone on `<prefix>/<id>/zone/<zone id>/occupancy`;
* `x`, `y` - sensors in metres (device_class distance, no state_class: room coordinates have no
  meaningful long-term statistics) read from the position object with a value template; each is
  *unavailable* while the position has no coordinates (nobody there) and `expire_after` a few
  position periods (positions stopped while the gateway stays online);
* `quality` - the position quality in percent, diagnostic, unavailable like x and y;
* `zone_event` - an event entity with event types enter and exit, from `<prefix>/<id>/event`;
  the template hands Home Assistant the `event_type` it expects, with `zone_id` and `zone_name`;
* diagnostics from `<prefix>/<id>/diagnostics` (`mqtt.diagnostics`): links up, superframe rate,
  node losses, inference latency, environment change, the empty room and the last capture
  (sensors), "Mesh" and "Empty room" problem binary_sensors;
* controls: buttons `capture_empty_room` and `restart_acquisition`, which publish on
  `<prefix>/<id>/command/<name>` (the broker's ACL decides who may).

Every entity is available while `<prefix>/<id>/status` says `online` (the gateway's retained
birth message and `offline` last will). When a zone is removed, its component is sent once more
with only its platform, which is how Home Assistant is told to drop it from the device. Each
component names its own `qos` (Home Assistant 2025.4 ignores a device-level one) and an
`object_id`, so entity ids are `<platform>.pcc_<id>_<component>` whatever the device's name.

Pure: a function from the gateway's identity, topics and zones to the JSON document.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from pcc import __version__
from pcc.gateway.service.mqtt.topics import Topics


@dataclass(frozen=True)
class ZoneRef:
    """What discovery needs of a zone."""

    id: int
    name: str


def discovery_topic(discovery_prefix: str, gateway_id: str) -> str:
    return f"{discovery_prefix}/device/{gateway_id}/config"


def zone_component_id(zone_id: int) -> str:
    return f"zone_{int(zone_id)}"


#: payloads the buttons send on their command topics
PAYLOAD_PRESS = "PRESS"
COMMANDS = ("capture_empty_room", "restart_acquisition")


def _without_coordinates_unavailable(topics: Topics) -> list[dict]:
    """Availability of what a position carries only while someone is there: the gateway online,
    and the latest position with coordinates."""
    return [{"topic": topics.status, "payload_available": "online", "payload_not_available": "offline"},
            {"topic": topics.position, "value_template": "{{ 'online' if value_json.x is not none else 'offline' }}"}]


def expire_after_s(position_rate_hz: float) -> int:
    """Position sensors go unavailable when no position came for this long (four periods, at least 5 s)."""
    return max(5, int(4.0 / position_rate_hz + 0.999))


def people_component(uid: str, topics: Topics) -> dict:
    """The people count beside the occupancy binary_sensor (2 means two or more)."""
    return {
        "platform": "sensor", "unique_id": f"{uid}_people", "object_id": f"{uid}_people", "name": "People",
        "icon": "mdi:account-multiple", "state_class": "measurement", "suggested_display_precision": 0,
        "state_topic": topics.people, "qos": 1,
    }


def discovery_payload(*, gateway_id: str, topics: Topics, zones: Sequence[ZoneRef], removed_zone_ids: Iterable[int] = (),
                      sw_version: str = __version__, device_name: str | None = None,
                      configuration_url: str | None = None, position_rate_hz: float = 2.0) -> dict:
    """The device discovery document (publish it retained, as JSON, on `discovery_topic`)."""
    uid = f"pcc_{gateway_id}"
    components: dict[str, dict] = {
        "occupancy": {
            "platform": "binary_sensor", "unique_id": f"{uid}_occupancy", "object_id": f"{uid}_occupancy",
            "name": "Occupancy", "device_class": "occupancy", "state_topic": topics.occupancy, "payload_on": "ON",
            "payload_off": "OFF", "qos": 1,
        },
    }
    components["people"] = people_component(uid, topics)
    position_sensor = {"platform": "sensor", "state_topic": topics.position, "qos": 0,
                       "expire_after": expire_after_s(position_rate_hz),
                       "availability": _without_coordinates_unavailable(topics), "availability_mode": "all"}
    for axis in ("x", "y"):
        components[axis] = {
            **position_sensor, "unique_id": f"{uid}_{axis}", "object_id": f"{uid}_{axis}", "name": f"Position {axis}",
            "device_class": "distance", "unit_of_measurement": "m", "suggested_display_precision": 2,
            "icon": f"mdi:axis-{axis}-arrow", "value_template": "{{ value_json." + axis + " }}",
        }
    components["quality"] = {
        **position_sensor, "unique_id": f"{uid}_quality", "object_id": f"{uid}_quality", "name": "Position quality",
        "unit_of_measurement": "%", "entity_category": "diagnostic", "icon": "mdi:target",
        "value_template": "{{ (value_json.quality * 100) | round(0) }}",
    }
    components["zone_event"] = {
        "platform": "event", "unique_id": f"{uid}_zone_event", "object_id": f"{uid}_zone_event", "name": "Zone event",
        "event_types": ["enter", "exit"], "state_topic": topics.event, "qos": 1, "icon": "mdi:map-marker-radius",
        "value_template": "{{ {'event_type': value_json.event, 'zone_id': value_json.zone, "
                          "'zone_name': value_json.name} | to_json }}",
    }
    components.update(diagnostic_components(uid, topics))
    components.update(control_components(uid, topics))
    for zone in sorted(zones, key=lambda z: z.id):
        components[zone_component_id(zone.id)] = {
            "platform": "binary_sensor", "unique_id": f"{uid}_zone_{zone.id}", "object_id": f"{uid}_zone_{zone.id}",
            "name": f"{zone.name} occupancy", "device_class": "occupancy", "state_topic": topics.zone_occupancy(zone.id),
            "payload_on": "ON", "payload_off": "OFF", "qos": 1,
        }
    live = {z.id for z in zones}
    for zone_id in sorted(set(removed_zone_ids) - live):
        components[zone_component_id(zone_id)] = {"platform": "binary_sensor"}
    device = {
        "identifiers": [uid], "name": device_name or f"PCC gateway {gateway_id}", "manufacturer": "pcc-gateway",
        "model": "passive channel charting on a DW1000 UWB mesh", "sw_version": sw_version, "serial_number": gateway_id,
    }
    if configuration_url:
        device["configuration_url"] = configuration_url
    return {
        "device": device,
        "origin": {"name": "pcc-gateway", "sw_version": sw_version},
        "availability": [{"topic": topics.status, "payload_available": "online", "payload_not_available": "offline"}],
        "components": components,
    }


def diagnostic_components(uid: str, topics: Topics) -> dict[str, dict]:
    """Sensors on the diagnostics topic (`mqtt.diagnostics`), in the device's diagnostic section."""
    def component(key: str, platform: str, name: str, template: str, **extra) -> tuple[str, dict]:
        return key, {"platform": platform, "unique_id": f"{uid}_{key}", "object_id": f"{uid}_{key}", "name": name,
                     "state_topic": topics.diagnostics, "value_template": template, "entity_category": "diagnostic",
                     "qos": 1, **extra}

    on_when = "{{ 'ON' if value_json.%s else 'OFF' }}"
    return dict([
        component("links_up", "sensor", "Links up", "{{ value_json.links_up }}", icon="mdi:access-point-network",
                  json_attributes_topic=topics.diagnostics,
                  json_attributes_template="{{ {'links': value_json.links, 'nodes_connected': value_json.nodes_connected,"
                                           " 'nodes': value_json.nodes} | to_json }}"),
        component("superframe_rate", "sensor", "Superframe rate", "{{ value_json.superframe_rate_hz }}",
                  device_class="frequency", unit_of_measurement="Hz", suggested_display_precision=1),
        component("node_losses", "sensor", "Node losses", "{{ value_json.node_losses }}", state_class="total_increasing",
                  icon="mdi:lan-disconnect"),
        component("inference_latency", "sensor", "Inference latency", "{{ value_json.inference_ms }}",
                  device_class="duration", unit_of_measurement="ms", suggested_display_precision=2),
        component("mesh", "binary_sensor", "Mesh", on_when % "mesh_degraded", device_class="problem",
                  json_attributes_topic=topics.diagnostics,
                  json_attributes_template="{{ {'problem': value_json.mesh_problem} | to_json }}"),
        component("environment_change", "sensor", "Environment change", "{{ value_json.environment_change }}",
                  icon="mdi:sofa-outline", suggested_display_precision=3, json_attributes_topic=topics.diagnostics,
                  json_attributes_template="{{ {'warning': value_json.environment_warning} | to_json }}"),
        component("empty_room", "sensor", "Empty room", "{{ value_json.presence }}", icon="mdi:home-outline",
                  device_class="enum", options=["known", "learning", "capturing"]),
        component("empty_room_problem", "binary_sensor", "Empty room check", on_when % "presence_problem",
                  device_class="problem", json_attributes_topic=topics.diagnostics,
                  json_attributes_template="{{ {'reason': value_json.presence_problem} | to_json }}"),
        component("capture", "sensor", "Empty room capture", "{{ value_json.capture }}", icon="mdi:home-search-outline",
                  json_attributes_topic=topics.diagnostics,
                  json_attributes_template="{{ {'reason': value_json.capture_reason} | to_json }}"),
    ])


def control_components(uid: str, topics: Topics) -> dict[str, dict]:
    """Buttons: each publishes `PRESS` on `<prefix>/<id>/command/<name>` (never retained)."""
    return {
        "capture_empty_room": {
            "platform": "button", "unique_id": f"{uid}_capture_empty_room", "object_id": f"{uid}_capture_empty_room",
            "name": "Capture empty room", "command_topic": topics.command("capture_empty_room"),
            "payload_press": PAYLOAD_PRESS, "qos": 1, "retain": False, "entity_category": "config",
            "icon": "mdi:home-search-outline",
        },
        "restart_acquisition": {
            "platform": "button", "unique_id": f"{uid}_restart_acquisition", "object_id": f"{uid}_restart_acquisition",
            "name": "Restart acquisition", "command_topic": topics.command("restart_acquisition"),
            "payload_press": PAYLOAD_PRESS, "qos": 1, "retain": False, "entity_category": "config",
            "device_class": "restart",
        },
    }
