"""Benchmark: fp32 against int8 (`pcc quantize`) for `lite` and `paper`, in one run on one machine.

    .venv/bin/python -m pytest -q -m slow -s bench/test_quantized.py      (part of `make bench`)

Models: `lite` is the shipped model (models/pretrained, whatever it holds when this runs); `paper`
is the paper-size network with random weights (no trained one exists; latency does not depend on
the weights), given the shipped model's `model.json` so that real CIRs preprocess as they would.
Each int8 twin is made by `pcc quantize`, calibrated on a simulated recording of the training
person and seed (P0, seed 0).

For each of the four it prints
* `bare_fps`: the bare onnxruntime call, one frame a call, on preprocessed frames, with the
  session options the gateway uses (`pcc.gateway.service.pipeline.inference.load_model`);
* `replay_*`: `pcc replay --speed max` on a simulated recording of P1 (frames/s, and latency from
  each frame's hand-over to its position on the bus); `replay_over_bare` the ratio of the two
  frame rates, `replay_over_bare_cpu` the same in CPU time per frame (process CPU over all threads),
  which is what the ratio would be on a core of its own: on shared cores the wall-clock one
  mostly measures the neighbours;
* `live_*`: `pcc emulate` -> `pcc serve --smoothing` (position log on, the default) with
  `PCC_BENCH_WS_CLIENTS` (100) WebSocket clients attached: latency from a superframe's last
  report to its position as the gateway measures it (`/health`), and as the clients see it;
* for `lite`, MAE and CE90 of both on P1 and P2 (`pcc evaluate`); asserted: int8 at most 0.02 m
  worse in MAE.
Environment: PCC_BENCH_QUANT_S (live seconds per model, default 15), PCC_BENCH_QUANT_MINUTES
(length of the P1 and P2 recordings, default 2), PCC_INFERENCE_THREADS (default 1),
PCC_BENCH_GATEWAY_CPU (a CPU number: the bare call and `pcc replay` run on that core, and so does
the live gateway, every thread of it, with the emulator and the clients on the others; unset,
everything shares whatever cores the bench has).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from pcc.dataset import read_meta
from pcc.gateway.contract import MeshSpec
from pcc.gateway.service.gateway import find_default_model
from pcc.gateway.service.pipeline.inference import load_model
from pcc.models.quantize import quantize_model_dir, recording_tensors
from pcc.runtime.onnx_session import SessionConfig, make_session
from tests.support.bench_models import network_model_dir
from tests.support.fanout import fan_out
from tests.support.procs import REPO, start_emulator, start_gateway, wait_for_position
from tests.support.require import require

LIVE_S = float(os.environ.get("PCC_BENCH_QUANT_S", "15"))
TEST_MINUTES = float(os.environ.get("PCC_BENCH_QUANT_MINUTES", "2"))
WS_CLIENTS = int(os.environ.get("PCC_BENCH_WS_CLIENTS", "100"))
THREADS = int(os.environ.get("PCC_INFERENCE_THREADS", "1"))
# the CPU the live gateway gets to itself (the emulator and the WebSocket clients take the rest)
GATEWAY_CPU = int(os.environ["PCC_BENCH_GATEWAY_CPU"]) if os.environ.get("PCC_BENCH_GATEWAY_CPU") else None
MAX_MAE_LOSS_M = 0.02


def _simulate(path: Path, person: str, seed: int, minutes: float) -> Path:
    if not path.exists():
        _pcc("simulate", "--out", str(path), "--person", person, "--minutes", str(minutes), "--seed", str(seed),
             "--no-pdr", "--quiet")
    return path


def _pcc(*args: str, timeout_s: float = 1800) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "pcc.cli", *args], cwd=REPO, capture_output=True, text=True,
                       timeout=timeout_s, env=env)
    assert r.returncode == 0, f"pcc {' '.join(args)}: {r.stderr[-2000:]}"
    lines = r.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}


def served(model: Path, recording: Path):
    """The model as the gateway loads it, and 500 preprocessed frames of the recording."""
    meta = read_meta(recording)
    mesh = MeshSpec(links=tuple(meta.links), first_path_tap=meta.first_path_tap, rate_hz=meta.rate_hz)
    loaded = load_model(model, mesh, threads=THREADS)
    _, x = recording_tensors(loaded.info, recording, 500)
    return loaded, x


def bare_fps(model: Path, recording: Path, seconds: float = 3.0, config: SessionConfig | None = None,
             loaded_frames=None) -> dict:
    """One frame per `session.run`, cycling over real preprocessed frames; by default with the
    session the gateway builds (`pcc.gateway.service.pipeline.inference.load_model`)."""
    loaded, x = loaded_frames or served(model, recording)
    session = loaded.session if config is None else make_session(loaded.path / loaded.info.onnx_file, config)
    io = loaded.info.io
    frames = warm_feeds(session, io, x)
    times = []
    t_end = time.perf_counter() + seconds
    cpu_start = time.process_time()
    while time.perf_counter() < t_end:
        for f in frames:
            t0 = time.perf_counter()
            session.run([io.output_name], f)
            times.append(time.perf_counter() - t0)
    cpu_ms = (time.process_time() - cpu_start) * 1e3 / len(times)
    ms = np.asarray(times) * 1e3
    return {"bare_fps": round(len(ms) / (ms.sum() / 1e3), 1), "bare_ms_p50": round(float(np.percentile(ms, 50)), 4),
            "bare_ms_p99": round(float(np.percentile(ms, 99)), 4), "bare_cpu_ms": round(cpu_ms, 4)}


def warm_feeds(session, io, x) -> list[dict]:
    """One feed a preprocessed frame, after 50 warm-up calls of `session` on them."""
    feeds = [{io.input_name: x[i : i + 1]} for i in range(len(x))]
    for f in feeds[:50]:
        session.run([io.output_name], f)
    return feeds


def batched_ms_per_frame(model: Path, recording: Path, batches=(1, 8, 32), seconds: float = 1.0) -> dict:
    """The network's cost a frame when frames are run in batches (what batching replay could win)."""
    loaded, x = served(model, recording)
    io = loaded.info.io
    out = {}
    for b in batches:
        feed = {io.input_name: np.ascontiguousarray(np.resize(x, (b,) + x.shape[1:]))}
        loaded.session.run([io.output_name], feed)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            loaded.session.run([io.output_name], feed)
            n += 1
        out[f"batch_{b}_ms_per_frame"] = round((time.perf_counter() - t0) * 1e3 / (n * b), 4)
    return out


def replay_figures(model: Path, recording: Path) -> dict:
    out = _pcc("replay", str(recording), "--model", str(model), "--speed", "max", "--quiet")
    assert out["frames"] == out["fed"] and out["errors"] == 0, out
    return {"replay_fps": out["fps"], "replay_ms_p50": out["latency_ms_p50"], "replay_ms_p99": out["latency_ms_p99"],
            "replay_cpu_ms": out["cpu_ms_per_frame"], "replay_model_ms_p50": out["model_ms_p50"]}


def _pin(pid: int, cpus: set[int]) -> None:
    """Every thread of process `pid` onto `cpus` (`taskset -a -p`)."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        os.sched_setaffinity(int(task.name), cpus)


@contextlib.contextmanager
def affinity(cpus: set[int] | None):
    """This process (and what it starts meanwhile) on `cpus`; None: left as it is."""
    own_cpus = os.sched_getaffinity(0)
    if cpus:
        os.sched_setaffinity(0, cpus)
    try:
        yield
    finally:
        os.sched_setaffinity(0, own_cpus)


def on_gateway_cpu():
    """The bare call and `pcc replay` (which inherits it) on the gateway's core, when one is named."""
    return affinity(None if GATEWAY_CPU is None else {GATEWAY_CPU})


def live_figures(model: Path, data_dir: Path) -> dict:
    emu, urls = start_emulator()
    gw = None
    try:
        gw, base = start_gateway(urls, model, data_dir, extra=["--smoothing"])
        others = None
        if GATEWAY_CPU is not None:  # the gateway alone on its core; emulator and clients on the others
            others = (os.sched_getaffinity(0) - {GATEWAY_CPU}) or os.sched_getaffinity(0)
            _pin(gw.proc.pid, {GATEWAY_CPU})
            _pin(emu.proc.pid, others)
        with affinity(others):
            return _live_figures(base)
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()


