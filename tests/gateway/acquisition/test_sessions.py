"""Node sessions over real TCP sockets: handshake, retransmission, refusals, loss detection, and a
short acquisition against six protocol peers."""

from __future__ import annotations

import asyncio
import time

import pytest

from pcc.firmware_protocol.wire.messages import Config, Role, Schedule
from pcc.gateway.acquisition.node_session import NodeSession, NodeState
from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import DEFAULT_LINKS, MeshConfig, load_mesh_config
from pcc.gateway.acquisition.tdma import compute_slot_table
from tests.support.peer_node import PeerNode

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone


@pytest.fixture
def peers():
    made = []

    def make(*args, **kwargs):
        p = PeerNode(*args, **kwargs)
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


def one_node_config(url: str, node_id: int = 0, role: str = "transceiver") -> MeshConfig:
    nodes = [{"id": node_id, "role": role, "url": url}, {"id": 9, "role": "receiver", "url": "socket://127.0.0.1:2"}]
    return load_mesh_config(nodes=nodes, links=[f"{node_id}-9"] if role == "transceiver" else ["9-0"])


async def run_session(cfg: MeshConfig, until, timeout_s: float = 3.0) -> NodeSession:
    s = NodeSession(cfg.nodes[0], cfg, compute_slot_table(cfg), on_report=lambda *a: None)
    task = asyncio.create_task(s.run())
    t0 = time.monotonic()
    try:
        while not until(s) and time.monotonic() - t0 < timeout_s:
            await asyncio.sleep(0.01)
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    return s


def test_handshake_configures_and_starts(peers):
    peer = peers(0)
    cfg = one_node_config(peer.url)
    s = asyncio.run(run_session(cfg, lambda s: s.state is NodeState.RUNNING))
    assert s.state is NodeState.RUNNING and s.info.fw_minor == 2
    cfgs = [m for m in peer.received if isinstance(m, Config)]
    scheds = [m for m in peer.received if isinstance(m, Schedule)]
    assert cfgs[0].channel == 3 and cfgs[0].cir_taps == 90 and cfgs[0].taps_before_fp == cfg.first_path_tap
    assert scheds[0].superframe_period_us == 25_000
    assert [sl.offset_us for sl in scheds[0].slots] == [1000]
    assert not scheds[0].slots[0].report  # a node never reports its own slot


def test_report_flags_follow_the_links(peers):
    peer = peers(4, role=Role.RECEIVER)
    nodes = [{"id": i, "role": "transceiver" if i < 4 else "receiver", "url": peer.url if i == 4 else f"socket://127.0.0.1:{i + 1}"} for i in range(6)]
    cfg = load_mesh_config(nodes=nodes)
    s = NodeSession(cfg.nodes[4], cfg, compute_slot_table(cfg), on_report=lambda *a: None)

    async def go():
        task = asyncio.create_task(s.run())
        while s.state is not NodeState.RUNNING:
            await asyncio.sleep(0.01)
        task.cancel()

    asyncio.run(asyncio.wait_for(go(), 3))
    sched = [m for m in peer.received if isinstance(m, Schedule)][0]
    assert [(sl.tx_node, sl.report) for sl in sched.slots] == [(0, True), (1, True), (2, True), (3, True)]
    assert [sl.offset_us for sl in sched.slots] == [1000, 3000, 5000, 7000] and sched.report_offset_us == 9000


def test_unanswered_commands_are_retransmitted(peers):
    peer = peers(0, swallow_first=2)
    s = asyncio.run(run_session(one_node_config(peer.url), lambda s: s.state is NodeState.RUNNING))
    assert s.state is NodeState.RUNNING
    assert s.counters.commands_retransmitted >= 2
    configs = [m for m in peer.received if isinstance(m, Config)]
    assert len(configs) == 3 and len({c.seq for c in configs}) == 1  # same seq on every try


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"node_id": 3}, "answers as node 3"),
        ({"node_id": 0, "protocol_major": 2}, "speaks protocol 2.0, gateway 1.1"),
        ({"node_id": 0, "role": Role.RECEIVER}, "is a receiver, configured as a transceiver"),
    ],
)
def test_wrong_node_is_refused_with_a_clear_reason(peers, kwargs, message):
    peer = peers(kwargs.pop("node_id"), **kwargs)
    s = asyncio.run(run_session(one_node_config(peer.url), lambda s: s.last_error is not None))
    assert s.state is NodeState.LOST and message in s.last_error
    assert not any(isinstance(m, Config) for m in peer.received)


def test_connection_refused_is_retried_with_backoff():
    cfg = one_node_config("socket://127.0.0.1:1")
    s = asyncio.run(run_session(cfg, lambda s: s.counters.connect_failures >= 3, timeout_s=2.0))
    assert s.state is NodeState.LOST and "connection refused" in s.last_error
    assert s.counters.reconnects >= 2


