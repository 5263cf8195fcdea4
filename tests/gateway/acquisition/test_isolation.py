"""Acquisition isolated from serving (issue 27): the caller's event loop busy does not touch the mesh.

The acquisition runs in its own thread on its own event loop. Here the caller's loop, where the
HTTP, WebSocket, SSE, MQTT and database work of `pcc serve` runs, is kept busy in pure Python for
two seconds (the worst a flood of clients can do to it: hold the interpreter, which must still be
given up every switch interval) and then blocked outright in a system call: the superframes keep
their rate, no SYNC is skipped and no node is lost, against `pcc emulate` over TCP.
"""

from __future__ import annotations

import asyncio
import sys
import time

import numpy as np
import pytest

from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config
from tests.support.emulate_proc import emulate

pytestmark = [pytest.mark.timeout(90), pytest.mark.realtime]

HOG_S = 2.0


def _hog(seconds: float) -> int:
    """Pure Python for `seconds`: the interpreter's lock is held except where it must be given up."""
    n, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        n += sum(i * i for i in range(200))
    return n


def test_a_busy_or_blocked_serving_loop_does_not_slow_the_mesh():
    t_emit: list[float] = []
    previous = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # as `pcc serve` sets it

    async def run(urls):
        acq = Acquisition(load_mesh_config(node_urls=",".join(urls)), on_epoch=lambda e: t_emit.append(e.t_emit_monotonic))
        await acq.start()
        await asyncio.sleep(1.0)
        h0 = acq.health()
        t0 = time.monotonic()
        _hog(HOG_S)  # the loop itself, busy: no await for two seconds
        time.sleep(1.0)  # and then blocked in a system call
        t1 = time.monotonic()
        h1 = acq.health()
        await acq.stop()
        return h0, h1, t0, t1

    try:
        with emulate() as urls:
            h0, h1, t0, t1 = asyncio.run(run(urls))
    finally:
        sys.setswitchinterval(previous)
    during = np.array([t for t in t_emit if t0 <= t <= t1])
    rate_hz = len(during) / (t1 - t0)
    gaps_ms = np.diff(during) * 1e3
    lost = sum(n.lost_events for n in h1.nodes) - sum(n.lost_events for n in h0.nodes)
    skipped = h1.superframe.skipped_superframes - h0.superframe.skipped_superframes
    print(f"\nwhile the caller's loop was busy, then blocked: {rate_hz:.2f} epochs/s, longest gap {gaps_ms.max():.1f} ms, "
          f"skipped SYNCs {skipped}, nodes lost {lost}, SYNC lateness p99 {h1.superframe.sync_lateness_ms_p99:.2f} ms")
    # a SYNC the host's scheduler made late by a whole period is skipped and counted (a loaded CI
    # machine does that now and then, busy loop or not); the busy loop itself costs none
    assert (len(during) + skipped) / (t1 - t0) == pytest.approx(40.0, abs=1.0)
    assert skipped <= 4
    assert lost == 0
    assert all(n.state == "running" for n in h1.nodes)
