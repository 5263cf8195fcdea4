"""Benchmark: issue 27's attacks against a live gateway, with and without tokens.

    make bench   (or: .venv/bin/python -m pytest -q -m slow -s bench/test_attacks.py)

`pcc emulate` and `pcc serve` (the emulated mesh on loopback TCP, a descriptor limit of 1,024 as in
the issue) run as their own processes; the attacker is this process, on loopback only. "without
tokens": `pcc serve` on 127.0.0.1 with no token. "with tokens": on 0.0.0.0 (reached through
127.0.0.1) with PCC_API_TOKEN and PCC_READ_TOKEN, so every read needs a token.

Per attack it prints: the superframe rate while it ran (epochs released over the attack's window,
from /health before and after), the node losses (`lost_events` summed over the nodes), the
gateway's resident memory before and after, what a well-behaved WebSocket client connected before
the attack received (positions per second), what the gateway wrote to stderr, and what the
attacker got. PCC_BENCH_ATTACK_S sets each attack's window (default 8 s).

The mesh's figures under fan-out depend on where the acquisition runs: while the serial links
share the event loop with HTTP (before issue 27's first bullet), heavy fan-out and floods slow
it; the rows say so as they are.
"""

from __future__ import annotations

import asyncio
import json
import os
import threading
import time
from dataclasses import dataclass, field

import httpx
import pytest
from websockets.asyncio.client import connect as ws_connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from tests.support import attacks
from tests.support.bench_models import shipped_or_lite
from tests.support.procs import start_emulator, start_gateway

WINDOW_S = float(os.environ.get("PCC_BENCH_ATTACK_S", "8"))
READ, API = "bench-read-token", "bench-api-token"
NOFILE = 1024


