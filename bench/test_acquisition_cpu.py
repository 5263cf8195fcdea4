"""Benchmark: what acquisition alone costs at 40 Hz (six TCP links from `pcc emulate`, 14 links).

    make bench   (or: .venv/bin/python -m pytest -q -m slow -s bench/test_acquisition_cpu.py)

The emulator runs in its own process, so this process's CPU time (the acquisition's thread with its
event loop, links, decoding, ring buffer; the caller's idle loop) is the gateway's acquisition. PCC_BENCH_CPU_S sets the
length (default 60 s).
"""

from __future__ import annotations

import asyncio
import os
import resource
import time

import pytest

from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config
from tests.support.emulate_proc import emulate

DURATION_S = float(os.environ.get("PCC_BENCH_CPU_S", "60"))


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


@pytest.mark.slow
@pytest.mark.timeout(DURATION_S + 120)
def test_acquisition_cpu_at_40_hz():
    count = [0]

    def on_epoch(e):
        count[0] += 1

    async def run(urls):
        acq = Acquisition(load_mesh_config(node_urls=",".join(urls)), on_epoch=on_epoch)
        await acq.start()
        await asyncio.sleep(2.0)  # settle
        n0, cpu0, t0 = count[0], _cpu_s(), time.monotonic()
        await asyncio.sleep(DURATION_S)
        n1, cpu1, t1 = count[0], _cpu_s(), time.monotonic()
        h = acq.health()
        await acq.stop()
        return (n1 - n0) / (t1 - t0), (cpu1 - cpu0) / (t1 - t0), h

    with emulate() as urls:
        rate_hz, cpu_frac, h = asyncio.run(run(urls))
    reports_s = sum(n.reports_per_s for n in h.nodes)
    print(
        f"\nacquisition CPU: {100 * cpu_frac:.1f} % of one core at {rate_hz:.2f} epochs/s "
        f"({reports_s:.0f} reports/s, {1e6 * cpu_frac / rate_hz:.0f} us of CPU per superframe) over {DURATION_S:.0f} s; "
        f"skipped superframes {h.superframe.skipped_superframes}, SYNC lateness p99 {h.superframe.sync_lateness_ms_p99:.2f} ms; "
        f"the acquisition thread's own clock since start: {1e3 * h.superframe.acquisition_cpu_s / max(1, h.superframe.epochs):.3f} ms "
        "a superframe"
    )
    assert rate_hz == pytest.approx(40.0, abs=0.5)
    # 7.7 % on the first development host; 19.5-23 % on this wave's last one (AMD EPYC VM), where
    # the commit that first measured 7.7 % (db98d8e) gives 25.5 % too: the host, not the code. The
    # guard: acquisition leaves most of a core to inference and the service.
    assert cpu_frac < 0.35
