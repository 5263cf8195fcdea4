"""One node's byte stream: a pyserial port opened with `serial_for_url`, read and written on its loop.

`/dev/ttyACM0`, a pty path and `socket://127.0.0.1:7000` take exactly the same path: the port is
opened non-blocking and the acquisition's event loop (its own thread, `runner.py`) watches its
descriptor (`add_reader`): when bytes arrive, one `os.read` takes what is there and the protocol's
StreamDecoder checks the frames. A CIR report's payload goes, in place, to the session's fast path
(`on_cir_payload`: no message object); other messages go to the session in the same callback.
Frames to the node are written with `os.write` at once; what the port does not take yet waits in
a bounded buffer that the loop writes when the port can take more (`add_writer`), so a node that
stops reading can never block the loop; what does not fit is dropped and counted. Earlier designs
read in a thread per node (a hand-over per chunk), then on the service's loop with a writer thread
per node (a queue, a condition and a GIL hand-over per SYNC): docs/performance.md has the
measurements. A URL handler without a descriptor still gets a reader thread that polls and a
writer thread.

The link does not reconnect by itself: it reports its failure once (`on_error`) and the node's
session decides when to try again (with back-off) and re-runs the handshake.

Every frame each way also goes into a `FrameLog` (Klipper's `dump_debug`): a bounded record of
the last frames sent and received, with their monotonic times, that costs a deque append per
chunk while all is well and is formatted only when someone asks (a node declared lost, the
health/debug API). Frames the fast path took are kept as their bytes and decoded for the dump.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import queue
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from itertools import repeat
from typing import NamedTuple

import serial

from pcc.firmware_protocol.wire.codec import (
    FRAME_OVERHEAD_BYTES,
    HEADER_BYTES,
    TRAILER_BYTES,
    StreamDecoder,
    decode_all,
)
from pcc.firmware_protocol.wire.messages import Message, MsgType
from pcc.firmware_protocol.wire.registry import summary

log = logging.getLogger(__name__)

READ_CHUNK_BYTES = 65536
_POLL_S = 0.1  # how often the waiting writer re-checks that it should still run


class LinkError(Exception):
    """The port could not be opened, or failed while in use; the message says which and why."""


class FrameRecord(NamedTuple):
    """One line of a frame dump: a decoded message received, a raw frame sent, or an event."""

    t_monotonic: float
    direction: str  # "rx", "tx" or "--" (the link opened, failed, was declared lost; damaged bytes)
    item: Message | bytes | str


_DAMAGE_COUNTERS = ("header_errors", "crc_errors", "length_errors", "unknown_type", "payload_errors")
_HEX_BYTES = 24  # bytes of a sent frame shown in hex; the rest is counted


class FrameLog:
    """The last `frames_each_way` frames received and sent on one node's link, for debugging.

    Received frames are kept decoded (the message object: no copy, no formatting on the hot
    path), sent frames as the raw bytes queued for the port; bytes the decoder rejected and link
    events (opened, failed, lost) are kept as text. Thread-safe: the reader thread, the writer
    side on the loop and a dump from anywhere may use it at once. One log may outlive many
    links (a node session passes its own to each connection), so a dump shows the reconnects.
    """

    def __init__(self, frames_each_way: int = 100) -> None:
        self.frames_each_way = frames_each_way
        # (t_monotonic, item) pairs: the records are made only when someone asks
        self._rx: deque[tuple[float, Message | bytes]] = deque(maxlen=frames_each_way)
        self._tx: deque[tuple[float, bytes]] = deque(maxlen=frames_each_way)
        self._events: deque[tuple[float, str]] = deque(maxlen=frames_each_way)
        self._lock = threading.Lock()

    def received(self, t_monotonic: float, messages: list[Message] | list[bytes]) -> None:
        """Messages decoded from one chunk, or the raw frames the fast path took (kept as bytes)."""
        with self._lock:
            self._rx.extend(zip(repeat(t_monotonic), messages))  # no Python call per frame

    def sent(self, t_monotonic: float, frame: bytes) -> None:
        with self._lock:
            self._tx.append((t_monotonic, frame))

    def event(self, t_monotonic: float, text: str) -> None:
        with self._lock:
            self._events.append((t_monotonic, text))

    def records(self) -> list[FrameRecord]:
        """Everything kept, oldest first."""
        with self._lock:
            out = [FrameRecord(t, direction, item) for direction, kept in (("rx", self._rx), ("tx", self._tx),
                                                                          ("--", self._events)) for t, item in kept]
        return sorted(out, key=lambda r: r.t_monotonic)

    def format(self, *, now_monotonic: float | None = None, title: str = "") -> str:
        """The dump: one line per record, its age in seconds before `now_monotonic` (default: now)."""
        now = time.monotonic() if now_monotonic is None else now_monotonic
        recs = self.records()
        n_rx = sum(r.direction == "rx" for r in recs)
        n_tx = sum(r.direction == "tx" for r in recs)
        lines = [f"{title or 'frame dump'}: last {n_rx} frames received, {n_tx} sent (of at most {self.frames_each_way} each way)"]
        lines += [f"{r.t_monotonic - now:+10.3f} s  {r.direction}  {_describe(r.item)}" for r in recs]
        return "\n".join(lines)


def _describe(item: Message | bytes | str) -> str:
    if isinstance(item, str):
        return item
    if not isinstance(item, bytes):
        return summary(item)
    msgs = decode_all(item)
    what = "; ".join(summary(m) for m in msgs) if msgs else "undecodable"
    shown = item[:_HEX_BYTES].hex(" ") + (f" ... ({len(item)} B)" if len(item) > _HEX_BYTES else "")
    return f"{what}  [{shown}]" if len(item) > FRAME_OVERHEAD_BYTES else what


def open_port(url: str, *, baudrate: int, timeout_s: float = 1.0) -> serial.SerialBase:
    """Open a pyserial URL non-blocking; clear messages for the usual mistakes.

    `timeout_s` bounds connecting to a socket:// URL; a device path fails (or succeeds) at once.
    """
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=timeout_s, write_timeout=timeout_s, do_not_open=True)
        port.open()
        port.timeout = 0  # non-blocking reads from now on; the loop waits for the descriptor
    except serial.SerialException as exc:
        text = str(exc)
        if "No such file" in text or "could not open port" in text and "Errno 2" in text:
            raise LinkError(f"{url}: no such device") from None
        if "Errno 16" in text or "busy" in text.lower():
            raise LinkError(f"{url}: port busy (another program has it open)") from None
        if "Connection refused" in text or "Errno 111" in text:
            raise LinkError(f"{url}: connection refused (is the node or `pcc emulate` running?)") from None
        raise LinkError(f"{url}: {text}") from None
    except (OSError, ValueError) as exc:
        raise LinkError(f"{url}: {exc}") from None
    return port


class SerialLink:
    """A connected port, read and written on its loop without blocking it.

    Parameters
    ----------
    url, baudrate : where the node is.
    loop : the event loop that reads and writes the port (the acquisition's own).
    on_messages : called on the loop with (messages, t_read_monotonic) for every chunk that
        decoded to at least one message.
    on_error : called once on the loop with a LinkError when the port fails or closes.
    on_cir_payload : the fast path for CIR reports: called on the loop, during the decode, with
        (view, payload offset, payload length, t_read_monotonic) for every good CIR_REPORT frame;
        True when it took the payload, False to have it decoded into a `CirReport` message.
    write_queue_bytes : bytes that may wait for the port before new frames are dropped (counted).
    frame_log : where the frames each way are recorded (a new `FrameLog` if not given).

    A port with a file descriptor (a device, a pty, `socket://`) is read with one `os.read` of
    what is there when the loop sees it readable, and written with `os.write` at once; what the
    port does not take yet waits in a buffer that the loop writes out when the port can take more
    (`add_writer`). No thread, no queue, no wake-up of anyone per frame. A URL handler without a
    descriptor gets a thread that polls it and one that writes it, as before.
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int,
        loop: asyncio.AbstractEventLoop,
        on_messages: Callable[[list[Message], float], None],
        on_error: Callable[[LinkError], None],
        on_cir_payload: Callable[[memoryview, int, int, float], bool] | None = None,
        write_queue_bytes: int = 65536,
        frame_log: FrameLog | None = None,
    ) -> None:
        self.url = url
        self.baudrate = baudrate
        self._loop = loop
        self._on_messages = on_messages
        self._on_error = on_error
        self._on_cir_payload = on_cir_payload
        self._t_read = 0.0
        self._rx_frames: list[bytes] = []  # the chunk's raw-decoded frames, for the frame log
        raw = {MsgType.CIR_REPORT: self._cir_payload} if on_cir_payload is not None else None
        self.decoder = StreamDecoder(raw=raw)
        self.frame_log = frame_log if frame_log is not None else FrameLog()
        self._port: serial.SerialBase | None = None
        self._stop = threading.Event()
        self._failed = False
        self._fail_lock = threading.Lock()
        self.write_queue_bytes = write_queue_bytes
        self._wbuf = bytearray()  # what the port has not taken yet (descriptor ports)
        self._writing = False  # the loop watches the descriptor for room (add_writer)
        self._wq: queue.Queue[bytes | None] | None = None  # the writer thread's (ports without a descriptor)
        self._threads: list[threading.Thread] = []
        self._fd: int | None = None
        self._reader_fd: int | None = None  # watched by the loop (`add_reader`) while open
        self.bytes_tx = 0
        self.frames_dropped_tx = 0
        self.t_open_monotonic: float | None = None

    # -- life cycle (blocking: call through run_in_executor) --------------------------------
    def open(self, timeout_s: float = 1.0) -> None:
        self._port = open_port(self.url, baudrate=self.baudrate, timeout_s=timeout_s)
        # A real port may hold bytes from before we connected: they belong to nobody.
        with contextlib.suppress(serial.SerialException, OSError, AttributeError, NotImplementedError):
            self._port.reset_input_buffer()
        self.t_open_monotonic = time.monotonic()
        self.frame_log.event(self.t_open_monotonic, f"{self.url} opened")
        try:
            fd = self._port.fileno()
            os.set_blocking(fd, False)
        except (AttributeError, NotImplementedError, OSError, serial.SerialException):
            fd = None
        if fd is not None:
            self._fd = self._reader_fd = fd
            self._on_loop(self._loop.add_reader, fd, self._on_readable)
            return
        name = self.url.rsplit("/", 1)[-1]
        self._wq = queue.Queue(maxsize=max(1, self.write_queue_bytes // 256))
        for target, role in ((self._write_loop, "tx"), (self._read_loop, "rx")):
            t = threading.Thread(target=target, name=f"serial-{role}-{name}", daemon=True)
            t.start()
            self._threads.append(t)

    def _on_loop(self, fn: Callable, *args) -> None:
        """Run `fn(*args)` on the loop: now when called there, else scheduled and waited for
        (open and close run in an executor thread; add_reader and remove_reader are loop-only)."""
        loop = self._loop
        if loop.is_closed():
            return
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is loop:
            fn(*args)
            return
        done = threading.Event()

        def call() -> None:
            try:
                fn(*args)
            finally:
                done.set()

        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(call)
            done.wait(1.0)

    def _stop_watching(self) -> None:
        fd, self._reader_fd = self._reader_fd, None
        if fd is not None:
            self._loop.remove_reader(fd)
        if self._writing and self._fd is not None:
            self._writing = False
            self._loop.remove_writer(self._fd)

    def stop_soon(self) -> None:
        """Stop delivering and sending at once (non-blocking); close() then releases the port."""
        self._stop.set()
        if not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._stop_watching)

    def close(self) -> None:
        """Stop reading and writing and close the port; safe to call twice and from any state."""
        self._stop.set()
        self._on_loop(self._stop_watching)
        if self._wq is not None:
            with contextlib.suppress(queue.Full):
                self._wq.put_nowait(None)
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=1.0)
        self._threads.clear()
        if self._port is not None:
            with contextlib.suppress(Exception):
                self._port.close()

    @property
    def is_open(self) -> bool:
        return self._port is not None and not self._stop.is_set() and not self._failed

    # -- writing (on the loop; never blocks) ----------------------------------------------------
    def send(self, frame: bytes) -> bool:
        """Write one encoded frame, or queue it behind what the port has not taken yet; False (and
        counted) when more than `write_queue_bytes` already wait."""
        if not self.is_open:
            return False
        if self._wq is not None:  # a port without a descriptor: its writer thread
            try:
                self._wq.put_nowait(frame)
            except queue.Full:
                self.frames_dropped_tx += 1
                return False
        elif self._wbuf:
            if len(self._wbuf) + len(frame) > self.write_queue_bytes:
                self.frames_dropped_tx += 1
                return False
            self._wbuf += frame
        else:
            try:
                n = os.write(self._fd, frame)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                self._write_failed(exc)
                return False
            self.bytes_tx += n
            if n < len(frame):
                self._wbuf += frame[n:]
                self._writing = True
                self._loop.add_writer(self._fd, self._flush)
        self.frame_log.sent(time.monotonic(), frame)
        return True

    def _flush(self) -> None:
        """The port can take more: write what waits."""
        try:
            n = os.write(self._fd, self._wbuf)
        except BlockingIOError:
            return
        except OSError as exc:
            self._write_failed(exc)
            return
        self.bytes_tx += n
        del self._wbuf[:n]
        if not self._wbuf and self._writing:
            self._writing = False
            self._loop.remove_writer(self._fd)

    def _write_failed(self, exc: OSError) -> None:
        self._stop_watching()
        self._wbuf.clear()
        if not self._stop.is_set():
            self._fail(LinkError(f"{self.url}: write failed: {exc}"))

    def _write_loop(self) -> None:
        port, wq = self._port, self._wq
        assert port is not None and wq is not None
        while not self._stop.is_set():
            try:
                frame = wq.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            if frame is None:
                break
            try:
                port.write(frame)
                self.bytes_tx += len(frame)
            except (serial.SerialException, OSError) as exc:
                if not self._stop.is_set():
                    self._fail(LinkError(f"{self.url}: write failed: {exc}"))
                break

    # -- reading ------------------------------------------------------------------------------
    def _on_readable(self) -> None:
        """The loop saw the descriptor readable: read what is there and hand on what it decodes."""
        fd = self._reader_fd
        if self._stop.is_set() or fd is None:
            return
        try:
            data = os.read(fd, READ_CHUNK_BYTES)
        except BlockingIOError:
            return
        except OSError as exc:  # EIO: a pty whose other side closed; ECONNRESET
            self._read_failed(str(exc))
            return
        if not data:
            # end of file: a socket whose peer closed; a pty only once its other side is gone
            if not isinstance(self._port, serial.Serial) or not _fd_alive(fd):
                self._read_failed("closed by the other side")
            return
        t_read = time.monotonic()
        messages = self._decode(data, t_read)
        if messages:
            self._on_messages(messages, t_read)

    def _read_failed(self, why: str) -> None:
        self._stop_watching()
        if not self._stop.is_set():
            self._fail(LinkError(f"{self.url}: {why or 'read failed'}"))

    def _cir_payload(self, view: memoryview, offset: int, length: int) -> bool:
        """The decoder's raw handler for CIR_REPORT: the session's fast path, the frame kept for the log."""
        if self._on_cir_payload(view, offset, length, self._t_read):
            self._rx_frames.append(bytes(view[offset - HEADER_BYTES : offset + length + TRAILER_BYTES]))
            return True
        return False

    def _decode(self, data: bytes, t_read: float) -> list[Message]:
        """Bytes -> messages (CIR reports to the fast path); damage and what was received noted in the frame log."""
        stats = self.decoder.stats
        skipped = stats.bytes_skipped
        self._t_read = t_read
        messages = self.decoder.feed(data)
        if stats.bytes_skipped != skipped:
            self.frame_log.event(t_read, _damage_text(self.decoder, stats.bytes_skipped - skipped))
        if self._rx_frames:
            self.frame_log.received(t_read, self._rx_frames)
            self._rx_frames = []
        if messages:
            self.frame_log.received(t_read, messages)
        return messages

    def _read_loop(self) -> None:
        """A URL handler without a file descriptor: a thread polls it."""
        port = self._port
        assert port is not None
        while not self._stop.is_set():
            try:
                data = port.read(READ_CHUNK_BYTES)
            except (serial.SerialException, OSError, ValueError, TypeError) as exc:
                if not self._stop.is_set():
                    self._fail(LinkError(f"{self.url}: {exc or 'read failed'}"))
                return
            if not data:
                time.sleep(0.002)
                continue
            try:
                self._loop.call_soon_threadsafe(self._on_chunk, data, time.monotonic())
            except RuntimeError:  # the loop is closed: we are shutting down
                return

    def _on_chunk(self, data: bytes, t_read: float) -> None:
        if self._stop.is_set():
            return
        messages = self._decode(data, t_read)
        if messages:
            self._on_messages(messages, t_read)

    def _fail(self, exc: LinkError) -> None:
        with self._fail_lock:
            if self._failed:
                return
            self._failed = True
        log.info("link %s failed: %s", self.url, exc)
        self.frame_log.event(time.monotonic(), f"failed: {exc}")
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self._on_error, exc)


def _damage_text(decoder: StreamDecoder, skipped: int) -> str:
    """What the decoder rejected so far, for the dump (cumulative counters of this link)."""
    stats = decoder.stats.as_dict()
    counts = ", ".join(f"{k} {stats[k]}" for k in _DAMAGE_COUNTERS if stats[k])
    return f"rx: {skipped} bytes skipped" + (f" (so far on this link: {counts})" if counts else "")


def _fd_alive(fd: int) -> bool:
    try:
        poller = select.poll()
        poller.register(fd, select.POLLIN | select.POLLHUP | select.POLLERR)
        events = poller.poll(0)
        return not any(ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL) for _, ev in events)
    except (OSError, ValueError):
        return False
