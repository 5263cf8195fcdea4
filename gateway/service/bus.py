"""Publish/subscribe for what the service produces; the pipeline does not know who listens.

Each subscriber (a WebSocket, an SSE stream, the MQTT publisher) owns one bounded asyncio queue of
typed events (`pcc.gateway.service.events`). `publish` never waits: when a queue is full, its
oldest event is dropped to make room and counted against that subscriber alone, so a client that
stops reading loses old positions and nobody else notices. An event's JSON text is made once,
by whichever subscriber asks first (`Event.json`), not once per client.

Runs on the event loop only (the pipeline hands its results over with
`loop.call_soon_threadsafe`). A subscriber's queue is an `EventQueue`: asyncio.Queue's methods
that the bus and its readers use, on a deque with one waiting reader; publishing to 20 clients 40
times a second through asyncio.Queue's general machinery (its getters and putters, a future per
`get`) cost the serving thread more than the sends themselves (docs/performance.md).
"""

from __future__ import annotations

import asyncio
import itertools
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

from pcc.gateway.service.events import Event, Topic


class EventQueue:
    """A bounded FIFO of events for one reader: `put_nowait`, `get_nowait`, `await get()`, `empty`,
    `full`, `qsize`, as asyncio.Queue has them (QueueFull, QueueEmpty included). One reader at a
    time awaits `get` (each subscription has one); the writer never waits."""

    __slots__ = ("maxsize", "_items", "_waiter")

    def __init__(self, maxsize: int) -> None:
        self.maxsize = int(maxsize)
        self._items: deque[Event] = deque()
        self._waiter: asyncio.Future | None = None

    def qsize(self) -> int:
        return len(self._items)

    def empty(self) -> bool:
        return not self._items

    def full(self) -> bool:
        return 0 < self.maxsize <= len(self._items)

    def put_nowait(self, item: Event) -> None:
        if self.full():
            raise asyncio.QueueFull
        self._items.append(item)
        waiter = self._waiter
        if waiter is not None:
            self._waiter = None
            if not waiter.done():
                waiter.set_result(None)

    def get_nowait(self) -> Event:
        if not self._items:
            raise asyncio.QueueEmpty
        return self._items.popleft()

    async def get(self) -> Event:
        while not self._items:
            waiter = self._waiter = asyncio.get_running_loop().create_future()
            try:
                await waiter
            finally:
                if self._waiter is waiter:
                    self._waiter = None
        return self._items.popleft()


@dataclass(eq=False)
class Subscription:
    id: int
    topics: frozenset[Topic]
    queue: EventQueue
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
        sub = Subscription(next(self._ids), frozenset(topics), EventQueue(queue_size or self.queue_size), label)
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
