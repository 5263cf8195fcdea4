"""`pcc replay FILE.h5`: a recording through the live pipeline, from the ring buffer to positions.

The composition root of a replay: the very `Gateway` `pcc serve` runs, with a `RecordingSource`
(`pcc.gateway.acquisition.recording_source`) as its epoch source instead of the serial links, and
one more bus subscriber that collects the positions. Each epoch is stamped as if its last report had
just arrived, so `latency_ms_*` is what a live superframe would see from its last report to its
position on the bus. `--speed 1` paces frames at the recording's own rate; `--speed max` hands
each frame over as soon as the pipeline has room (nothing is skipped). The last line is one JSON
object.
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import click
import numpy as np

from pcc.constants import WINDOW_TAPS
from pcc.errors import UserError


def _speed(value: str) -> float | None:
    if value.strip().lower() == "max":
        return None
    try:
        speed = float(value)
    except ValueError:
        raise UserError(f"--speed must be a positive number or 'max', got {value!r}") from None
    if not (speed > 0 and math.isfinite(speed)):
        raise UserError(f"--speed must be a positive number or 'max', got {value!r}")
    return speed


async def replay_recording(path: Path, model_dir: Path | None, speed: float | None, *, quiet: bool = True,
                           smoothing: bool = False, limit_frames: int | None = None,
                           empty_room_s: float | None = None, data_dir: Path | None = None,
                           presence_out: dict[int, bool | None] | None = None, people_counting: bool = True,
                           zones: Sequence[dict] = (), events: list | None = None,
                           ignore_areas_m: list | None = None, average_frames: int | None = None) -> dict:
    """The replay (module docstring). `data_dir`: the gateway's state directory (the empty rooms it
    keeps), used and kept; by default a temporary one. `presence_out`: filled with each
    superframe's `present` by seq. `zones`: zones ({"name", "polygon", "margin_m", "dwell_s"})
    stored before the first frame; `events`: a list that receives every position, occupancy and
    zone event of the bus, in order (tests and benches read the messages themselves);
    `ignore_areas_m`: the `presence_ignore_areas_m` setting (where something moves by itself);
    `average_frames`: the `position_average_frames` setting (None: the gateway's default)."""
    from pcc.dataset import read_meta, read_recording
    from pcc.gateway.acquisition.recorder import recording_diag
    from pcc.gateway.acquisition.recording_source import RecordingSource
    from pcc.gateway.contract import MeshSpec
    from pcc.gateway.service.events import Topic
    from pcc.gateway.service.gateway import Gateway, find_default_model
    from pcc.gateway.service.settings import ServeSettings
    from pcc.gateway.service.store import Store

    meta = read_meta(path)
    model_dir = model_dir or find_default_model()
    if model_dir is None:
        raise UserError("no model: pass --model DIR (models/pretrained/ holds no shipped model yet)")
    mesh = MeshSpec(links=tuple(meta.links), window_taps=WINDOW_TAPS, first_path_tap=meta.first_path_tap, rate_hz=meta.rate_hz,
                    nodes=tuple(n.to_dict() for n in meta.nodes))
    rec_for_truth = read_recording(path)
    if "fp_index" not in recording_diag(rec_for_truth.extras) and _needs_fp_index(Path(model_dir)):
        raise UserError(f"recording {path} has no per-report FP_INDEX (`fp_index` or `diag_fp_index`), which model "
                        f"{model_dir} (complex_residual) needs")
    truth = rec_for_truth.position
    truth_present = rec_for_truth.present
    truth_people = rec_for_truth.people
    times = rec_for_truth.t
    del rec_for_truth

    with tempfile.TemporaryDirectory(prefix="pcc-replay-") as tmp:
        settings = ServeSettings(data_dir=Path(data_dir or tmp), model_dir=Path(model_dir), position_log=False,
                                 smoothing=smoothing, ws_queue_size=100_000, health_interval_s=1.0,
                                 people_counting=people_counting, presence_ignore_areas_m=ignore_areas_m,
                                 **({} if average_frames is None else {"position_average_frames": average_frames}))
        store = await asyncio.to_thread(Store, f"sqlite:///{tmp}/replay.db")
        for zone in zones:
            await asyncio.to_thread(store.add_zone, **zone)
        switch_interval_s = sys.getswitchinterval()
        sys.setswitchinterval(settings.gil_switch_interval_s)  # as `pcc serve` runs (gateway/cli.py)
        sources: list[RecordingSource] = []

        def recording(sink) -> RecordingSource:
            """Built once the model serves, just before the first frame."""
            if empty_room_s:  # as POST /occupancy/background: the operator says the room is empty now
                gateway.room.capture_background(empty_room_s)
            source = RecordingSource(path, sink, speed=speed, rate_hz=mesh.frame_rate_hz, limit_frames=limit_frames,
                                     progress=not quiet)
            sources.append(source)
            return source

        gateway = Gateway(settings, mesh, store=store, source_factory=recording)
        latencies: list[float] = []
        positions: dict[int, tuple[float | None, float | None]] = {}
        present: dict[int, bool | None] = {} if presence_out is None else presence_out
        counted: dict[int, tuple[int | None, float]] = {}  # seq -> (people, quality)

        async def consume(sub) -> None:
            while True:
                position = (await sub.get()).position
                latencies.append((time.monotonic() - position.t_report_mono) * 1e3)
                positions[position.seq] = (position.x, position.y)
                present[position.seq] = position.present
                counted[position.seq] = (position.people, position.quality)

        sub = gateway.bus.subscribe((Topic.POSITION,), label="replay", queue_size=1_000_000)
        consumer = asyncio.create_task(consume(sub))
        if events is not None:
            every = gateway.bus.subscribe((Topic.POSITION, Topic.OCCUPANCY, Topic.ZONE), label="replay-events",
                                          queue_size=1_000_000)

            async def keep(sub) -> None:
                while True:
                    events.append(await sub.get())

            keeper = asyncio.create_task(keep(every))
        t_start = time.monotonic()
        cpu_start = time.process_time()  # every thread of this process: what one core would have to do
        try:
            await gateway.start()
            fed = await sources[0].finished()
            await asyncio.to_thread(gateway.worker.drain, 30)
            for _ in range(100):  # let the last positions reach the bus
                if len(positions) + gateway.worker.stats.skipped + gateway.worker.stats.errors >= fed:
                    break
                await asyncio.sleep(0.01)
            elapsed = time.monotonic() - t_start
            cpu_s = time.process_time() - cpu_start
        finally:
            consumer.cancel()
            if events is not None:
                while not every.queue.empty():
                    events.append(every.get_nowait())
                keeper.cancel()
            await gateway.stop()
            store.close()
            sys.setswitchinterval(switch_interval_s)

    worker, charts = gateway.worker.stats, gateway.pipeline.stats
    frames = len(positions)
    summary = {
        "frames": frames,
        "fed": fed,
        "skipped": worker.skipped,
        "errors": worker.errors,
        # frames nobody was in (presence said so): their chart was not computed
        "uncharted": charts.uncharted,
        "seconds": round(elapsed, 3),
        "fps": round(frames / elapsed, 2) if elapsed > 0 else 0.0,
        "cpu_ms_per_frame": round(cpu_s * 1e3 / frames, 4) if frames else None,
        # preprocessing + the onnxruntime call inside the pipeline, to set beside the bare call
        "model_ms_p50": charts.compute_ms.percentiles((50,), digits=4)[0],
        "latency_ms_p50": round(float(np.percentile(latencies, 50)), 3) if latencies else None,
        "latency_ms_p99": round(float(np.percentile(latencies, 99)), 3) if latencies else None,
        "speed": "max" if speed is None else speed,
        "model": str(model_dir),
        "calibrated": gateway.estimator.transform is not None,
        # complex_residual models: whose empty room was subtracted at the end ("model": the training day's)
        "chart_background": gateway.model.background_source,
        # empty rooms given up because they did not fit the receiver noise (docs/presence.md)
        "presence_relearns": gateway.room.detector.relearns,
        "presence_relearn_reason": gateway.room.detector.problem,
    }
    seqs = np.array(sorted(positions))
    # seq of a replayed frame = its index in the recording (unless the file stores `seq`)
    idx = (np.clip(seqs, 0, len(times) - 1) if "seq" not in _extras(path) else _seq_index(path, seqs)) if len(seqs) else seqs
    if truth_present is not None and len(seqs):
        from pcc.runtime.presence import presence_metrics

        said = np.array([present[s] is True for s in seqs])
        known = np.array([present[s] is not None for s in seqs])
        m = presence_metrics(truth_present[idx], said, rate_hz=mesh.frame_rate_hz, known=known)
        summary["presence_seconds_right"] = round(m["seconds_right"], 4)  # of the seconds the detector knew
        summary["presence_unknown_s"] = m["unknown_s"]
        summary["presence_changes"] = {"true": m["true_changes"], "detected": m["detected_changes"],
                                       "missed": m["missed_changes"], "max_delay_s": m["max_delay_s"]}
    err = np.empty(0)
    est = np.empty((0, 2))
    if truth is not None and gateway.estimator.transform is not None and positions:
        est = np.array([(np.nan, np.nan) if positions[s][0] is None else positions[s] for s in seqs], dtype=np.float64)
        ok = np.isfinite(est).all(axis=1) & np.isfinite(truth[idx]).all(axis=1)
        if truth_present is not None:
            ok &= truth_present[idx]
        err = np.linalg.norm(est[ok] - truth[idx][ok], axis=1)
    if len(err):
        summary["mae_m"] = round(float(np.mean(err)), 4)
        summary["ce90_m"] = round(float(np.percentile(err, 90)), 4)
        summary["n"] = int(len(err))
    if truth_people is not None and len(seqs):
        summary["people"] = _people_summary(truth_people[idx], [counted[s] for s in seqs], est,
                                            None if truth is None else truth[idx], mesh.frame_rate_hz)
    del times
    return summary


def _people_summary(truth_people: np.ndarray, counted: list[tuple[int | None, float]], est: np.ndarray,
                    truth_xy: np.ndarray | None, rate_hz: float) -> dict:
    """The count against the recording's `people` (docs/people.md): seconds right per true count,
    delays, the two-people seconds with a confident position, and the MAE where one person, the
    labelled one, was in (and how many of those frames had a position)."""
    from pcc.runtime.people import count_metrics, crowd_metrics

    said = np.array([-1 if p is None else p for p, _ in counted])
    quality = np.array([q for _, q in counted])
    m = count_metrics(truth_people, said, rate_hz=rate_hz)
    delays = [d for d in m["delays_s"] if d is not None]
    count_delays = [d for d, k in zip(m["delays_s"], m["change_kinds"], strict=True) if d is not None and k == "count"]
    out = {"seconds_right": {str(k): None if v["right"] is None else round(v["right"], 4) for k, v in m["per_count"].items()},
           "seconds": {str(k): v["seconds"] for k, v in m["per_count"].items()},
           # seconds the count did not know (its empty room, or presence, not known yet): not in seconds_right
           "unknown_s": {str(k): v["unknown_s"] for k, v in m["per_count"].items()},
           "changes": m["changes"], "missed": m["missed_changes"],
           "delay_median_s": round(float(np.median(delays)), 3) if delays else None,
           "delay_max_s": round(float(max(delays)), 3) if delays else None,
           "count_changes": sum(k == "count" for k in m["change_kinds"]),
           "count_delay_median_s": round(float(np.median(count_delays)), 3) if count_delays else None,
           "count_delay_max_s": round(float(max(count_delays)), 3) if count_delays else None,
           "unknown_share": round(float(np.mean(said < 0)), 4)}
    has_xy = np.isfinite(est).all(axis=1) if len(est) else np.zeros(len(said), bool)
    out.update({k: v if v is None or isinstance(v, int) else round(v, 4)
                for k, v in crowd_metrics(truth_people, has_xy, quality, rate_hz=rate_hz).items()})
    if truth_xy is not None and len(est):
        one = (np.asarray(truth_people) == 1) & np.isfinite(truth_xy).all(axis=1)
        ok = one & has_xy
        if one.any():
            out["one_coverage"] = round(float(ok.sum() / one.sum()), 4)
        if ok.any():
            e = np.linalg.norm(est[ok] - truth_xy[ok], axis=1)
            out["mae_one_m"], out["ce90_one_m"], out["n_one"] = round(float(e.mean()), 4), round(float(np.percentile(e, 90)), 4), int(ok.sum())
    return out


def _needs_fp_index(model_dir: Path) -> bool:
    from pcc.runtime.model_dir import ModelDirError, load_model_dir
    from pcc.runtime.preprocessing import COMPLEX_RESIDUAL

    try:
        return load_model_dir(model_dir).info.preprocessing.kind == COMPLEX_RESIDUAL
    except ModelDirError:
        return False  # the gateway refuses it with its own message


def _extras(path: Path) -> set[str]:
    import h5py

    with h5py.File(path, "r") as f:
        return set(f.keys())


def _seq_index(path: Path, seqs: np.ndarray) -> np.ndarray:
    import h5py

    with h5py.File(path, "r") as f:
        stored = np.asarray(f["seq"][:], dtype=np.int64)
    order = np.argsort(stored)
    pos = np.searchsorted(stored[order], seqs)
    return order[np.clip(pos, 0, len(order) - 1)]


@click.command(name="replay")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--model", "model_dir", type=click.Path(path_type=Path), default=None,
              help="model directory (default: the shipped model)")
