"""What the network alone costs at the live frame rate, against back to back (issue 17, make bench).

    .venv/bin/python -m pytest -q -m slow -s bench/test_network_at_frame_rate.py
    PYTHONPATH=. .venv/bin/python bench/test_network_at_frame_rate.py RECORDING.h5 [MODEL_DIR]

The bare call in `bench/test_quantized.py` runs frames back to back: the network's weights and
onnxruntime's buffers stay in the caches. Live, a frame comes every 25 ms and the core does other
things in between (the gateway's own fan-out, the acquisition, other processes), so each call
finds its working set evicted. Issue 17's live target (p50 0.5 ms from last report to position)
includes that call, so its cost paced at 40 Hz is a floor that no amount of work on the glue
around it can go under. Three ways to call the same session on the same preprocessed frames, in
one run: back to back (`bare_fps` of `bench/test_quantized.py`); `FRAMES` calls one every 25 ms
with the core idle between; as many with `SWEEP_MB` of memory read and written between (a
stand-in for the rest of the machine's work).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

PERIOD_S = 0.025
FRAMES = 400  # 10 s at 40 Hz
SWEEP_MB = 16


def _percentiles(ms: list[float]) -> dict:
    return {"p50_ms": round(float(np.percentile(ms, 50)), 4), "p99_ms": round(float(np.percentile(ms, 99)), 4)}


def network_at_frame_rate(recording: Path, model: Path | None = None, frames: int = FRAMES) -> dict:
    from bench.test_quantized import bare_fps, served, warm_feeds
    from pcc.gateway.service.gateway import find_default_model

    model = model or find_default_model()
    loaded, x = served(model, recording)
    io = loaded.info.io
    feeds = warm_feeds(loaded.session, io, x)
    run = loaded.session.run
    sweep = np.ones(SWEEP_MB * 2**20 // 8)

    def paced(between=None) -> list[float]:
        ms, next_t = [], time.perf_counter()
        for i in range(frames):
            if between is not None:
                between()
            t0 = time.perf_counter()
            run([io.output_name], feeds[i % len(feeds)])
            ms.append((time.perf_counter() - t0) * 1e3)
            next_t += PERIOD_S
            time.sleep(max(0.0, next_t - time.perf_counter()))
        return ms

    def sweep_memory() -> None:
        np.multiply(sweep, 1.0, out=sweep)

    bare = bare_fps(model, recording, loaded_frames=(loaded, x))  # the bare call of bench/test_quantized.py
    return {
        "back_to_back": {"p50_ms": bare["bare_ms_p50"], "p99_ms": bare["bare_ms_p99"]},
        "every_25_ms_idle_between": _percentiles(paced()),
        f"every_25_ms_{SWEEP_MB}_mb_swept_between": _percentiles(paced(between=sweep_memory)),
    }


def _print(figures: dict) -> None:
    rows = [f"| {name.replace('_', ' ')} | {f['p50_ms']} | {f['p99_ms']} |" for name, f in figures.items()]
    print("\n| the network's call | p50 ms | p99 ms |\n| --- | --- | --- |\n" + "\n".join(rows))
    print(json.dumps(figures))


@pytest.mark.slow
def test_network_cost_at_the_live_frame_rate(tmp_path):
    from tests.support.quantized import simulated_recording

    figures = network_at_frame_rate(simulated_recording(tmp_path / "walk.h5"))
    _print(figures)
    assert all(f["p50_ms"] > 0 for f in figures.values())


if __name__ == "__main__":
    _print(network_at_frame_rate(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None))
