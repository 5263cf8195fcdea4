"""Benchmark: superframes on absolute deadlines do not drift (10 minutes against `pcc emulate`).

    make bench   (or: .venv/bin/python -m pytest -q -m slow -s bench/test_acquisition_drift.py)

Prints the superframe count against the wall clock, the fitted period, and the SYNC lateness.
PCC_BENCH_DRIFT_S shortens the run (default 600 s).
"""

from __future__ import annotations

import asyncio
import os
import time

import numpy as np
import pytest

from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config
from tests.support.emulate_proc import emulate

DURATION_S = float(os.environ.get("PCC_BENCH_DRIFT_S", "600"))


@pytest.mark.slow
@pytest.mark.timeout(DURATION_S + 120)
def test_no_drift_over_ten_minutes():
    seqs = np.zeros(int(DURATION_S * 45) + 1000, dtype=np.int64)
    t_unix = np.zeros_like(seqs, dtype=np.float64)
    t_emit = np.zeros_like(t_unix)
    count = [0]

    def on_epoch(e):
        i = count[0]
        if i < len(seqs):
            seqs[i], t_unix[i], t_emit[i] = e.seq, e.t, e.t_emit_monotonic
        count[0] += 1

    async def run(urls):
        acq = Acquisition(load_mesh_config(node_urls=",".join(urls)), on_epoch=on_epoch)
        await acq.start()
        wall0, mono0 = time.time(), time.monotonic()
        await asyncio.sleep(DURATION_S)
        wall1, mono1 = time.time(), time.monotonic()
        h = acq.health()
        await acq.stop()
        return wall0, wall1, mono0, mono1, h

    with emulate() as urls:
        wall0, wall1, mono0, mono1, h = asyncio.run(run(urls))
    n = min(count[0], len(seqs))
    s, te, tu = seqs[:n], t_emit[:n], t_unix[:n]
    sel = (te >= mono0) & (te <= mono1)
    s, te, tu = s[sel], te[sel], tu[sel]
    elapsed_s = mono1 - mono0
    expected = elapsed_s * 40.0
    got = len(s)
    span = int(s[-1] - s[0])
    slope_s, _ = np.polyfit(s - s[0], te - te[0], 1)
    # superframe time (from the clock) minus the wall clock at release, start vs end: drift
    lag = te - (tu - tu[0]) - te[0]
    drift_ms = (np.median(lag[-400:]) - np.median(lag[:400])) * 1e3
    print(
        f"\nsuperframe drift over {elapsed_s:.0f} s: {got} epochs released, {expected:.0f} expected at 40 Hz "
        f"({got - expected:+.0f}), seq span {span + 1}, skipped {h.superframe.skipped_superframes}; fitted period "
        f"{slope_s * 1e3:.6f} ms ({(slope_s / 0.025 - 1) * 1e6:+.1f} ppm); release time vs superframe time drift "
        f"{drift_ms:+.2f} ms start->end; wall clock advanced {wall1 - wall0:.3f} s vs monotonic {elapsed_s:.3f} s; "
        f"SYNC lateness p50 {h.superframe.sync_lateness_ms_p50:.2f} ms p99 {h.superframe.sync_lateness_ms_p99:.2f} ms"
    )
    # No drift: the sequence advances with the wall clock, one per period, to within a superframe.
    assert abs(span + 1 - expected) <= 2
    assert abs(drift_ms) < 5.0
    # A superframe is only skipped (never sent late, which would overlap the next one's slots) when
    # the host stalled the event loop for a whole period; every other one is released.
    assert got + h.superframe.skipped_superframes >= span + 1 - 2
    assert h.superframe.skipped_superframes <= 0.002 * expected
