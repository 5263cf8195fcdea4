"""A recording as an epoch source: its superframes through the ring buffer, as live, to the service.

`pcc replay` runs the service on one instead of the serial links (`pcc.gateway.replay_cli`), so a
replayed position comes out of the same code as a live one. The frames go through
`recorder.replay_epochs` (the ring buffer and its missing-link policy, as `pcc record` stored
them), from a thread of their own, as the serial links would deliver them. Each epoch is stamped
as if its last report had just arrived, so the service's latencies are what a live superframe
would see. `speed` 1 paces the frames at the recording's own rate and hands each over without
waiting (a late pipeline skips, as live); `speed` None hands each over as soon as the pipeline has
room (nothing is skipped).
"""

from __future__ import annotations

import asyncio
import dataclasses
import sys
import threading
import time
from pathlib import Path

from pcc.gateway.acquisition.recorder import replay_epochs
from pcc.gateway.contract import AcquisitionHealth, EpochSink, SuperframeHealth

#: how long a frame at full speed may wait for the pipeline before it is handed over anyway
WAIT_FOR_ROOM_S = 30.0


class RecordingSource:
    def __init__(self, path: str | Path, sink: EpochSink, *, speed: float | None, rate_hz: float,
                 limit_frames: int | None = None, progress: bool = False) -> None:
        self.path = Path(path)
        self.sink = sink
        self.speed = speed
        self.rate_hz = float(rate_hz)
        self.limit_frames = limit_frames
        self.progress = progress
        self.fed = 0
        self.complete = 0
        self.degraded = 0
        self.last_seq: int | None = None
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._feed, name="pcc-recording", daemon=True)
        self._t_start = time.monotonic()

    async def start(self) -> None:
        self._t_start = time.monotonic()
        self._thread.start()

    async def stop(self) -> None:
        self._stop.set()
        await asyncio.to_thread(self._thread.join, 5.0)

    async def finished(self) -> int:
        """Wait until every frame was handed over; the number handed over (raises what the feed raised)."""
        await asyncio.to_thread(self._done.wait)
        if self.error is not None:
            raise self.error
        return self.fed

    def _feed(self) -> None:
        try:
            t0_wall, t0_rec = time.monotonic(), None
            for n, epoch in enumerate(replay_epochs(self.path)):
                if self._stop.is_set() or (self.limit_frames is not None and n >= self.limit_frames):
                    break
                if self.progress and n and n % 400 == 0:
                    print(f"\rreplayed {n} frames", end="", file=sys.stderr, flush=True)
                if self.speed is not None:
                    t0_rec = epoch.t if t0_rec is None else t0_rec
                    delay_s = t0_wall + (epoch.t - t0_rec) / self.speed - time.monotonic()
                    if delay_s > 0:
                        time.sleep(delay_s)
                now = time.monotonic()
                arrived = dataclasses.replace(epoch, t_last_report_monotonic=now, t_emit_monotonic=now)
                if self.speed is None:
                    self.sink.on_epoch_waiting(arrived, WAIT_FOR_ROOM_S)
                else:
                    self.sink.on_epoch(arrived)
                self.fed += 1
                self.complete += epoch.complete
                self.degraded += epoch.degraded
                self.last_seq = epoch.seq
        except BaseException as exc:  # handed to `finished`
            self.error = exc
        finally:
            if self.progress:
                print(file=sys.stderr)
            self._done.set()

    def health(self) -> AcquisitionHealth:
        """No nodes or links: the superframes handed over so far."""
        running_s = time.monotonic() - self._t_start
        rate = self.fed / running_s if running_s > 0 else 0.0
        target = self.rate_hz * self.speed if self.speed is not None else 0.0
        superframe = SuperframeHealth(
            rate_hz=round(rate, 3), target_rate_hz=target, period_s=1.0 / target if target else 0.0,
            seq=self.last_seq, epochs=self.fed, complete=self.complete, degraded=self.degraded,
            incomplete=self.fed - self.complete, skipped_superframes=0,
            late_wakeups=0, reports=0, late_reports=0, duplicate_reports=0, unexpected_reports=0, ring_overflow=0,
            ring_pending=0, callback_errors=0, sync_lateness_ms_p50=0.0, sync_lateness_ms_p99=0.0,
            running_s=round(running_s, 3))
        return AcquisitionHealth(t=time.time(), running=not self._done.is_set(), nodes=[], links=[],
                                 superframe=superframe)