@dataclass
class Mode:
    tokens: bool
    base: str = ""
    pid: int = 0

    @property
    def port(self) -> int:
        return int(self.base.rsplit(":", 1)[1])

    @property
    def ws_url(self) -> str:
        return self.base.replace("http://", "ws://") + "/ws"

    def headers(self, token: str | None = READ) -> dict:
        return {"Authorization": f"Bearer {token}"} if self.tokens and token else {}


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _health(mode: Mode, timeout_s: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            r = httpx.get(mode.base + "/health", headers=mode.headers(), timeout=10)
            if r.status_code == 200:
                return r.json()
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise AssertionError("the gateway's /health did not come back after the attack")
        time.sleep(0.2)


@dataclass
class Watcher:
    """A well-behaved WebSocket client, connected before the attack: counts the positions it gets."""

    mode: Mode
    positions: int = 0
    closed: str | None = None
    _stop: threading.Event = field(default_factory=threading.Event)
    _ready: threading.Event = field(default_factory=threading.Event)

    async def _run(self) -> None:
        try:
            async with ws_connect(self.mode.ws_url, open_timeout=20, compression=None, max_queue=64) as ws:
                if self.mode.tokens:
                    await ws.send(json.dumps({"type": "auth", "token": READ}))
                self._ready.set()
                while not self._stop.is_set():
                    try:
                        m = json.loads(await asyncio.wait_for(ws.recv(), 0.5))
                    except TimeoutError:
                        continue
                    self.positions += m.get("type") == "position"
        except (ConnectionClosed, OSError, InvalidStatus) as exc:
            self.closed = type(exc).__name__
        finally:
            self._ready.set()

    def __enter__(self) -> Watcher:
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self._thread.start()
        self._ready.wait(30)
        time.sleep(0.5)
        self.positions = 0
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(10)


# -- the attacks: each returns what the attacker got, in words ------------------------------------

async def _ws_reader(mode: Mode, until: float, out: dict) -> None:
    try:
        async with ws_connect(mode.ws_url, open_timeout=30, compression=None, max_queue=64) as ws:
            if mode.tokens:
                await ws.send(json.dumps({"type": "auth", "token": READ}))
            while time.monotonic() < until:
                try:
                    m = json.loads(await asyncio.wait_for(ws.recv(), max(0.1, until - time.monotonic())))
                except TimeoutError:
                    break
                if m.get("type") == "position":
                    out["positions"] += 1
            out["readers"] += 1
    except ConnectionClosed as exc:
        code = exc.rcvd.code if exc.rcvd else None
        out[f"closed {code}"] = out.get(f"closed {code}", 0) + 1
    except (OSError, InvalidStatus, TimeoutError) as exc:
        out[type(exc).__name__] = out.get(type(exc).__name__, 0) + 1


def ws_readers(mode: Mode, n: int = 500) -> str:
    async def main():
        out = {"readers": 0, "positions": 0}
        until = time.monotonic() + WINDOW_S
        await asyncio.gather(*[_ws_reader(mode, until, out) for _ in range(n)])
        return out

    out = asyncio.run(main())
    rate = out.pop("positions") / max(1, out["readers"]) / WINDOW_S
    return f"{out} ({rate:.1f} positions/s per reader)"


def idle_connections(mode: Mode, n: int = 1100) -> str:
    socks = attacks.open_sockets(mode.port, n)
    time.sleep(0.5)
    t0 = time.monotonic()
    try:
        r = httpx.get(mode.base + "/health", headers=mode.headers(), timeout=10)
        probe = f"/health {r.status_code} in {time.monotonic() - t0:.2f} s"
    except httpx.HTTPError as exc:
        probe = f"/health {type(exc).__name__} after {time.monotonic() - t0:.1f} s"
    time.sleep(max(0.0, WINDOW_S - (time.monotonic() - t0)))
    answered = sum(attacks.read_answer(s, 0.01).startswith(b"HTTP/1.1 503") for s in socks)
    attacks.close_all(socks)
    return f"{len(socks)} opened, {answered} answered 503 at once; {probe}"


def huge_header(mode: Mode) -> str:
    a = attacks.huge_header(mode.port, 32 * 1024 * 1024, timeout_s=WINDOW_S)
    return f"status {a.status} after {a.seconds:.2f} s, {a.sent_bytes / 2**20:.1f} MB of 32 MB sent"


def unfinished_headers(mode: Mode, n: int = 10) -> str:
    results: list[attacks.Answer] = []
    threads = [threading.Thread(target=lambda: results.append(attacks.huge_header(
        mode.port, 20 * 1024 * 1024, finish=False, timeout_s=WINDOW_S))) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(WINDOW_S + 30)
    statuses = sorted({a.status for a in results}, key=str)
    return (f"statuses {statuses} within {max(a.seconds for a in results):.2f} s; "
            f"{max(a.sent_bytes for a in results) / 2**20:.1f} MB of 20 MB sent at most")


def slowloris(mode: Mode, n: int = 200, seconds: float = 30.0) -> str:
    socks = attacks.open_sockets(mode.port, n)
    t0 = time.monotonic()
    closed_after = None
    i = 0
    while time.monotonic() - t0 < seconds:
        attacks.slowloris_step(socks, i)
        i += 1
        if attacks.still_open(socks) == 0:
            closed_after = time.monotonic() - t0
            break
        time.sleep(1.0)
    left = attacks.still_open(socks)
    attacks.close_all(socks)
    return (f"all {n} closed by the gateway after {closed_after:.1f} s" if closed_after is not None
            else f"{left} of {n} still open after {seconds:g} s")


def big_first_messages(mode: Mode, n: int = 8) -> str:
    codes, sent = [], []
    for _ in range(n):
        sock, status, rest = attacks.ws_handshake(mode.port)
        if status != 101:
            codes.append(f"handshake {status}")
            sock.close()
            continue
        sent.append(attacks.ws_send_frame(sock, 15 * 1024 * 1024, timeout_s=WINDOW_S))
        codes.append(attacks.ws_close_code(sock, already=rest))
        sock.close()
    return f"close codes {sorted(set(codes), key=str)}; {max(sent or [0]) / 2**20:.2f} MiB of 15 MiB sent at most"


def cross_site_ws(mode: Mode) -> str:
    async def main():
        try:
            async with ws_connect(mode.ws_url, open_timeout=10, origin="https://evil.example") as ws:
                if mode.tokens:
                    await ws.send(json.dumps({"type": "auth", "token": READ}))
                n, until = 0, time.monotonic() + 6.5
                while time.monotonic() < until:
                    try:
                        m = json.loads(await asyncio.wait_for(ws.recv(), 1.0))
                    except TimeoutError:
                        continue
                    n += m.get("type") == "position"
                return f"accepted; {n} positions in 6.5 s"
        except InvalidStatus as exc:
            return f"handshake refused {exc.response.status_code}; 0 positions"

    return asyncio.run(main())


def dns_rebinding(mode: Mode) -> str:
    r = httpx.get(mode.base + "/positions", headers={"Host": f"evil.example:{mode.port}", **mode.headers()}, timeout=10)
    got = len(r.json().get("positions", [])) if r.headers.get("content-type", "").startswith("application/json") else 0
    return f"GET /positions with Host evil.example: {r.status_code}, {got} positions"


def cross_site_form(mode: Mode) -> str:
    auth = mode.headers(API)
    before = httpx.get(mode.base + "/calibration", headers=mode.headers(), timeout=10).json()
    ids = [c["id"] for c in before["history"]]
    target = ids[-1] if ids else 1
    r = httpx.post(f"{mode.base}/calibration/{target}/activate", content=b"x=1", timeout=10,
                   headers={"Content-Type": "application/x-www-form-urlencoded", "Origin": "https://evil.example", **auth})
    after = httpx.get(mode.base + "/calibration", headers=mode.headers(), timeout=10).json()
    return f"form POST activate: {r.status_code}; active calibration {'unchanged' if after['active'] == before['active'] else 'CHANGED'}"


def absurd_calibrations(mode: Mode) -> str:
    cases = {"collinear room points": ([[1, 1], [4, 1], [1, 4]], [[0, 0], [1, 1], [2, 2]]),
             "chart spread 1e-12": ([[0, 0], [1e-12, 0], [0, 1e-12]], [[1, 1], [4, 1], [1, 4]]),
             "chart 1e308": ([[1e308, 0], [0, 1e308], [-1e308, 0]], [[1, 1], [4, 1], [1, 4]])}
    out = []
    for name, (chart, xy) in cases.items():
        body = {"points": [{"x": p[0], "y": p[1], "chart": c} for c, p in zip(chart, xy, strict=True)]}
        r = httpx.post(mode.base + "/calibrate", json=body, headers=mode.headers(API), timeout=10)
        out.append(f"{name} {r.status_code}")
    return "; ".join(out)


def read_token_on_writes(mode: Mode) -> str:
    statuses = [httpx.post(mode.base + "/calibrate", json={"points": []}, headers=mode.headers(READ), timeout=10).status_code
                for _ in range(10)]
    read = httpx.get(mode.base + "/calibration", headers=mode.headers(READ), timeout=10).status_code
    return f"10 writes with the read token: {sorted(set(statuses))}; then a read: {read}"


def many_guessers(mode: Mode, addresses: int = 20, guesses: int = 10) -> str:
    t0 = time.monotonic()
    statuses = []
    for i in range(addresses):
        with httpx.Client(transport=httpx.HTTPTransport(local_address=f"127.0.1.{i + 1}"), timeout=10) as c:
            statuses += [c.get(mode.base + "/health", headers={"Authorization": "Bearer guess"}).status_code
                         for _ in range(guesses)]
    return (f"{addresses} addresses x {guesses} guesses in {time.monotonic() - t0:.1f} s: "
            f"{statuses.count(401)} checked (401), {statuses.count(429)} refused unchecked (429)")


def deep_model_json(mode: Mode, tmp_path) -> str:
    d = tmp_path / "deep_model"
    d.mkdir(exist_ok=True)
    (d / "model.onnx").write_bytes(b"not a model")
    (d / "model.json").write_text("[" * 100_000 + "]" * 100_000)
    r = httpx.post(mode.base + "/model", json={"path": str(d)}, headers=mode.headers(API), timeout=30)
    return f"POST /model (100,000 deep): {r.status_code} {r.json().get('detail', '')[-60:]!r}"


ATTACKS = [
    ("500 WebSocket readers", ws_readers, None),
    ("1,100 idle connections, 1,024 descriptors", idle_connections, None),
    ("one 32 MB header", huge_header, None),
    ("ten unfinished 20 MB headers", unfinished_headers, None),
    ("200 slowloris sockets (30 s)", slowloris, None),
    ("8 WebSocket first messages of 15 MiB", big_first_messages, None),
    ("cross-site /ws (Origin evil)", cross_site_ws, None),
    ("DNS rebinding (Host evil)", dns_rebinding, None),
    ("cross-site form POST", cross_site_form, None),
    ("absurd calibrations", absurd_calibrations, None),
    ("read token on write routes", read_token_on_writes, "tokens"),
    ("20 addresses x 10 wrong tokens", many_guessers, "tokens"),
    ("model.json nested 100,000 deep", deep_model_json, None),
]


def _lost(h: dict) -> int:
    return sum(n["lost_events"] for n in h["nodes"])


@pytest.mark.slow
@pytest.mark.parametrize("tokens", [False, True], ids=["without tokens", "with tokens"])
def test_attacks_against_a_live_gateway(tmp_path, tokens):
    model, label = shipped_or_lite(tmp_path / "lite")
    emu, urls = start_emulator()
    gw = None
    mode = Mode(tokens)
    rows = []
    try:
        env = {"PCC_READ_TOKEN": READ} if tokens else {}
        extra = ["--host", "0.0.0.0"] if tokens else []
        gw, mode.base = start_gateway(urls, model, tmp_path / "data", token=API if tokens else None, extra=extra,
                                      env=env, nofile=NOFILE)
        mode.pid = gw.proc.pid
        deadline = time.monotonic() + 60
        while httpx.get(mode.base + "/position", headers=mode.headers(), timeout=10).status_code != 200:
            assert time.monotonic() < deadline, "no position within 60 s"
            time.sleep(0.2)
        time.sleep(3.0)  # the mesh settles
        for name, attack, only in ATTACKS:
            if only == "tokens" and not tokens:
                continue
            before, rss0, err0 = _health(mode), _rss_mb(mode.pid), sum(len(line) for line in gw.stderr)
            t0 = time.monotonic()
            with Watcher(mode) as watcher:
                got = attack(mode, tmp_path) if attack is deep_model_json else attack(mode)
                time.sleep(max(0.0, 3.0 - (time.monotonic() - t0)))
                seconds = time.monotonic() - t0
                watched = watcher.positions / seconds
            after = _health(mode)
            dt = after["t"] - before["t"]
            rows.append({
                "attack": name,
                "superframe_hz": round((after["superframe"]["epochs"] - before["superframe"]["epochs"]) / dt, 1),
                "node_losses": _lost(after) - _lost(before),
                "rss_mb": f"{rss0:.0f} -> {_rss_mb(mode.pid):.0f}",
                "watcher_positions_hz": round(watched, 1),
                "stderr_bytes": sum(len(line) for line in gw.stderr) - err0,
                "attacker_got": got,
            })
            time.sleep(1.0)
        refused = _health(mode)["refused"]
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()
    print(f"\nissue 27 attacks, {'with' if tokens else 'without'} tokens (model {label}, descriptor limit {NOFILE}, "
          f"window {WINDOW_S:g} s; bench/test_attacks.py):")
    for row in rows:
        print(json.dumps(row))
    print("refused: " + json.dumps(refused))
    # what the limits guarantee whatever the acquisition does: every attack was refused, the gateway
    # answered afterwards, and no header or message was held (node losses depend on the acquisition)
    assert refused["connections"] > 0 and refused["requests"]["header_too_large"] > 0, refused
    assert refused["subscribers"]["ws"] > 0 and refused["requests"]["ws_message_too_large"] > 0, refused
    for row in rows:
        if "header" in row["attack"] or "15 MiB" in row["attack"]:
            rss0, rss1 = (float(v) for v in row["rss_mb"].split(" -> "))
            assert rss1 - rss0 < 50, row

