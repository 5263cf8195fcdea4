"""Latency bookkeeping: histograms in seconds, for Prometheus (`pcc_inference_duration_seconds`,
`pcc_pipeline_latency_seconds`), and windows of the last durations in milliseconds, for the p50
and p99 of `/health`.

prometheus-client's own `Histogram`, not registered anywhere: each gateway owns its pair (tests
build several gateways in one process) and the app's collector exposes them. An observation is a
lock and a bucket search, cheap enough for every superframe. Buckets cluster around the 25 ms
superframe period.

A `MillisecondsWindow` is appended up to 40 times a second by the pipeline (the acquisition's
thread) and summarised once a second by the health snapshot (the serving thread): a preallocated
ring of float64, so a snapshot is one `np.percentile` call per window for both quantiles. The deques
it replaces were turned into arrays ten times a snapshot, 2,000 values each, about 2 ms of the
serving thread's CPU a second (issue 28's profile).
"""

from __future__ import annotations

import numpy as np
from prometheus_client import Histogram

#: superframes a window keeps (50 s at 40 Hz)
LATENCY_WINDOW = 2000
BUCKETS_S = (0.0005, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.025, 0.035, 0.05, 0.075, 0.1,
             0.25, 0.5, 1.0)


class LatencyHistograms:
    def __init__(self) -> None:
        self.inference = Histogram("pcc_inference_duration_seconds",
                                   "preprocessing + ONNX inference of one superframe", buckets=BUCKETS_S, registry=None)
        self.pipeline = Histogram("pcc_pipeline_latency_seconds",
                                  "last CIR report of a superframe -> its position published to clients",
                                  buckets=BUCKETS_S, registry=None)

    def collect(self):
        yield from self.inference.collect()
        yield from self.pipeline.collect()


class MillisecondsWindow:
    """`append(ms)`; `len()`; `percentiles((50, 99))` -> rounded values (None each while empty).

    A reader on another thread may see the newest value written and the count not yet raised (or
    the count raised and one old value): a percentile over 2,000 values does not notice."""

    __slots__ = ("_values", "_count")

    def __init__(self, capacity: int = LATENCY_WINDOW) -> None:
        if capacity < 1:
            raise ValueError(f"a latency window holds at least one value, not {capacity}")
        self._values = np.zeros(int(capacity), dtype=np.float64)
        self._count = 0

    def append(self, ms: float) -> None:
        self._values[self._count % len(self._values)] = ms
        self._count += 1

    def __len__(self) -> int:
        return min(self._count, len(self._values))

    def values(self) -> np.ndarray:
        """The kept values, oldest first (a copy)."""
        n, cap = len(self), len(self._values)
        if n < cap:
            return self._values[:n].copy()
        start = self._count % cap
        return np.concatenate([self._values[start:], self._values[:start]])

    def percentiles(self, qs: tuple[float, ...] = (50.0, 99.0), digits: int = 3) -> tuple[float | None, ...]:
        n = len(self)
        if n == 0:
            return (None,) * len(qs)
        return tuple(round(float(v), digits) for v in np.percentile(self._values[:n], qs))
