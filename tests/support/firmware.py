"""The node firmware for the tests: its toolchains (each a `require` name, so CI fails where one is
missing), one build per suite run under a file lock (pytest-xdist workers share build/firmware),
and node-host processes on ephemeral loopback ports."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tests.support.require import require

REPO = Path(__file__).resolve().parents[2]
FIRMWARE = REPO / "firmware"
BUILD = REPO / "build" / "firmware"
NODE_HOST = BUILD / "node-host"
HOW_CROSS = "Debian's gcc-arm-none-eabi and libnewlib-arm-none-eabi: `make firmware` or .ci/system-deps.sh as root"
HOW_FUZZ = "Debian's clang and libclang-rt-14-dev (libFuzzer): .ci/system-deps.sh as root"
_URL = re.compile(r"node (\d+): (\S+)")


def have_cross() -> bool:
    return shutil.which("arm-none-eabi-gcc") is not None and Path("/usr/lib/arm-none-eabi/newlib/libc_nano.a").exists()


def have_libfuzzer() -> bool:
    return shutil.which("clang") is not None and any(Path("/usr/lib").glob("llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a"))


def require_cross() -> None:
    require("gcc-arm-none-eabi", have_cross(), HOW_CROSS)


def require_libfuzzer() -> None:
    require("clang-libfuzzer", have_libfuzzer(), HOW_FUZZ)


def make(*targets: str, timeout_s: float = 600) -> subprocess.CompletedProcess:
    """`make -C firmware TARGETS` into build/firmware, one at a time across processes; raises with the
    compiler's output when it fails. make itself skips what is up to date."""
    BUILD.mkdir(parents=True, exist_ok=True)
    with open(BUILD.parent / ".firmware-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        env = dict(os.environ, MAKEFLAGS="")
        done = subprocess.run(["make", "-j2", "-C", str(FIRMWARE), f"BUILD={BUILD}", *targets], capture_output=True, text=True,
                              timeout=timeout_s, env=env)
    if done.returncode != 0:
        raise AssertionError(f"make {' '.join(targets)} failed:\n{done.stdout[-4000:]}\n{done.stderr[-4000:]}")
    return done


def run(binary: Path, *args: str, input_text: str | None = None, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(binary), *args], capture_output=True, text=True, input=input_text, timeout=timeout_s)


@dataclass
class NodeHost:
    """One node-host process; `url` is its pyserial URL."""

    node_id: int
    recording: Path
    port: int = 0
    pty: bool = False  # a pseudo-terminal instead of a TCP port
    proc: subprocess.Popen | None = None
    url: str = ""
    stderr: list[str] = field(default_factory=list)

    def start(self, timeout_s: float = 10.0) -> NodeHost:
        where = ["--pty"] if self.pty else ["--port", str(self.port)]
        self.proc = subprocess.Popen([str(NODE_HOST), "--node-id", str(self.node_id), "--recording", str(self.recording),
                                      *where], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + timeout_s
        line = ""
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            m = _URL.search(line)
            if m:
                self.url = m.group(2)
                if not self.pty:
                    self.port = int(self.url.rsplit(":", 1)[1])
                break
            if self.proc.poll() is not None:
                break
        if not self.url:
            err = self.proc.stderr.read() if self.proc.poll() is not None else ""
            raise RuntimeError(f"node-host {self.node_id} did not start: {line!r} {err}")
        threading.Thread(target=self._drain, daemon=True).start()
        return self

    def _drain(self) -> None:
        assert self.proc is not None
        for line in self.proc.stderr:
            self.stderr.append(line)

    def kill(self) -> None:
        """SIGKILL: the board unplugged."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@contextlib.contextmanager
def node_hosts(recording: Path, n_nodes: int = 6) -> Iterator[list[NodeHost]]:
    """`n_nodes` node-host processes on ephemeral ports, stopped (and their exit checked) after."""
    hosts: list[NodeHost] = []
    try:
        for i in range(n_nodes):
            hosts.append(NodeHost(i, recording).start())
        yield hosts
    finally:
        for h in hosts:
            h.stop()
