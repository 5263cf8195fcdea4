"""Node and link state changes, as the acquisition reports them (`pcc.gateway.contract.MeshEvent`),
written to the database's node_events / link_events tables.

The acquisition calls `record` on the event loop where it sees the change; the rows are written
in batches off the loop, so a slow database never delays the superframes.
"""

from __future__ import annotations

import asyncio
import logging

from pcc.gateway.contract import MeshEvent
from pcc.gateway.service.health import MeshEventsHealth
from pcc.gateway.service.store import Store

log = logging.getLogger(__name__)

MAX_PENDING_EVENTS = 10_000


class MeshEventLog:
    def __init__(self, store: Store, *, flush_s: float = 1.0) -> None:
        self.store = store
        self.flush_s = flush_s
        self._pending: list[MeshEvent] = []
        self.recorded = 0
        self.errors = 0

    def record(self, event: MeshEvent) -> None:
        if len(self._pending) < MAX_PENDING_EVENTS:
            self._pending.append(event)

    async def run(self) -> None:
        while True:
            await asyncio.sleep(self.flush_s)
            await self.flush()

    async def flush(self) -> None:
        if not self._pending:
            return
        events, self._pending = self._pending, []
        nodes = [{"t": e.t, "node_id": int(e.subject), "event": e.event, "detail": e.detail}
                 for e in events if e.kind == "node"]
        links = [{"t": e.t, "link": e.subject, "event": e.event, "detail": e.detail} for e in events if e.kind == "link"]
        try:
            await asyncio.to_thread(self.store.log_node_events, nodes)
            await asyncio.to_thread(self.store.log_link_events, links)
            self.recorded += len(events)
        except Exception as exc:  # the database being away must not stop the gateway
            self.errors += 1
            log.warning("mesh event write failed (%d events dropped): %s", len(events), exc)

    def health(self) -> MeshEventsHealth:
        return MeshEventsHealth(recorded=self.recorded, pending=len(self._pending), errors=self.errors)
