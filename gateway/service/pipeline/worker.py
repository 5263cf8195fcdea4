"""Where the per-superframe work runs: inline where the epoch arrives, or one thread where the
newest epoch wins. It knows nothing of what the work is: `process(epoch)` returns a result (or
None), `deliver(result)` takes it on.

* **Work never queues without bound.** The thread holds at most `max_pending` epochs (2). If the
  pipeline falls behind the mesh, a new epoch pushes out the oldest pending one, which is counted
  in `skipped`: a position that is late is worth less than the next one. Two slots rather than
  one because the acquisition releases an epoch with a lost report only when the next superframe
  shows the report is not coming, so that epoch and the next arrive together and both deserve a
  position. A recording at full speed, which must process every frame, submits with
  ``block=True`` instead.
* **Fast work runs where the epoch arrives.** Handing an epoch to the thread and the result
  back costs two wake-ups and two GIL hand-overs, more than the whole `lite` network (0.1-0.2 ms).
  While `inline` is set (the gateway sets it at each model swap, from the model's `run_ms`
  against `inference_inline_below_ms`), `submit` runs the work in the caller's thread, with
  nothing to queue and so nothing to skip; otherwise the thread runs it, so that a slow model
  (the `paper` network) never blocks the caller.
* One bad epoch does not end the stream: an exception in `process` or `deliver` is counted in
  `errors` (and shown in /health) and the next epoch goes on.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from pcc.gateway.contract import Epoch

R = TypeVar("R")


@dataclass
class WorkerStats:
    submitted: int = 0
    skipped: int = 0  # replaced while pending: the pipeline fell behind
    errors: int = 0
    last_error: str | None = None


class SuperframeWorker(Generic[R]):
    def __init__(self, process: Callable[[Epoch], R | None], deliver: Callable[[R], None], *,
                 name: str = "pcc-inference", max_pending: int = 2) -> None:
        self._process_fn = process
        self._deliver = deliver
        # one lock, two conditions: the thread waits for work, submit(block) and drain for room or
        # idleness; an inline epoch then wakes nobody who cannot use it
        lock = threading.Lock()
        self._cond = threading.Condition(lock)
        self._work = threading.Condition(lock)
        self.max_pending = max(1, int(max_pending))
        self.inline = False
        self._pending: deque[Epoch] = deque()
        self._busy = False  # an epoch is being processed (by the thread or inline): one at a time
        self._stop = False
        self.stats = WorkerStats()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
            self._work.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def submit(self, epoch: Epoch, *, block: bool = False, timeout_s: float | None = None) -> None:
        """Hand over an epoch. Inline when `inline` is set and nothing else is in flight; otherwise
        queued, non-blocking by default: when `max_pending` epochs wait, the oldest is dropped and
        counted."""
        with self._cond:
            self.stats.submitted += 1
            inline = self.inline and not self._pending and not self._busy and not self._stop
            if inline:
                self._busy = True
            else:
                if block:
                    self._cond.wait_for(lambda: len(self._pending) < self.max_pending or self._stop, timeout=timeout_s)
                if len(self._pending) >= self.max_pending:
                    self._pending.popleft()
                    self.stats.skipped += 1
                self._pending.append(epoch)
                self._work.notify()
                return
        try:
            self._process(epoch)
        finally:
            with self._cond:
                self._busy = False
                if self._pending:
                    self._work.notify()
                self._cond.notify_all()

    def drain(self, timeout_s: float = 10.0) -> bool:
        """Wait until nothing is pending or running (a recording's end)."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._pending and not self._busy, timeout=timeout_s)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._work.wait_for(lambda: (self._pending and not self._busy) or self._stop)
                if self._stop:
                    return
                epoch = self._pending.popleft()
                self._busy = True
                self._cond.notify_all()
            self._process(epoch)
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def _process(self, epoch: Epoch) -> None:
        try:
            result = self._process_fn(epoch)
            if result is not None:
                self._deliver(result)
        except Exception as exc:  # one bad epoch must not kill the stream; it is counted and shown in /health
            self.stats.errors += 1
            self.stats.last_error = f"{type(exc).__name__}: {exc}"
