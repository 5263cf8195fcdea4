"""Issue 32: an empty-room capture that is not of an empty room is refused, and a wrong kept
background is noticed, through the real gateway.

Simulated session-2 recordings of the office (an empty half minute; a walker who never leaves),
replayed as epochs through the ring buffer (`replay_epochs`) into a live gateway (uvicorn on
loopback, `POST /occupancy/background`), and through `pcc replay`'s pipeline with a data directory
whose kept empty room was captured while the walker walked (what an API fuzzer once did).
"""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from pcc.gateway.acquisition.recorder import replay_epochs
from pcc.gateway.service.gateway import find_default_model
from pcc.gateway.service.pipeline.chart_background import ChartBackground
from pcc.runtime.presence import Background, PresenceSettings
from tests.support.procs import run_pcc
from tests.support.require import require

TOKEN = "empty-room"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RATE_HZ = 40


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("empty_room")
    out = {}
    for name, args in {"empty": ["--person", "none", "--minutes", "0.5", "--seed", "21"],
                       "walk": ["--person", "P1", "--minutes", "1", "--seed", "12"],
                       "earlier_walk": ["--person", "P1", "--minutes", "0.25", "--seed", "13"]}.items():
        out[name] = folder / f"{name}.h5"
        r = run_pcc("simulate", "--out", str(out[name]), *args, "--session", "2", "--no-pdr", "--quiet", timeout=300)
        assert r.returncode == 0, r.stderr
    return out


def _restamped(epochs, t0: float, seq0: int):
    """Epochs as if arriving now, one superframe after another (the gateway's clock)."""
    for i, e in enumerate(epochs):
        yield dataclasses.replace(e, seq=seq0 + i, t=t0 + i / RATE_HZ)


def _folder_state(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


class _Post(threading.Thread):
    """`POST /occupancy/background` with wait, answered once the capture's frames were fed."""

    def __init__(self, url: str, seconds: float) -> None:
        super().__init__(daemon=True)
        self.url, self.seconds, self.response = url, seconds, None

    def run(self) -> None:
        self.response = httpx.post(self.url + "/occupancy/background", json={"seconds": self.seconds, "wait": True},
                                   headers=AUTH, timeout=60)


def test_a_capture_with_a_walker_is_refused_and_one_of_the_empty_room_taken(make_server, model_dir, tmp_path, recordings):
    data = tmp_path / "data"
    server = make_server(model_dir, presence_detection=True, data_dir=data, api_token=TOKEN)
    gateway = server.gateway
    empty, walk = list(replay_epochs(recordings["empty"])), list(replay_epochs(recordings["walk"]))
    t0, seq = time.time(), 0

    def feed(epochs) -> None:
        nonlocal seq
        for e in _restamped(epochs, t0, seq):
            gateway.on_epoch_waiting(e)
        seq += len(epochs)

    feed(empty[:120])  # no empty room known: not known (`present` null), never occupied
    assert gateway.room.detector.present is None
    post = _Post(server.url, 5.0)
    post.start()
    assert _wait(lambda: gateway.room.capturing)
    second = httpx.post(server.url + "/occupancy/background", json={"seconds": 5}, headers=AUTH)
    assert second.status_code == 409 and "running already" in second.json()["detail"]
    feed(empty[120:400])
    post.join(30)
    assert post.response.status_code == 200, post.response.text
    assert post.response.json()["background"] == "known" and post.response.json()["capture"]["state"] == "done"
    kept = Background.load(data / "empty_room.npz")
    before = _folder_state(data)

    # someone walks through the room while a capture runs: refused, nothing changes
    post = _Post(server.url, 5.0)
    post.start()
    assert _wait(lambda: gateway.room.capturing)
    feed(walk[:240])
    post.join(30)
    assert post.response.status_code == 409, post.response.text
    detail = post.response.json()["detail"]
    assert "refused" in detail and "not an empty room" in detail and "moved" in detail, detail
    assert _folder_state(data) == before  # nothing written
    in_use = gateway.room.detector.background
    assert np.array_equal(in_use.var, kept.var) or np.abs(in_use.var - kept.var).max() < 0.05 * kept.var.max()
    health = httpx.get(server.url + "/health").json()["occupancy"]
    assert health["capture"]["state"] == "refused" and health["capture"]["variation"] > 1.6, health
    assert health["background"] == "known" and health["relearns"] == 0, health
    assert gateway.room.detector.present is True  # and the walker is seen with the old one

    # the room empty again: a capture is taken (202 at once without wait, as before)
    r = httpx.post(server.url + "/occupancy/background", json={"seconds": 3}, headers=AUTH)
    assert r.status_code == 202 and r.json()["background"] == "capturing"
    feed(empty[:160])
    assert gateway.room.capture.state == "done" and _folder_state(data) != before


def _wait(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _chart_background_of(path: Path, frames_of: Path, data: Path) -> None:
    """The chart's empty room captured from the same frames, as the gateway would have kept it."""
    import h5py

    with h5py.File(path, "r") as f:
        first_path_tap = int(f.attrs["first_path_tap"])
    chart = ChartBackground(n_links=14, n_taps=90, first_path_tap=first_path_tap, rate_hz=RATE_HZ,
                            path=data / "empty_room_complex.npz")
    chart.start_capture()
    for e in list(replay_epochs(frames_of))[:200]:
        chart.update(e, empty=False)
    chart.finish_capture()
    assert (data / "empty_room_complex.npz").is_file()


def test_a_gateway_started_with_a_background_captured_with_a_walker_recovers(tmp_path, recordings):
    """The fuzzer's capture: 5 s of a walker kept as the empty room (presence's and the chart's).
    Without the check the walker read as nobody much of the time; with it the background is given
    up within seconds, set aside, and the walker is present in every second after 30 s."""
    model = find_default_model()
    require("shipped-model", model is not None, "models/pretrained/ (`make model`)")
    from pcc.dataset import read_recording
    from pcc.gateway.replay_cli import replay_recording

    data = tmp_path / "data"
    data.mkdir()
    earlier = read_recording(recordings["earlier_walk"])
    Background.fit(earlier.cir[:200], PresenceSettings().window_frames,  # as the gateway captures one
                   fp_index=earlier.extras["fp_index"][:200]).save(data / "empty_room.npz")
    _chart_background_of(recordings["earlier_walk"], recordings["earlier_walk"], data)

    present: dict[int, bool | None] = {}
    summary = asyncio.run(replay_recording(recordings["walk"], model, None, data_dir=data, presence_out=present))
    assert summary["presence_relearns"] == 1, summary
    assert "captured with someone moving" in summary["presence_relearn_reason"], summary
    said = np.array([present[s] is True for s in sorted(present)])
    per_second = said[: len(said) // RATE_HZ * RATE_HZ].reshape(-1, RATE_HZ).mean(axis=1) >= 0.5
    assert per_second[30:].mean() >= 0.99, per_second.astype(int)
    assert per_second[8:].all(), per_second.astype(int)  # in fact from a few seconds on
    # neither kept background comes back at the next start; the chart subtracts the model's own again
    assert not (data / "empty_room.npz").exists() and (data / "empty_room.rejected.npz").is_file()
    assert not (data / "empty_room_complex.npz").exists() and (data / "empty_room_complex.rejected.npz").is_file()
    assert summary["chart_background"] == "model", summary
