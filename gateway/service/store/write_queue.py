"""Rows for one table, written in batches off the event loop.

The event loop only appends to a bounded deque (the oldest row dropped and counted when full);
`flush` hands the batch to a synchronous writer in a worker thread. When the database is away the
batch goes back to the front of the queue for the next try, so nothing is lost until the bound.
Flushes take turns: one that a reader starts (to see every row so far) waits for a batch the
background task is still writing, so when it returns every row appended before it is in the table.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from collections.abc import Callable, Iterable

log = logging.getLogger(__name__)


class WriteQueue:
    def __init__(self, write: Callable[[list[dict]], object], *, max_rows: int, what: str) -> None:
        self._write = write
        self.max_rows = int(max_rows)
        self.what = what
        self._rows: deque[dict] = deque()
        self.written = 0
        self.dropped = 0
        self.errors = 0
        self._flushing = asyncio.Lock()

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, row: dict) -> None:
        if len(self._rows) >= self.max_rows:
            self._rows.popleft()
            self.dropped += 1
        self._rows.append(row)

    def discard(self, keep: Callable[[dict], bool]) -> None:
        """Drop the waiting rows for which `keep` is false (their subject was deleted)."""
        self._rows = deque(r for r in self._rows if keep(r))

    async def flush(self) -> None:
        async with self._flushing:
            if not self._rows:
                return
            rows = list(self._rows)
            self._rows.clear()
            try:
                await asyncio.to_thread(self._write, rows)
                self.written += len(rows)
            except Exception as exc:  # the database being away must not stop the gateway
                self.errors += 1
                log.warning("%s write failed (%d rows kept for the next try): %s", self.what, len(rows), exc)
                self._requeue(rows)

    def _requeue(self, rows: Iterable[dict]) -> None:
        rows = list(rows)[-self.max_rows:]
        self._rows.extendleft(reversed(rows))
        while len(self._rows) > self.max_rows:
            self._rows.popleft()
            self.dropped += 1
