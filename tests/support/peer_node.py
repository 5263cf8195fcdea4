"""A minimal protocol peer for session tests: answers like PROTOCOL.md says, over a real TCP socket.

It exists for the node behaviours the emulator does not offer as settings (another protocol major,
the wrong node id on a port, swallowing the first tries of a command); the acquisition's
end-to-end tests use `pcc emulate` itself.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

from pcc.firmware_protocol.wire.codec import MSG_TYPE, StreamDecoder, encode
from pcc.firmware_protocol.wire.messages import (
    Ack,
    CirReport,
    Config,
    Hello,
    Info,
    Nack,
    NackCode,
    NodeState,
    Role,
    Schedule,
    Start,
    Status,
    Stop,
    Sync,
)


class PeerNode:
    def __init__(self, node_id: int, *, role: Role = Role.TRANSCEIVER, protocol_major: int = 1,
                 swallow_first: int = 0, reports_per_sync: list[int] | None = None) -> None:  # fmt: skip
        self.node_id = node_id
        self.role = role
        self.protocol_major = protocol_major
        self.swallow_first = swallow_first  # commands ignored before the node starts answering
        self.reports_per_sync = reports_per_sync or []  # tx ids whose CIR it reports on SYNC
        self.state = NodeState.IDLE
        self.received: list = []
        self.mute = False
        self._srv = socket.create_server(("127.0.0.1", 0))
        self.port = self._srv.getsockname()[1]
        self.url = f"socket://127.0.0.1:{self.port}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._srv.close()
        self._thread.join(timeout=2)

    def _serve(self) -> None:
        self._srv.settimeout(0.1)
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            self.state = NodeState.IDLE
            self._session(conn)

    def _session(self, conn: socket.socket) -> None:
        dec = StreamDecoder()
        conn.settimeout(0.05)
        last_status = 0.0
        with conn:
            while not self._stop.is_set():
                try:
                    data = conn.recv(4096)
                    if not data:
                        return
                except TimeoutError:
                    data = b""
                except OSError:
                    return
                out = b""
                for msg in dec.feed(data):
                    self.received.append(msg)
                    if self.mute:
                        continue
                    out += self._answer(msg)
                if not self.mute and time.monotonic() - last_status > 0.2:
                    last_status = time.monotonic()
                    out += encode(Status(0, self.state, 0, 0, 0, 0, 0, 0, 2500, 3300))
                if out:
                    try:
                        conn.sendall(out)
                    except OSError:
                        return

    def _answer(self, msg) -> bytes:
        if isinstance(msg, Hello):
            return encode(Info(msg.seq, self.protocol_major, 0, self.node_id, self.role, 1, 2, 3))
        if isinstance(msg, Sync):
            if self.state != NodeState.RUNNING:
                return b""
            rng = np.random.default_rng(msg.superframe_seq)
            return b"".join(
                encode(CirReport(msg.superframe_seq, tx, self.node_id, 0, 748 * 64, 1, 1, 1, 1, 118, 118, 40,
                                 1000, 743, 0, rng.integers(-500, 500, (90, 2)).astype(np.int16)))
                for tx in self.reports_per_sync
            )  # fmt: skip
        if isinstance(msg, Config | Schedule | Start | Stop):
            cmd = int(MSG_TYPE[type(msg)])
            if self.swallow_first > 0:
                self.swallow_first -= 1
                return b""
            if self.protocol_major != 1:
                return encode(Nack(msg.seq, cmd, NackCode.VERSION_MISMATCH))
            if isinstance(msg, Start):
                self.state = NodeState.RUNNING
            elif isinstance(msg, Stop):
                self.state = NodeState.CONFIGURED
            elif self.state == NodeState.RUNNING:
                return encode(Nack(msg.seq, cmd, NackCode.BUSY))
            else:
                self.state = NodeState.CONFIGURED
            return encode(Ack(msg.seq, cmd))
        return b""
