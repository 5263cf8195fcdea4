"""The gateway's acquisition: six serial links in, one epoch per superframe out.

    Acquisition(config, on_epoch=callback)
        start()  opens every node's session (handshake, CONFIG, SCHEDULE, START), waits until they
                 run (or `timing.start_timeout_s`), then drives superframes: SYNC to every running
                 node on absolute deadlines of the monotonic clock.
        reports  are aligned to the dataset's first-path tap and collected by the ring buffer.
        epochs   are released when complete or at their deadline and handed to `on_epoch`
                 (a plain function or a coroutine function; its errors are counted, never fatal).
        health() a typed snapshot of node, link and superframe counters.
        stop()   STOPs the nodes and closes the ports.

All of it runs in a thread of its own, `pcc-acquisition`, on an event loop of its own (`loop_factory`;
`pcc serve` gives uvloop's where it is installed, `pcc.gateway.event_loop`):
the six links (read and written without blocking, `serial_link.py`), the node sessions, the SYNC
clock, the ring buffer and the hand-off of each epoch. The service's event loop (HTTP, WebSocket,
SSE, MQTT, the database) is another thread, so however busy its clients keep it, nothing of its
work stands between a node's bytes and the next SYNC; the two share the interpreter's lock,
which the serving thread must give up every `sys.getswitchinterval()` (0.5 ms in `pcc serve`).
docs/performance.md has the measurements behind the choice of a thread over a process.

`start()`, `stop()` are coroutines of the caller's loop; `health()` and `serial_dump()` may be
called from any thread. Consumers (`on_epoch`, `add_listener`, `on_event`) are called on the
acquisition's thread; a coroutine consumer runs on its loop. `own_thread=False` keeps everything
on the caller's loop (tests that drive the internals by hand).
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import logging
import operator
import os
import threading
import time
from collections.abc import Awaitable, Callable

import numpy as np

from pcc.errors import UserError
from pcc.firmware_protocol.wire.cir_records import ROUTE, payload_bytes
from pcc.firmware_protocol.wire.codec import encode
from pcc.firmware_protocol.wire.messages import FINAL_SINCE_MINOR, CirFlags, CirReport, Sync
from pcc.gateway.acquisition.health import RateMeter, monotonic_to_unix
from pcc.gateway.acquisition.node_session import NodeSession, NodeState
from pcc.gateway.acquisition.ring_buffer import RingBuffer
from pcc.gateway.acquisition.settings import MeshConfig
from pcc.gateway.acquisition.tdma import SuperframeClock, compute_slot_table
from pcc.gateway.acquisition.window import align_window
from pcc.gateway.contract import (
    DIAG_FIELDS,
    AcquisitionHealth,
    Epoch,
    EventCallback,
    LinkHealth,
    MeshEvent,
    NodeHealth,
    SuperframeHealth,
)

log = logging.getLogger(__name__)

EpochCallback = Callable[[Epoch], None] | Callable[[Epoch], Awaitable[None]]
# a report's diagnostics as the ring buffer stores them: DIAG_FIELDS, in order, are CirReport's own names
_diag_record = operator.attrgetter(*DIAG_FIELDS)
_FINAL, _LDE_ERROR = int(CirFlags.FINAL), int(CirFlags.LDE_ERROR)
_METERS_EVERY_S = 0.25  # 21 rate meters (epochs, links, nodes) over a 2 s window: 8 samples each are plenty, and 20 a second cost 10 calls a superframe


def name_os_thread(name: str) -> None:
    """Give the calling thread its name in the kernel too (`top -H`, /proc/PID/task/TID/comm), where
    Python's own names do not reach: the board bench reads each thread's CPU by it."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME


