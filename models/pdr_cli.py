"""`pcc pdr`: raw foot-IMU samples -> the recording's `velocity` (docs/contract.md).

    pcc pdr --data FILE.h5 [--imu FILE.csv] [--time-offset-s X] [--allow-gaps]

Reads the samples from the recording's `imu/` group (written by `pcc simulate --imu`) or from a
CSV whose header states its units, runs the PDR chain of `pcc.models.pdr`, and writes `velocity`
(N, 2) float32 with attributes saying how it was made. Progress goes to stderr; the last line on
stdout is one JSON object with what was measured.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click
import h5py
import numpy as np

from pcc.dataset import read_meta, write_dataset
from pcc.errors import UserError
from pcc.models.pdr.io import read_imu, read_imu_csv
from pcc.models.pdr.pipeline import estimate_velocity
from pcc.models.pdr.resample import activity_from_change, link_change


def _say(msg: str) -> None:
    click.echo(f"pcc pdr: {msg}", err=True)


def _read_frames(path: Path) -> tuple[np.ndarray, h5py.File]:
    """The superframe times and the open file (for the CIRs). Never `position`: this path is label-free."""
    f = h5py.File(path, "r")
    if "t" not in f:
        f.close()
        raise UserError(f"recording {path} lacks the superframe times `t`")
    return f["t"][...].astype(np.float64), f


def _cir_activity_chunked(f: h5py.File, rate_hz: float, chunk: int = 2000) -> np.ndarray | None:
    """CIR change rate without holding the whole (N, L, 90) array: one frame of overlap per chunk."""
    if "cir" not in f or len(f["cir"]) < 2:
        return None
    ds = f["cir"]
    n = len(ds)
    parts = [link_change(ds[max(0, start - 1):min(n, start + chunk)]) for start in range(0, n, chunk)]
    return activity_from_change(np.concatenate(parts), rate_hz)


@click.command(name="pdr")
@click.option("--data", "data", required=True, type=click.Path(path_type=Path), help="recording (HDF5) to add `velocity` to")
@click.option("--imu", "imu_csv", type=click.Path(path_type=Path), default=None,
              help="CSV of raw samples, header with units (t_s,acc_x_mps2,...,gyr_z_dps); default: the recording's imu/")
@click.option("--time-offset-s", type=float, default=None,
              help="t_gateway - t_imu in seconds; default: estimated from the IMU and the CIRs (movement energy)")
@click.option("--allow-gaps", is_flag=True, help="reconstruct each gap-free section on its own (frames in gaps get NaN)")
def pdr(data: Path, imu_csv: Path | None, time_offset_s: float | None, allow_gaps: bool) -> None:
    """Raw foot-IMU samples -> the walker's velocity at each superframe, written as `velocity`."""
    started = time.monotonic()
    meta = read_meta(data)  # UserError for a missing or unreadable file
    imu = read_imu_csv(imu_csv) if imu_csv is not None else read_imu(data)
    t_frames, f = _read_frames(data)
    try:
        cir_act = None
        if time_offset_s is None:
            _say("estimating the IMU-to-gateway clock offset from how fast the CIRs change ...")
            cir_act = _cir_activity_chunked(f, meta.rate_hz)
    finally:
        f.close()
    result = estimate_velocity(
        imu, t_frames, time_offset_s=time_offset_s, cir_activity=cir_act, allow_gaps=allow_gaps, progress=_say,
    )
    off = result.offset
    if off.source == "given":
        _say(f"time offset {off.time_offset_s:+.3f} s (given)")
    else:
        _say(f"time offset {off.time_offset_s:+.3f} s (estimated from {off.source}, correlation {off.correlation:.2f})")
        if off.source != "start times" and not off.correlation >= 0.5:
            _say("warning: weak correlation; the offset may be wrong, pass --time-offset-s if you know it")
    missing = result.frames_without_velocity
    if missing:
        _say(f"warning: {missing} of {len(t_frames)} superframes lie outside the IMU data or in its gaps; "
             "their velocity is NaN (pcc train refuses NaN: trim the recording)")
    write_dataset(data, "velocity", result.velocity_mps, attrs={
        "source": "pcc pdr (gaitmap RtsKalman)",
        "frame": "PDR heading frame: room frame rotated about z by an unknown angle",
        "imu": imu.source,
        "time_offset_s": off.time_offset_s,
        "time_offset_source": off.source,
    })
    speed = np.hypot(*result.velocity_mps.T)
    summary = {
        "frames": len(t_frames),
        "frames_without_velocity": missing,
        "imu_samples": len(imu),
        "imu_rate_hz": round(result.check.rate_hz, 3),
        "sections": len(result.sections),
        "zupts": sum(s.n_zupts for s in result.sections),
        "distance_m": round(result.distance_m, 3),
        "mean_speed_mps": round(float(np.nanmean(speed)), 4),
        "time_offset_s": round(off.time_offset_s, 4),
        "time_offset_source": off.source,
        "seconds": round(time.monotonic() - started, 2),
    }
    _say(f"wrote `velocity` ({len(t_frames)}, 2) to {data}: {summary['distance_m']:.1f} m walked")
    click.echo(json.dumps(summary))