def _live_figures(base: str) -> dict:
    wait_for_position(base, 60)
    clients = asyncio.run(fan_out(base, n_ws=WS_CLIENTS, n_sse=0, seconds=LIVE_S, warmup_s=3.0, stalled=0))
    h = httpx.get(base + "/health").json()
    inference, log = h["inference"], h["position_log"]
    assert log["enabled"] and log["written"] > 0 and log["errors"] == 0, log
    return {
        "live_ms_p50": inference.get("position_ms_p50", inference["latency_ms_p50"]),
        "live_ms_p99": inference.get("position_ms_p99", inference["latency_ms_p99"]),
        "live_clients_ms_p50": clients.get("latency_ms_p50"), "live_clients_ms_p99": clients.get("latency_ms_p99"),
        "live_rate_hz": clients.get("gateway_rate_hz"), "live_ws_rate_hz_min": clients.get("ws_rate_hz_min"),
        "live_skipped": inference["skipped"],
        # where the live latency goes: last report -> chart, the ring buffer's release -> chart, and
        # the preprocessing and the ONNX call alone
        "live_chart_ms_p50": inference["latency_ms_p50"], "live_released_to_chart_ms_p50": inference["from_emit_ms_p50"],
        "live_compute_ms_p50": inference["compute_ms_p50"],
    }


def accuracy(model: Path, recordings: dict[str, Path]) -> dict:
    from pcc.models.evaluate import evaluate

    out = {}
    for person, path in recordings.items():
        s = evaluate(model, path).summary
        out[f"{person}_mae_m"], out[f"{person}_ce90_m"] = s["mae_m"], s["ce90_m"]
    return out


def _table(rows: dict[str, dict]) -> str:
    keys = list(dict.fromkeys(k for r in rows.values() for k in r))
    lines = ["| model | " + " | ".join(keys) + " |", "| --- |" + " --- |" * len(keys)]
    lines += [f"| {name} | " + " | ".join(str(r.get(k, "")) for k in keys) + " |" for name, r in rows.items()]
    return "\n".join(lines)


@pytest.fixture(scope="module")
def bench_set(tmp_path_factory) -> tuple[dict[str, Path], dict[str, Path]]:
    """The four model directories and the recordings: calibration, P1 and P2 tests, replay."""
    shipped = find_default_model()
    require("shipped model", shipped is not None, "make model writes models/pretrained/")
    tmp = tmp_path_factory.mktemp("quant-bench")
    data = {"P0": _simulate(tmp / "P0.h5", "P0", 0, 2.0)}
    data |= {p: _simulate(tmp / f"{p}.h5", p, seed, TEST_MINUTES) for p, seed in (("P1", 1), ("P2", 2))}
    data["replay"] = _simulate(tmp / "P1-replay.h5", "P1", 1, 1.0)
    models = {"lite fp32": shipped, "paper fp32": network_model_dir(tmp / "paper", "paper", like=shipped)}
    for arch in ("lite", "paper"):
        models[f"{arch} int8"] = quantize_model_dir(models[f"{arch} fp32"], data["P0"], tmp / f"{arch}-int8").out
    return models, data


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_fp32_against_int8(bench_set, tmp_path):
    models, data = bench_set
    tests = {p: data[p] for p in ("P1", "P2")}
    rows: dict[str, dict] = {}
    for name, model in models.items():
        with on_gateway_cpu():
            rows[name] = bare_fps(model, data["replay"]) | replay_figures(model, data["replay"])
        rows[name]["replay_over_bare"] = round(rows[name]["replay_fps"] / rows[name]["bare_fps"], 3)
        # the same ratio in CPU time per frame: what the throughputs would be on one core of its own
        rows[name]["replay_over_bare_cpu"] = round(rows[name]["bare_cpu_ms"] / rows[name]["replay_cpu_ms"], 3)
        rows[name] |= live_figures(model, tmp_path / name.replace(" ", "-"))
        if name.startswith("lite"):
            rows[name] |= accuracy(model, tests)
        print(f"\n{name}: {json.dumps(rows[name])}", flush=True)
    print(f"\nfp32 against int8 ({os.cpu_count()} CPUs, {THREADS} inference thread(s), {WS_CLIENTS} WS clients live, "
          f"lite = {models['lite fp32']}):\n" + _table(rows))
    print(json.dumps(rows))
    for person in tests:
        loss = rows["lite int8"][f"{person}_mae_m"] - rows["lite fp32"][f"{person}_mae_m"]
        assert loss <= MAX_MAE_LOSS_M, f"int8 MAE on {person} is {loss:.3f} m worse than fp32: {rows}"
    # int8 pays where the CPU has an 8-bit dot product (VNNI): 244 against 76 frames/s on one such
    # machine. Without it (AVX2 alone: this wave's AMD EPYC) onnxruntime's u8s8 convolutions are no
    # faster than its fp32 NCHWc ones (docs/api.md "int8 without VNNI"), so there it is only reported.
    speedup = rows["paper int8"]["bare_fps"] / rows["paper fp32"]["bare_fps"]
    print(f"paper int8 / fp32, bare call: {speedup:.2f}x; CPU with VNNI: {has_vnni()}")
    if has_vnni():
        assert speedup > 1.0, rows


