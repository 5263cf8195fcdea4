"""The MQTT publisher against a real broker (mosquitto) and a real subscriber (paho-mqtt).

The bus is the gateway's own; the test plays the pipeline, publishing position and zone messages
on it at 40 Hz, and reads what arrives on the broker.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

import pytest

from pcc.gateway.service.bus import Bus
from pcc.gateway.service.events import ZoneEvent
from pcc.gateway.service.mqtt.discovery import ZoneRef
from pcc.gateway.service.mqtt.publisher import MqttPublisher
from pcc.gateway.service.mqtt.settings import MqttSettings
from tests.support.broker import Recorder, retained
from tests.support.gateway import position_event

pytestmark = [pytest.mark.asyncio, pytest.mark.realtime]  # realtime: `make test` runs it alone
GW = "gw1"
BASE = f"pcc/{GW}"
DISCOVERY = f"homeassistant/device/{GW}/config"
# a first connect attempt that the broker does not answer in time (10 s, `timeout_s`) is retried:
# leave room for the retry on a loaded machine
CONNECT_WITHIN_S = 25.0


def _settings(broker, **kw) -> MqttSettings:
    return MqttSettings(url=broker.url, gateway_id=GW, reconnect_min_s=0.1, reconnect_max_s=0.4, **kw)


async def _feed(bus: Bus, seconds: float, *, seq0: int = 0, zones=(), x: float | None = 1.0) -> list[float]:
    """Positions at 40 Hz on the bus for `seconds`; returns the loop's period between them (s)."""
    periods, last = [], time.monotonic()
    start = time.monotonic()
    i = 0
    while time.monotonic() - start < seconds:
        bus.publish(position_event(seq0 + i, time.time(), x=x, zones=zones, present=x is not None))
        i += 1
        await asyncio.sleep(max(0.0, start + i * 0.025 - time.monotonic()))
        now = time.monotonic()
        periods.append(now - last)
        last = now
    return periods


async def _seen(rec: Recorder, topic: str, predicate=lambda m: True, timeout_s: float = 10.0):
    """`Recorder.wait_for` off the event loop: the publisher under test runs on this loop and must
    keep sending while the test waits for what it sent."""
    return await asyncio.to_thread(rec.wait_for, topic, predicate, timeout_s)


async def _retained(port: int, topic: str, **kw) -> str | None:
    return await asyncio.to_thread(retained, port, topic, **kw)


async def _until(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.02)


async def test_discovery_rate_occupancy_events_and_clean_stop(mosquitto):
    rec = Recorder(mosquitto.port)
    bus = Bus()
    pub = MqttPublisher(_settings(mosquitto), bus)
    pub.set_zones([ZoneRef(1, "desk"), ZoneRef(2, "sofa")])
    await pub.start()
    try:
        await _until(lambda: pub.stats.connected, CONNECT_WITHIN_S)
        online = await _seen(rec, f"{BASE}/status")
        assert online.payload == "online"
        assert await _retained(mosquitto.port, f"{BASE}/status") == "online"

        doc = json.loads((await _seen(rec, DISCOVERY)).payload)
        comps = doc["components"]
        platforms = {k: v["platform"] for k, v in comps.items()}
        assert {k: platforms[k] for k in ("occupancy", "x", "y", "quality", "zone_event", "zone_1", "zone_2",
                                          "capture_empty_room", "mesh")} == {
            "occupancy": "binary_sensor", "x": "sensor", "y": "sensor", "quality": "sensor",
            "zone_event": "event", "zone_1": "binary_sensor", "zone_2": "binary_sensor",
            "capture_empty_room": "button", "mesh": "binary_sensor"}
        assert comps["x"]["unit_of_measurement"] == "m" and "state_class" not in comps["x"]
        assert comps["zone_1"]["state_topic"] == f"{BASE}/zone/1/occupancy"
        assert comps["zone_event"]["event_types"] == ["enter", "exit"]
        assert doc["availability"][0]["topic"] == f"{BASE}/status"
        assert len({c["unique_id"] for c in comps.values()}) == len(comps)
        assert json.loads(await _retained(mosquitto.port, DISCOVERY))["device"]["identifiers"] == [f"pcc_{GW}"]

        # 4 s of positions at 40 Hz: 2 Hz on MQTT, room occupancy ON (retained)
        n0 = len(rec.on(f"{BASE}/position"))
        t0 = time.monotonic()
        await _feed(bus, 4.0)
        await asyncio.sleep(0.3)
        sent = rec.on(f"{BASE}/position")[n0:]
        rate = len(sent) / (time.monotonic() - t0 - 0.3)
        assert 1.7 <= rate <= 2.3, rate
        assert json.loads(sent[-1].payload)["x"] == 1.0
        assert await _retained(mosquitto.port, f"{BASE}/occupancy") == "ON"
        assert await _retained(mosquitto.port, f"{BASE}/zone/1/occupancy") == "OFF"

        # a zone event: on the event topic, and the zone's occupancy turns ON (retained)
        bus.publish(ZoneEvent(1, "desk", "enter", time.time()))
        await _feed(bus, 0.2, zones=[1])
        event = json.loads((await _seen(rec, f"{BASE}/event")).payload)
        assert (event["zone"], event["name"], event["event"]) == (1, "desk", "enter")
        await _seen(rec, f"{BASE}/zone/1/occupancy", lambda m: m.payload == "ON")
        assert await _retained(mosquitto.port, f"{BASE}/zone/1/occupancy") == "ON"

        # nobody there (positions without coordinates, `present` false): room occupancy OFF
        await _feed(bus, 0.2, x=None)
        await _seen(rec, f"{BASE}/occupancy", lambda m: m.payload == "OFF")

        # Home Assistant restarts and says so: discovery again
        n_disc = len(rec.on(DISCOVERY))
        rec.publish("homeassistant/status", "online")
        await _until(lambda: len(rec.on(DISCOVERY)) > n_disc, 5)

        # the sofa is deleted: discovery drops it (platform only), its retained state is cleared
        pub.set_zones([ZoneRef(1, "desk")])
        await _until(lambda: len(rec.on(DISCOVERY)) > n_disc + 1, 5)
        comps = json.loads(rec.on(DISCOVERY)[-1].payload)["components"]
        assert comps["zone_2"] == {"platform": "binary_sensor"} and "unique_id" in comps["zone_1"]
        assert await _retained(mosquitto.port, f"{BASE}/zone/2/occupancy", timeout_s=1.0) is None
        assert pub.dropped_total == 0
    finally:
        await pub.stop()
    await _seen(rec, f"{BASE}/status", lambda m: m.payload == "offline")
    assert await _retained(mosquitto.port, f"{BASE}/status") == "offline"
    rec.close()


