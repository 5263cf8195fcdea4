"""`pcc emulate` and `pcc serve` as real subprocesses on ephemeral loopback ports."""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[2]
PCC = [sys.executable, "-m", "pcc.cli"]


def run_pcc(*args: str, env: dict | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """`pcc ARGS` as a user runs it (one BLAS thread), from the repository root; output captured."""
    e = dict(os.environ, OMP_NUM_THREADS="1", **(env or {}))
    return subprocess.run([sys.executable, "-m", "pcc.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout, env=e)


def _env(**extra) -> dict:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env["PYTHONUNBUFFERED"] = "1"
    env.update({k: v for k, v in extra.items() if v is not None})
    return env


def _read_until(proc: subprocess.Popen, lines: queue.Queue, pattern: str, timeout_s: float, count: int = 1) -> list[re.Match]:
    """Take lines from a stream's queue until `pattern` matched `count` times."""
    found, seen = [], []
    deadline = time.monotonic() + timeout_s
    while len(found) < count:
        left = deadline - time.monotonic()
        try:
            line = lines.get(timeout=max(0.01, min(0.2, left)))
        except queue.Empty:
            if left <= 0 or (proc.poll() is not None and lines.empty()):
                raise RuntimeError(f"{proc.args[3:]} did not print {pattern!r}; output so far:\n{''.join(seen)}") from None
            continue
        seen.append(line)
        m = re.search(pattern, line)
        if m:
            found.append(m)
    return found


def _pump(stream, lines: queue.Queue, keep: list[str]) -> None:
    """Drain a child's pipe (a full pipe would block the child) into a queue and a transcript."""
    for line in iter(stream.readline, ""):
        lines.put(line)
        keep.append(line)
    stream.close()


def _descriptor_limit(nofile: int | None):
    """A preexec_fn that sets the child's RLIMIT_NOFILE (soft and hard: it cannot raise it back)."""
    if nofile is None:
        return None

    def limit() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))

    return limit


class Proc:
    def __init__(self, args: list[str], *, nofile: int | None = None, **env) -> None:
        self.proc = subprocess.Popen([*PCC, *args], cwd=REPO, env=_env(**env), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1,
                                     preexec_fn=_descriptor_limit(nofile))
        self.stdout_lines: queue.Queue[str] = queue.Queue()
        self.stderr_lines: queue.Queue[str] = queue.Queue()
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._pumps = [threading.Thread(target=_pump, args=(self.proc.stdout, self.stdout_lines, self.stdout), daemon=True),
                       threading.Thread(target=_pump, args=(self.proc.stderr, self.stderr_lines, self.stderr), daemon=True)]
        for t in self._pumps:
            t.start()

    def stop(self, timeout_s: float = 15.0) -> tuple[str, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for t in self._pumps:
            t.join(5)
        return "".join(self.stdout), "".join(self.stderr)


def start_emulator(*, person: str = "P1", seed: int = 0, truth_out: Path | None = None,
                   faults: list[str] | None = None, recording: Path | None = None,
                   extra: list[str] | None = None) -> tuple[Proc, list[str]]:
    """`recording`: play a register export (`pcc emulate --recording`) instead of simulating;
    `extra`: more `pcc emulate` options (`--session`, `--others`, ...)."""
    args = ["emulate", "--port-base", "0", "--person", person, "--seed", str(seed), *(extra or [])]
    if recording is not None:
        args += ["--recording", str(recording)]
    for fault in faults or []:
        args += ["--fault", fault]
    if truth_out is not None:
        args += ["--truth-out", str(truth_out)]
    p = Proc(args)
    try:
        matches = _read_until(p.proc, p.stdout_lines, r"node (\d+): (socket://\S+)", 180, count=6)
    except BaseException:
        p.stop()
        raise
    return p, [m.group(2) for m in matches]


def start_gateway(node_urls: list[str], model: Path, data_dir: Path, *, token: str | None = None,
                  extra: list[str] | None = None, env: dict[str, str] | None = None,
                  nofile: int | None = None) -> tuple[Proc, str]:
    """`pcc serve`; the URL it listens on (0.0.0.0 given as 127.0.0.1, where the clients go).
    `env`: more environment for the gateway (`PCC_*` settings)."""
    args = ["serve", "--node-urls", ",".join(node_urls), "--model", str(model), "--port", "0",
            "--data-dir", str(data_dir), *(extra or [])]
    p = Proc(args, nofile=nofile, PCC_API_TOKEN=token, **(env or {}))
    try:
        m = _read_until(p.proc, p.stderr_lines, r"listening on (http://\S+)", 180)[0]
    except BaseException:
        p.stop()
        raise
    return p, m.group(1).replace("//0.0.0.0:", "//127.0.0.1:")


def wait_for_position(base: str, timeout_s: float = 60.0, poll_s: float = 0.2, *, present: bool = False) -> dict:
    """Poll `GET /position` until the gateway has produced a position (with `present`, one with
    someone in the room, so it has a chart and metres); return it."""
    deadline = time.monotonic() + timeout_s
    while (r := httpx.get(base + "/position")).status_code != 200 or (present and not r.json()["present"]):
        assert time.monotonic() < deadline, f"no position{' with someone present' if present else ''} within {timeout_s:g} s"
        time.sleep(poll_s)
    return r.json()
