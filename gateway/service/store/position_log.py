"""The position log: every published position, batched into the database off the event loop.

The hot path only appends a row to a bounded deque; a background task writes the batch every
`position_log_flush_s` and applies the retention rule (gateway/service/store/retention.py: full rate for
the last hour, one row a second for the day, nothing older; on the data's own clock). When the database
is away rows wait (up to MAX_PENDING_ROWS, ~80 min at 40 Hz, the oldest dropped first and
counted) and are written once it answers again.
"""

from __future__ import annotations

import asyncio
import logging
import math

from sqlalchemy.exc import SQLAlchemyError

from pcc.gateway.service.errors import StorageUnavailable
from pcc.gateway.service.events import Position
from pcc.gateway.service.health import PositionLogHealth
from pcc.gateway.service.store import Store
from pcc.gateway.service.store.retention import PrunePlan, RetentionRule
from pcc.gateway.service.store.write_queue import WriteQueue

log = logging.getLogger(__name__)

MAX_PENDING_ROWS = 200_000


class PositionLog:
    def __init__(self, store: Store, *, enabled: bool, flush_s: float, rule: RetentionRule) -> None:
        self.store = store
        self.enabled = enabled
        self.flush_s = flush_s
        self.rule = rule
        self._pending = WriteQueue(store.log_positions, max_rows=MAX_PENDING_ROWS, what="position log")
        self.prune_errors = 0
        self.rows_pruned = 0
        self.newest_t: float | None = None  # the retention rule's clock: the data's own
        self._db = asyncio.Lock()  # a prune and a flush never hold the database at once (SQLite: one writer)

    def append(self, position: Position) -> None:
        """Event loop, once per position: never blocks."""
        if not self.enabled:
            return
        self.newest_t = position.t if self.newest_t is None else max(self.newest_t, position.t)
        self._pending.append({
            "seq": position.seq, "t": position.t, "x": position.x, "y": position.y, "u": position.u,
            "v": position.v, "calibrated": position.calibrated, "quality": position.quality,
            "n_links": position.n_links,
        })

    async def run(self) -> None:
        """Flush every `flush_s`, apply the retention rule every `prune_every_s` of data time; until cancelled."""
        last_prune_t: float | None = None
        thinned_until_t = -math.inf
        while True:
            await asyncio.sleep(self.flush_s)
            await self.flush()
            newest = self.newest_t
            if newest is None or not self.rule.due(newest, last_prune_t):
                continue
            last_prune_t = newest
            plan = self.rule.plan(newest, thinned_until_t)
            try:
                async with self._db:
                    self.rows_pruned += await asyncio.to_thread(self._prune, plan)
                thinned_until_t = plan.thinned_until_t
            except Exception as exc:  # the database being away must not stop the gateway
                self.prune_errors += 1
                log.warning("position log prune failed: %s", exc)

    def _prune(self, plan: PrunePlan) -> int:
        removed = 0
        if plan.delete_before_t is not None:
            removed += self.store.prune_positions(plan.delete_before_t)
        if plan.thin is not None:
            removed += self.store.thin_positions(*plan.thin, self.rule.downsample_s)
        return removed

    async def flush(self) -> None:
        async with self._db:
            await self._pending.flush()

    async def history(self, start: float, end: float, max_points: int):
        """The logged positions in [start, end], at most `max_points` evenly spaced, with what the
        last second added; (rows, total). StorageUnavailable when the database is away."""
        await self.flush()
        try:
            return await asyncio.to_thread(self.store.positions_downsampled, start, end, max_points)
        except SQLAlchemyError as exc:
            raise StorageUnavailable.because("", exc) from exc

    @property
    def rows_written(self) -> int:
        return self._pending.written

    @property
    def rows_dropped(self) -> int:
        return self._pending.dropped

    @property
    def errors(self) -> int:
        """Failed writes and prunes."""
        return self._pending.errors + self.prune_errors

    def health(self) -> PositionLogHealth:
        return PositionLogHealth(enabled=self.enabled, pending=len(self._pending), written=self.rows_written,
                                 dropped=self.rows_dropped, pruned=self.rows_pruned, errors=self.errors)
