"""An int8 model directory (`pcc quantize`) through the real app: served, hot-swapped both ways."""

from __future__ import annotations

import dataclasses
import json
from itertools import islice

import httpx
import numpy as np

from pcc.gateway.acquisition.recorder import replay_epochs
from pcc.gateway.service.gateway import find_default_model
from tests.support.gateway import wait_until
from tests.support.quantized import quantized, simulated_recording
from tests.support.require import require_mark

SHIPPED = find_default_model()
pytestmark = require_mark("shipped model", SHIPPED is not None, "make model writes models/pretrained/")


def test_hot_swap_fp32_to_int8_and_back(make_server, tmp_path):
    recording = simulated_recording(tmp_path / "p1.h5", person="P1", minutes=0.1, seed=5)
    int8 = quantized(SHIPPED, recording, tmp_path / "int8")
    epochs = list(islice(replay_epochs(recording), 0, 200, 40))
    server = make_server(SHIPPED)
    seqs = iter(range(1_000_000))

    def charts() -> np.ndarray:
        out = []
        for epoch in epochs:
            seq = next(seqs)
            server.feed(dataclasses.replace(epoch, seq=seq))
            assert wait_until(lambda s=seq: server.gateway.latest and server.gateway.latest.position.seq == s, 5.0)
            out.append(httpx.get(server.url + "/position").json()["chart"])
        return np.array(out)

    def swap(path) -> dict:
        r = httpx.post(server.url + "/model", json={"path": str(path)})
        assert r.status_code == 200, r.text
        return r.json()["active"]

    fp32 = charts()
    active = swap(int8)
    assert active["precision"] == "int8" and active["quantized_from"] == str(SHIPPED)
    assert httpx.get(server.url + "/calibration").json()["active"]["source"] == "model"  # the shipped transform
    int8_charts = charts()
    assert not np.array_equal(int8_charts, fp32)  # another graph serves
    assert np.abs(int8_charts - fp32).max() < 0.15  # ... and it draws the same chart
    assert swap(SHIPPED)["precision"] == "fp32"
    np.testing.assert_allclose(charts(), fp32, atol=1e-4)
    assert server.gateway.worker.stats.errors == 0 and server.gateway.models.swaps == 2


def test_serve_and_replay_accept_an_int8_directory(tmp_path):
    from tests.gateway.test_cli import pcc
    from tests.support.procs import Proc, _read_until, wait_for_position

    recording = simulated_recording(tmp_path / "p0.h5", minutes=0.05)
    int8 = quantized(SHIPPED, recording, tmp_path / "int8")
    r = pcc("replay", str(recording), "--model", str(int8), "--speed", "max", "--quiet")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["frames"] == out["fed"] > 0 and out["errors"] == 0 and out["calibrated"] is True

    serve = Proc(["serve", "--simulate", "--model", str(int8), "--port", "0", "--data-dir", str(tmp_path)])
    try:
        base = _read_until(serve.proc, serve.stderr_lines, r"listening on (http://\S+)", 120)[0].group(1)
        assert wait_for_position(base, 60)["calibrated"] is True
        assert httpx.get(base + "/model").json()["active"]["precision"] == "int8"
    finally:
        serve.stop()
