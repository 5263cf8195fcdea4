"""Counters of the acquisition, folded into the typed `pcc.gateway.contract.AcquisitionHealth`.

Counters are plain integers bumped on the hot path (no locks: they are only written from the event
loop, where the ports are read). `Acquisition.health()`
folds them into an `AcquisitionHealth` (the contract's pydantic model), which the service embeds
in `GET /health` and the WebSocket health message as it is.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass


class RateMeter:
    """Events per second over the last `window_s`, from a monotonic running count."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, int]] = deque()

    def update(self, now_monotonic: float, count: int) -> None:
        s = self._samples
        if s and now_monotonic - s[-1][0] < 0.05:  # at most 20 samples a second
            return
        s.append((now_monotonic, count))
        while len(s) > 2 and now_monotonic - s[1][0] >= self.window_s:
            s.popleft()

    def rate(self, now_monotonic: float, count: int) -> float:
        if not self._samples:
            return 0.0
        t0, c0 = self._samples[0]
        dt = now_monotonic - t0
        return (count - c0) / dt if dt > 0.2 else 0.0


@dataclass
class NodeCounters:
    """What one node's session counts; mutated in place by the acquisition."""

    frames: int = 0  # decoded messages of any kind
    reports: int = 0  # CIR reports
    heartbeats: int = 0  # STATUS messages
    bytes_rx: int = 0
    bytes_tx: int = 0
    crc_errors: int = 0
    bytes_skipped: int = 0
    decode_errors: int = 0  # frames with a good CRC the codec could not parse
    commands_sent: int = 0
    commands_retransmitted: int = 0
    nacks: int = 0
    reconnects: int = 0
    connect_failures: int = 0
    lost_events: int = 0
    last_seen_monotonic: float | None = None
    # the node's own counters, from its last STATUS
    node_tx: int | None = None
    node_rx: int | None = None
    node_rx_errors: int | None = None
    node_overruns: int | None = None
    temperature_c: float | None = None
    supply_v: float | None = None

    # Counters that NodeHealth reports unchanged; the byte and error counts there add the
    # serial link's and the decoder's own, so they are computed by the acquisition instead.
    PASSTHROUGH = (
        "frames", "reports", "heartbeats", "commands_sent", "commands_retransmitted", "nacks",
        "reconnects", "connect_failures", "lost_events", "node_tx", "node_rx", "node_rx_errors",
        "node_overruns", "temperature_c", "supply_v",
    )

    def passthrough(self) -> dict[str, int | float | None]:
        return {name: getattr(self, name) for name in self.PASSTHROUGH}


def monotonic_to_unix(t_monotonic: float | None) -> float | None:
    if t_monotonic is None:
        return None
    return time.time() - (time.monotonic() - t_monotonic)
