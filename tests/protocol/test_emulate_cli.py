"""`pcc emulate` as a user runs it: a real process, real TCP ports, SIGTERM / SIGINT, the truth CSV."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pcc.firmware_protocol.wire import messages as m

from .gateway_client import TestGateway

pytestmark = [pytest.mark.timeout(90), pytest.mark.realtime]  # realtime: `make test` runs it alone
ROOT = Path(__file__).resolve().parents[2]


def _start(*args: str) -> tuple[subprocess.Popen, list[str]]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "pcc.cli", "emulate", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    urls = []
    while len(urls) < 6:
        line = proc.stdout.readline()
        if not line:
            raise AssertionError(f"pcc emulate ended early: {proc.stderr.read()}")
        if line.startswith("node "):
            urls.append(line.split(": ", 1)[1].strip())
    return proc, urls


def test_emulate_serves_six_nodes_and_writes_truth_until_stopped(tmp_path, sig=signal.SIGTERM):
    truth = tmp_path / "truth.csv"
    proc, urls = _start("--port-base", "0", "--seed", "2", "--truth-out", str(truth))
    try:
        assert [u.split(":")[0] for u in urls] == ["socket"] * 6
        gw = TestGateway(urls)
        try:
            gw.setup_all()
            gw.run_superframes(20)
            gw.pump(0.2)
            n_reports = sum(len(gw.messages(i, m.CirReport)) for i in range(6))
            time.sleep(1.1)  # flushed at least once a second, while still running
            rows = list(csv.reader(truth.open()))
        finally:
            gw.close()
        assert rows[0] == ["t", "x", "y", "people"]
        assert len(rows) == 21
        dt = []
        for seq, row in enumerate(rows[1:]):
            t, x, y = map(float, row[:3])
            assert row[3] == "1"
            dt.append(abs(t - gw.sync_times[seq]))  # the gateway's clock at SYNC
            assert 0 < x < 20 and 0 < y < 20
        assert sorted(dt)[len(dt) // 2] < 0.005 and max(dt) < 0.1  # a few ms; the tail is a loaded machine
        assert n_reports >= 14 * 20 * 0.9
    finally:
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "stopped after" in err


def test_emulate_exits_cleanly_on_ctrl_c(tmp_path):
    proc, urls = _start("--port-base", "0", "--truth-out", str(tmp_path / "t.csv"))
    proc.send_signal(signal.SIGINT)
    # the shutdown is bounded by its own timeouts (ports, loop thread, simulator thread: 5 s each);
    # a host with heavy CPU steal took more than 20 s once, so the bound here is theirs plus margin
    out, err = proc.communicate(timeout=45)
    assert proc.returncode == 0 and "Traceback" not in err
    assert (tmp_path / "t.csv").read_text().splitlines() == ["t,x,y,people"]


def test_emulate_rejects_bad_settings_in_one_line():
    for args, words in ((["--fault", "drop_rate=2"], "probability"), (["--fault", "nope"], "name=value"),
                        (["--fault", "jitter_ms=-1"], ">= 0")):
        r = subprocess.run([sys.executable, "-m", "pcc.cli", "emulate", "--port-base", "0", *args], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr
