"""Emulated DW1000 nodes that speak PROTOCOL.md, reachable over TCP, a pty, or in-process.

    mesh = EmulatedMesh("office", "P1", seed=0, faults=["drop_rate=0.05"])
    urls = mesh.start_tcp("127.0.0.1", port_base=0)   # ['socket://127.0.0.1:40123', ...]
    ...                                               # the gateway opens them with pyserial
    mesh.stop()

All nodes share one `World` (world.py), so each superframe is simulated once. The I/O runs on
one asyncio loop in a background thread; the caller's thread (and event loop) is never blocked.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import os
import threading
import time
import tty
from pathlib import Path
from typing import Any

from pcc.constants import SUPERFRAME_RATE_HZ
from pcc.errors import UserError
from pcc.firmware_protocol.emulator.faults import Faults, parse_fault_specs
from pcc.firmware_protocol.emulator.node import EmulatedNode, default_schedule
from pcc.firmware_protocol.emulator.world import ReportSource, World
from pcc.firmware_protocol.wire import messages as m

__all__ = ["EmulatedMesh", "EmulatedNode", "Faults", "default_schedule", "load_source"]


def load_source(scenario: str = "office", person: str = "P1", seed: int = 0, *, session: int = 0, others: int = 0,
                absent_fraction: float = 0.0, others_absent_fraction: float = 0.0) -> ReportSource:
    """The simulator of docs/ARCHITECTURE.md (person "none": an empty room); UserError for an
    unknown scenario or person or a bad session, number of others or absent fraction."""
    from pcc.simulator import MeshSimulator, load_scenario
    from pcc.simulator.cli import scene_person

    return MeshSimulator(load_scenario(scenario), scene_person(person), seed=seed, session=session, others=others,
                         absent_fraction=absent_fraction, others_absent_fraction=others_absent_fraction)


def _role(node: Any) -> m.Role:
    role = getattr(node, "role", "transceiver")
    return m.Role.RECEIVER if str(role) == "receiver" else m.Role.TRANSCEIVER


class EmulatedMesh:
    """Six (or however many the scenario has) emulated nodes around one simulated world."""

    def __init__(self, scenario: str = "office", person: str = "P1", seed: int = 0,
                 faults: Faults | list[str] | tuple[str, ...] | None = None, *,
                 truth_out: str | Path | None = None, rate_hz: float = SUPERFRAME_RATE_HZ,
                 source: ReportSource | None = None, session: int = 0, others: int = 0,
                 absent_fraction: float = 0.0, others_absent_fraction: float = 0.0, world: Any = None) -> None:
        """`world`: a ready world instead of one built around the simulator (a RecordingWorld,
        `recording.py`, plays an export; its `source` gives the nodes and links)."""
        if world is not None:
            source = world.source
        self.source = source if source is not None else load_source(
            scenario, person, seed, session=session, others=others, absent_fraction=absent_fraction,
            others_absent_fraction=others_absent_fraction)
        n = len(self.source.nodes)
        if faults is None:
            per_node = [Faults() for _ in range(n)]
        elif isinstance(faults, Faults):
            per_node = [faults.copy() for _ in range(n)]
        else:
            per_node = parse_fault_specs(list(faults), n)
        self.world = world if world is not None else World(self.source, rate_hz=rate_hz, seed=seed, truth_out=truth_out)
        self.nodes = [EmulatedNode(int(getattr(nd, "id", i)), _role(nd), self.world, per_node[i], seed=seed)
                      for i, nd in enumerate(self.source.nodes)]
        self.links = list(self.source.links)
        self.first_path_tap = int(self.source.first_path_tap)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._closers: list = []
        self._tasks: set[asyncio.Task] = set()
        self._stopped = False
        self._tasks_started = False
        self.urls: list[str] = []
        self.pty_paths: list[str] = []

    # -- the I/O thread ----------------------------------------------------------------------
    def _ensure_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            self._loop = asyncio.new_event_loop()
            self._thread = threading.Thread(target=self._loop.run_forever, name="pcc-emulator-io", daemon=True)
            self._thread.start()
        return self._loop

    def _run(self, coro, timeout: float = 10.0):
        loop = self._ensure_loop()
        if not self._tasks_started:
            self._tasks_started = True
            asyncio.run_coroutine_threadsafe(self._flusher(), loop)
        return asyncio.run_coroutine_threadsafe(coro, loop).result(timeout)

    async def _flusher(self) -> None:
        """The truth file is flushed at least every 0.5 s, also while no superframes come."""
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        while not self._stopped:
            await asyncio.sleep(0.5)
            await asyncio.to_thread(self.world.flush)

    def set_fault(self, name: str, value: float, node: int | None = None) -> None:
        """Change a fault while running (all nodes, or one)."""
        targets = self.nodes if node is None else [self.nodes[node]]
        for nd in targets:
            nd.faults.set(name, value)

    def default_schedule(self, node_id: int, seq: int = 0) -> m.Schedule:
        return default_schedule(node_id, self.links, seq)

    # -- TCP ---------------------------------------------------------------------------------
    def start_tcp(self, host: str = "127.0.0.1", port_base: int = 0) -> list[str]:
        """Listen for node i on `port_base + i` (ephemeral ports when port_base is 0); returns
        the pyserial URLs `socket://host:port` in node order."""
        self.urls = self._run(self._start_tcp(host, port_base))
        return self.urls

    async def _start_tcp(self, host: str, port_base: int) -> list[str]:
        urls = []
        for i, node in enumerate(self.nodes):
            port = port_base + i if port_base else 0
            try:
                server = await self._listen(node, host, port)
            except OSError as exc:
                for s in self._closers:
                    s.close()
                raise UserError(f"cannot listen for node {i} on {host}:{port}: {exc.strerror or exc}; "
                                "choose another --port-base or --host") from None
            bound = server.sockets[0].getsockname()[1]
            urls.append(f"socket://{host}:{bound}")
        return urls

    async def _listen(self, node: EmulatedNode, host: str, port: int) -> asyncio.base_events.Server:
        holder: dict[str, Any] = {}

        async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            if node.connected or time.monotonic() < node.down_until:
                writer.close()  # one gateway at a time; a node that is "unplugged" is not there
                return
            try:
                dropped = await self._pump_stream(node, reader, writer)
            finally:
                with contextlib.suppress(Exception):
                    writer.close()
            if dropped and not self._stopped:  # disconnect fault: go away, come back later
                server = holder["server"]
                server.close()
                await asyncio.sleep(node.faults.disconnect_down_s)
                if not self._stopped:
                    holder["server"] = await asyncio.start_server(on_client, host, bound_port, reuse_address=True)
                    self._closers.append(holder["server"])

        server = await asyncio.start_server(on_client, host, port, reuse_address=True)
        bound_port = server.sockets[0].getsockname()[1]
        holder["server"] = server
        self._closers.append(server)
        return server

    async def _pump_stream(self, node: EmulatedNode, reader: asyncio.StreamReader,
                           writer: asyncio.StreamWriter) -> bool:
        """Serve one connection; True when the disconnect fault ended it."""
        wake = asyncio.Event()
        state = {"eof": False}
        node.connect(time.monotonic())

        async def rx() -> None:
            try:
                while True:
                    data = await reader.read(65536)
                    if not data:
                        break
                    node.feed(data, time.monotonic())
                    wake.set()
            except (ConnectionError, OSError):
                pass
            state["eof"] = True
            wake.set()

        task = asyncio.ensure_future(rx())
        self._tasks.add(task)
        try:
            while not state["eof"] and not self._stopped:
                now = time.monotonic()
                if node.should_disconnect(now):
                    node.counters.disconnects += 1
                    node.down_until = now + node.faults.disconnect_down_s
                    return True
                data = node.poll(now)
                if data:
                    writer.write(data)
                    await writer.drain()
                wake.clear()
                timeout = min(max(node.next_due() - time.monotonic(), 0.0), 0.05)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(wake.wait(), timeout)
            return False
        except (ConnectionError, OSError):
            return False
        finally:
            task.cancel()
            self._tasks.discard(task)
            node.disconnect(time.monotonic())

    # -- pty ---------------------------------------------------------------------------------
    def start_pty(self) -> list[str]:
        """One pseudo-terminal per node; returns the slave paths (open them with pyserial).

        The disconnect fault on a pty resets the node (it sends INFO seq 0xFFFF again) and
        loses what was in flight, since a pty path cannot vanish and come back."""
        self.pty_paths = self._run(self._start_pty())
        return self.pty_paths

    async def _start_pty(self) -> list[str]:
        paths = []
        for node in self.nodes:
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            paths.append(os.ttyname(slave))
            task = asyncio.ensure_future(self._pump_pty(node, master, slave))
            self._tasks.add(task)
        return paths

    async def _pump_pty(self, node: EmulatedNode, master: int, slave: int) -> None:
        loop = asyncio.get_running_loop()
        wake = asyncio.Event()

        def readable() -> None:
            try:
                data = os.read(master, 65536)
            except OSError:
                return
            if data:
                node.feed(data, time.monotonic())
                wake.set()

        loop.add_reader(master, readable)
        node.connect(time.monotonic())
        pending = b""
        try:
            while not self._stopped:
                now = time.monotonic()
                if node.should_disconnect(now):
                    node.counters.disconnects += 1
                    node.disconnect(now)
                    pending = b""
                    await asyncio.sleep(node.faults.disconnect_down_s)
                    node.connect(time.monotonic())
                    continue
                pending += node.poll(now)
                if pending:
                    try:
                        n = os.write(master, pending)
                        pending = pending[n:]
                    except BlockingIOError:
                        pass  # nobody reads: the line is full
                    except OSError as exc:
                        if exc.errno != errno.EIO:
                            raise
                        pending = b""
                    if len(pending) > 65536:  # the node's buffer overflows, as on a real UART
                        node.counters.overrun_count += 1
                        pending = b""
                wake.clear()
                timeout = 0.005 if pending else min(max(node.next_due() - time.monotonic(), 0.0), 0.05)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(wake.wait(), timeout)
        finally:
            loop.remove_reader(master)
            os.close(master)
            os.close(slave)

    # -- shutdown ----------------------------------------------------------------------------
    def stop(self) -> None:
        """Close every port and the world (flushes the truth file). Safe to call twice."""
        if self._stopped:
            return
        self._stopped = True
        if self._loop is not None:
            async def shutdown() -> None:
                for s in self._closers:
                    s.close()
                for t in list(self._tasks):
                    t.cancel()
                await asyncio.sleep(0.1)

            with contextlib.suppress(Exception):
                self._run(shutdown(), timeout=5)
            self._loop.call_soon_threadsafe(self._loop.stop)
            if self._thread is not None:
                self._thread.join(timeout=5)
            with contextlib.suppress(Exception):
                self._loop.close()
        self.world.close()

    def __enter__(self) -> EmulatedMesh:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
