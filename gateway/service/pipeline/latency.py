"""Latency histograms in seconds, for Prometheus (`pcc_inference_duration_seconds`,
`pcc_pipeline_latency_seconds`).

prometheus-client's own `Histogram`, not registered anywhere: each gateway owns its pair (tests
build several gateways in one process) and the app's collector exposes them. An observation is a
lock and a bucket search, cheap enough for every superframe. Buckets cluster around the 25 ms
superframe period.
"""

from __future__ import annotations

from prometheus_client import Histogram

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