async def test_full_rate_on_request(mosquitto):
    rec = Recorder(mosquitto.port, f"{BASE}/position")
    bus = Bus()
    pub = MqttPublisher(_settings(mosquitto, position_rate_hz=40, discovery=False), bus)
    await pub.start()
    try:
        await _until(lambda: pub.stats.connected, CONNECT_WITHIN_S)
        await _feed(bus, 3.0)
        await asyncio.sleep(0.3)
        seqs = [json.loads(m.payload)["seq"] for m in rec.on(f"{BASE}/position")]
        assert len(seqs) >= 0.97 * 120 and seqs == sorted(seqs), len(seqs)
    finally:
        await pub.stop()
        rec.close()


async def test_broker_outage_the_feed_keeps_its_pace_and_the_publisher_catches_up(mosquitto):
    bus = Bus()
    pub = MqttPublisher(_settings(mosquitto), bus)
    pub.set_zones([ZoneRef(1, "desk")])
    await pub.start()
    try:
        await _until(lambda: pub.stats.connected, CONNECT_WITHIN_S)
        await _feed(bus, 0.5)
        mosquitto.stop()
        await _until(lambda: not pub.stats.connected, 5)
        # 3 s without a broker: the 40 Hz feed keeps its period; an event waits in the buffer
        bus.publish(ZoneEvent(1, "desk", "enter", time.time()))
        periods = await _feed(bus, 3.0, zones=[1])
        # (a single late tick is the shared machine, not the publisher: reconnect attempts cost < 1 ms)
        assert abs(sum(periods) / len(periods) - 0.025) < 0.002 and sorted(periods)[int(0.95 * len(periods))] < 0.04
        dropped = pub.snapshot()["dropped"]["disconnected"]
        assert dropped >= 4, "positions due while the broker was away are counted as dropped"
        mosquitto.start()
        rec = await asyncio.to_thread(Recorder, mosquitto.port)
        await _until(lambda: pub.stats.connected, CONNECT_WITHIN_S)
        assert pub.stats.connects == 2 and pub.stats.connection_errors >= 1
        await _feed(bus, 1.5, zones=[1])
        event = json.loads((await _seen(rec, f"{BASE}/event")).payload)
        assert (event["zone"], event["event"]) == (1, "enter")
        await _seen(rec, f"{BASE}/position")
        # the broker kept nothing (no persistence): the publisher re-sent every retained state
        assert await _retained(mosquitto.port, f"{BASE}/status") == "online"
        assert await _retained(mosquitto.port, f"{BASE}/zone/1/occupancy") == "ON"
        assert await _retained(mosquitto.port, f"{BASE}/occupancy") == "ON"
        assert await _retained(mosquitto.port, DISCOVERY) is not None
        rec.close()
    finally:
        await pub.stop()


async def test_an_unanswered_connect_is_closed_not_left_open():
    """A broker that accepts the connection but never answers: each attempt times out and its socket
    is closed (aiomqtt alone would leave it open, and a late answer would log us in twice)."""
    open_now, accepted = set(), []

    async def silent(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        open_now.add(writer)
        accepted.append(writer)
        try:
            while await reader.read(1024):
                pass  # CONNECT, then DISCONNECT; never a CONNACK
        finally:
            open_now.discard(writer)
            writer.close()

    async with _publisher_against(silent, timeout_s=0.2) as pub:
        await _until(lambda: pub.stats.connection_errors >= 4)
        await asyncio.sleep(0.1)
        assert len(accepted) >= 4 and not pub.stats.connected
        assert len(open_now) <= 1, f"{len(open_now)} of {len(accepted)} attempts still open"
        assert "timed out" in pub.stats.last_error


@contextlib.asynccontextmanager
async def _publisher_against(handler, *, timeout_s: float):
    """A started publisher (retrying every 50 ms) against a hand-made server on loopback."""
    server = await asyncio.start_server(handler, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    settings = MqttSettings(url=f"mqtt://127.0.0.1:{port}", gateway_id=GW, reconnect_min_s=0.05,
                            reconnect_max_s=0.05, timeout_s=timeout_s)
    pub = MqttPublisher(settings, Bus())
    await pub.start()
    try:
        yield pub
    finally:
        await pub.stop()
        server.close()
        await server.wait_closed()


async def _mqtt_packet(reader: asyncio.StreamReader) -> tuple[int, bytes]:
    """(first byte, body) of one MQTT control packet (fixed header, then the remaining length)."""
    first = (await reader.readexactly(1))[0]
    length, shift = 0, 0
    while True:
        byte = (await reader.readexactly(1))[0]
        length |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            break
    return first, await reader.readexactly(length)


async def test_a_connection_lost_while_a_publish_waits_for_its_puback_is_noticed_at_once():
    """A broker that accepts us and then drops the connection with a QoS 1 message in flight: the
    publisher says disconnected and reconnects at once, not after the PUBACK's timeout (10 s here;
    aiomqtt alone waited that long)."""
    dropped_at: list[float] = []

    async def dies_on_publish(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while True:
                first, _ = await _mqtt_packet(reader)
                if first >> 4 == 1:  # CONNECT -> CONNACK, session not present, accepted
                    writer.write(bytes([0x20, 0x02, 0x00, 0x00]))
                    await writer.drain()
                elif first >> 4 == 3 and (first >> 1) & 0x03 == 1:  # a QoS 1 PUBLISH: die before its PUBACK
                    dropped_at.append(time.monotonic())
                    return
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            writer.close()

    async with _publisher_against(dies_on_publish, timeout_s=10.0) as pub:
        await _until(lambda: pub.stats.connection_errors >= 2, timeout_s=5.0)
        assert len(dropped_at) >= 2 and pub.stats.connects >= 2
        assert dropped_at[1] - dropped_at[0] < 2.0  # noticed and reconnected well inside the 10 s timeout
        assert "lost while a publish waited for its PUBACK" in pub.stats.last_error
        assert pub.stats.messages_published == 0  # the message in flight is not counted as sent


async def test_commands_run_their_handler_and_a_retained_one_is_ignored(mosquitto):
    """`<prefix>/<id>/command/<name>` from the broker to the gateway's handler (Home Assistant's
    buttons); a retained command (it would run at every reconnect) and an unknown one do nothing."""
    rec = Recorder(mosquitto.port)
    got: list[str] = []
    ran = asyncio.Event()

    async def capture(payload: str) -> None:
        got.append(payload)
        ran.set()

    async def failing(payload: str) -> None:
        raise RuntimeError("refused")

    # a command someone left retained: the broker hands it over at subscription, flagged retained
    await asyncio.to_thread(rec.publish, f"{BASE}/command/capture_empty_room", "PRESS", True)
    pub = MqttPublisher(_settings(mosquitto, discovery=False), Bus(),
                        commands={"capture_empty_room": capture, "restart_acquisition": failing})
    await pub.start()
    try:
        await _until(lambda: pub.stats.connected, CONNECT_WITHIN_S)
        await _seen(rec, f"{BASE}/status")
        await asyncio.sleep(0.3)  # the command subscription follows the birth message
        assert got == [] and pub.snapshot()["commands"] == {}
        await asyncio.to_thread(rec.publish, f"{BASE}/command/capture_empty_room", "", True)  # cleared
        await asyncio.to_thread(rec.publish, f"{BASE}/command/unknown", "PRESS")
        await asyncio.to_thread(rec.publish, f"{BASE}/command/restart_acquisition", "PRESS")  # fails: logged only
        await asyncio.to_thread(rec.publish, f"{BASE}/command/capture_empty_room", "PRESS")
        await asyncio.wait_for(ran.wait(), 5)
        assert got == ["PRESS"] and pub.stats.connected
        assert pub.snapshot()["commands"] == {"restart_acquisition": 1, "capture_empty_room": 1}
    finally:
        await pub.stop()
        rec.close()
