"""MQTT publisher: what the pipeline puts on the bus, out to a broker (docs/contract.md, "MQTT"; docs/mqtt.md).

    Bus --(bounded subscription of typed events, oldest dropped)--> consume task --> Outbox
        --> connection task --> broker

The publisher is one more bus subscriber, so the 40 Hz pipeline never waits for it: the bus
drops the oldest message when the publisher falls behind and counts it. Two tasks on the event
loop do the rest:

* the consume task turns bus events into MQTT messages in the `Outbox` (pure, no I/O):
  positions throttled to `position_rate_hz`; room and zone occupancy kept as retained state,
  sent on change; zone events queued in a bounded buffer that survives a broker outage;
* the connection task (aiomqtt on paho-mqtt) connects with `offline` as its retained last
  will, publishes the current retained states, the Home Assistant discovery message and then
  `online` (retained), then sends whatever the outbox holds. It listens on Home Assistant's status
  topic and republishes discovery when Home Assistant comes `online`. When the broker goes
  away it retries after `reconnect_min_s`, doubling up to `reconnect_max_s`; on a clean stop
  it publishes `offline` itself before disconnecting.

While disconnected, positions are not kept (they would be stale) but counted as dropped; events
wait in the buffer (the oldest dropped past `buffer_size`, counted); occupancy needs no buffer,
its latest state is sent at reconnect.

Room presence has three states: `ON`, `OFF`, and `None` while the detector does not know (Home
Assistant shows unknown); the zones say `None` too then. The health snapshots become the retained
diagnostics topic (`mqtt.diagnostics`). Commands arrive on `<prefix>/<id>/command/<name>` (the
buttons of the discovery document) and go to the handlers the gateway gave; a retained command
is ignored (it would run again at every reconnect), and so is an empty one (it clears a retained one).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import ssl
from collections import OrderedDict, deque
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass

from pcc import __version__
from pcc.constants import SUPERFRAME_RATE_HZ
from pcc.gateway.service.events import Event, HealthEvent, OccupancyEvent, PositionEvent, Topic, ZoneEvent
from pcc.gateway.service.mqtt.diagnostics import diagnostics_of
from pcc.gateway.service.mqtt.discovery import ZoneRef, discovery_payload, discovery_topic
from pcc.gateway.service.mqtt.settings import MqttSettings
from pcc.gateway.service.mqtt.topics import Topics

log = logging.getLogger("pcc.gateway.mqtt")

BUS_TOPICS = (Topic.POSITION, Topic.ZONE, Topic.OCCUPANCY, Topic.HEALTH)
#: a command handler: takes the message's payload text (`PRESS` from a button)
CommandHandler = Callable[[str], Awaitable[None]]
QOS_STATE = 1  # status, occupancy, events, discovery: delivered at least once
QOS_POSITION = 0  # positions: the next one replaces a lost one


@dataclass(frozen=True)
class Outgoing:
    topic: str
    payload: str
    qos: int = 0
    retain: bool = False


class Throttle:
    """At most `rate_hz` items per second on the items' own clock (superframe `t`), without drift.

    Slots are 1/rate_hz apart; an item is due when it reaches the next slot, less half a frame of
    tolerance, so that 40 Hz arrivals with a few ms of jitter keep exactly every 20th at 2 Hz.
    At or above the frame rate every item is due.
    """

    def __init__(self, rate_hz: float, frame_rate_hz: float = SUPERFRAME_RATE_HZ) -> None:
        self.every = rate_hz >= frame_rate_hz
        self.period_s = 1.0 / rate_hz
        self.tolerance_s = 0.5 / frame_rate_hz
        self._next_t: float | None = None

    def due(self, t: float) -> bool:
        if self.every:
            return True
        nxt = self._next_t
        if nxt is None or t < nxt - self.period_s - self.tolerance_s or t >= nxt + self.period_s:
            self._next_t = t + self.period_s  # first item, a clock jump back, or a gap: start over
            return True
        if t >= nxt - self.tolerance_s:
            self._next_t = nxt + self.period_s
            return True
        return False


def _on_off(value: bool | None) -> str:
    """ON, OFF, or `None`: not known (Home Assistant's MQTT binary_sensor shows unknown): the
    presence detector still learning, or a zone while two or more people are in."""
    return "None" if value is None else ("ON" if value else "OFF")


def _count(people: int | None) -> str:
    """The people count as a retained payload; None (no empty room known yet) is Home Assistant's `None`."""
    return "None" if people is None else str(int(people))


@dataclass
class OutboxStats:
    positions_sent: int = 0
    positions_throttled: int = 0
    positions_dropped_disconnected: int = 0
    events_queued: int = 0
    dropped_buffer: int = 0  # events and positions pushed out of a full buffer


class Outbox:
    """Bus events in, MQTT messages out (pure: the connection task calls `take`).

    Room presence comes from each position's `present`; an `OccupancyEvent` sets it too. A
    position's payload is its event's JSON text, the same the WebSocket clients get.
    """

    def __init__(self, topics: Topics, *, position_rate_hz: float, frame_rate_hz: float = SUPERFRAME_RATE_HZ,
                 buffer_size: int = 1000, diagnostics_interval_s: float = 10.0) -> None:
        self.topics = topics
        self.throttle = Throttle(position_rate_hz, frame_rate_hz)
        self._connected = False
        self.stats = OutboxStats()
        # not known until the pipeline says: a connection before the first position replaces the
        # previous run's retained state with `None`, not leaves it standing
        self._present: bool | None = None
        self._present_said = True
        self._diagnostics: str | None = None
        self._diagnostics_states: tuple | None = None
        self._diagnostics_t = -math.inf
        self.diagnostics_interval_s = float(diagnostics_interval_s)
        self._people: int | None = None
        self._people_counted = False  # a count came since start (before one does, the topic is left alone)
        self._zone_names: dict[int, str] = {}
        self._zone_occupied: dict[int, bool | None] = {}
        self._removed_zones: set[int] = set()
        self._dirty: OrderedDict[str, str] = OrderedDict()  # retained topic -> latest payload not yet sent
        self._queue: deque[Outgoing] = deque()
        self._buffer_size = int(buffer_size)
        self.discovery_dirty = False

    @property
    def connected(self) -> bool:
        return self._connected

    @connected.setter
    def connected(self, value: bool) -> None:
        """Losing the broker drops the queued positions (stale by the time it returns), not the events."""
        self._connected = bool(value)
        if not value:
            kept = deque(item for item in self._queue if item.topic != self.topics.position)
            self.stats.positions_dropped_disconnected += len(self._queue) - len(kept)
            self._queue = kept

    # ----- inputs --------------------------------------------------------------------------
    def on_event(self, event: Event) -> None:
        if isinstance(event, PositionEvent):
            self._on_position(event)
        elif isinstance(event, ZoneEvent):
            self._on_zone_event(event)
        elif isinstance(event, OccupancyEvent):
            self._set_present(event.present)
            self._set_people(event.people)
        elif isinstance(event, HealthEvent):
            self._on_health(event)

    def _on_position(self, event: PositionEvent) -> None:
        position = event.position
        self._set_present(position.present)
        self._set_people(position.people)
        inside = None if event.zones is None else set(event.zones)  # the debounced state: repairs a dropped zone event
        for zone_id in self._zone_names:
            self._set_zone(zone_id, None if inside is None else zone_id in inside)
        if not math.isfinite(position.t) or not self.throttle.due(position.t):
            self.stats.positions_throttled += 1
            return
        if not self.connected:
            self.stats.positions_dropped_disconnected += 1
            return
        self._push(Outgoing(self.topics.position, event.json, QOS_POSITION, False))

    def _on_zone_event(self, event: ZoneEvent) -> None:
        if event.event in ("enter", "exit"):
            self._set_zone(event.zone, event.event == "enter")
        self.stats.events_queued += 1
        self._push(Outgoing(self.topics.event, event.json, QOS_STATE, False))

    def _on_health(self, event: HealthEvent) -> None:
        """The diagnostics topic: at once when a state in it changed, else every interval."""
        diagnostics = diagnostics_of(event.health)
        states = diagnostics.states()
        if states == self._diagnostics_states and diagnostics.t - self._diagnostics_t < self.diagnostics_interval_s:
            return
        self._diagnostics_states, self._diagnostics_t = states, diagnostics.t
        self._diagnostics = json.dumps(diagnostics.to_dict(), separators=(",", ":"))
        self._dirty[self.topics.diagnostics] = self._diagnostics

    def _set_present(self, present: bool | None) -> None:
        if self._present_said and present == self._present:
            return
        unknown = self._present_said and self._present is None
        self._present, self._present_said = present, True
        self._dirty[self.topics.occupancy] = _on_off(present)
        if unknown != (present is None):  # the zones are not known either while the room is not
            for zone_id in self._zone_names:
                self._dirty[self.topics.zone_occupancy(zone_id)] = self._zone_payload(zone_id)

    def _zone_payload(self, zone_id: int) -> str:
        if self._present_said and self._present is None:
            return _on_off(None)
        return _on_off(self._zone_occupied.get(zone_id, False))

    def _set_people(self, people: int | None) -> None:
        if people != self._people:
            self._people = people
            self._people_counted = True
            self._dirty[self.topics.people] = _count(people)

    def _set_zone(self, zone_id: int, occupied: bool | None) -> None:
        if zone_id not in self._zone_names:
            return
        if self._zone_occupied.get(zone_id) != occupied:
            self._zone_occupied[zone_id] = occupied
            self._dirty[self.topics.zone_occupancy(zone_id)] = self._zone_payload(zone_id)

    def set_zones(self, zones: Sequence[ZoneRef], occupied: dict[int, bool | None] | None = None) -> None:
        """The zones now defined (after an API change): new ones get a retained state, removed
        ones have theirs cleared, and discovery is sent again."""
        occupied = occupied or {}
        new = {z.id: z.name for z in zones}
        for gone in set(self._zone_names) - set(new):
            self._zone_occupied.pop(gone, None)
            self._removed_zones.add(gone)
            self._dirty[self.topics.zone_occupancy(gone)] = ""  # an empty retained message clears it
        for zone_id in new:
            self._removed_zones.discard(zone_id)
        changed = new != self._zone_names
        self._zone_names = new
        for zone_id in new:
            state = occupied.get(zone_id, self._zone_occupied.get(zone_id, False))
            state = None if state is None else bool(state)
            if zone_id not in self._zone_occupied or self._zone_occupied[zone_id] != state:
                self._zone_occupied[zone_id] = state
                self._dirty[self.topics.zone_occupancy(zone_id)] = self._zone_payload(zone_id)
        if changed:
            self.discovery_dirty = True

    def _push(self, item: Outgoing) -> None:
        if len(self._queue) >= self._buffer_size:
            self._queue.popleft()
            self.stats.dropped_buffer += 1
        self._queue.append(item)

    # ----- outputs -------------------------------------------------------------------------
    def zones(self) -> list[ZoneRef]:
        return [ZoneRef(i, n) for i, n in sorted(self._zone_names.items())]

    def removed_zones(self) -> set[int]:
        return set(self._removed_zones)

    def retained_snapshot(self) -> list[Outgoing]:
        """Every retained state as it is now, for a fresh connection (pending changes included)."""
        self._dirty.clear()
        out = []
        if self._present_said:
            out.append(Outgoing(self.topics.occupancy, _on_off(self._present), QOS_STATE, True))
        if self._people_counted:
            out.append(Outgoing(self.topics.people, _count(self._people), QOS_STATE, True))
        for zone_id in sorted(self._zone_names):
            out.append(Outgoing(self.topics.zone_occupancy(zone_id), self._zone_payload(zone_id), QOS_STATE, True))
        if self._diagnostics is not None:
            out.append(Outgoing(self.topics.diagnostics, self._diagnostics, QOS_STATE, True))
        for zone_id in sorted(self._removed_zones):
            out.append(Outgoing(self.topics.zone_occupancy(zone_id), "", QOS_STATE, True))
        return out

    def take(self) -> list[Outgoing]:
        """What to send now: changed retained states first, then events and positions in order."""
        out = [Outgoing(topic, payload, QOS_STATE, True) for topic, payload in self._dirty.items()]
        self._dirty.clear()
        out.extend(self._queue)
        self._queue.clear()
        return out

    def pending(self) -> bool:
        return bool(self._dirty or self._queue)


@dataclass
class ConnectionStats:
    connected: bool = False
    connects: int = 0
    connection_errors: int = 0
    messages_published: int = 0
    publish_errors: int = 0
    discovery_published: int = 0
    last_error: str | None = None


class MqttPublisher:
    """Runs the consume and connection tasks; `start()` / `stop()` on the event loop.

    `bus` is the gateway's `Bus`; `frame_rate_hz` the superframe rate (for the throttle's
    tolerance); `sw_version` goes into discovery.
    """

    def __init__(self, settings: MqttSettings, bus, *, frame_rate_hz: float = SUPERFRAME_RATE_HZ,
                 sw_version: str = __version__, commands: Mapping[str, CommandHandler] | None = None) -> None:
        """`settings` with the gateway id resolved (`MqttSettings.resolved`); `commands`: name ->
        handler of `<prefix>/<id>/command/<name>`."""
        if not settings.enabled:
            raise ValueError("MQTT settings without a URL")
        if not settings.gateway_id:
            raise ValueError("MQTT settings without a gateway id (MqttSettings.resolved)")
        self.settings = settings
        self.bus = bus
        self.commands = dict(commands or {})
        self.topics = Topics(settings.topic_prefix, settings.gateway_id)
        self.outbox = Outbox(self.topics, position_rate_hz=settings.position_rate_hz, frame_rate_hz=frame_rate_hz,
                             buffer_size=settings.buffer_size, diagnostics_interval_s=settings.diagnostics_interval_s)
        self.stats = ConnectionStats()
        self.sw_version = sw_version
        self._wake = asyncio.Event()
        self._stop = asyncio.Event()
        self._discovery_requested = False
        self._subscription = None
        self._tasks: list[asyncio.Task] = []
        self._command_tasks: set[asyncio.Task] = set()
        self.commands_received: dict[str, int] = {}

    # ----- life cycle ----------------------------------------------------------------------
    async def start(self) -> None:
        self._subscription = self.bus.subscribe(BUS_TOPICS, label="mqtt", queue_size=self.settings.queue_size)
        self._tasks = [asyncio.create_task(self._consume(), name="mqtt-consume"),
                       asyncio.create_task(self._run(), name="mqtt-connection")]

    async def stop(self, timeout_s: float = 3.0) -> None:
        """Publish `offline` (when connected) and disconnect cleanly; then end both tasks."""
        self._stop.set()
        self._wake.set()
        consume, run = self._tasks or (None, None)
        if run is not None:
            try:
                await asyncio.wait_for(run, timeout_s)
            except (TimeoutError, asyncio.CancelledError):
                pass
            except Exception as exc:  # pragma: no cover - logged, stopping anyway
                log.warning("mqtt connection task ended with %r", exc)
        if consume is not None:
            consume.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await consume
        if self._subscription is not None:
            self.bus.unsubscribe(self._subscription)
            self._subscription = None

    def set_zones(self, zones: Sequence[ZoneRef], occupied: dict[int, bool | None] | None = None) -> None:
        """Call on the loop after zones changed; discovery and retained states follow."""
        self.outbox.set_zones(zones, occupied)
        self._wake.set()

    @property
    def dropped_total(self) -> int:
        """Everything that did not reach the broker: bus drops, positions while away, events past the buffer."""
        sub = self._subscription
        return (sub.dropped if sub else 0) + self.outbox.stats.positions_dropped_disconnected + \
            self.outbox.stats.dropped_buffer

    def snapshot(self) -> dict:
        """For /health and /metrics."""
        sub = self._subscription
        o = self.outbox.stats
        return {
            "url": self.settings.redacted_url(), "gateway_id": self.settings.gateway_id,
            "connected": self.stats.connected, "connects": self.stats.connects,
            "connection_errors": self.stats.connection_errors, "messages_published": self.stats.messages_published,
            "publish_errors": self.stats.publish_errors, "discovery_published": self.stats.discovery_published,
            "last_error": self.stats.last_error, "positions_sent": o.positions_sent,
            "dropped": {"bus": sub.dropped if sub else 0, "disconnected": o.positions_dropped_disconnected,
                        "buffer": o.dropped_buffer},
            "position_rate_hz": self.settings.position_rate_hz,
            "commands": dict(self.commands_received),
        }

    # ----- consume: bus -> outbox ----------------------------------------------------------
    async def _consume(self) -> None:
        sub = self._subscription
        assert sub is not None
        while True:
            self.outbox.on_event(await sub.get())
            while not sub.queue.empty():  # take what is there in one go, then wake the sender once
                self.outbox.on_event(sub.get_nowait())
            if self.outbox.pending():
                self._wake.set()

    # ----- connection ----------------------------------------------------------------------
    def _client(self):
        import aiomqtt

        s = self.settings
        user, password = s.credentials()
        tls_context = None
        if s.use_tls:
            tls_context = ssl.create_default_context(cafile=str(s.ca_file) if s.ca_file else None)
            if s.cert_file is not None:
                tls_context.load_cert_chain(str(s.cert_file), str(s.key_file))
            if s.tls_insecure:
                tls_context.check_hostname = False
        will = aiomqtt.Will(self.topics.status, "offline", qos=QOS_STATE, retain=True)
        return aiomqtt.Client(s.host, s.port, identifier=s.effective_client_id(), username=user, password=password,
                              will=will, keepalive=s.keepalive_s, tls_context=tls_context,
                              tls_insecure=s.tls_insecure if s.use_tls else None, timeout=s.timeout_s)

    async def _run(self) -> None:
        import aiomqtt

        backoff_s = self.settings.reconnect_min_s
        while not self._stop.is_set():
            client = self._client()
            try:
                async with client:
                    self.stats.connected = True
                    self.outbox.connected = True
                    self.stats.connects += 1
                    backoff_s = self.settings.reconnect_min_s
                    log.info("mqtt connected to %s", self.settings.redacted_url())
                    await self._session(client)
                    return  # a clean stop
            except aiomqtt.MqttError as exc:
                self.stats.connection_errors += 1
                self.stats.last_error = str(exc)
                log.warning("mqtt: %s; retrying in %.1f s", exc, backoff_s)
                _drop_half_open(client)
            finally:
                self.stats.connected = False
                self.outbox.connected = False
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), backoff_s)
            backoff_s = min(backoff_s * 2, self.settings.reconnect_max_s)

    async def _publish(self, client, item: Outgoing) -> None:
        publishing = client.publish(item.topic, item.payload, qos=item.qos, retain=item.retain)
        await (_unless_disconnected(client, publishing) if item.qos else publishing)
        self.stats.messages_published += 1
        if item.topic == self.topics.position:
            self.outbox.stats.positions_sent += 1

    async def _publish_discovery(self, client) -> None:
        s = self.settings
        self.outbox.discovery_dirty = False
        self._discovery_requested = False
        if not s.discovery:
            return
        payload = discovery_payload(gateway_id=s.gateway_id, topics=self.topics, zones=self.outbox.zones(),
                                    removed_zone_ids=self.outbox.removed_zones(), sw_version=self.sw_version,
                                    device_name=s.device_name, configuration_url=s.configuration_url,
                                    position_rate_hz=s.position_rate_hz)
        await self._publish(client, Outgoing(discovery_topic(s.discovery_prefix, s.gateway_id),
                                             json.dumps(payload, separators=(",", ":")), QOS_STATE, True))
        self.stats.discovery_published += 1

    async def _session(self, client) -> None:
        # the states first, `online` last: Home Assistant shows an entity's last state the moment it
        # is available again, which would be the previous run's until this run's arrived
        for item in self.outbox.retained_snapshot():
            await self._publish(client, item)
        await self._publish_discovery(client)
        await self._publish(client, Outgoing(self.topics.status, "online", QOS_STATE, True))
        listener = None
        if self.settings.discovery:
            await client.subscribe(f"{self.settings.discovery_prefix}/status", qos=1)
        if self.commands:
            await client.subscribe(self.topics.commands, qos=1)
        if self.settings.discovery or self.commands:
            listener = asyncio.create_task(self._listen(client), name="mqtt-listen")
        try:
            while True:
                if listener is not None and listener.done():
                    listener.result()  # the connection failed under the listener: raise its MqttError
                if self._stop.is_set():
                    await self._publish(client, Outgoing(self.topics.status, "offline", QOS_STATE, True))
                    return
                if self.outbox.discovery_dirty or self._discovery_requested:
                    await self._publish_discovery(client)
                for item in self.outbox.take():
                    await self._publish(client, item)
                self._wake.clear()
                if self.outbox.pending() or self.outbox.discovery_dirty:
                    continue
                waits = [asyncio.ensure_future(self._wake.wait())]
                if listener is not None:
                    waits.append(listener)
                done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
                if waits[0] not in done:
                    waits[0].cancel()
        finally:
            if listener is not None and not listener.done():
                listener.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await listener

    async def _listen(self, client) -> None:
        """Home Assistant's birth message (`online` on its status topic) asks for discovery again;
        a message on a command topic runs its handler."""
        command_base = self.topics.command("")
        async for message in client.messages:
            payload = message.payload.decode(errors="replace") if isinstance(message.payload, bytes) else str(message.payload)
            topic = str(message.topic)
            if topic.startswith(command_base):
                self._command(topic.removeprefix(command_base), payload, bool(message.retain))
            elif payload.strip() == "online":
                self._discovery_requested = True
                self._wake.set()

    def _command(self, name: str, payload: str, retained: bool) -> None:
        """Run a command's handler as its own task (a capture takes seconds; the listener goes on)."""
        handler = self.commands.get(name)
        if not payload.strip():  # an empty message clears a retained one: no command
            return
        if retained or handler is None:
            log.warning("mqtt: %s command %r ignored", "retained" if retained else "unknown", name)
            return
        self.commands_received[name] = self.commands_received.get(name, 0) + 1
        log.info("mqtt: command %s", name)
        task = asyncio.create_task(self._run_command(name, handler, payload), name=f"mqtt-command-{name}")
        self._command_tasks.add(task)
        task.add_done_callback(self._command_tasks.discard)

    @staticmethod
    async def _run_command(name: str, handler: CommandHandler, payload: str) -> None:
        try:
            await handler(payload)
        except Exception as exc:  # a refused command is the handler's to report (diagnostics)
            log.warning("mqtt: command %s failed: %s", name, exc)


