"""Recorder: dataset format, link masks, replay to identical epochs, readable after a kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from pcc.dataset import read_meta, read_recording
from pcc.gateway.acquisition.recorder import EpochRecorder, replay_epochs
from pcc.gateway.acquisition.ring_buffer import RingBuffer
from pcc.gateway.acquisition.settings import MeshConfig

REPO = Path(__file__).resolve().parents[3]


def synthetic_epochs(n: int, seed: int = 0, hold_frames: int = 3):
    rng = np.random.default_rng(seed)
    ring = RingBuffer(14, hold_frames=hold_frames)
    out = []
    for seq in range(100, 100 + n):
        ring.open(seq, 1.7e9 + seq / 40, seq + 0.5)
        for link in range(14):
            if rng.random() < 0.1:
                continue
            cir = (rng.integers(-3000, 3000, 90) + 1j * rng.integers(-3000, 3000, 90)).astype(np.complex64)
            ring.add(seq, link, cir, {"fp_index": 748 * 64 + link, "rxpacc": 118}, 0.0)
        out += ring.poll(seq + 0.5)
    return out


def test_recording_holds_the_epochs_and_replays_to_them(tmp_path):
    cfg = MeshConfig()
    epochs = synthetic_epochs(130)
    path = tmp_path / "rec.h5"
    with EpochRecorder(path, cfg, chunk_frames=40) as rec:
        for e in epochs:
            rec.write(e)
    r = read_recording(path)
    assert len(r) == 130 and r.cir.shape == (130, 14, 90) and r.cir.dtype == np.complex64
    meta = read_meta(path)
    assert meta.links == cfg.links and meta.first_path_tap == cfg.first_path_tap and meta.rate_hz == 40.0
    assert meta.extra["hold_frames"] == 3 and [n.id for n in meta.nodes] == list(range(6))
    np.testing.assert_array_equal(r.extras["link_mask"], np.stack([e.link_mask for e in epochs]))
    np.testing.assert_array_equal(r.extras["seq"], [e.seq for e in epochs])
    np.testing.assert_array_equal(r.extras["diag_fp_index"][:, 3], [e.diag["fp_index"][3] for e in epochs])
    replayed = list(replay_epochs(path))
    assert len(replayed) == len(epochs)
    for a, b in zip(epochs, replayed, strict=True):
        assert a.seq == b.seq and a.t == b.t and a.degraded == b.degraded
        np.testing.assert_array_equal(a.cir, b.cir)
        np.testing.assert_array_equal(a.usable_mask, b.usable_mask)
        np.testing.assert_array_equal(a.diag["rxpacc"], b.diag["rxpacc"])


def test_killed_recorder_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.h5"
    script = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(REPO)!r})  # a child interpreter of its own, not pytest's
        from tests.gateway.acquisition.test_recorder import synthetic_epochs
        from pcc.gateway.acquisition.settings import MeshConfig
        from pcc.gateway.acquisition.recorder import EpochRecorder
        rec = EpochRecorder({str(path)!r}, MeshConfig(), chunk_frames=20)
        for i, e in enumerate(synthetic_epochs(1000)):
            rec.write(e)
            if i == 70:
                print("written", flush=True)
                time.sleep(0.5)  # let the writer thread flush the three full chunks
                print("flushed", flush=True)
                time.sleep(60)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert proc.stdout.readline().strip() == "written"
        assert proc.stdout.readline().strip() == "flushed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    r = read_recording(path)
    assert len(r) == 60  # three chunks of 20; the 11 frames after them were never flushed
    assert np.isfinite(r.t).all() and r.extras["link_mask"].shape == (60, 14)