def has_vnni() -> bool:
    """The CPU has an 8-bit dot-product instruction (AVX512-VNNI or AVX-VNNI), by /proc/cpuinfo."""
    try:
        flags = next((line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags")), "")
    except OSError:
        return False
    return bool({"avx512_vnni", "avx_vnni"} & set(flags.split()))


SWEEP = {
    "default (1 thread, all, arena, patterns, no spinning)": SessionConfig(),
    "opt basic": SessionConfig(opt_level="basic"),
    "opt extended": SessionConfig(opt_level="extended"),
    "no arena": SessionConfig(cpu_mem_arena=False),
    "no memory patterns": SessionConfig(mem_pattern=False),
    "2 threads, spinning": SessionConfig(threads=2, spinning=True),
    "2 threads, no spinning": SessionConfig(threads=2),
}


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_session_options(bench_set):
    """The bare call under each session option, one changed at a time from the gateway's default."""
    models, data = bench_set
    loaded = {name: served(model, data["replay"]) for name, model in models.items()}
    rows = {}
    for label, config in SWEEP.items():
        for name, model in models.items():
            rows.setdefault(label, {})[name] = bare_fps(model, data["replay"], seconds=2.0, config=config,
                                                        loaded_frames=loaded[name])["bare_ms_p50"]
    print(f"\nsession options, bare call p50 ms ({os.cpu_count()} CPUs):\n" + _table(rows))
    print(json.dumps(rows))


def main(argv: list[str]) -> None:
    """`PYTHONPATH=. python bench/test_quantized.py [--live] RECORDING MODEL_DIR...`: the bare call,
    the network in batches and `pcc replay --speed max` (with `--live`, the live gateway with 100
    WebSocket clients too), one model after the other in one run, without the rest of the bench."""
    live = "--live" in argv
    recording, *models = (Path(a) for a in argv if a != "--live")
    for model in models:
        with on_gateway_cpu():
            row = bare_fps(model, recording) | replay_figures(model, recording)
            row |= batched_ms_per_frame(model, recording)
        row["replay_over_bare"] = round(row["replay_fps"] / row["bare_fps"], 3)
        row["replay_over_bare_cpu"] = round(row["bare_cpu_ms"] / row["replay_cpu_ms"], 3)
        if live:
            import tempfile

            with tempfile.TemporaryDirectory() as data_dir:
                row |= live_figures(model, Path(data_dir))
        print(f"{model}: {json.dumps(row)}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
