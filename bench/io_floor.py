"""What the acquisition's I/O alone costs at 40 Hz: the floor under its 1 ms target, by event loop.

    PYTHONPATH=. nice .venv/bin/python bench/io_floor.py [--window-s 15]

Six fake nodes in another process answer each SYNC 12 ms later with their superframe's report
bytes (3, 3, 3, 3, 2 reports of 412 bytes from nodes 1-5, as the mesh's 14 links do; node 0 sends
nothing), over loopback TCP. The reader, in a thread of its own, sends the six SYNCs on the 25 ms
grid, arms an epoch-deadline timer each superframe, and reads each socket when it is readable:
and does nothing else (no decode, no ring buffer, no release). Its CPU a superframe
(`time.thread_time`) is the floor any acquisition on that loop pays before its first line of
work: asyncio's own loop, uvloop's, and a bare `select.epoll` loop, in turns, twice. One JSON line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import select
import socket
import threading
import time

PERIOD_S = 0.025
REPORT_BYTES = 412
REPORTS_BY_NODE = (0, 3, 3, 3, 3, 2)
SYNC = b"s" * 24  # a SYNC frame's size


def fake_nodes(ports: multiprocessing.Queue) -> None:
    async def main() -> None:
        async def node(reader, writer, i: int) -> None:
            loop = asyncio.get_running_loop()
            while await reader.read(4096):
                if REPORTS_BY_NODE[i]:
                    loop.call_later(0.012 + 0.0005 * i, writer.write, b"x" * (REPORT_BYTES * REPORTS_BY_NODE[i]))

        servers = [await asyncio.start_server(lambda r, w, i=i: node(r, w, i), "127.0.0.1", 0) for i in range(6)]
        ports.put([s.sockets[0].getsockname()[1] for s in servers])
        await asyncio.sleep(3600)

    asyncio.run(main())


def connect(ports: list[int]) -> list[socket.socket]:
    socks = []
    for port in ports:
        s = socket.create_connection(("127.0.0.1", port))
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        socks.append(s)
    return socks


def _read(fd: int) -> None:
    try:
        os.read(fd, 65536)
    except BlockingIOError:
        pass


def on_loop(new_loop, socks: list[socket.socket], window_s: float) -> float:
    """CPU ms a superframe of the reader on an asyncio-API loop (asyncio's or uvloop's)."""
    loop = new_loop()
    fds = [s.fileno() for s in socks]
    rounds = [0]
    marks: dict[str, tuple[float, int]] = {}
    for fd in fds:
        loop.add_reader(fd, _read, fd)
    t0 = loop.time() + 0.05

    def tick(k: int) -> None:
        for fd in fds:
            os.write(fd, SYNC)
        rounds[0] += 1
        loop.call_at(t0 + (k + 1) * PERIOD_S, tick, k + 1)
        loop.call_at(t0 + k * PERIOD_S + 0.020, lambda: None)  # the epoch deadline's timer

    loop.call_at(t0, tick, 0)
    loop.call_later(1.0, lambda: marks.__setitem__("start", (time.thread_time(), rounds[0])))
    loop.call_later(1.0 + window_s, loop.stop)
    loop.run_forever()
    loop.close()
    (c0, n0), c1, n1 = marks["start"], time.thread_time(), rounds[0]
    return (c1 - c0) * 1e3 / (n1 - n0)


def on_epoll(socks: list[socket.socket], window_s: float) -> float:
    """The same on a bare `select.epoll` loop (the floor of any loop in Python)."""
    ep = select.epoll()
    fds = [s.fileno() for s in socks]
    for fd in fds:
        ep.register(fd, select.EPOLLIN)
    t_start = time.monotonic()
    t0, k, c0, n0 = t_start + 0.05, 0, None, 0
    while True:
        now = time.monotonic()
        due = t0 + k * PERIOD_S
        if now >= due:
            for fd in fds:
                os.write(fd, SYNC)
            k += 1
            if c0 is None and now - t_start > 1.0:
                c0, n0 = time.thread_time(), k
            if now - t_start > 1.0 + window_s:
                break
            continue
        for fd, _ in ep.poll(due - now):
            _read(fd)
    ep.close()
    return (time.thread_time() - c0) * 1e3 / (k - n0)


def _run_into(result: list[float], reader, socks: list[socket.socket]) -> None:
    result.append(reader(socks))


def main(argv: list[str] | None = None) -> dict:
    import uvloop

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--window-s", type=float, default=15.0)
    args = ap.parse_args(argv)
    queue: multiprocessing.Queue = multiprocessing.Queue()
    nodes = multiprocessing.Process(target=fake_nodes, args=(queue,), daemon=True)
    nodes.start()
    ports = queue.get(timeout=30)
    readers = {"asyncio": lambda socks: on_loop(asyncio.new_event_loop, socks, args.window_s),
               "uvloop": lambda socks: on_loop(uvloop.new_event_loop, socks, args.window_s),
               "epoll": lambda socks: on_epoll(socks, args.window_s)}
    out: dict[str, list[float]] = {name: [] for name in readers}
    try:
        for _ in range(2):
            for name, reader in readers.items():
                socks = connect(ports)
                result: list[float] = []
                t = threading.Thread(target=_run_into, args=(result, reader, socks))
                t.start()
                t.join()
                out[name].append(round(result[0], 3))
                for s in socks:
                    s.close()
    finally:
        nodes.terminate()
    figures = {"cpu_ms_per_superframe": out, "window_s": args.window_s, "loadavg": os.getloadavg()}
    print(json.dumps(figures))
    return figures


if __name__ == "__main__":
    main()
