"""Publish/subscribe for what the service produces; the pipeline does not know who listens.

Each subscriber (a WebSocket, an SSE stream, the MQTT publisher) owns one bounded asyncio queue of
typed events (`pcc.gateway.service.events`). `publish` never waits: when a queue is full, its
oldest event is dropped to make room and counted against that subscriber alone, so a client that
stops reading loses old positions and nobody else notices. An event's JSON text is made once,
by whichever subscriber asks first (`Event.json`), not once per client.

Runs on the event loop only (the pipeline hands its results over with
`loop.call_soon_threadsafe`).
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field

from pcc.gateway.service.events import Event, Topic


@dataclass(eq=False)
class Subscription:
    id: int
    topics: frozenset[Topic]
    queue: asyncio.Queue[Event]
    label: str = ""
    delivered: int = 0
    dropped: int = 0
    closed: bool = field(default=False)

    async def get(self) -> Event:
        event = await self.queue.get()
        self.delivered += 1
        return event

    def get_nowait(self) -> Event:
        event = self.queue.get_nowait()
        self.delivered += 1
        return event


class Bus:
    def __init__(self, *, queue_size: int = 64) -> None:
        self.queue_size = int(queue_size)
        self._subs: dict[int, Subscription] = {}
        self._ids = itertools.count(1)
        self.published = {topic: 0 for topic in Topic}
        self.dropped_total = 0
        self.latest: dict[Topic, Event] = {}

    def subscribe(self, topics: Iterable[Topic] = tuple(Topic), *, label: str = "",
                  queue_size: int | None = None) -> Subscription:
        sub = Subscription(next(self._ids), frozenset(topics), asyncio.Queue(queue_size or self.queue_size), label)
        self._subs[sub.id] = sub
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        sub.closed = True
        self._subs.pop(sub.id, None)

    @property
    def subscribers(self) -> list[Subscription]:
        return list(self._subs.values())

    def publish(self, event: Event) -> None:
        topic = event.topic
        self.latest[topic] = event
        self.published[topic] += 1
        for sub in self._subs.values():
            if topic not in sub.topics:
                continue
            q = sub.queue
            if q.full():
                try:
                    q.get_nowait()
                except asyncio.QueueEmpty:  # pragma: no cover - single-threaded, cannot happen
                    pass
                sub.dropped += 1
                self.dropped_total += 1
            q.put_nowait(event)