class Acquisition:
    """Drives the mesh and assembles epochs. See the module docstring for the life cycle."""

    def __init__(self, config: MeshConfig, on_epoch: EpochCallback | None = None,
                 on_event: EventCallback | None = None, *, own_thread: bool = True,
                 loop_factory: Callable[[], asyncio.AbstractEventLoop] = asyncio.new_event_loop) -> None:
        self.config = config
        self.own_thread = own_thread
        self._loop_factory = loop_factory  # the thread's event loop (pcc.gateway.event_loop)
        self._thread: threading.Thread | None = None
        self._cpu_clock: int | None = None  # the acquisition thread's CPU clock (time.pthread_getcpuclockid)
        self._cpu_s_at_end = 0.0  # its last reading, once the thread has ended
        self.consumers_cpu_s = 0.0  # of it, spent in the epoch consumers (an inline pipeline)
        self._on_event = on_event
        self.table = compute_slot_table(config)
        self._callbacks: list[EpochCallback] = [on_epoch] if on_epoch is not None else []
        self._link_index = {pair: i for i, pair in enumerate(config.link_pairs)}
        n_links = len(config.links)
        self.ring = RingBuffer(
            n_links,
            capacity=config.timing.ring_capacity,
            hold_frames=config.timing.hold_frames,
            link_rx=[rx for _, rx in config.link_pairs],
            first_path_tap=config.first_path_tap,
        )
        # the fast path takes reports of the ring's window; another length goes through CirReport
        self._cir_taps = int(config.radio.cir_taps)
        self._payload_bytes = self.ring.payload_bytes
        self._cir_taps = self._cir_taps if payload_bytes(self._cir_taps) == self._payload_bytes else -1
        self.sessions = [
            NodeSession(node, config, self.table, on_report=self._on_report, on_state=self._on_state,
                        on_cir_payload=self._on_cir_payload)
            for node in config.nodes
        ]
        for node in config.nodes:
            self.ring.set_receiver_down(node.id, True)  # until it runs
        self.clock: SuperframeClock | None = None
        self._tasks: list[asyncio.Task] = []
        self._sf_task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._running = False
        # False from the end of stop() until the next start(): a report a reader read just before
        # (a polling thread hands it to the loop later) completes no superframe and reaches no
        # listener, whose consumer (a recorder, the gateway) may be closed by then
        self._delivering = True
        self._t_start = 0.0
        self._first_path_tap = config.first_path_tap
        self._scratch = np.empty(config.radio.cir_taps, dtype=np.complex64)
        # counters
        self.epochs_emitted = 0
        self.last_seq: int | None = None
        self.callback_errors = 0
        self.reports_unlisted = 0  # reports of a (tx, rx) pair that is not one of the links
        self.reports_misrouted = 0  # rx_id other than the node whose port it came on
        self.reports_lde_error = 0  # LDEERR: the first path is unknown, the window cannot be aligned
        self.syncs_sent = 0
        self.syncs_rounds = 0  # superframes started
        self._sync_lateness_s = np.zeros(2048)  # how late each of the last SYNC rounds woke up
        self.link_last_seen = np.full(n_links, np.nan)
        self._epoch_rate = RateMeter()
        self._link_rates = [RateMeter() for _ in range(n_links)]
        self._node_rates = [RateMeter() for _ in self.sessions]
        self._pending_callbacks: set[asyncio.Task] = set()
        self._link_missing = np.zeros(n_links, dtype=bool)  # as last reported by a MeshEvent
        self._t_meters = 0.0

    def add_listener(self, callback: EpochCallback) -> None:
        """Another consumer of epochs (the recorder beside inference, for instance)."""
        self._callbacks.append(callback)

    # -- life cycle ---------------------------------------------------------------------------
    async def start(self, *, wait_for_nodes: bool = True) -> None:
        """Start every node's session and the superframes (in the acquisition's thread).

        With `wait_for_nodes`, waits up to `timing.start_timeout_s` for every node to run and
        raises UserError (naming each node's problem) if none does; superframes then start
        with the nodes that are up, the others join when they come.
        """
        if self._running:
            return
        if not self.own_thread:
            await self._start_here(wait_for_nodes)
            return
        loop = self._loop_factory()
        self._thread = threading.Thread(target=self._thread_main, args=(loop,), name="pcc-acquisition", daemon=True)
        self._thread.start()
        try:
            await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(self._start_here(wait_for_nodes), loop))
        except BaseException:
            await self._end_thread()
            raise

    def _thread_main(self, loop: asyncio.AbstractEventLoop) -> None:
        """The acquisition's thread: its own event loop until `_end_thread` stops it."""
        asyncio.set_event_loop(loop)
        name_os_thread("pcc-acquisition")
        self._set_priority(self.config.timing.thread_nice)
        with contextlib.suppress(OSError, AttributeError):
            self._cpu_clock = time.pthread_getcpuclockid(threading.get_ident())
        try:
            loop.run_forever()
        finally:
            self._cpu_s_at_end, self._cpu_clock = time.thread_time(), None
            pending = [t for t in asyncio.all_tasks(loop) if not t.done()]
            for t in pending:
                t.cancel()
            if pending:
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.run_until_complete(loop.shutdown_default_executor())
            loop.close()

    @staticmethod
    def _set_priority(nice: int | None) -> None:
        """`timing.thread_nice` for the calling thread alone (Linux schedules threads one by one)."""
        if nice is None:
            return
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
        except (OSError, AttributeError) as exc:
            log.warning("acquisition thread: nice %d refused (%s); it runs at the process's priority", nice, exc)

    async def _end_thread(self) -> None:
        thread, loop = self._thread, self._loop
        if thread is None:
            return
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(loop.stop)
        await asyncio.to_thread(thread.join, 10.0)
        self._thread = None

    async def _start_here(self, wait_for_nodes: bool) -> None:
        self._loop = asyncio.get_running_loop()
        self._running = True
        self._delivering = True
        self._t_start = time.monotonic()
        for s in self.sessions:
            self._tasks.append(asyncio.create_task(s.run(), name=f"node-{s.node.id}"))
        if wait_for_nodes:
            waits = [asyncio.create_task(s.running_event.wait()) for s in self.sessions]
            done, pending = await asyncio.wait(waits, timeout=self.config.timing.start_timeout_s)
            for w in pending:
                w.cancel()
            if not any(s.state is NodeState.RUNNING for s in self.sessions):
                problems = "; ".join(f"node {s.node.id} ({s.node.url}): {s.last_error or s.state.value}" for s in self.sessions)
                await self._stop_here()
                raise UserError(f"no node came up within {self.config.timing.start_timeout_s:g} s: {problems}")
            for s in self.sessions:
                if s.state is not NodeState.RUNNING:
                    log.warning("starting without node %d: %s", s.node.id, s.last_error or s.state.value)
        self.clock = SuperframeClock(self.config.period_s)
        self._sf_task = asyncio.create_task(self._superframes(), name="superframes")
        for s in self.sessions:  # liveness from the superframe tick: no timer of their own per node
            s.liveness_by_caller = True

    async def stop(self) -> None:
        """Stop the superframes and the nodes. Epochs completed meanwhile are still delivered; once
        it returns, no listener is called again (a recorder may be closed right after)."""
        if not self._running:
            return
        loop = self._loop
        if self._thread is not None and loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(self._stop_here(), loop))
            await self._end_thread()
        else:
            await self._stop_here()

    async def _stop_here(self) -> None:
        if not self._running:
            return
        self._running = False
        if self._sf_task is not None:
            self._sf_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._sf_task
            self._sf_task = None
        for s in self.sessions:
            s.liveness_by_caller = False
        # release what is already complete; incomplete superframes at shutdown are dropped
        self._deliver(self.ring.poll(time.monotonic()))
        for s in self.sessions:
            if s.link is not None and s.state is NodeState.RUNNING:
                s.link.send(s.shutdown_frames())
        await asyncio.sleep(0.02)  # let the ports take the STOPs
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()
        if self._pending_callbacks:
            await asyncio.gather(*self._pending_callbacks, return_exceptions=True)
        self._delivering = False  # after stop() returns, no listener is called again

    async def __aenter__(self) -> Acquisition:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    @property
    def running(self) -> bool:
        return self._running

    # -- superframes ------------------------------------------------------------------------
    async def _superframes(self) -> None:
        clock = self.clock
        assert clock is not None and self._loop is not None
        deadline_s = self.config.timing.epoch_deadline_s
        loop = self._loop
        lateness = self._sync_lateness_s
        while True:
            tick = await clock.wait()
            lateness[self.syncs_rounds % len(lateness)] = time.monotonic() - tick.deadline_monotonic
            self.syncs_rounds += 1
            frame = encode(Sync(superframe_seq=tick.seq, gateway_time_us=round(tick.t_unix * 1e6)))
            epoch_deadline = tick.deadline_monotonic + deadline_s
            self._deliver(self.ring.open(tick.seq, tick.t_unix, epoch_deadline))
            for s in self.sessions:
                if s.send_sync(frame):
                    self.syncs_sent += 1
            loop.call_at(epoch_deadline + 1e-4, self._poll_at, epoch_deadline)
            self._poll()
            now = time.monotonic()
            for s in self.sessions:
                s.check_liveness(now)

    def _poll_at(self, deadline_monotonic: float) -> None:
        """An epoch deadline's timer. A loop whose timers keep milliseconds (uvloop's) may run it up
        to about a millisecond early: it then comes back once the deadline has passed, so the
        superframe is released at its deadline, not at the next SYNC."""
        if time.monotonic() < deadline_monotonic:
            self._loop.call_at(deadline_monotonic + 1e-3, self._poll_at, deadline_monotonic)
            return
        self._poll()

    def _poll(self) -> None:
        if self.ring.pending:
            self._deliver(self.ring.poll(time.monotonic()))

    def _on_cir_payload(self, session: NodeSession, view: memoryview, offset: int, length: int, t_read: float) -> bool:
        """A CIR_REPORT payload in place, from the decoder (the fast path): routed by its header
        alone and copied into the ring buffer as it is (decoded there, a superframe at a time).
        False for a report of another window length: the codec then decodes it for `_on_report`.
        The same checks and counters as `_on_report`, which stays the reference."""
        seq, tx, rx, flags, n_taps = ROUTE.unpack_from(view, offset)
        if n_taps != self._cir_taps or length < self._payload_bytes:
            return False
        if not self._delivering:
            return True
        if rx != session.node.id:
            self.reports_misrouted += 1
            return True
        idx = self._link_index.get((tx, rx))
        if idx is None:
            self.reports_unlisted += 1
            return True
        info = session.info
        final = bool(flags & _FINAL) and info is not None and info.protocol_minor >= FINAL_SINCE_MINOR
        ring = self.ring
        if flags & _LDE_ERROR:
            self.reports_lde_error += 1
            if final:
                ring.mark_final(seq, rx)
                self._deliver(ring.poll(time.monotonic()))
            return True
        completed = ring.add_payload(seq, idx, view, offset, t_read, final=final)
        if completed or final or seq != ring.oldest_seq:
            self._deliver(ring.poll(time.monotonic()))
        return True

    def _on_report(self, session: NodeSession, rep: CirReport, t_read: float) -> None:
        if not self._delivering:
            return
        if rep.rx_id != session.node.id:
            self.reports_misrouted += 1
            return
        idx = self._link_index.get((rep.tx_id, rep.rx_id))
        if idx is None:
            self.reports_unlisted += 1
            return
        # FINAL (protocol 1.1): the node sends nothing more for this superframe, so its links still
        # missing there were lost on air. From an older node the bit means nothing: it falls back
        # to "a report of a later superframe" or the deadline.
        info = session.info
        final = bool(rep.flags & CirFlags.FINAL) and info is not None and info.protocol_minor >= FINAL_SINCE_MINOR
        ring = self.ring
        if rep.flags & CirFlags.LDE_ERROR:
            self.reports_lde_error += 1
            if final:  # no usable window, but it still ends the node's superframe
                ring.mark_final(rep.superframe_seq, rep.rx_id)
                self._deliver(ring.poll(time.monotonic()))
            return
        taps = rep.taps.astype(np.float32).view(np.complex64).reshape(-1)
        cir = align_window(taps, rep.fp_index, rep.window_start_tap, self._first_path_tap, out=self._scratch)
        diag = _diag_record(rep)  # DIAG_FIELDS, in order
        completed = ring.add(rep.superframe_seq, idx, cir, diag, t_read, final=final)
        # Only completing a superframe, a FINAL report, or a report of a later one than the oldest
        # open (which may settle the oldest's lost links) can release epochs.
        if completed or final or rep.superframe_seq != ring.oldest_seq:
            self._deliver(ring.poll(time.monotonic()))

    def _on_state(self, session: NodeSession, state: NodeState, previous: NodeState) -> None:
        self.ring.set_receiver_down(session.node.id, state is not NodeState.RUNNING)
        self._emit(MeshEvent("node", str(session.node.id), state.value, time.time(),
                             {"previous": previous.value, "error": session.last_error}))
        if state is not NodeState.RUNNING:
            self._poll()

    def _emit(self, event: MeshEvent) -> None:
        if self._on_event is None:
            return
        try:
            self._on_event(event)
        except Exception:  # noqa: BLE001 - a consumer's bug must not stop acquisition
            self.callback_errors += 1
            log.exception("mesh event callback failed")

    def _note_link_changes(self, epoch: Epoch) -> None:
        """A link without its report for longer than the hold policy's `hold_frames` is missing (its
        window is zeros now); its first fresh report again makes it present. One event per change."""
        missing = epoch.age_frames > self.config.timing.hold_frames
        changed = missing != self._link_missing
        if not changed.any():
            return
        self._link_missing = missing
        for i in np.flatnonzero(changed):
            self._emit(MeshEvent("link", self.config.links[i], "missing" if missing[i] else "present", epoch.t,
                                 {"age_frames": int(epoch.age_frames[i]), "seq": epoch.seq}))

    def _deliver(self, epochs: list[Epoch]) -> None:
        if not epochs or not self._delivering:
            return
        now = time.monotonic()
        cpu0 = time.thread_time()
        for ep in epochs:
            self.epochs_emitted += 1
            self.last_seq = ep.seq
            if ep.link_mask.any():
                self.link_last_seen[ep.link_mask] = ep.t
            self._note_link_changes(ep)
            for cb in self._callbacks:
                try:
                    result = cb(ep)
                    if inspect.isawaitable(result):
                        task = asyncio.ensure_future(result)
                        self._pending_callbacks.add(task)
                        task.add_done_callback(self._callback_done)
                except Exception:  # noqa: BLE001 - a consumer's bug must not stop acquisition
                    self.callback_errors += 1
                    log.exception("epoch callback failed")
        self.consumers_cpu_s += time.thread_time() - cpu0
        if now - self._t_meters < _METERS_EVERY_S:
            return
        self._t_meters = now
        self._epoch_rate.update(now, self.epochs_emitted)
        for i, meter in enumerate(self._link_rates):
            meter.update(now, int(self.ring.link_reports[i]))
        for i, s in enumerate(self.sessions):
            self._node_rates[i].update(now, s.counters.reports)

    def acquisition_cpu_s(self) -> float:
        """CPU seconds of the acquisition's thread, less what its epoch consumers took there (0
        without a thread of its own: its work is then not told apart from the caller's)."""
        clock = self._cpu_clock
        try:
            cpu_s = self._cpu_s_at_end if clock is None else time.clock_gettime(clock)
        except OSError:  # the thread ended meanwhile
            cpu_s = self._cpu_s_at_end
        return max(0.0, cpu_s - self.consumers_cpu_s) if cpu_s else 0.0

    def _callback_done(self, task: asyncio.Task) -> None:
        self._pending_callbacks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            self.callback_errors += 1
            log.error("epoch callback failed: %r", task.exception())

    # -- health -----------------------------------------------------------------------------
    def serial_dump(self, node_id: int | None = None) -> dict[int, str]:
        """{node id: the last frames each way on its link} for one node or all (debugging;
        the same text is logged at INFO when a node is declared lost)."""
        return {s.node.id: s.serial_dump() for s in self.sessions if node_id is None or s.node.id == node_id}

    def health(self) -> AcquisitionHealth:
        now = time.monotonic()
        t_unix = time.time()
        nodes = []
        for i, s in enumerate(self.sessions):
            c = s.counters
            d = s.decoder_stats()
            last = monotonic_to_unix(c.last_seen_monotonic)
            info = s.info
            nodes.append(
                NodeHealth(
                    id=s.node.id,
                    role=s.node.role,
                    url=s.node.url,
                    state=s.state.value,
                    connected=s.connected,
                    state_since_s=now - s.state_since_monotonic,
                    last_seen=last,
                    last_seen_age_s=None if c.last_seen_monotonic is None else now - c.last_seen_monotonic,
                    reports_per_s=self._node_rates[i].rate(now, c.reports),
                    bytes_rx=d.get("bytes_in", 0),
                    bytes_tx=c.bytes_tx + (s.link.bytes_tx if s.link is not None else 0),
                    crc_errors=d.get("crc_errors", 0) + d.get("header_errors", 0),
                    bytes_skipped=d.get("bytes_skipped", 0),
                    decode_errors=d.get("payload_errors", 0) + d.get("length_errors", 0) + d.get("unknown_type", 0),
                    firmware_version=None if info is None else f"{info.fw_major}.{info.fw_minor}.{info.fw_patch}",
                    last_error=s.last_error,
                    **c.passthrough(),
                )
            )
        ring = self.ring
        age = ring._age
        links = []
        for i, (name, (tx, rx)) in enumerate(zip(self.config.links, self.config.link_pairs, strict=True)):
            seen = self.link_last_seen[i]
            links.append(
                LinkHealth(
                    link=name,
                    tx=tx,
                    rx=rx,
                    reports=int(ring.link_reports[i]),
                    reports_per_s=self._link_rates[i].rate(now, int(ring.link_reports[i])),
                    missing=int(ring.link_missing[i]),
                    late=int(ring.link_late[i]),
                    duplicate=int(ring.link_duplicate[i]),
                    age_frames=int(age[i]),
                    last_seen=None if np.isnan(seen) else float(seen),
                )
            )
        st = ring.stats
        clock = self.clock
        lat = self._sync_lateness_s[: min(self.syncs_rounds, len(self._sync_lateness_s))]
        lat_p50, lat_p99 = (float(v) * 1e3 for v in np.percentile(lat, [50, 99])) if len(lat) else (0.0, 0.0)
        sf = SuperframeHealth(
            rate_hz=self._epoch_rate.rate(now, self.epochs_emitted),
            target_rate_hz=self.config.superframe_rate_hz,
            period_s=self.config.period_s,
            seq=self.last_seq,
            epochs=st.emitted,
            complete=st.complete,
            degraded=st.degraded,
            incomplete=st.emitted - st.complete,
            skipped_superframes=0 if clock is None else clock.skipped_total,
            late_wakeups=0 if clock is None else clock.late_wakeups,
            reports=st.reports,
            late_reports=st.late,
            duplicate_reports=st.duplicate,
            unexpected_reports=st.unexpected + self.reports_unlisted + self.reports_misrouted,
            ring_overflow=st.overflow,
            ring_pending=ring.pending,
            callback_errors=self.callback_errors,
            sync_lateness_ms_p50=lat_p50,
            sync_lateness_ms_p99=lat_p99,
            running_s=(now - self._t_start) if self._running else 0.0,
            acquisition_cpu_s=self.acquisition_cpu_s(),
            consumers_cpu_s=self.consumers_cpu_s,
        )
        return AcquisitionHealth(t=t_unix, running=self._running, nodes=nodes, links=links, superframe=sf)
