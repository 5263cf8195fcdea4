"""Where a frame's time goes between the ring buffer and the bus (issue 17), in one run (make bench).

    .venv/bin/python -m pytest -q -m slow -s bench/test_pipeline_stages.py
    PYTHONPATH=. .venv/bin/python bench/test_pipeline_stages.py RECORDING.h5 [MODEL_DIR]
    PYTHONPATH=. .venv/bin/python bench/test_pipeline_stages.py --cpu RECORDING.h5 --empty-room-s 10 [--against REV]

`pcc replay --speed max` of a simulated recording (or the one given) through the shipped model, with
a wall-clock timer around each stage of the hot path: the recording's frames through the ring
buffer, the shared preprocessing (`LoadedModel.epoch_tensor`), the network (`run_tensor`), the
presence detector (`RoomMonitor.update`) and, inside it, the detector's own step and the chart's
empty-room learning, the position estimator, the JSON text and the publishing. Beside them, in the
same run: the bare onnxruntime call on the same preprocessed frames, so the network's share can be
read against what it costs alone (cache effects make it dearer inside the pipeline). A timer costs
about half a microsecond a call, so the replay itself runs a little slower than without them.

`pipeline_cpu` is the figure issue 28 asks of the consumers: the CPU time (the worker thread's own
clock, `time.thread_time`) of `SuperframePipeline.process` a superframe, presence to zones, on a
replay whose first seconds are captured as the empty room (as `POST /occupancy/background`), so
that the residual presence, the people count and the chart all run; with the replay's frames/s
against the bare call of the same run, and a digest of every position and occupancy event, so
two trees (`--against REV`: the same figures of a git revision, in a child process, run in turn
with the current tree's) can be compared for speed and for the same answers in one run.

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
import hashlib
import json
import os
import subprocess
import sys
import tempfile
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


def pipeline_cpu(recording: Path, empty_room_s: float | None, model: Path | None = None) -> dict:
    """CPU ms a superframe of `SuperframePipeline.process` (its thread's clock), the replay's
    frames/s against the bare call, and a digest of what the replay published (module docstring)."""
    import pcc.gateway.replay_cli as replay_cli
    import pcc.runtime
    from bench.test_quantized import bare_fps
    from pcc.gateway.service.gateway import find_default_model
    from pcc.gateway.service.pipeline.superframe import SuperframePipeline

    model = model or find_default_model()
    spent = collections.Counter()

    def timed(fn):
        @functools.wraps(fn)
        def process(self, epoch):
            t0 = time.thread_time()
            try:
                return fn(self, epoch)
            finally:
                spent["cpu_s"] += time.thread_time() - t0
                spent["n"] += 1
        return process

    events: list = []
    with _patched([(SuperframePipeline, "process", timed)]):
        result = asyncio.run(replay_cli.replay_recording(recording, model, None, quiet=True,
                                                         empty_room_s=empty_room_s, events=events))
    bare = bare_fps(model, recording)
    return {"frames": result["frames"], "pipeline_cpu_ms": round(spent["cpu_s"] * 1e3 / spent["n"], 4),
            "replay_fps": result["fps"], "replay_cpu_ms": result["cpu_ms_per_frame"], "bare_fps": bare["bare_fps"],
            "replay_over_bare": round(result["fps"] / bare["bare_fps"], 3), "events": len(events),
            "answers": _digest(events), "tree": str(Path(pcc.runtime.__file__).resolve().parent.parent)}


def _digest(events: list) -> str:
    """sha256 of what every published event says (positions, presence, count, zones), not when."""
    timing = {"latency_ms", "t_report_mono", "t_emit_mono"}
    h = hashlib.sha256()
    for event in events:
        body = {k: v for k, v in sorted(vars(event).items())}
        position = body.get("position")
        if position is not None and hasattr(position, "__dataclass_fields__"):
            body["position"] = {k: v for k, v in sorted(vars(position).items()) if k not in timing}
        h.update(repr((type(event).__name__, body)).encode())
    return h.hexdigest()[:16]


def _tree_at(rev: str, into: Path) -> Path:
    """The repository's files at `rev` (`git archive`), to import `pcc` from."""
    repo = Path(__file__).resolve().parent.parent
    archive = subprocess.run(["git", "-C", str(repo), "archive", rev], check=True, capture_output=True).stdout
    into.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


_CHILD = """
import importlib.abc, importlib.util, json, sys
from pathlib import Path
tree = Path(sys.argv[1])
import setup as _setup  # setup.py's map: import name -> folder (the same in both trees)
parts = {name: tree / folder for name, folder in _setup.PARTS.items()}
class Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        folder = parts.get(name)
        if folder is None:
            return None
        return importlib.util.spec_from_file_location(name, folder / "__init__.py",
                                                      submodule_search_locations=[str(folder)])
sys.meta_path.insert(0, Finder())
from bench.test_pipeline_stages import pipeline_cpu
empty = float(sys.argv[3]) if sys.argv[3] != "none" else None
print(json.dumps(pipeline_cpu(Path(sys.argv[2]), empty, Path(sys.argv[4]) if len(sys.argv) > 4 else None)))
"""


def compare_trees(recording: Path, empty_room_s: float | None, against: str, rounds: int = 2,
                  model: Path | None = None) -> dict:
    """`pipeline_cpu` of the current tree and of revision `against`, each in its own process, in
    turn `rounds` times (the machine is shared: turns spread its noise over both)."""
    from pcc.gateway.service.gateway import find_default_model

    model = model or find_default_model()
    repo = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory(prefix="pcc-bench-tree-") as tmp:
        trees = {"current": repo, against: _tree_at(against, Path(tmp) / "tree")}
        runs: dict[str, list[dict]] = {name: [] for name in trees}
        env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(repo))
        for _ in range(rounds):
            for name, tree in trees.items():
                args = [sys.executable, "-c", _CHILD, str(tree), str(recording),
                        "none" if empty_room_s is None else str(empty_room_s), str(model)]
                out = subprocess.run(args, cwd=repo, env=env, check=True, capture_output=True, text=True).stdout
                runs[name].append(json.loads(out.strip().splitlines()[-1]))
    best = {name: min(r, key=lambda x: x["pipeline_cpu_ms"]) for name, r in runs.items()}
    return {"recording": str(recording), "empty_room_s": empty_room_s, "runs": runs,
            "pipeline_cpu_ms": {n: [r["pipeline_cpu_ms"] for r in rs] for n, rs in runs.items()},
            "replay_over_bare": {n: [r["replay_over_bare"] for r in rs] for n, rs in runs.items()},
            "same_answers": len({r["answers"] for rs in runs.values() for r in rs}) == 1,
            "best": best}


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
def test_the_consumers_cpu_with_a_captured_empty_room(tmp_path):
    from pcc.gateway.service.gateway import find_default_model
    from tests.support.people import crowd_recording
    from tests.support.require import require

    require("shipped model", find_default_model() is not None, "make model writes models/pretrained/")
    path = crowd_recording(tmp_path / "crowd.h5", "P1", "P2", session=0, seed=1, minutes=1.0, empty_s=10.0)
    figures = pipeline_cpu(path, 10.0)
    print(json.dumps(figures))
    # every superframe went through the pipeline and reached the bus, and it cost something
    assert figures["frames"] == 2800 and figures["events"] >= figures["frames"] and figures["pipeline_cpu_ms"] > 0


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
    if sys.argv[1] == "--cpu":
        import argparse

        ap = argparse.ArgumentParser(prog="bench/test_pipeline_stages.py --cpu")
        ap.add_argument("recording", type=Path)
        ap.add_argument("--empty-room-s", type=float, default=None)
        ap.add_argument("--against", default=None, help="a git revision measured in turn with the current tree")
        ap.add_argument("--rounds", type=int, default=2)
        a = ap.parse_args(sys.argv[2:])
        if a.against:
            figures = compare_trees(a.recording, a.empty_room_s, a.against, a.rounds)
            for name, ms in figures["pipeline_cpu_ms"].items():
                print(f"{name}: process {ms} CPU ms a superframe, replay/bare {figures['replay_over_bare'][name]}")
            print(f"same answers: {figures['same_answers']}")
            print(json.dumps(figures))
        else:
            print(json.dumps(pipeline_cpu(a.recording, a.empty_room_s)))
        sys.exit(0)
    recording, model = Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None
    _print(stage_figures(recording, model))
    _print_ceilings(ceilings(recording, model))
