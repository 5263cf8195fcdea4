"""The pipeline's last step: each superframe's output onto the event loop and out.

    SuperframeOutput --deliver (any thread)--> the event loop --> Bus: occupancy, zone events, position
                                                              \\-> zone event log, position log

`deliver` is called where the superframe was processed: on the loop (inline inference) it
publishes at once; from another thread it hands the output over with one wake-up of the loop per
batch, not per position (while the loop has not yet taken what is waiting, later outputs join it
in order without another write to the loop's self-pipe, which cost as much as the Kalman filter
and the JSON). It also keeps what /health says of the published positions: the latest, the rate,
last report -> published.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections import deque

from pcc.gateway.service.bus import Bus
from pcc.gateway.service.events import PositionEvent
from pcc.gateway.service.pipeline.latency import LatencyHistograms, MillisecondsWindow
from pcc.gateway.service.pipeline.superframe import SuperframeOutput
from pcc.gateway.service.store.position_log import PositionLog
from pcc.gateway.service.zones.service import ZoneService


class Publisher:
    def __init__(self, bus: Bus, latency: LatencyHistograms, *, n_links: int | None = None) -> None:
        self.bus = bus
        self.latency = latency
        self.position_log: PositionLog | None = None  # bound at start, with the database
        self.zones: ZoneService | None = None
        self.latest: PositionEvent | None = None
        self.published = 0
        self._pub_times: deque[float] = deque(maxlen=400)
        # last report -> position handed to the bus, the figure the pipeline is judged by
        self.position_ms = MillisecondsWindow()
        # the same for superframes with every one of the mesh's `n_links` links fresh: what the
        # pipeline costs, without the wait for a report lost on air (released a superframe later)
        self.n_links = n_links
        self.position_complete_ms = MillisecondsWindow()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._outbox: deque[SuperframeOutput] = deque()
        self._outbox_lock = threading.Lock()
        self._outbox_scheduled = False

    def bind(self, loop: asyncio.AbstractEventLoop, *, position_log: PositionLog | None,
             zones: ZoneService | None) -> None:
        """The loop to publish on (the calling thread is its thread) and the logs to feed."""
        self._loop = loop
        self._loop_thread = threading.get_ident()
        self.position_log = position_log
        self.zones = zones

    def deliver(self, out: SuperframeOutput) -> None:
        if threading.get_ident() == self._loop_thread:  # inline inference on the loop: publish now
            self._publish(out)
            return
        with self._outbox_lock:
            self._outbox.append(out)
            if self._outbox_scheduled:
                return
            self._outbox_scheduled = True
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # loop closing during shutdown
                loop.call_soon_threadsafe(self._publish_outbox)

    def _publish_outbox(self) -> None:
        with self._outbox_lock:
            waiting = list(self._outbox)
            self._outbox.clear()
            self._outbox_scheduled = False
        for out in waiting:
            self._publish(out)

    def _publish(self, out: SuperframeOutput) -> None:
        event = out.position
        position = event.position
        self.latest = event
        self.published += 1
        now = time.monotonic()
        self._pub_times.append(now)
        self.latency.pipeline.observe(max(0.0, now - position.t_report_mono))
        ms = (now - position.t_report_mono) * 1e3
        self.position_ms.append(ms)
        if position.n_links == self.n_links:
            self.position_complete_ms.append(ms)
        bus = self.bus
        if out.occupancy is not None:
            bus.publish(out.occupancy)
        if out.zone_events:
            if self.zones is not None:
                self.zones.record(out.zone_events)
            for zone_event in out.zone_events:
                bus.publish(zone_event)
        bus.publish(event)
        if self.position_log is not None and position.present:
            self.position_log.append(position)

    def rate_hz(self) -> float:
        """Positions published per second over the last 2 s (0 when none came in the last second)."""
        times = self._pub_times
        if len(times) < 2:
            return 0.0
        now = time.monotonic()
        recent = [t for t in times if now - t <= 2.0]
        if len(recent) < 2 or now - recent[-1] > 1.0:
            return 0.0
        return (len(recent) - 1) / (recent[-1] - recent[0]) if recent[-1] > recent[0] else 0.0
