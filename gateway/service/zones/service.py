"""The zones of a running gateway: the stored set, its checks, the tracker and the event log.

    API --create/replace/delete--> check (pcc.gateway.service.zones.geometry) --> database --> tracker, listeners
    pipeline (per superframe) --position--> tracker.update --> occupied zones + events
    event loop --record(events)--> the zone_events table (batched, off the loop)

A request is checked completely before anything is written, so a refused zone leaves the database,
the tracker and the MQTT discovery as they were. Listeners (the MQTT publisher) hear about every
change of the zone set, with the current occupancy.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from shapely.geometry.base import BaseGeometry
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from pcc.gateway.service.errors import InvalidRequest, NotFound, StorageUnavailable
from pcc.gateway.service.health import ZonesHealth
from pcc.gateway.service.store.write_queue import WriteQueue
from pcc.gateway.service.zones.geometry import (
    Zone,
    ZoneError,
    ZoneEvent,
    ZoneTracker,
    check_zone,
)

MAX_PENDING_EVENTS = 100_000


class ZoneNotFound(NotFound):
    def __init__(self, zone_id: int) -> None:
        super().__init__(f"no zone with id {zone_id}")
        self.zone_id = zone_id


@dataclass(frozen=True)
class ZoneInput:
    name: str
    polygon: list[list[float]]
    margin_m: float | None = None
    dwell_s: float | None = None


class ZoneService:
    def __init__(self, store, room: BaseGeometry | None, *, default_margin_m: float, default_dwell_s: float,
                 max_zones: int = 100, tracker: ZoneTracker | None = None) -> None:
        """`tracker`: the one the pipeline updates with every position (a new one by default)."""
        self.store = store
        self.room = room
        self.default_margin_m = float(default_margin_m)
        self.default_dwell_s = float(default_dwell_s)
        self.max_zones = int(max_zones)
        self.tracker = tracker if tracker is not None else ZoneTracker()
        self._zones: dict[int, Zone] = {}
        self._lock = asyncio.Lock()
        self._pending = WriteQueue(store.log_zone_events, max_rows=MAX_PENDING_EVENTS, what="zone event")
        self.listeners: list[Callable[[Sequence[Zone], dict[int, bool | None]], None]] = []
        self.events_total = {"enter": 0, "exit": 0}

    # ----- the zone set --------------------------------------------------------------------
    async def load(self) -> None:
        rows = await asyncio.to_thread(self.store.zones)
        self._zones = {r["id"]: Zone.build(r["id"], r["name"], r["polygon"], margin_m=r["margin_m"], dwell_s=r["dwell_s"])
                       for r in rows}
        self._changed()

    def zones(self) -> list[Zone]:
        return [self._zones[k] for k in sorted(self._zones)]

    def get(self, zone_id: int) -> Zone:
        zone = self._zones.get(zone_id)
        if zone is None:
            raise ZoneNotFound(zone_id)
        return zone

    def _checked(self, body: ZoneInput, *, except_id: int | None = None) -> tuple[str, list, float, float]:
        margin = self.default_margin_m if body.margin_m is None else float(body.margin_m)
        dwell = self.default_dwell_s if body.dwell_s is None else float(body.dwell_s)
        others = [z.name for i, z in self._zones.items() if i != except_id]
        check_zone(body.name, body.polygon, room=self.room, margin_m=margin, dwell_s=dwell, other_names=others)
        return body.name.strip(), [[float(x), float(y)] for x, y in body.polygon], margin, dwell

    async def create(self, body: ZoneInput) -> Zone:
        """Raises ZoneError (422) before storing anything."""
        async with self._lock:
            if len(self._zones) >= self.max_zones:
                raise ZoneError(f"at most {self.max_zones} zones (max_zones); delete one first")
            name, polygon, margin, dwell = self._checked(body)
            row = await self._store(self.store.add_zone, name=name, polygon=polygon, margin_m=margin, dwell_s=dwell)
            zone = Zone.build(row["id"], name, polygon, margin_m=margin, dwell_s=dwell)
            self._zones[zone.id] = zone
            self._changed()
            return zone

    async def replace(self, zone_id: int, body: ZoneInput) -> Zone:
        async with self._lock:
            old = self.get(zone_id)
            margin_default = old.margin_m if body.margin_m is None else body.margin_m
            dwell_default = old.dwell_s if body.dwell_s is None else body.dwell_s
            body = ZoneInput(body.name, body.polygon, margin_default, dwell_default)
            name, polygon, margin, dwell = self._checked(body, except_id=zone_id)
            row = await self._store(self.store.update_zone, zone_id, name=name, polygon=polygon, margin_m=margin,
                                    dwell_s=dwell)
            if row is None:
                raise ZoneNotFound(zone_id)
            zone = Zone.build(zone_id, name, polygon, margin_m=margin, dwell_s=dwell)
            self._zones[zone_id] = zone
            self._changed()
            return zone

    async def delete(self, zone_id: int) -> None:
        async with self._lock:
            self.get(zone_id)
            if not await self._store(self.store.delete_zone, zone_id):
                raise ZoneNotFound(zone_id)
            del self._zones[zone_id]
            self._pending.discard(lambda row: row["zone_id"] != zone_id)
            self._changed()

    async def _store(self, fn, *args, **kw):
        try:
            return await asyncio.to_thread(fn, *args, **kw)
        except IntegrityError as exc:  # a name taken between the check and the write
            raise ZoneError(f"name: a zone named {kw.get('name')!r} exists already; zone names must be unique") from exc
        except SQLAlchemyError as exc:
            raise StorageUnavailable.because("nothing was stored", exc) from exc

    async def events(self, zone_id: int, start: float | None, end: float | None) -> list[dict]:
        """The zone's stored events in [start, end] (inclusive, either open), oldest first."""
        self.get(zone_id)
        if start is not None and end is not None and end < start:
            raise InvalidRequest(f"end ({end}) is before start ({start})")
        await self.flush()  # the events of the last second are in the table too
        try:
            return await asyncio.to_thread(self.store.zone_events, zone_id, start, end)
        except SQLAlchemyError as exc:
            raise StorageUnavailable.because("", exc) from exc

    def _changed(self) -> None:
        zones = self.zones()
        self.tracker.set_zones(zones)
        occupied = self.tracker.occupancy()
        for listener in self.listeners:
            listener(zones, occupied)

    # ----- events ---------------------------------------------------------------------------
    def record(self, events: Sequence[ZoneEvent]) -> None:
        """Event loop: count the pipeline's zone events and queue them for the database."""
        for event in events:
            self.events_total[event.event] = self.events_total.get(event.event, 0) + 1
            self._pending.append({"zone_id": event.zone, "name": event.name, "event": event.event, "t": event.t})

    async def flush(self) -> None:
        await self._pending.flush()

    async def run(self, flush_s: float) -> None:
        while True:
            await asyncio.sleep(flush_s)
            await self.flush()

    def occupancy(self) -> dict[int, bool | None]:
        """Zone id -> occupied (None: unknown, two or more people in the room)."""
        return self.tracker.occupancy()

    def health(self) -> ZonesHealth:
        occupied = self.occupancy()
        return ZonesHealth(count=len(occupied), occupied=sorted(k for k, v in occupied.items() if v),
                           events=dict(self.events_total), events_written=self._pending.written,
                           events_pending=len(self._pending), write_errors=self._pending.errors)
