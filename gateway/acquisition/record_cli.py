"""`pcc record`: what the gateway receives, written to a recording in the dataset format."""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import sys
import threading
import time
from pathlib import Path

import click

from pcc.errors import UserError


@click.command(name="record")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False, path_type=Path), help="new HDF5 recording")
@click.option("--seconds", "seconds", required=True, type=float, help="how long to record (Ctrl-C stops early)")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="mesh configuration (TOML); PCC_* environment variables override it")
@click.option("--node-urls", default=None, help="pyserial URLs of nodes 0, 1, ... in order, comma-separated")
@click.option("--chunk-frames", default=40, show_default=True, type=click.IntRange(1, 100_000),
              help="superframes per flushed chunk (what a crash can lose at most)")
@click.option("--overwrite", is_flag=True, help="replace --out if it exists")
@click.option("--quiet", is_flag=True, help="no progress line on stderr")
def record(out_path: Path, seconds: float, config_path: Path | None, node_urls: str | None, chunk_frames: int,
           overwrite: bool, quiet: bool) -> None:  # fmt: skip
    """Record CIR epochs from the mesh into OUT (cir, t, link_mask, diagnostics).

    Prints, as its last line, a JSON object: frames, seconds, rate_hz, complete, degraded, out.
    """
    from pcc.gateway.acquisition.settings import load_mesh_config

    if not seconds > 0:
        raise UserError(f"--seconds must be positive, got {seconds}")
    if out_path.exists() and not overwrite:
        raise UserError(f"--out {out_path} already exists (pass --overwrite to replace it)")
    if not out_path.parent.exists():
        raise UserError(f"--out {out_path}: folder {out_path.parent} does not exist")
    config = load_mesh_config(config_path, node_urls=node_urls)
    summary = asyncio.run(_record(config, out_path, seconds, chunk_frames, quiet))
    click.echo(json.dumps(summary))


async def _record(config, out_path: Path, seconds: float, chunk_frames: int, quiet: bool) -> dict:
    from pcc.gateway.acquisition.recorder import EpochRecorder
    from pcc.gateway.acquisition.runner import Acquisition

    acq = Acquisition(config)
    recorder: EpochRecorder | None = None
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    t0 = time.monotonic()
    made: list[EpochRecorder] = []
    making = threading.Lock()

    def recorder_made() -> EpochRecorder:
        with making:
            if not made:
                made.append(EpochRecorder(out_path, config, chunk_frames=chunk_frames))
            return made[0]

    def record(epoch) -> None:  # the first epoch makes the file: none is made if no node comes up
        (made[0] if made else recorder_made()).write(epoch)

    # listening before the superframes start (in the acquisition's thread): the first cannot slip past
    acq.add_listener(record)
    try:
        await acq.start()  # raises UserError, before any file is made, if no node comes up
        recorder_made()  # the nodes run: the file exists from now on, with or without a superframe in it
        t0 = time.monotonic()
        while not stop.is_set():
            left = seconds - (time.monotonic() - t0)
            if left <= 0:
                break
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=min(1.0, left))
            recorder = made[0] if made else None
            if not quiet and recorder is not None:
                h = acq.health().superframe
                up = sum(n.state == "running" for n in acq.health().nodes)
                print(
                    f"\rrecording {time.monotonic() - t0:6.1f}/{seconds:g} s  {recorder.frames_queued} frames  "
                    f"{h.rate_hz:5.2f} Hz  {h.complete} complete  {h.degraded} degraded  {up}/{len(acq.sessions)} nodes",
                    end="", file=sys.stderr, flush=True,
                )  # fmt: skip
    finally:
        await acq.stop()
        recorder = made[0] if made else None
        if recorder is not None:
            recorder.close()
        if not quiet:
            print(file=sys.stderr)
    assert recorder is not None
    elapsed = time.monotonic() - t0
    st = acq.ring.stats
    return {
        "frames": recorder.frames_written,
        "seconds": round(elapsed, 3),
        "rate_hz": round(recorder.frames_written / elapsed, 3) if elapsed > 0 else 0.0,
        "complete": st.complete,
        "degraded": st.degraded,
        "out": str(out_path),
    }
