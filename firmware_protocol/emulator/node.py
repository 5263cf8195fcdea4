"""One emulated DW1000 node, written like its firmware: a protocol state machine with no I/O.

A transport calls `connect(now)`, `feed(bytes, now)` with what the gateway sent, `poll(now)` for
the bytes due on the wire, and sleeps until `next_due()`. Faults (faults.py) are applied where a
real node would suffer them: lost frames on air, a full serial buffer, a noisy line, a replug.
"""

from __future__ import annotations

import heapq
import itertools
import random
from dataclasses import dataclass, field, replace

from pcc.constants import SUPERFRAME_RATE_HZ
from pcc.firmware_protocol.emulator.faults import Faults
from pcc.firmware_protocol.emulator.world import World
from pcc.firmware_protocol.wire import codec, dw1000, registry
from pcc.firmware_protocol.wire import messages as m

FW_VERSION = (1, 0, 0)
HEARTBEAT_S = 0.5  # STATUS period: PROTOCOL.md asks for at least 1 Hz
OUTPUT_LIMIT_FRAMES = 256  # serial TX buffer of the node; beyond it reports are dropped (overrun)

VALID = {
    "channel": {1, 2, 3, 4, 5, 7},
    "prf_mhz": {16, 64},
    "preamble_length": {64, 128, 256, 512, 1024, 1536, 2048, 4096},
    "data_rate_kbps": {110, 850, 6800},
    "sfd_mode": {0, 1},
}
_CONFIG_LAYOUT = registry.BY_CLASS[m.Config].layout


def config_error(c: m.Config) -> int | None:
    """The field number (PROTOCOL.md 5.3) of the first invalid CONFIG field, or None."""
    for name, ok in VALID.items():
        if getattr(c, name) not in ok:
            return _CONFIG_LAYOUT.field_number(name)
    lo, hi = (1, 8) if c.prf_mhz == 16 else (9, 24)
    if not lo <= c.preamble_code <= hi:
        return _CONFIG_LAYOUT.field_number("preamble_code")
    acc = 992 if c.prf_mhz == 16 else m.MAX_TAPS
    if not 1 <= c.cir_taps <= acc:
        return _CONFIG_LAYOUT.field_number("cir_taps")
    if not 0 <= c.taps_before_fp < c.cir_taps:
        return _CONFIG_LAYOUT.field_number("taps_before_fp")
    return None


def schedule_error(s: m.Schedule, node_id: int) -> bool:
    if not 1 <= len(s.slots) <= m.MAX_SLOTS or s.superframe_period_us == 0:
        return True
    offs = [x.offset_us for x in s.slots]
    if any(b <= a for a, b in zip(offs, offs[1:], strict=False)):
        return True
    if offs[-1] >= s.superframe_period_us or s.report_offset_us >= s.superframe_period_us:
        return True
    return any(x.report and x.tx_node == node_id for x in s.slots)


def default_schedule(node_id: int, links: list[str], seq: int = 0, rate_hz: float = SUPERFRAME_RATE_HZ,
                     transmitters: tuple[int, ...] = (0, 1, 2, 3)) -> m.Schedule:
    """The project's slot table (PROTOCOL.md 3.4) with node `node_id`'s report flags."""
    reported = {tuple(int(v) for v in link.split("-")) for link in links}
    slots = tuple(m.Slot(tx, 1000 + 2000 * i, (tx, node_id) in reported) for i, tx in enumerate(transmitters))
    return m.Schedule(seq, int(round(1e6 / rate_hz)), 1000 + 2000 * len(transmitters), slots)


@dataclass
class NodeCounters:
    tx_count: int = 0
    rx_count: int = 0
    rx_error_count: int = 0
    overrun_count: int = 0
    report_count: int = 0
    sync_count: int = 0
    dropped_reports: int = 0  # by the drop_rate fault
    duplicated_reports: int = 0
    reordered_reports: int = 0
    corrupted_bytes: int = 0
    garbage_bytes: int = 0
    connections: int = 0
    disconnects: int = 0
    commands_lost: int = 0  # by command_drop_rate / swallow_commands
    commands: dict[str, int] = field(default_factory=dict)


