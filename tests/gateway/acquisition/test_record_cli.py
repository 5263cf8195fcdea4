"""`pcc record`: a real recording from `pcc emulate`, stopped by Ctrl-C, and clear refusals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pcc.cli import main
from pcc.dataset import read_meta, read_recording
from tests.support.emulate_proc import REPO, emulate

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone


@pytest.mark.timeout(90)
def test_record_until_ctrl_c(tmp_path):
    out = tmp_path / "rec.h5"
    with emulate(person="P0") as urls:
        cmd = [sys.executable, "-m", "pcc.cli", "record", "--out", str(out), "--seconds", "60",
               "--node-urls", ",".join(urls), "--chunk-frames", "20"]  # fmt: skip
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))  # fmt: skip
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30 and proc.poll() is None:  # until three chunks are on disk
            time.sleep(0.2)
            try:
                if len(read_recording(out)) >= 60:
                    break
            except Exception:  # noqa: BLE001 - not created yet, or being created
                continue
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    rec = read_recording(out)
    assert summary["frames"] == len(rec) >= 60
    assert rec.cir.shape[1:] == (14, 90) and rec.extras["link_mask"].shape == (len(rec), 14)
    dseq = np.diff(rec.extras["seq"])
    # in order; a host stall may skip a few superframes (a fresh CI machine skipped 2 of 67 once)
    assert np.all(dseq >= 1) and int(np.sum(dseq - 1)) <= 12, dseq
    assert np.allclose(np.diff(rec.t), 0.025 * dseq, atol=1e-6)  # superframe times, not arrival times
    meta = read_meta(out)
    assert meta.first_path_tap == 5 and meta.extra["source"] == "pcc record"
    # aligned like the dataset: the first path sits at first_path_tap in the mean magnitude profile
    profile = np.abs(rec.cir[rec.extras["link_mask"]]).mean(axis=0)
    assert abs(int(np.argmax(np.diff(profile))) + 1 - meta.first_path_tap) <= 2


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seconds", "0"], "--seconds must be positive"),
        (["--seconds", "1", "--node-urls", "socket://127.0.0.1:1"], "node_urls gives 1 URLs for 6 nodes"),
        (["--seconds", "1", "--config", "/nonexistent/mesh.toml"], "does not exist"),
    ],
)
def test_record_refuses_bad_arguments(tmp_path, capsys, args, message):
    rc = main(["record", "--out", str(tmp_path / "x.h5"), *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.h5").exists()


def test_record_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "exists.h5"
    out.write_bytes(b"precious")
    assert main(["record", "--out", str(out), "--seconds", "1"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_bytes() == b"precious"


def test_record_with_no_node_reachable(tmp_path, capsys, monkeypatch):
    urls = ",".join(f"socket://127.0.0.1:{p}" for p in range(1, 7))
    monkeypatch.setenv("PCC_TIMING__START_TIMEOUT_S", "0.5")
    out = tmp_path / "none.h5"
    rc = main(["record", "--out", str(out), "--seconds", "1", "--node-urls", urls, "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "no node came up" in err and "connection refused" in err
    assert not out.exists()
