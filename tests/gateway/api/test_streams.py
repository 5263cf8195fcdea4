"""SSE and WebSocket delivery over real uvicorn: every superframe, health at least once a second,
a client that stops reading loses its own old messages and delays nobody."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import socket
import threading
import time

import httpx
import numpy as np
import pytest
from websockets.sync.client import connect

from pcc.gateway.service.bus import Bus
from pcc.gateway.service.events import OccupancyEvent, Topic
from tests.support.gateway import epoch_at, position_event, wait_until

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone


def _pace(server, n, rate_hz, start_seq=1, block=False):
    """Feed n epochs at rate_hz on absolute deadlines (as the acquisition would)."""
    t0 = time.monotonic()
    for i in range(n):
        delay = t0 + i / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        e = epoch_at(start_seq + i, 1.0 + (i % 50) / 10, 2.0)
        if block:
            server.gateway.worker.submit(e, block=True, timeout_s=5)
        else:
            server.feed(e)


def stalled_ws_client(port: int) -> socket.socket:
    """A WebSocket client that completes the handshake and then stops reading (small buffer)."""
    raw = socket.socket()
    raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    raw.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    raw.sendall(f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode())
    assert raw.recv(12) == b"HTTP/1.1 101"
    return raw


def _sse_reader(url, out, stop, ready):
    with httpx.Client(timeout=10) as client, client.stream("GET", url + "/position",
                                                          headers={"Accept": "text/event-stream"}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        ready.set()
        for line in r.iter_lines():
            if line.startswith("data: "):
                out.append(json.loads(line[6:]))
            if stop.is_set():
                return


def test_sse_delivers_every_superframe(make_server, model_dir):
    server = make_server(model_dir)
    got, stop, ready = [], threading.Event(), threading.Event()
    reader = threading.Thread(target=_sse_reader, args=(server.url, got, stop, ready), daemon=True)
    reader.start()
    assert ready.wait(5) and wait_until(lambda: len(server.gateway.bus.subscribers) == 1)
    _pace(server, 40, 40.0)
    assert wait_until(lambda: len(got) >= 40, 3)
    stop.set()
    _pace(server, 1, 40.0, start_seq=1000)  # wakes the reader so it sees `stop`
    reader.join(5)
    assert [p["seq"] for p in got[:40]] == list(range(1, 41))
    assert all(p["type"] == "position" for p in got)
    assert wait_until(lambda: len(server.gateway.bus.subscribers) == 0, 5)  # disconnect unsubscribes


def test_ws_positions_and_health_every_second(make_server, model_dir):
    server = make_server(model_dir, health_interval_s=0.5)
    with connect(server.ws_url, open_timeout=5) as ws:
        assert wait_until(lambda: len(server.gateway.bus.subscribers) == 1)
        feeder = threading.Thread(target=_pace, args=(server, 80, 40.0), daemon=True)
        feeder.start()
        positions, health_t = [], []
        deadline = time.monotonic() + 5
        while len(positions) < 80 and time.monotonic() < deadline:
            m = json.loads(ws.recv(timeout=2))
            if m["type"] == "health":
                health_t.append(time.monotonic())
                assert {"nodes", "links", "inference", "model"} <= set(m)
            else:
                positions.append(m)
        feeder.join()
    assert [p["seq"] for p in positions] == list(range(1, 81))
    assert len(health_t) >= 3 and np.max(np.diff(health_t)) <= 1.0


def test_a_client_that_stops_reading_delays_nobody(make_server, model_dir):
    # the default per-client queue (64): positions reach the loop in batches (issue 17), so a queue
    # much shorter than a batch would drop for a reader that reads promptly
    server = make_server(model_dir)
    stalled = stalled_ws_client(server.port)  # handshakes, then never reads a byte
    readers = [connect(server.ws_url, open_timeout=5).__enter__() for _ in range(3)]
    assert wait_until(lambda: len(server.gateway.bus.subscribers) == 4)
    n = 1000
    received = [[] for _ in readers]
    latency_ms = [[] for _ in readers]

    def read(i):
        ws = readers[i]
        while len(received[i]) < n:
            try:
                m = json.loads(ws.recv(timeout=5))
            except TimeoutError:
                return
            if m["type"] == "position":
                received[i].append(m["seq"])
                latency_ms[i].append((time.monotonic() - m["t_report_mono"]) * 1e3)

    threads = [threading.Thread(target=read, args=(i,), daemon=True) for i in range(len(readers))]
    for t in threads:
        t.start()
    _pace(server, n, 400.0, block=True)
    for t in threads:
        t.join(20)
    stalled_sub = [s for s in server.gateway.bus.subscribers if s.dropped > 0]
    for ws in readers:
        ws.close()
    stalled.close()
    for i in range(len(readers)):
        assert received[i] == list(range(1, n + 1)), f"reader {i} lost or reordered positions"
        assert np.percentile(latency_ms[i], 99) < 250
    assert len(stalled_sub) == 1, "the stalled client should have lost its oldest messages"
    assert server.gateway.publisher.published >= n


def test_bus_drops_oldest_for_a_full_queue_only():
    async def run():
        bus = Bus(queue_size=4)
        slow, fast = bus.subscribe(), bus.subscribe((Topic.POSITION,))
        got = []
        for i in range(10):
            bus.publish(position_event(i, 100.0 + i))
            got.append(json.loads((await fast.get()).json)["seq"])
        bus.publish(OccupancyEvent(False, 110.0))
        assert fast.queue.empty()  # not subscribed to occupancy
        assert slow.dropped == 7 and fast.dropped == 0
        left = [slow.queue.get_nowait() for _ in range(4)]
        assert [getattr(e, "position", None) and e.position.seq for e in left] == [7, 8, 9, None]
        assert got == list(range(10))
        assert bus.latest[Topic.OCCUPANCY] is left[-1] and bus.published[Topic.POSITION] == 10

    asyncio.run(run())
