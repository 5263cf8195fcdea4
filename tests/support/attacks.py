"""What a hostile client does, on raw loopback sockets: for the tests (tests/gateway/api/test_hostile.py)
and the bench (bench/test_attacks.py). Every loop is bounded in bytes, count and time."""

from __future__ import annotations

import base64
import contextlib
import os
import socket
import time
from dataclasses import dataclass


@dataclass
class Answer:
    status: int | None  # None: closed without a status line
    body: bytes
    sent_bytes: int
    seconds: float


def _status(data: bytes) -> int | None:
    if data.startswith(b"HTTP/1.1 ") and len(data) >= 12:
        return int(data[9:12])
    return None


def read_answer(sock: socket.socket, timeout_s: float = 5.0) -> bytes:
    """What the server sends until it closes or `timeout_s` passes."""
    sock.settimeout(timeout_s)
    chunks = []
    deadline = time.monotonic() + timeout_s
    with contextlib.suppress(OSError):
        while time.monotonic() < deadline:
            chunk = sock.recv(65536)
            if not chunk:
                break
            chunks.append(chunk)
    return b"".join(chunks)


def connect(port: int, source: str | None = None) -> socket.socket:
    sock = socket.socket()
    if source:
        sock.bind((source, 0))
    sock.settimeout(10)
    sock.connect(("127.0.0.1", port))
    return sock


def huge_header(port: int, total_bytes: int, *, chunk_bytes: int = 256 * 1024, finish: bool = True,
                timeout_s: float = 10.0) -> Answer:
    """One request whose header is `total_bytes` long, sent in chunks until the server answers
    or closes (then the rest is not sent)."""
    t0 = time.monotonic()
    sock = connect(port)
    sent = 0
    try:
        sock.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: ")
        sock.setblocking(False)
        filler = b"a" * chunk_bytes
        while sent < total_bytes and time.monotonic() - t0 < timeout_s:
            try:
                if sock.recv(1, socket.MSG_PEEK):  # the server answered
                    break
            except BlockingIOError:
                pass
            except OSError:
                break
            try:
                sent += sock.send(filler[:total_bytes - sent])
            except BlockingIOError:
                time.sleep(0.001)
            except OSError:  # reset: the server closed it
                break
        sock.setblocking(True)
        if finish and sent >= total_bytes:
            with contextlib.suppress(OSError):
                sock.sendall(b"\r\n\r\n")
        data = read_answer(sock, timeout_s)
    finally:
        sock.close()
    return Answer(_status(data), data.partition(b"\r\n\r\n")[2], sent, time.monotonic() - t0)


def many_headers(port: int, count: int) -> Answer:
    t0 = time.monotonic()
    sock = connect(port)
    try:
        fields = b"".join(b"X-%d: 1\r\n" % i for i in range(count))
        with contextlib.suppress(OSError):
            sock.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n" + fields + b"\r\n")
        data = read_answer(sock)
    finally:
        sock.close()
    return Answer(_status(data), data.partition(b"\r\n\r\n")[2], len(fields), time.monotonic() - t0)


def open_sockets(port: int, n: int, *, first_bytes: bytes = b"") -> list[socket.socket]:
    """`n` connections that send `first_bytes` (nothing: idle) and then wait."""
    socks = []
    for _ in range(n):
        try:
            s = connect(port)
        except OSError:
            break
        if first_bytes:
            with contextlib.suppress(OSError):
                s.sendall(first_bytes)
        socks.append(s)
    return socks


def still_open(socks: list[socket.socket]) -> int:
    """How many of `socks` the server has not closed (a closed one reads EOF or an error)."""
    n = 0
    for s in socks:
        s.setblocking(False)
        try:
            data = s.recv(65536)
            n += 0 if data == b"" or data.startswith(b"HTTP/1.1 4") else 1
        except BlockingIOError:
            n += 1
        except OSError:
            pass
    return n


def slowloris_step(socks: list[socket.socket], i: int) -> None:
    """Each socket sends one more header byte (the request never ends)."""
    for s in socks:
        with contextlib.suppress(OSError):
            s.send(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-a: "[i:i + 1] if i < 34 else b"a")


def close_all(socks: list[socket.socket]) -> None:
    for s in socks:
        with contextlib.suppress(OSError):
            s.close()


def ws_handshake(port: int, *, host: str = "127.0.0.1", origin: str | None = None,
                 path: str = "/ws") -> tuple[socket.socket, int | None, bytes]:
    """A raw WebSocket handshake; (socket, HTTP status of the answer, frames read past it)."""
    sock = connect(port)
    key = base64.b64encode(os.urandom(16)).decode()
    extra = f"Origin: {origin}\r\n" if origin else ""
    sock.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                 f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n{extra}\r\n".encode())
    sock.settimeout(5)
    head = b""
    with contextlib.suppress(OSError):
        while b"\r\n\r\n" not in head and len(head) < 65536:
            chunk = sock.recv(4096)
            if not chunk:
                break
            head += chunk
    head, _, rest = head.partition(b"\r\n\r\n")
    return sock, _status(head), rest


def ws_send_frame(sock: socket.socket, payload_bytes: int, *, chunk_bytes: int = 256 * 1024,
                  timeout_s: float = 10.0) -> int:
    """Send one masked text frame of `payload_bytes` (the mask is zero, so the payload is plain);
    stops when the server closes. Returns the bytes sent."""
    if payload_bytes < 126:
        head = bytes([0x81, 0x80 | payload_bytes])
    elif payload_bytes < 65536:
        head = bytes([0x81, 0x80 | 126]) + payload_bytes.to_bytes(2, "big")
    else:
        head = bytes([0x81, 0x80 | 127]) + payload_bytes.to_bytes(8, "big")
    sent = 0
    t0 = time.monotonic()
    try:
        sock.sendall(head + b"\0\0\0\0")
        filler = b"a" * chunk_bytes
        while sent < payload_bytes and time.monotonic() - t0 < timeout_s:
            sent += sock.send(filler[:payload_bytes - sent])
    except OSError:
        pass
    return sent


def ws_close_code(sock: socket.socket, timeout_s: float = 5.0, already: bytes = b"") -> int | None:
    """The close code of the first close frame the server sends (None: no close frame);
    `already`: the frames read with the handshake."""
    data = already + read_answer(sock, timeout_s)
    i = 0
    while i + 2 <= len(data):
        opcode, length = data[i] & 0x0F, data[i + 1] & 0x7F
        j = i + 2
        if length == 126:
            length, j = int.from_bytes(data[j:j + 2], "big"), j + 2
        elif length == 127:
            length, j = int.from_bytes(data[j:j + 8], "big"), j + 8
        if opcode == 0x8:
            return int.from_bytes(data[j:j + 2], "big") if length >= 2 else None
        i = j + length
    return None