def _drop_half_open(client) -> None:
    """Close the socket of a connection attempt that timed out before the broker's CONNACK.

    aiomqtt gives up on such an attempt but leaves paho's socket open and registered on the loop,
    with its keepalive task running: one descriptor leaked per failed attempt, and if that CONNECT
    is answered late, the broker sees two sessions under our client id and drops the newer one
    (the connection we are using). paho's own `disconnect()` sends DISCONNECT and closes it.
    """
    paho = getattr(client, "_client", None)  # aiomqtt keeps the paho client here (2.x)
    if paho is not None and paho.socket() is not None:
        paho.disconnect()


async def _unless_disconnected(client, publishing) -> None:
    """Await a QoS 1 publish, but give up as soon as the connection is lost.

    aiomqtt (2.5) waits for the PUBACK until its timeout (`[mqtt] timeout_s`) even after paho has
    reported the connection gone, so a broker that died with a state message in flight kept the
    publisher "connected", queueing positions instead of counting them dropped, for up to 10 s
    (tests/gateway/api/test_mqtt_e2e.py caught it). Its `_disconnected` future is where the loss
    is known first.
    """
    import aiomqtt

    disconnected = getattr(client, "_disconnected", None)
    task = asyncio.ensure_future(publishing)
    if not isinstance(disconnected, asyncio.Future):
        await task
        return
    await asyncio.wait({task, disconnected}, return_when=asyncio.FIRST_COMPLETED)
    if task.done():
        task.result()
        return
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
        await task
    cause = disconnected.exception()
    raise aiomqtt.MqttError("the connection was lost while a publish waited for its PUBACK") from cause