class EmulatedNode:
    def __init__(self, node_id: int, role: m.Role, world: World, faults: Faults | None = None, *,
                 seed: int = 0, eui64: int | None = None) -> None:
        self.node_id = node_id
        self.role = role
        self.world = world
        self.faults = faults if faults is not None else Faults()
        self.rng = random.Random(seed * 1000 + node_id)
        self.eui64 = eui64 if eui64 is not None else 0x00DECA0000000000 | node_id
        self.counters = NodeCounters()
        self._clock_offset = self.rng.randrange(1 << 40)  # the chip's free-running counter
        self._out: list[tuple[float, int, bytes]] = []
        self._order = itertools.count()
        self._last_due = 0.0
        self._reset(0.0)
        self.connected = False
        self.connected_at = 0.0
        self.down_until = 0.0  # disconnect fault: away until then
        self.decoder = codec.StreamDecoder()
        self._commands_seen = 0
        self._handlers = registry.handler_table(self)

    # -- lifecycle ---------------------------------------------------------------------------
    def _reset(self, now: float) -> None:
        self.state = m.NodeState.IDLE
        self.config: m.Config | None = None
        self.schedule: m.Schedule | None = None
        self.gateway_major: int | None = None
        self._last_answer: tuple[int, int, bytes] | None = None
        self.boot_time = now
        self._next_heartbeat = now
        self._out.clear()

    def connect(self, now: float) -> None:
        """A gateway opened the port. A node that was away (or never seen) has just booted."""
        self.connected = True
        self.connected_at = now
        self.counters.connections += 1
        self.decoder = codec.StreamDecoder(on_unknown=self._unknown_command, on_short=self._short_command)
        self._reset(now)
        self._commands_seen = 0
        self._send(self._info(0xFFFF), now)

    @property
    def protocol_major(self) -> int:
        return int(self.faults.protocol_major) or m.PROTOCOL_MAJOR

    def _info(self, seq: int) -> m.Info:
        announced = (self.node_id + int(self.faults.node_id_shift)) % 256
        return m.Info(seq, self.protocol_major, m.PROTOCOL_MINOR, announced, self.role, *FW_VERSION,
                      m.DW1000_DEVICE_ID, m.MAX_TAPS, self.eui64)

    def disconnect(self, now: float) -> None:
        self.connected = False
        self._reset(now)

    def stalled(self, now: float) -> bool:
        f = self.faults
        if not f.stall_after_s or now - self.connected_at < f.stall_after_s:
            return False
        return not f.stall_s or now - self.connected_at < f.stall_after_s + f.stall_s

    def should_disconnect(self, now: float) -> bool:
        f = self.faults
        return bool(self.connected and f.disconnect_after_s and now - self.connected_at >= f.disconnect_after_s)

    # -- input -------------------------------------------------------------------------------
    def feed(self, data: bytes, now: float) -> None:
        if self.stalled(now):
            return
        self._now = now  # for the NACKs the decoder's callbacks send while it parses `data`
        for msg in self.decoder.feed(data):
            self._handle(msg, now)

    def _unknown_command(self, mtype: int, payload: bytes) -> None:
        self._refuse(mtype, payload, m.NackCode.UNKNOWN_COMMAND)

    def _short_command(self, mtype: int, payload: bytes) -> None:
        if registry.BY_TYPE[mtype].is_command:  # a short SYNC is only counted, as a lost one
            self._refuse(mtype, payload, m.NackCode.BAD_LENGTH)

    def _refuse(self, mtype: int, payload: bytes, code: m.NackCode) -> None:
        """NACK a frame the decoder could not make a command of; its seq is in its first two bytes."""
        seq = int.from_bytes(payload[:2], "little") if len(payload) >= 2 else 0xFFFF
        self._answer(seq, mtype, m.Nack(seq, mtype, code), self._now)

    _now = 0.0

    def _handle(self, msg: m.Message, now: float) -> None:
        """Dispatch through the message dictionary: `on_<name>` handles a message; commands first
        pass what every command suffers (loss on the line, retransmission, version check)."""
        self._now = now
        name = type(msg).__name__
        self.counters.commands[name] = self.counters.commands.get(name, 0) + 1
        handler = self._handlers.get(type(msg))
        if handler is None:
            return  # node -> gateway messages echoed back: ignore
        spec = registry.spec_of(msg)
        if not spec.is_command:
            handler(msg, now)
            return
        f = self.faults
        self._commands_seen += 1
        if self._commands_seen <= f.swallow_commands or (f.command_drop_rate and self.rng.random() < f.command_drop_rate):
            self.counters.commands_lost += 1
            return
        if m.MsgType.ACK not in spec.answer:  # HELLO: answered by INFO, always, in every state
            handler(msg, now)
            return
        mtype = spec.msg_type
        if self._last_answer and self._last_answer[:2] == (msg.seq, mtype):
            self._queue(self._last_answer[2], now)  # a retransmission: answer again, apply once
            return
        if self.gateway_major is not None and self.gateway_major != self.protocol_major:
            self._answer(msg.seq, mtype, m.Nack(msg.seq, mtype, m.NackCode.VERSION_MISMATCH), now)
            return
        reply = handler(msg, now)
        if self.state == m.NodeState.IDLE and self.config is not None and self.schedule is not None:
            self.state = m.NodeState.CONFIGURED
        self._answer(msg.seq, mtype, reply, now)

    # -- handlers (found by registry.handler_table; an ACKed command's handler returns the answer)
    def on_sync(self, msg: m.Sync, now: float) -> None:
        if self.state == m.NodeState.RUNNING:
            self._superframe(msg, now)

    def on_hello(self, msg: m.Hello, now: float) -> None:
        self.gateway_major = msg.protocol_major
        self._send(self._info(msg.seq), now)

    def on_config(self, msg: m.Config, now: float) -> m.Ack | m.Nack:
        if self.state == m.NodeState.RUNNING:
            return m.Nack(msg.seq, m.MsgType.CONFIG, m.NackCode.BUSY)
        bad = config_error(msg)
        if bad is not None:
            return m.Nack(msg.seq, m.MsgType.CONFIG, m.NackCode.BAD_PARAMETER, bad)
        self.config = msg
        return m.Ack(msg.seq, m.MsgType.CONFIG)

    def on_schedule(self, msg: m.Schedule, now: float) -> m.Ack | m.Nack:
        if self.state == m.NodeState.RUNNING:
            return m.Nack(msg.seq, m.MsgType.SCHEDULE, m.NackCode.BUSY)
        if schedule_error(msg, self.node_id):
            return m.Nack(msg.seq, m.MsgType.SCHEDULE, m.NackCode.SCHEDULE_CONFLICT)
        self.schedule = msg
        return m.Ack(msg.seq, m.MsgType.SCHEDULE)

    def on_start(self, msg: m.Start, now: float) -> m.Ack | m.Nack:
        if self.config is None or self.schedule is None:
            return m.Nack(msg.seq, m.MsgType.START, m.NackCode.NOT_CONFIGURED)
        self.state = m.NodeState.RUNNING
        return m.Ack(msg.seq, m.MsgType.START)

    def on_stop(self, msg: m.Stop, now: float) -> m.Ack:
        if self.state == m.NodeState.RUNNING:
            self.state = m.NodeState.CONFIGURED
        return m.Ack(msg.seq, m.MsgType.STOP)

    def _answer(self, seq: int, mtype: int, reply: m.Message, now: float) -> None:
        data = codec.encode(reply)
        self._last_answer = (seq, mtype, data)
        self._queue(data, now)

    # -- the superframe ----------------------------------------------------------------------
    def _superframe(self, sync: m.Sync, now: float) -> None:
        cfg, sched = self.config, self.schedule
        assert cfg is not None and sched is not None
        self.counters.sync_count += 1
        sf = self.world.superframe(sync.superframe_seq)
        regs = self.world.registers(sf, cfg.cir_taps, cfg.taps_before_fp)
        base = self._clock_offset + int((now - self.boot_time) / dw1000.TIMESTAMP_UNIT_S)
        reports = []
        for slot in sched.slots:
            if slot.tx_node == self.node_id:
                self.counters.tx_count += 1
                continue
            li = self.world.link_index(slot.tx_node, self.node_id)
            if li is None:
                continue  # nobody transmits in that slot in this world
            r = regs[li]
            if r.lost:
                self.counters.rx_error_count += 1
                continue
            self.counters.rx_count += 1
            if not slot.report:
                continue
            ts = (base + slot.offset_us * 63_898 + r.fp_index) % (1 << 40)  # 1 us = 63 898 units
            reports.append(m.CirReport(
                sync.superframe_seq, slot.tx_node, self.node_id, ts, r.fp_index, *r.fp_ampl, r.cir_pwr,
                r.rxpacc, r.rxpacc, r.std_noise, r.lde_threshold, r.window_start_tap, r.flags, r.taps,
            ))
        f = self.faults
        out = []
        for rep in reports:
            if f.drop_rate and self.rng.random() < f.drop_rate:
                self.counters.dropped_reports += 1
                continue
            out.append(rep)
            if f.duplicate_rate and self.rng.random() < f.duplicate_rate:
                self.counters.duplicated_reports += 1
                out.append(rep)
        if f.reorder_rate:
            for i in range(len(out) - 1):
                if self.rng.random() < f.reorder_rate:
                    out[i], out[i + 1] = out[i + 1], out[i]
                    self.counters.reordered_reports += 1
        if out:  # FINAL on the last report sent (PROTOCOL.md 3.4); with none sent there is nothing to mark
            out[-1] = replace(out[-1], flags=int(out[-1].flags | m.CirFlags.FINAL))
        due = now + sched.report_offset_us * 1e-6
        for rep in out:
            self.counters.report_count += 1
            self._send(rep, due)

    # -- output ------------------------------------------------------------------------------
    def _send(self, msg: m.Message, due: float) -> None:
        self._queue(codec.encode(msg), due)

    def _queue(self, data: bytes, due: float) -> None:
        f = self.faults
        if len(self._out) >= OUTPUT_LIMIT_FRAMES:
            self.counters.overrun_count += 1
            return
        if f.garbage_rate and self.rng.random() < f.garbage_rate:
            junk = bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 16)))
            self.counters.garbage_bytes += len(junk)
            data = junk + data
        due += f.delay_ms * 1e-3 + (self.rng.random() * f.jitter_ms * 1e-3 if f.jitter_ms else 0.0)
        due = max(due, self._last_due)  # a serial line keeps order
        self._last_due = due
        heapq.heappush(self._out, (due, next(self._order), data))

    def _heartbeat(self, now: float) -> None:
        c = self.counters
        temp = 2350 + int(50 * self.rng.random())  # the SAR temperature, 23.5 degC +- noise
        self._queue(codec.encode(m.Status(
            int((now - self.boot_time) * 1000) & 0xFFFFFFFF, self.state, c.tx_count, c.rx_count,
            c.rx_error_count, c.overrun_count, c.report_count, c.sync_count, temp, 3300,
        )), now)

    def next_due(self) -> float:
        due = self._next_heartbeat
        if self._out:
            due = min(due, self._out[0][0])
        return due

    def poll(self, now: float) -> bytes:
        """The bytes due on the wire by `now` (empty while stalled)."""
        if self.stalled(now):
            self._out.clear()
            self._next_heartbeat = now + HEARTBEAT_S
            return b""
        if now >= self._next_heartbeat:
            self._heartbeat(now)
            self._next_heartbeat += HEARTBEAT_S
            if self._next_heartbeat <= now:  # fell behind (a stall, a slow loop): no burst
                self._next_heartbeat = now + HEARTBEAT_S
        parts = []
        while self._out and self._out[0][0] <= now:
            parts.append(heapq.heappop(self._out)[2])
        data = b"".join(parts)
        if data and self.faults.corrupt_rate:
            data = self._corrupt(data)
        return data

    def _corrupt(self, data: bytes) -> bytes:
        rate = self.faults.corrupt_rate
        b = bytearray(data)
        # geometric gaps between corrupted bytes: O(number of flips), not O(bytes)
        i = int(self.rng.expovariate(rate)) if rate < 1 else 0
        while i < len(b):
            b[i] ^= 1 << self.rng.randrange(8)
            self.counters.corrupted_bytes += 1
            i += 1 + (int(self.rng.expovariate(rate)) if rate < 1 else 0)
        return bytes(b)