@click.option("--speed", default="max", show_default=True, help="1 = the recording's own rate, 2 = twice, max = as fast as inference goes")
@click.option("--smoothing/--no-smoothing", default=False, help="constant-velocity Kalman filter on positions")
@click.option("--average-frames", type=click.IntRange(1, 40), default=None,
              help="the position served is the mean of this many superframes' (default: the gateway's, 3)")
@click.option("--quiet", is_flag=True, help="no progress on stderr")
@click.option("--empty-room-s", type=click.FloatRange(min=1.0), default=None,
              help="the recording starts with this many seconds of empty room: measure the background on them "
                   "(as POST /occupancy/background); default: the detector learns the first static spell")
@click.option("--data-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="the gateway's state directory (its kept empty rooms), used and kept; default: a temporary one")
def replay(file: Path, model_dir: Path | None, speed: str, smoothing: bool, average_frames: int | None, quiet: bool,
           empty_room_s: float | None, data_dir: Path | None) -> None:
    """Drive a recording through the gateway pipeline; the last line is JSON with frames, fps,
    latency_ms_p50, latency_ms_p99 (and mae_m, ce90_m when the file has reference positions and
    the model a transform)."""
    if not file.exists():
        raise UserError(f"recording {file} does not exist")
    summary = asyncio.run(replay_recording(file, model_dir, _speed(speed), quiet=quiet, smoothing=smoothing,
                                           empty_room_s=empty_room_s, data_dir=data_dir, average_frames=average_frames))
    click.echo(json.dumps(summary))
