"""What the service publishes: one typed event per kind, each on its topic.

    pipeline --PositionEvent, OccupancyEvent, ZoneEvent--> Bus --> /ws, SSE (the JSON text)
    health loop --HealthEvent--> Bus                         \\-> MQTT (fields and the text)
    acquisition --MeshEvent--> MeshStateEvent --> Bus          \\-> database (fields)

An event is made once, where it happens, and never changes. Each edge that needs bytes serialises
it once: `json` is the docs/contract.md JSON text, computed on first use and kept, so a hundred
WebSocket clients, the SSE streams and the MQTT position topic share one serialisation; the MQTT
publisher and the database read the fields. Nothing downstream parses JSON back.

`Topic` is the one registry of bus topics; a subscriber names the topics it wants.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property
from typing import TYPE_CHECKING, ClassVar

import orjson

from pcc.gateway.contract import MeshEvent

if TYPE_CHECKING:
    from pcc.gateway.service.health import GatewayHealth


class Topic(StrEnum):
    POSITION = "position"
    OCCUPANCY = "occupancy"
    ZONE = "zone"
    HEALTH = "health"
    MESH = "mesh"


#: what a dashboard client (/ws) receives; SSE takes the same less health
CLIENT_TOPICS = frozenset({Topic.POSITION, Topic.HEALTH, Topic.ZONE, Topic.OCCUPANCY})
STREAM_TOPICS = frozenset({Topic.POSITION, Topic.ZONE, Topic.OCCUPANCY})


class Event:
    """Base of the bus's events: `topic` says where it goes, `to_message()` what it says."""

    topic: ClassVar[Topic]

    def to_message(self) -> dict:
        raise NotImplementedError

    @cached_property
    def json(self) -> str:
        """The message as compact JSON text, made once per event (orjson: numpy scalars included)."""
        return orjson.dumps(self.to_message(), option=orjson.OPT_SERIALIZE_NUMPY).decode()


@dataclass(frozen=True)
class Position:
    """One superframe's answer: where (metres when calibrated), how sure, and whether anyone is there.

    While nobody is present `x`, `y`, `u`, `v` carry nothing (None / NaN); `xy` is the one rule
    for "coordinates of someone present" that zones, MQTT and the API use. `present` None: the
    presence detector does not know yet (it is learning the empty room); no coordinates either.
    `people` counts who is there (0, 1, or 2 meaning two or more; None while the room's empty room
    is not known): with two or more, no one position is right, so `x`, `y` and the chart carry
    nothing and `quality` is 0 (docs/people.md).
    """

    seq: int
    t: float
    x: float | None
    y: float | None
    u: float
    v: float
    calibrated: bool
    n_links: int
    quality: float
    degraded: bool
    latency_ms: float
    t_report_mono: float
    t_emit_mono: float
    present: bool | None = True
    presence_score: float | None = None
    people: int | None = None
    people_score: float | None = None

    @property
    def xy(self) -> tuple[float, float] | None:
        """(x, y) in metres of one person present, else None (nobody there, not known yet, two or
        more, or not calibrated)."""
        if self.present is True and self.x is not None and self.y is not None:
            return self.x, self.y
        return None

    @property
    def crowded(self) -> bool:
        """Two or more people: the position's coordinates are held (docs/people.md)."""
        return self.people is not None and self.people >= 2

    def to_message(self) -> dict:
        """The docs/contract.md position object (plus `type`, `degraded` and latency diagnostics)."""
        return {
            "type": "position",
            "seq": self.seq,
            "t": self.t,
            "x": None if self.x is None else round(self.x, 4),
            "y": None if self.y is None else round(self.y, 4),
            "chart": [round(self.u, 5), round(self.v, 5)] if self.present is True and not self.crowded else None,
            "calibrated": self.calibrated,
            "n_links": self.n_links,
            "quality": round(self.quality, 3),
            "degraded": self.degraded,
            "latency_ms": round(self.latency_ms, 3),
            "t_report_mono": self.t_report_mono,
            "t_emit_mono": self.t_emit_mono,
            "present": self.present,
            "presence_score": None if self.presence_score is None else round(self.presence_score, 3),
            "people": self.people,
            "people_score": None if self.people_score is None else round(self.people_score, 3),
        }


@dataclass(frozen=True, eq=False)
class PositionEvent(Event):
    """A position with the zones it is in (occupied zone ids, debounced: `zones.geometry`); None
    while the zones' occupancy is unknown (two or more people: held, docs/people.md)."""

    topic: ClassVar[Topic] = Topic.POSITION
    position: Position
    zones: tuple[int, ...] | None = ()

    def to_message(self) -> dict:
        message = self.position.to_message()
        message["zones"] = None if self.zones is None else list(self.zones)
        return message


@dataclass(frozen=True, eq=False)
class OccupancyEvent(Event):
    """The room's presence or its people count changed (pushed on /ws and SSE; MQTT's retained
    occupancy and people)."""

    topic: ClassVar[Topic] = Topic.OCCUPANCY
    present: bool | None  # None: the detector does not know (yet)
    t: float
    people: int | None = None
    people_score: float | None = None

    def to_message(self) -> dict:
        return {"type": "occupancy", "present": self.present, "t": self.t, "people": self.people,
                "people_score": None if self.people_score is None else round(self.people_score, 3)}


@dataclass(frozen=True)
class ZoneEvent(Event):
    """Someone entered or left a zone (docs/contract.md zone event)."""

    topic: ClassVar[Topic] = Topic.ZONE
    zone: int
    name: str
    event: str  # "enter" | "exit"
    t: float

    def to_message(self) -> dict:
        return {"type": "zone", "zone": self.zone, "name": self.name, "event": self.event, "t": self.t}


@dataclass(frozen=True, eq=False)
class HealthEvent(Event):
    """The gateway's health snapshot, as /ws sends it at least once a second."""

    topic: ClassVar[Topic] = Topic.HEALTH
    health: GatewayHealth

    def _tagged(self):
        from pcc.gateway.service.health import HealthMessage

        return HealthMessage.model_construct(**dict(self.health))  # validated already, only tagged

    def to_message(self) -> dict:
        return self._tagged().model_dump(mode="json")

    @cached_property
    def json(self) -> str:
        return self._tagged().model_dump_json()


@dataclass(frozen=True, eq=False)
class MeshStateEvent(Event):
    """A node's session or a link changed state (the acquisition's `MeshEvent`)."""

    topic: ClassVar[Topic] = Topic.MESH
    event: MeshEvent

    def to_message(self) -> dict:
        e = self.event
        return {"type": "mesh", "kind": e.kind, "subject": e.subject, "event": e.event, "t": e.t, "detail": e.detail}
