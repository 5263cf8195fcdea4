"""Home Assistant device discovery: one retained message that describes the gateway and its entities.

Device-based discovery (Home Assistant 2024.11 and later): `homeassistant/device/<id>/config`
names the device, the software that made the message (`origin`) and its components, each a
mapping under `components` with its platform and a `unique_id`:

* `occupancy` - binary_sensor (device_class occupancy) on `<prefix>/<id>/occupancy`, ON/OFF;
* `people` - sensor on `<prefix>/<id>/people`: how many people are in the room, 0, 1 or 2 (two or
  more); `None` (unknown) while the gateway has no empty room yet (docs/people.md);
* `zone_<zone id>` - one binary_sensor per zone on `<prefix>/<id>/zone/<zone id>/occupancy`;
* `x`, `y` - sensors in metres (device_class distance, state_class measurement) read from the
  position object with a value template; a null coordinate renders as `None`, which Home
  Assistant shows as unknown;
* `quality` - the position quality in percent (state_class measurement);
* `zone_event` - an event entity with event types enter and exit, from `<prefix>/<id>/event`;
  the template hands Home Assistant the `event_type` it expects, with the zone's id and name.

Every entity is available while `<prefix>/<id>/status` says `online` (the gateway's retained
birth message and `offline` last will). When a zone is removed, its component is sent once more
with only its platform, which is how Home Assistant is told to drop it from the device.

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


def people_component(uid: str, topics: Topics) -> dict:
    """The people count beside the occupancy binary_sensor (2 means two or more)."""
    return {
        "platform": "sensor", "unique_id": f"{uid}_people", "name": "People", "icon": "mdi:account-multiple",
        "state_class": "measurement", "suggested_display_precision": 0, "state_topic": topics.people,
    }


def discovery_payload(*, gateway_id: str, topics: Topics, zones: Sequence[ZoneRef], removed_zone_ids: Iterable[int] = (),
                      sw_version: str = __version__, device_name: str | None = None) -> dict:
    """The device discovery document (publish it retained, as JSON, on `discovery_topic`)."""
    uid = f"pcc_{gateway_id}"
    components: dict[str, dict] = {
        "occupancy": {
            "platform": "binary_sensor", "unique_id": f"{uid}_occupancy", "name": "Occupancy",
            "device_class": "occupancy", "state_topic": topics.occupancy, "payload_on": "ON", "payload_off": "OFF",
        },
    }
    components["people"] = people_component(uid, topics)
    for axis in ("x", "y"):
        components[axis] = {
            "platform": "sensor", "unique_id": f"{uid}_{axis}", "name": f"Position {axis}",
            "device_class": "distance", "unit_of_measurement": "m", "state_class": "measurement",
            "suggested_display_precision": 2, "state_topic": topics.position,
            "value_template": "{{ value_json." + axis + " }}",
        }
    components["quality"] = {
        "platform": "sensor", "unique_id": f"{uid}_quality", "name": "Position quality", "unit_of_measurement": "%",
        "state_class": "measurement", "entity_category": "diagnostic", "state_topic": topics.position,
        "value_template": "{{ (value_json.quality * 100) | round(0) }}",
    }
    components["zone_event"] = {
        "platform": "event", "unique_id": f"{uid}_zone_event", "name": "Zone event", "event_types": ["enter", "exit"],
        "state_topic": topics.event,
        "value_template": "{{ {'event_type': value_json.event, 'zone': value_json.zone, "
                          "'name': value_json.name} | to_json }}",
    }
    for zone in sorted(zones, key=lambda z: z.id):
        components[zone_component_id(zone.id)] = {
            "platform": "binary_sensor", "unique_id": f"{uid}_zone_{zone.id}", "name": f"{zone.name} occupancy",
            "device_class": "occupancy", "state_topic": topics.zone_occupancy(zone.id), "payload_on": "ON",
            "payload_off": "OFF",
        }
    live = {z.id for z in zones}
    for zone_id in sorted(set(removed_zone_ids) - live):
        components[zone_component_id(zone_id)] = {"platform": "binary_sensor"}
    return {
        "device": {
            "identifiers": [uid], "name": device_name or f"PCC gateway {gateway_id}", "manufacturer": "pcc-gateway",
            "model": "passive channel charting on a DW1000 UWB mesh", "sw_version": sw_version,
        },
        "origin": {"name": "pcc-gateway", "sw_version": sw_version},
        "availability": [{"topic": topics.status, "payload_available": "online", "payload_not_available": "offline"}],
        "qos": 1,
        "components": components,
    }
