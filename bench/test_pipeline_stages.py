"""Where a frame's time goes between the ring buffer and the bus (issue 17), in one run (make bench).

    .venv/bin/python -m pytest -q -m slow -s bench/test_pipeline_stages.py
    PYTHONPATH=. .venv/bin/python bench/test_pipeline_stages.py RECORDING.h5 [MODEL_DIR]

`pcc replay --speed max` of a simulated recording (or the one given) through the shipped model, with
a wall-clock timer around each stage of the hot path: the recording's frames through the ring
buffer, the shared preprocessing (`LoadedModel.epoch_tensor`), the network (`run_tensor`), the
presence detector (`RoomMonitor.update`) and, inside it, the detector's own step and the chart's
empty-room learning, the position estimator, the JSON text and the publishing. Beside them, in the
same run: the bare onnxruntime call on the same preprocessed frames, so the network's share can be
read against what it costs alone (cache effects make it dearer inside the pipeline). A timer costs
about half a microsecond a call, so the replay itself runs a little slower than without them.

`ceilings` answers the question the stage table leaves: what would a stage in a compiled kernel
buy at most? It replays the recording again with the stages served from a cache filled by an
earlier pass of the same replay (a dictionary lookup a frame, the cost of a kernel that takes no
time): first the preprocessing, then the presence detector too, then the network as well, which
leaves the glue alone (ring buffer, estimator, JSON, bus and the replay's own loop). Without
timers, against the bare call of the same run.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import functools
import json
import sys
import time
from pathlib import Path

import pytest

STAGES = (  # (module, class, method, label): the hot path's stages, in the order a frame meets them
    ("pcc.gateway.service.pipeline.inference", "LoadedModel", "epoch_tensor", "preprocessing"),
    ("pcc.gateway.service.pipeline.inference", "LoadedModel", "run_tensor", "network"),
    ("pcc.gateway.service.pipeline.room_monitor", "RoomMonitor", "update", "presence (all)"),
    ("pcc.runtime.presence", "PresenceDetector", "update_magnitudes", "  presence detector"),
    ("pcc.gateway.service.pipeline.chart_background", "ChartBackground", "update", "  chart empty-room learning"),
    ("pcc.gateway.service.pipeline.positions", "PositionEstimator", "update", "position estimator"),
    ("pcc.gateway.service.pipeline.publisher", "Publisher", "_publish", "publishing"),
    ("pcc.gateway.service.pipeline.superframe", "SuperframePipeline", "process", "pipeline (presence to zones)"),
)


def _timed(fn, label: str, totals: collections.Counter):
    @functools.wraps(fn)
    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[label] += time.perf_counter() - t0
    return timed


@contextlib.contextmanager
def _patched(replacements):
    """(class, method, wrap) triples: each method replaced by `wrap(original)` for the block."""
    originals = [(cls, name, getattr(cls, name)) for cls, name, _ in replacements]
    for (cls, name, fn), (_, _, wrap) in zip(originals, replacements, strict=True):
        setattr(cls, name, wrap(fn))
    try:
        yield
    finally:
        for cls, name, fn in originals:
            setattr(cls, name, fn)


def stage_figures(recording: Path, model: Path | None = None) -> dict:
    """Microseconds a frame per stage of `pcc replay --speed max`, and the bare call beside them."""
    import importlib

    import pcc.gateway.acquisition.recording_source as recording_source
    import pcc.gateway.replay_cli as replay_cli
    from bench.test_quantized import bare_fps
    from pcc.gateway.service.gateway import find_default_model

    model = model or find_default_model()
    totals: collections.Counter = collections.Counter()
    timers = [(getattr(importlib.import_module(module_name), cls_name), method,
               functools.partial(_timed, label=label, totals=totals))
              for module_name, cls_name, method, label in STAGES]
    reading = recording_source.replay_epochs

    def timed_reading(path):
        frames = reading(path)
        while True:
            t0 = time.perf_counter()
            epoch = next(frames, None)
            totals["recording -> ring buffer -> epoch"] += time.perf_counter() - t0
            if epoch is None:
                return
            yield epoch

    recording_source.replay_epochs = timed_reading
    try:
        with _patched(timers):
            result = asyncio.run(replay_cli.replay_recording(recording, model, None, quiet=True))
    finally:
        recording_source.replay_epochs = reading
    n = result["frames"]
    us = {label: round(totals[label] / n * 1e6, 1) for label in
          ["recording -> ring buffer -> epoch"] + [s[3] for s in STAGES] if label in totals}
    bare = bare_fps(model, recording)
    return {"frames": n, "replay_fps": result["fps"], "replay_cpu_ms": result.get("cpu_ms_per_frame"),
            "bare_fps": bare["bare_fps"], "bare_us": round(1e6 / bare["bare_fps"], 1), "stages_us": us}


CEILINGS = (  # (label, what is served from the cache): each row adds one stage to the previous
    ("nothing (as shipped)", ()),
    ("preprocessing", ("epoch_tensor",)),
    ("preprocessing and presence", ("epoch_tensor", "presence")),
    ("preprocessing, presence and network (the glue alone)", ("epoch_tensor", "presence", "epoch_chart")),
)


def ceilings(recording: Path, model: Path | None = None) -> dict:
    """Replay frames/s and latency with stages served from a cache (module docstring), and the
    bare call in the same run: the most a compiled kernel for those stages could give."""
    import pcc.gateway.replay_cli as replay_cli
    from bench.test_quantized import bare_fps
    from pcc.gateway.service.gateway import find_default_model
    from pcc.gateway.service.pipeline.inference import LoadedModel
    from pcc.gateway.service.pipeline.room_monitor import RoomMonitor

    model = model or find_default_model()
    targets = {"epoch_tensor": (LoadedModel, "epoch_tensor"), "epoch_chart": (LoadedModel, "epoch_chart"),
               "presence": (RoomMonitor, "update")}
    rows = []
    for label, cached in CEILINGS:
        with _patched([(*targets[name], functools.partial(_served_from, cache={})) for name in cached]):
            # the first pass fills the caches (and warms everything up); the second is the figure
            for _ in range(2 if cached else 1):
                result = asyncio.run(replay_cli.replay_recording(recording, model, None, quiet=True))
        rows.append({"served_from_cache": label, "replay_fps": result["fps"],
                     "latency_ms_p50": result["latency_ms_p50"], "latency_ms_p99": result["latency_ms_p99"]})
    bare = bare_fps(model, recording)
    for row in rows:
        row["replay_over_bare"] = round(row["replay_fps"] / bare["bare_fps"], 3)
    return {"bare_fps": bare["bare_fps"], "rows": rows}


def _served_from(fn, cache: dict):
    """`fn(self, epoch)` computed once per superframe and then looked up."""
    @functools.wraps(fn)
    def served(self, epoch):
        value = cache.get(epoch.seq)
        if value is None:
            value = cache[epoch.seq] = fn(self, epoch)
        return value
    return served


def _print_ceilings(figures: dict) -> None:
    rows = [f"| {r['served_from_cache']} | {r['replay_fps']} | {r['replay_over_bare']} | "
            f"{r['latency_ms_p50']} / {r['latency_ms_p99']} |" for r in figures["rows"]]
    print(f"\nbare call {figures['bare_fps']} frames/s in the same run\n"
          "| served from a cache | replay frames/s | replay / bare | p50 / p99 ms |\n| --- | --- | --- | --- |\n"
          + "\n".join(rows))
    print(json.dumps(figures))


def _print(figures: dict) -> None:
    rows = [f"| {label} | {value} |" for label, value in figures["stages_us"].items()]
    print(f"\n{figures['frames']} frames, replay {figures['replay_fps']} frames/s, bare call {figures['bare_fps']}/s "
          f"({figures['bare_us']} us) in the same run\n| stage | us a frame |\n| --- | --- |\n" + "\n".join(rows))
    print(json.dumps(figures))


@pytest.mark.slow
def test_where_a_frame_goes(tmp_path):
    from pcc.gateway.service.gateway import find_default_model
    from tests.support.require import require

    require("shipped model", find_default_model() is not None, "make model writes models/pretrained/")
    from bench.test_quantized import _simulate

    figures = stage_figures(_simulate(tmp_path / "P1.h5", "P1", 1, 1.0))
    _print(figures)
    stages = figures["stages_us"]
    # every stage was timed on every frame, and the parts of the service fit inside it
    assert figures["frames"] == 2400 and stages["network"] > 0
    assert stages["preprocessing"] + stages["network"] + stages["presence (all)"] <= stages["pipeline (presence to zones)"]


@pytest.mark.slow
def test_what_a_compiled_kernel_could_buy(tmp_path):
    from pcc.gateway.service.gateway import find_default_model
    from tests.support.require import require

    require("shipped model", find_default_model() is not None, "make model writes models/pretrained/")
    from bench.test_quantized import _simulate

    figures = ceilings(_simulate(tmp_path / "P1.h5", "P1", 1, 1.0))
    _print_ceilings(figures)
    fps = [row["replay_fps"] for row in figures["rows"]]
    # each stage taken out of the frame's time makes the replay faster
    assert fps[0] < fps[1] < fps[2] < fps[3]


if __name__ == "__main__":
    recording, model = Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None
    _print(stage_figures(recording, model))
    _print_ceilings(ceilings(recording, model))
