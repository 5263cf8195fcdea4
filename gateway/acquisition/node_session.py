"""One node's protocol session: handshake, configuration, liveness, reconnection.

Each node gets a `NodeSession` that keeps it configured and running (PROTOCOL.md section 3): the
HELLO/INFO handshake, CONFIG and SCHEDULE with acknowledgement and retransmission, START, then
liveness (probes, silence timeout, resets) and reconnection with back-off. The superframe timing
it is configured with comes from `pcc.gateway.acquisition.tdma`.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import time
from collections.abc import Callable

from pcc.firmware_protocol.wire.codec import encode
from pcc.firmware_protocol.wire.messages import (
    DW1000_DEVICE_ID,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    Ack,
    CirReport,
    Config,
    Hello,
    Info,
    Message,
    MsgType,
    Nack,
    NackCode,
    Role,
    Schedule,
    Start,
    Status,
    Stop,
)
from pcc.firmware_protocol.wire.messages import NodeState as ProtoNodeState
from pcc.firmware_protocol.wire.messages import Slot as ProtoSlot
from pcc.firmware_protocol.wire.registry import handler_table, spec_of
from pcc.gateway.acquisition.health import NodeCounters
from pcc.gateway.acquisition.serial_link import FrameLog, LinkError, SerialLink
from pcc.gateway.acquisition.settings import MeshConfig, NodeConfig
from pcc.gateway.acquisition.tdma import SlotTable

log = logging.getLogger(__name__)
LOST_LOG_EVERY_S = 10.0  # the same failure of a node that cannot come back is logged at most this often


class NodeState(enum.StrEnum):
    CONNECTING = "connecting"  # opening the port, HELLO/INFO handshake
    CONFIGURED = "configured"  # CONFIG and SCHEDULE acknowledged, not yet started
    RUNNING = "running"  # START acknowledged; answers SYNC
    LOST = "lost"  # silent past node_timeout_s or the port failed; reconnecting with back-off


class Backoff:
    """Exponential reconnect delay, doubling from `min_s` to `max_s`, reset after a success."""

    def __init__(self, min_s: float, max_s: float) -> None:
        self.min_s = min_s
        self.max_s = max_s
        self._next_s = min_s

    def next_delay_s(self) -> float:
        delay = self._next_s
        self._next_s = min(self.max_s, self._next_s * 2)
        return delay

    def reset(self) -> None:
        self._next_s = self.min_s

    def hold_at_max(self) -> None:
        """For a node that answered but cannot be used: retrying fast would not help."""
        self._next_s = self.max_s


class CommandError(Exception):
    """A command was refused (NACK) or never answered; the node is reconnected."""


class NodeRefused(CommandError):
    """The node cannot be used as configured (wrong id, role, chip or protocol major)."""


def schedule_for(config: MeshConfig, table: SlotTable, node_id: int, seq: int) -> Schedule:
    """SCHEDULE for one node: the common slot table, with report flags for the links it receives."""
    links = set(config.link_pairs)
    slots = tuple(
        ProtoSlot(tx_node=s.node_id, offset_us=round(s.offset_s * 1e6), report=(s.node_id, node_id) in links)
        for s in table.slots
    )
    return Schedule(
        seq=seq,
        superframe_period_us=round(table.period_s * 1e6),
        report_offset_us=round(table.used_s * 1e6),
        slots=slots,
    )


def config_message(config: MeshConfig, seq: int) -> Config:
    r = config.radio
    return Config(
        seq=seq,
        channel=r.channel,
        prf_mhz=r.prf_mhz,
        preamble_length=r.preamble_length,
        data_rate_kbps=r.data_rate_kbps,
        preamble_code=r.preamble_code,
        sfd_mode=r.sfd_mode,
        cir_taps=r.cir_taps,
        taps_before_fp=r.taps_before_first_path,
    )


class NodeSession:
    """Keeps one node configured and running, for as long as the acquisition runs.

    `run()` loops: open the port, HELLO until INFO (checking id, role, chip and protocol version),
    CONFIG, SCHEDULE, START (each acknowledged, retransmitted as PROTOCOL.md 3.1 says), then watch
    the node: any frame counts as a sign of life, a HELLO probes a node that has been quiet for
    `probe_after_s`, and silence past `node_timeout_s`, a failed port, an unsolicited INFO (the node
    reset) or a STATUS saying it is no longer running makes it LOST. A lost node is reconnected
    after an exponential back-off and configured from scratch.
    """

    def __init__(
        self,
        node: NodeConfig,
        config: MeshConfig,
        table: SlotTable,
        *,
        on_report: Callable[[NodeSession, CirReport, float], None],
        on_state: Callable[[NodeSession, NodeState], None] | None = None,
        on_cir_payload: Callable[[NodeSession, memoryview, int, int, float], bool] | None = None,
    ) -> None:
        self.node = node
        self._on_cir = on_cir_payload
        self.config = config
        self.table = table
        self._on_report = on_report
        self._on_state = on_state
        self.state = NodeState.CONNECTING
        self.state_since_monotonic = time.monotonic()
        self.counters = NodeCounters()
        self.info: Info | None = None
        self.last_error: str | None = None
        self.link: SerialLink | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._cmd_seq = 0
        self._pending: dict[int, tuple[int, asyncio.Future]] = {}
        self._lost = asyncio.Event()  # set when the node is lost (asyncio.Event binds to no loop until used)
        self._lost_reason = ""
        self._running_since = 0.0
        self._last_probe = 0.0
        self._base_stats: dict[str, int] = {}
        self.backoff = Backoff(config.timing.reconnect_backoff_min_s, config.timing.reconnect_backoff_max_s)
        self.running_event = asyncio.Event()  # set while RUNNING
        self._handlers = handler_table(self)
        self.frame_log = FrameLog()  # the last frames each way, across reconnects (serial_dump)
        # True while the acquisition calls `check_liveness` at every superframe; until then (and for
        # a session on its own) `_watch` polls ten times a second
        self.liveness_by_caller = False
        self._lost_streak = 0  # failures since the node last ran
        self._lost_logged, self._lost_logged_t, self._lost_unlogged = "", 0.0, 0

    # -- state ------------------------------------------------------------------------------
    def _set_state(self, state: NodeState) -> None:
        if state is self.state:
            return
        previous, self.state = self.state, state
        self.state_since_monotonic = time.monotonic()
        if state is NodeState.RUNNING:
            self._running_since = self.state_since_monotonic
            self.running_event.set()
        else:
            self.running_event.clear()
        if self._on_state is not None:
            self._on_state(self, state, previous)

    @property
    def connected(self) -> bool:
        return self.link is not None and self.link.is_open

    def decoder_stats(self) -> dict[str, int]:
        """Decoder counters summed over every connection this session made."""
        out = dict(self._base_stats)
        if self.link is not None:
            for k, v in self.link.decoder.stats.as_dict().items():
                out[k] = out.get(k, 0) + v
        return out

    # -- the session loop -------------------------------------------------------------------
    async def run(self) -> None:
        self._loop = asyncio.get_running_loop()
        first = True
        try:
            while True:
                if not first:
                    delay = self.backoff.next_delay_s()
                    await asyncio.sleep(delay)
                    self.counters.reconnects += 1
                first = False
                self._set_state(NodeState.CONNECTING)
                self._lost.clear()
                try:
                    await self._connect()
                    await self._configure()
                    self._set_state(NodeState.RUNNING)
                    self._lost_streak = 0
                    self.backoff.reset()
                    self.last_error = None
                    await self._watch()
                except NodeRefused as exc:
                    self._mark_lost(str(exc))
                    self.backoff.hold_at_max()
                except (LinkError, CommandError, OSError) as exc:
                    self._mark_lost(str(exc))
                self._close_link()
        finally:
            self._close_link()
            for _, fut in self._pending.values():
                fut.cancel()
            self._pending.clear()

    def _mark_lost(self, reason: str) -> None:
        """Lost, or a reconnection that failed: one warning (and the frame dump at INFO) for the
        first failure of a streak; the same failure again within LOST_LOG_EVERY_S is counted and
        said in the next warning, so a node that cannot come back (no descriptor left: EMFILE; a
        refused connection) logs a line every few seconds, not one per try."""
        if self.state is not NodeState.LOST:
            self.counters.lost_events += 1
        self.last_error = reason
        now = time.monotonic()
        self.frame_log.event(now, f"declared lost: {reason}")
        repeat = self._lost_streak > 0 and reason == self._lost_logged and now - self._lost_logged_t < LOST_LOG_EVERY_S
        self._lost_streak += 1
        if repeat:
            self._lost_unlogged += 1
        else:
            more = f" (and {self._lost_unlogged} more tries since)" if self._lost_unlogged else ""
            log.warning("node %d (%s) lost: %s%s", self.node.id, self.node.url, reason, more)
            if self._lost_streak == 1 and log.isEnabledFor(logging.INFO):
                log.info("%s", self.serial_dump())
            self._lost_logged, self._lost_logged_t, self._lost_unlogged = reason, now, 0
        self._set_state(NodeState.LOST)

    def serial_dump(self) -> str:
        """The last frames each way on this node's link, oldest first (for logs and the debug API)."""
        return self.frame_log.format(title=f"node {self.node.id} ({self.node.url})")

    async def _connect(self) -> None:
        loop = asyncio.get_running_loop()
        link: SerialLink

        def on_error(exc: LinkError) -> None:
            if self.link is link:  # not a late word from a link already replaced
                self._lose(str(exc))

        link = SerialLink(
            self.node.url,
            baudrate=self.node.baudrate,
            loop=loop,
            on_messages=self._on_messages,
            on_error=on_error,
            on_cir_payload=self._on_cir_payload if self._on_cir is not None else None,
            frame_log=self.frame_log,
        )
        try:
            await loop.run_in_executor(None, link.open, self.config.timing.connect_timeout_s)
        except LinkError:
            self.counters.connect_failures += 1
            raise
        self.link = link
        info = await self._command(lambda seq: Hello(seq=seq))
        assert isinstance(info, Info)
        self._check_info(info)
        self.info = info

    def _check_info(self, info: Info) -> None:
        n = self.node
        if info.protocol_major != PROTOCOL_MAJOR:
            raise NodeRefused(
                f"node {n.id} speaks protocol {info.protocol_major}.{info.protocol_minor}, "
                f"gateway {PROTOCOL_MAJOR}.{PROTOCOL_MINOR}"
            )
        if info.device_id != DW1000_DEVICE_ID:
            raise NodeRefused(f"node {n.id}: DW1000 device id 0x{info.device_id:08X}, expected 0x{DW1000_DEVICE_ID:08X}")
        if info.node_id != n.id:
            raise NodeRefused(f"{n.url} answers as node {info.node_id}, but the configuration expects node {n.id} there")
        role = "transceiver" if info.role == Role.TRANSCEIVER else "receiver"
        if role != n.role:
            raise NodeRefused(f"node {n.id} is a {role}, configured as a {n.role}")
        if info.max_taps < self.config.radio.cir_taps:
            raise NodeRefused(f"node {n.id} sends at most {info.max_taps} taps, {self.config.radio.cir_taps} configured")

    async def _configure(self) -> None:
        cfg, table, node_id = self.config, self.table, self.node.id
        for make in (lambda s: config_message(cfg, s), lambda s: schedule_for(cfg, table, node_id, s)):
            try:
                await self._command(make)
            except CommandError as exc:
                if "BUSY" not in str(exc):
                    raise
                await self._command(lambda s: Stop(seq=s))  # still running from an earlier session
                await self._command(make)
        self._set_state(NodeState.CONFIGURED)
        await self._command(lambda s: Start(seq=s))

    async def _watch(self) -> None:
        tick_s = min(0.1, self.config.timing.probe_after_s / 2)
        while not self._lost.is_set():
            if self.liveness_by_caller:  # the acquisition checks at every superframe: nothing to poll here
                await self._lost.wait()
                break
            try:
                async with asyncio.timeout(tick_s):  # no extra task per tick, unlike wait_for
                    await self._lost.wait()
            except TimeoutError:
                pass
            if not self._lost.is_set():
                self.check_liveness(time.monotonic())
        raise CommandError(self._lost_reason or "lost")

    def check_liveness(self, now_monotonic: float) -> None:
        """A running node silent past `node_timeout_s` is lost; past `probe_after_s` it gets a HELLO
        (at most one per `probe_after_s`), whose INFO answer proves it is there. Any frame counts."""
        if self.state is not NodeState.RUNNING or self._lost.is_set():
            return
        timing = self.config.timing
        silent_s = now_monotonic - (self.counters.last_seen_monotonic or self._running_since)
        if silent_s > timing.node_timeout_s:
            self._lose(f"silent for {silent_s:.2f} s (node_timeout_s {timing.node_timeout_s} s)")
        elif silent_s > timing.probe_after_s and now_monotonic - self._last_probe > timing.probe_after_s:
            self._last_probe = now_monotonic
            self._send(Hello(seq=self._next_seq()))

    def _close_link(self) -> None:
        """Detach the link now; its threads are joined in the executor so the loop never waits."""
        link, self.link = self.link, None
        if link is not None:
            for k, v in link.decoder.stats.as_dict().items():
                self._base_stats[k] = self._base_stats.get(k, 0) + v
            self.counters.bytes_tx += link.bytes_tx
            link.stop_soon()
            loop = self._loop
            if loop is not None and not loop.is_closed():
                loop.run_in_executor(None, link.close)
            else:
                link.close()
        for _, fut in self._pending.values():
            if not fut.done():
                fut.set_exception(CommandError("link closed"))
        self._pending.clear()

    # -- commands ---------------------------------------------------------------------------
    def _next_seq(self) -> int:
        self._cmd_seq = (self._cmd_seq + 1) & 0xFFFF
        if self._cmd_seq == 0xFFFF:  # reserved for the unsolicited INFO after a reset
            self._cmd_seq = 0
        return self._cmd_seq

    def _send(self, msg) -> bool:
        link = self.link
        if link is None:
            return False
        self.counters.commands_sent += 1
        return link.send(encode(msg))

    async def _command(self, make: Callable[[int], Message]) -> Message:
        """Send, wait for the answer with the same seq, retransmit on a doubling timeout."""
        timing = self.config.timing
        seq = self._next_seq()
        msg = make(seq)
        frame = encode(msg)
        expected_type = spec_of(msg).msg_type
        fut: asyncio.Future = asyncio.get_running_loop().create_future()
        self._pending[seq] = (int(expected_type), fut)
        rto = timing.ack_timeout_s
        try:
            for attempt in range(timing.command_retries + 1):
                if self.link is None or not self.link.send(frame):
                    raise CommandError(f"{type(msg).__name__}: link not writable")
                self.counters.commands_sent += 1
                if attempt:
                    self.counters.commands_retransmitted += 1
                try:
                    answer = await asyncio.wait_for(asyncio.shield(fut), timeout=rto)
                except TimeoutError:
                    rto = min(rto * 2, timing.ack_timeout_max_s)
                    continue
                if isinstance(answer, Nack):
                    self.counters.nacks += 1
                    code = answer.code.name if isinstance(answer.code, NackCode) else str(answer.code)
                    if answer.code == NackCode.VERSION_MISMATCH:
                        raise NodeRefused(f"node {self.node.id} refuses protocol {PROTOCOL_MAJOR}.{PROTOCOL_MINOR}")
                    raise CommandError(f"{type(msg).__name__} refused by node {self.node.id}: {code} (detail {answer.detail})")
                return answer
            raise CommandError(
                f"{type(msg).__name__} unanswered after {timing.command_retries + 1} tries (node unresponsive)"
            )
        finally:
            self._pending.pop(seq, None)

    # -- incoming (on the loop, as the port is read) ---------------------------------------------
    def _on_messages(self, messages: list, t_read: float) -> None:
        c = self.counters
        c.frames += len(messages)
        c.last_seen_monotonic = t_read
        handlers = self._handlers
        for m in messages:
            handler = handlers.get(type(m))
            if handler is not None:  # commands echoed back have none: any frame is a sign of life
                handler(m, t_read)

    def _on_cir_payload(self, view: memoryview, offset: int, length: int, t_read: float) -> bool:
        """A CIR_REPORT's payload in place (the fast path, `on_cir_payload`): True when it was taken;
        False and the codec decodes it into a `CirReport` for `on_cir_report` instead."""
        if not self._on_cir(self, view, offset, length, t_read):
            return False
        c = self.counters
        c.frames += 1
        c.reports += 1
        c.last_seen_monotonic = t_read
        return True

    # handlers, found by registry.handler_table: on_<message name>(message, t_read_monotonic)
    def on_cir_report(self, report: CirReport, t_read: float) -> None:
        self.counters.reports += 1
        self._on_report(self, report, t_read)

    def on_ack(self, answer: Ack | Nack, t_read: float) -> None:
        pending = self._pending.get(answer.seq)
        if pending is not None and pending[0] == answer.cmd_type and not pending[1].done():
            pending[1].set_result(answer)

    on_nack = on_ack

    def on_info(self, info: Info, t_read: float) -> None:
        pending = self._pending.get(info.seq)
        if pending is not None and pending[0] == MsgType.HELLO and not pending[1].done():
            pending[1].set_result(info)
            return
        if info.seq == 0xFFFF and self.state in (NodeState.CONFIGURED, NodeState.RUNNING):
            self._lose("node reset (unsolicited INFO): reconfiguring")

    def on_status(self, st: Status, t_read: float) -> None:
        c = self.counters
        c.heartbeats += 1
        c.node_tx, c.node_rx = st.tx_count, st.rx_count
        c.node_rx_errors, c.node_overruns = st.rx_error_count, st.overrun_count
        c.temperature_c = st.temperature_cdeg / 100.0
        c.supply_v = st.supply_mv / 1000.0
        # a STATUS sent before our START was acted on may still arrive: give it a moment
        if (
            self.state is NodeState.RUNNING
            and st.state != ProtoNodeState.RUNNING
            and time.monotonic() - self._running_since > 0.5
        ):
            self._lose(f"node reports state {getattr(st.state, 'name', st.state)}, not RUNNING: reconfiguring")

    def _lose(self, reason: str) -> None:
        self._lost_reason = reason
        self._lost.set()
        for _, fut in self._pending.values():
            if not fut.done():
                fut.set_exception(CommandError(reason))

    # -- superframes --------------------------------------------------------------------------
    def send_sync(self, frame: bytes) -> bool:
        if self.state is not NodeState.RUNNING or self.link is None:
            return False
        return self.link.send(frame)

    def shutdown_frames(self) -> bytes:
        """A STOP to leave the node idle when the gateway stops (best effort, unacknowledged)."""
        return encode(Stop(seq=self._next_seq()))
