"""Codec throughput on one core, and `pcc emulate` delivering the full mesh for 10 s (make bench)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.codec import StreamDecoder, encode

ROOT = Path(__file__).resolve().parents[1]


def _reports(n: int) -> list[m.CirReport]:
    rng = np.random.default_rng(0)
    return [m.CirReport(k // 14, k % 4, 4 + k % 2, k * 1000, 47847, 7884, 7782, 5816, 1586, 118, 118, 44, 1116, 737,
                        0, rng.integers(-3000, 3000, size=(90, 2))) for k in range(n)]


@pytest.mark.slow
def test_codec_throughput_one_core():
    reps = _reports(5600)
    best_enc = best_dec = best_dec_damaged = 0.0
    stream = b"".join(encode(r) for r in reps)
    damaged = bytearray(stream)
    rng = np.random.default_rng(1)
    for i in rng.choice(len(damaged), size=len(reps) // 100, replace=False):  # ~1 % of frames hit
        damaged[i] ^= 0x10
    for _ in range(5):
        t = time.perf_counter()
        for r in reps:
            encode(r)
        best_enc = max(best_enc, len(reps) / (time.perf_counter() - t))
        for data, slot in ((stream, "ok"), (bytes(damaged), "damaged")):
            dec = StreamDecoder()
            t = time.perf_counter()
            n = 0
            for k in range(0, len(data), 4096):  # USB-CDC / socket reads come in chunks like these
                n += len(dec.feed(data[k : k + 4096]))
            rate = n / (time.perf_counter() - t)
            if slot == "ok":
                assert n == len(reps)
                best_dec = max(best_dec, rate)
            else:
                best_dec_damaged = max(best_dec_damaged, rate)
    print(f"\nprotocol codec, 90-tap CIR_REPORT (404 B), one core: encode {best_enc:,.0f} reports/s, "
          f"decode {best_dec:,.0f} reports/s, decode with 1 % damaged frames {best_dec_damaged:,.0f} reports/s "
          f"(mesh needs 560/s: decode {best_dec / 560:.0f}x)")
    assert best_dec >= 20_000 and best_enc >= 20_000


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_pcc_emulate_delivers_40_superframes_per_s_for_10_s(tmp_path):
    from tests.protocol.gateway_client import TestGateway

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "pcc.cli", "emulate", "--port-base", "0",
                             "--truth-out", str(tmp_path / "truth.csv")], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        urls = []
        while len(urls) < 6:
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
            if line.startswith("node "):
                urls.append(line.split(": ", 1)[1].strip())
        gw = TestGateway(urls)
        try:
            gw.setup_all()
            n_sf = 400
            t0 = time.monotonic()
            gw.run_superframes(n_sf)
            gw.pump(0.3)
            elapsed = time.monotonic() - t0
        finally:
            gw.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)
    reports = [(t, x) for i in range(6) for t, x in gw.timed(i, m.CirReport)]
    per_sf: dict[int, list[float]] = {}
    for t, x in reports:
        per_sf.setdefault(x.superframe_seq, []).append(t)
    complete = [k for k in range(n_sf) if len(per_sf.get(k, [])) >= 13]
    # superframe period as the client sees it: arrival of each superframe's first report
    first = np.array([min(per_sf[k]) for k in range(n_sf) if k in per_sf])
    periods_ms = np.diff(first) * 1e3
    sync_ms = np.diff([gw.sync_mono[k] for k in range(n_sf)]) * 1e3
    latency_ms = np.array([max(per_sf[k]) - gw.sync_mono[k] for k in per_sf]) * 1e3
    print(f"\npcc emulate over TCP: {n_sf} superframes in {elapsed:.2f} s, {len(reports)} reports "
          f"({len(reports) / (14 * n_sf):.1%} of 14 x {n_sf}; the simulator loses ~0.5 %), "
          f"{len(complete)} superframes with >= 13 links; "
          f"report period {periods_ms.mean():.2f} ms mean, jitter (std) {periods_ms.std():.2f} ms, "
          f"p1-p99 {np.percentile(periods_ms, 1):.2f}-{np.percentile(periods_ms, 99):.2f} ms; "
          f"SYNC period jitter (std) {sync_ms.std():.2f} ms; SYNC-to-last-report latency p50 "
          f"{np.percentile(latency_ms, 50):.1f} ms, p99 {np.percentile(latency_ms, 99):.1f} ms")
    assert len(reports) >= 0.97 * 14 * n_sf
    assert len(complete) >= 0.95 * n_sf
    assert abs(periods_ms.mean() - 25.0) < 1.0
