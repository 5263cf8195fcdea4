"""A minimal gateway for the protocol tests: real pyserial ports, the real codec, no shortcuts.

It is deliberately simple (one thread, non-blocking reads) so a test failure points at the
emulator, not at this client. The production gateway lives in gateway/.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import serial

from pcc.firmware_protocol.emulator.node import default_schedule
from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.codec import StreamDecoder, encode

LINKS = ["0-1", "0-2", "0-3", "1-2", "1-3", "2-3", "0-4", "0-5", "1-4", "1-5", "2-4", "2-5", "3-4", "3-5"]


@dataclass
class Port:
    url: str
    ser: serial.SerialBase
    decoder: StreamDecoder = field(default_factory=StreamDecoder)
    received: list[tuple[float, m.Message]] = field(default_factory=list)
    closed: bool = False


class TestGateway:
    __test__ = False  # not a pytest class

    def __init__(self, urls: list[str]) -> None:
        self.ports = [Port(u, serial.serial_for_url(u, timeout=0)) for u in urls]
        self.seq = 100
        self.sync_times: dict[int, float] = {}  # superframe seq -> time.time() when sent
        self.sync_mono: dict[int, float] = {}  # ... and time.monotonic()

    def close(self) -> None:
        for p in self.ports:
            try:
                p.ser.close()
            except Exception:  # noqa: BLE001
                pass

    def pump(self, duration_s: float = 0.0) -> None:
        end = time.monotonic() + duration_s
        while True:
            got = False
            for p in self.ports:
                if p.closed:
                    continue
                try:
                    data = p.ser.read(65536)
                except serial.SerialException:
                    p.closed = True
                    continue
                if data:
                    got = True
                    now = time.monotonic()
                    p.received.extend((now, msg) for msg in p.decoder.feed(data))
            if time.monotonic() >= end:
                return
            if not got:
                time.sleep(0.001)

    def send(self, i: int, msg: m.Message) -> None:
        self.ports[i].ser.write(encode(msg))

    def command(self, i: int, msg: m.Message, timeout_s: float = 2.0) -> m.Message:
        """Send a command and wait for the answer with its seq (INFO, ACK or NACK)."""
        p = self.ports[i]
        mark = len(p.received)
        self.send(i, msg)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.pump(0.005)
            for _, r in p.received[mark:]:
                if isinstance(r, m.Info | m.Ack | m.Nack) and r.seq == msg.seq:
                    return r
        raise TimeoutError(f"node {i}: no answer to {msg}")

    def next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def setup(self, i: int, taps_before_fp: int = 5, cir_taps: int = 90) -> m.Info:
        info = self.command(i, m.Hello(self.next_seq()))
        for msg in (m.Config(self.next_seq(), cir_taps=cir_taps, taps_before_fp=taps_before_fp),
                    default_schedule(info.node_id, LINKS, self.next_seq()), m.Start(self.next_seq())):
            r = self.command(i, msg)
            assert isinstance(r, m.Ack), f"node {i}: {msg} -> {r}"
        return info

    def setup_all(self) -> list[m.Info]:
        return [self.setup(i) for i in range(len(self.ports))]

    def run_superframes(self, n: int, rate_hz: float = 40.0, first_seq: int = 0,
                        nodes: list[int] | None = None) -> None:
        """Send SYNC to every node n times at rate_hz on absolute deadlines, reading meanwhile."""
        nodes = list(range(len(self.ports))) if nodes is None else nodes
        period = 1.0 / rate_hz
        t0 = time.monotonic()
        for k in range(n):
            deadline = t0 + k * period
            self.pump(max(deadline - time.monotonic(), 0.0))
            seq = first_seq + k
            self.sync_times[seq] = time.time()
            self.sync_mono[seq] = time.monotonic()
            for i in nodes:
                if not self.ports[i].closed:
                    try:
                        self.send(i, m.Sync(seq, int(self.sync_times[seq] * 1e6)))
                    except serial.SerialException:
                        self.ports[i].closed = True

    def messages(self, i: int, kind: type) -> list:
        return [msg for _, msg in self.ports[i].received if isinstance(msg, kind)]

    def timed(self, i: int, kind: type) -> list[tuple[float, m.Message]]:
        return [(t, msg) for t, msg in self.ports[i].received if isinstance(msg, kind)]
