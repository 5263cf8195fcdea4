"""A real MQTT broker for the tests (Debian's mosquitto) and a real client that records what it sees.

`Mosquitto` writes a config for a free loopback port (anonymous, no persistence) and runs the
broker as a child process; `stop()` and `start()` again keep the port, for outage tests.
`Recorder` is a paho-mqtt client subscribed to `#` that keeps every message with its arrival time.
"""

from __future__ import annotations

import getpass
import shutil
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import paho.mqtt.client as paho

MOSQUITTO_HOW = "Debian package `mosquitto`; .ci/system-deps.sh installs it"  # for tests.support.require.require


def mosquitto_binary() -> str | None:
    return shutil.which("mosquitto") or next((p for p in ("/usr/sbin/mosquitto",) if Path(p).exists()), None)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Mosquitto:
    """`persistent`: sessions and retained messages survive a restart (saved at a clean stop)."""

    def __init__(self, folder: Path, *, persistent: bool = False, extra_conf: str = "") -> None:
        """`extra_conf`: more lines (`allow_anonymous false`, `password_file`, `acl_file` ...)."""
        binary = mosquitto_binary()
        assert binary is not None, f"missing: mosquitto ({MOSQUITTO_HOW})"
        self.binary = binary
        self.port = free_port()
        self.folder = folder
        self.conf = folder / "mosquitto.conf"
        anonymous = "" if "allow_anonymous" in extra_conf else "allow_anonymous true\n"
        self.conf.write_text(
            f"listener {self.port} 127.0.0.1\n{anonymous}{extra_conf}"
            + (f"persistence true\npersistence_location {folder}/\n" if persistent else "persistence false\n") +
            f"user {getpass.getuser()}\nlog_dest file {folder / 'mosquitto.log'}\nlog_type error\nlog_type warning\n"
        )
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 10.0) -> Mosquitto:
        self.proc = subprocess.Popen([self.binary, "-c", str(self.conf)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"mosquitto exited: {self.proc.stderr.read().decode(errors='replace')}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return self
            except OSError:
                time.sleep(0.02)
        raise RuntimeError("mosquitto did not open its port")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None


@dataclass(frozen=True)
class Seen:
    topic: str
    payload: str
    retain: bool
    t_mono: float


class Recorder:
    """A subscriber on its own thread (paho's network loop); `messages` grows as they arrive.

    `session`: a persistent session under that client id, so that a broker with persistence
    queues the QoS 1 messages published while the recorder was cut off; paho reconnects by itself.
    """

    def __init__(self, port: int, topic: str = "#", *, session: str | None = None,
                 username: str | None = None, password: str | None = None) -> None:
        self.messages: list[Seen] = []
        self._lock = threading.Lock()
        self._subscribed = threading.Event()
        self.client = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id=session or f"test-recorder-{time.monotonic_ns()}",
                                  clean_session=session is None)
        self.client.reconnect_delay_set(min_delay=0.1, max_delay=0.5)
        self.client.on_message = self._on_message
        self.client.on_connect = lambda c, u, f, rc, p: c.subscribe(topic, qos=1)
        self.client.on_subscribe = lambda *a: self._subscribed.set()
        if username is not None:
            self.client.username_pw_set(username, password)
        self.client.connect("127.0.0.1", port, keepalive=30)
        self.client.loop_start()
        assert self._subscribed.wait(10), "the recorder could not subscribe"

    def _on_message(self, client, userdata, msg) -> None:
        with self._lock:
            self.messages.append(Seen(msg.topic, msg.payload.decode(errors="replace"), bool(msg.retain), time.monotonic()))

    def on(self, topic: str) -> list[Seen]:
        with self._lock:
            return [m for m in self.messages if m.topic == topic]

    def wait_for(self, topic: str, predicate=lambda m: True, timeout_s: float = 10.0) -> Seen:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.on(topic):
                if predicate(m):
                    return m
            time.sleep(0.02)
        raise AssertionError(f"no message on {topic} matched within {timeout_s} s; seen there: "
                             f"{[m.payload[:80] for m in self.on(topic)][-5:]}")

    def publish(self, topic: str, payload: str, retain: bool = False) -> None:
        self.client.publish(topic, payload, qos=1, retain=retain).wait_for_publish(5)

    def close(self) -> None:
        self.client.disconnect()  # first: it ends the network loop at once, loop_stop then joins it
        self.client.loop_stop()


def retained(port: int, topic: str, timeout_s: float = 3.0) -> str | None:
    """The retained payload on `topic` as a fresh subscriber sees it (None when nothing is retained)."""
    rec = Recorder(port, topic)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            hits = [m for m in rec.on(topic) if m.retain]
            if hits:
                return hits[-1].payload
            time.sleep(0.02)
        return None
    finally:
        rec.close()