def test_silent_node_is_lost_within_a_second(peers):
    peer = peers(0)
    cfg = one_node_config(peer.url)
    marks = {}

    def until(s):
        if s.state is NodeState.RUNNING and "mute" not in marks:
            peer.mute = True
            marks["mute"] = time.monotonic()
        if s.state is NodeState.LOST and "lost" not in marks:
            marks["lost"] = time.monotonic()
        return "lost" in marks

    s = asyncio.run(run_session(cfg, until, timeout_s=4.0))
    assert "lost" in marks, s.last_error
    assert marks["lost"] - marks["mute"] < 1.0
    assert "silent" in s.last_error


def test_acquisition_against_six_peers(peers):
    receivers = {r: [int(link.split("-")[0]) for link in DEFAULT_LINKS if int(link.split("-")[1]) == r] for r in range(6)}
    ps = [peers(i, role=Role.TRANSCEIVER if i < 4 else Role.RECEIVER, reports_per_sync=receivers[i]) for i in range(6)]
    cfg = load_mesh_config(node_urls=",".join(p.url for p in ps))
    epochs = []

    async def go():
        acq = Acquisition(cfg, on_epoch=epochs.append)
        await acq.start()
        await asyncio.sleep(2.0)
        h = acq.health()
        dumps = acq.serial_dump()
        await acq.stop()
        # superframes run in the acquisition's thread: from its start to its stop, which the
        # caller's loop sees a scheduling delay after each (long on a loaded host)
        return h, dumps, acq.health().superframe.skipped_superframes, time.monotonic() - acq.clock.origin_monotonic

    h, dumps, skipped, ran_s = asyncio.run(go())
    assert sorted(dumps) == list(range(6)) and dumps[4].startswith("node 4 (")
    assert "rx  CIR_REPORT superframe_seq=" in dumps[4] and "tx  SYNC superframe_seq=" in dumps[4]
    assert 70 <= len(epochs) + skipped <= 40 * ran_s + 1, (len(epochs), skipped, ran_s)
    assert sum(e.complete for e in epochs) >= len(epochs) - 2
    # in order, none twice; a gap only where the loop woke a whole period late and skipped a SYNC
    # (counted; a fresh CI machine stalled 0.2 s once, skipping 8)
    gaps = [b.seq - a.seq - 1 for a, b in zip(epochs[:-1], epochs[1:], strict=True)]
    assert min(gaps) >= 0 and sum(gaps) == skipped <= 12, (gaps, skipped)
    sent = 1 - skipped / (len(epochs) + skipped)  # the share of superframes whose SYNC went out
    assert h.superframe.rate_hz == pytest.approx(40 * sent, abs=1.5)
    assert all(n.state == "running" for n in h.nodes)
    assert h.link("0-4").reports >= 70 * sent and h.node(4).reports_per_s == pytest.approx(160 * sent, rel=0.1)


def test_a_node_that_cannot_reconnect_for_want_of_descriptors_logs_a_line_not_a_flood(peers, caplog):
    """Issue 27: 1,100 idle connections took every descriptor and a node's reconnects met EMFILE.
    Each failed try is one LinkError, not a traceback; the same failure is logged once in
    LOST_LOG_EVERY_S; once descriptors are free again the node comes back by itself."""
    import logging
    import os
    import resource

    peer = peers(0)
    cfg = one_node_config(peer.url)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    marks: dict[str, float] = {}
    filler: list[int] = []

    def exhaust() -> None:  # and again at every poll: a descriptor the lost link frees is taken at once, as a flood's would be
        if not filler:
            resource.setrlimit(resource.RLIMIT_NOFILE, (len(os.listdir("/proc/self/fd")) + 8, hard))
        try:
            while True:
                filler.append(os.open(os.devnull, os.O_RDONLY))
        except OSError:
            pass

    def release() -> None:
        for fd in filler:
            os.close(fd)
        filler.clear()
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))

    def until(s) -> bool:
        now = time.monotonic()
        if s.state is NodeState.RUNNING and "mute" not in marks:
            exhaust()
            peer.mute = True  # silent: lost, then reconnects that need a new socket
            marks["mute"] = now
        elif "mute" in marks and "release" not in marks and now - marks["mute"] < 3.0:
            exhaust()
        elif "mute" in marks and "release" not in marks:
            release()
            peer.mute = False
            marks["release"] = now
        elif "release" in marks and s.state is NodeState.RUNNING:
            marks["back"] = now
            return True
        return False

    try:
        with caplog.at_level(logging.WARNING, logger="pcc.gateway.acquisition"):
            s = asyncio.run(run_session(cfg, until, timeout_s=10.0))
    finally:
        release()
    lost_lines = [r for r in caplog.records if "lost:" in r.getMessage()]
    emfile = [r for r in lost_lines if "Too many open files" in r.getMessage() or "Errno 24" in r.getMessage()]
    assert "back" in marks, (s.last_error, [r.getMessage() for r in lost_lines])
    assert marks["back"] - marks["release"] < 2.0
    assert s.counters.connect_failures >= 3 and emfile  # it tried, and said why
    assert len(lost_lines) <= 3, [r.getMessage() for r in lost_lines]  # silent, then EMFILE once (or twice)
    assert not any(r.exc_info for r in caplog.records)
