"""Raw IMU samples in and out: the recording's `imu/` group and CSV files.

The recording stores them as `imu/t` (n,) float64 seconds, `imu/acc` (n, 3) m/s^2 and `imu/gyr`
(n, 3) deg/s, with the file attribute `imu_rate_hz` (docs/contract.md). `write_imu` is what
`pcc simulate --imu` calls once its recording is closed; `read_imu` what `pcc pdr` reads.
A CSV states its units in the header (`t_s,acc_x_mps2,...,gyr_z_dps`) and is converted here,
so every later stage sees seconds, m/s^2 and deg/s.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import h5py
import numpy as np

from pcc.errors import UserError
from pcc.models.pdr.constants import ACC_UNITS, AXES, GYR_UNITS, TIME_COLUMNS

IMU_GROUP = "imu"


@dataclass
class ImuSamples:
    """Raw samples in the sensor frame: seconds, m/s^2 (specific force), deg/s."""

    t_s: np.ndarray  # (n,) float64
    acc_mps2: np.ndarray  # (n, 3) float64
    gyr_dps: np.ndarray  # (n, 3) float64
    rate_hz: float | None = None  # as stated by the source; None: derive from t_s
    source: str = ""

    def __len__(self) -> int:
        return len(self.t_s)


class _HasImu(Protocol):
    t_s: np.ndarray
    acc_mps2: np.ndarray
    gyr_dps: np.ndarray
    rate_hz: float


def write_imu(path: str | Path, imu: _HasImu) -> None:
    """Store IMU samples in an existing (closed) recording, replacing any `imu/` group."""
    t = np.asarray(imu.t_s, dtype=np.float64)
    acc = np.asarray(imu.acc_mps2, dtype=np.float32)
    gyr = np.asarray(imu.gyr_dps, dtype=np.float32)
    if acc.shape != (len(t), 3) or gyr.shape != (len(t), 3):
        raise ValueError(f"IMU arrays disagree: t {t.shape}, acc {acc.shape}, gyr {gyr.shape}")
    try:
        with h5py.File(path, "a") as f:
            if IMU_GROUP in f:
                del f[IMU_GROUP]
            g = f.create_group(IMU_GROUP)
            g.create_dataset("t", data=t).attrs["units"] = "s"
            g.create_dataset("acc", data=acc, compression="gzip", compression_opts=4).attrs["units"] = "m/s^2"
            g.create_dataset("gyr", data=gyr, compression="gzip", compression_opts=4).attrs["units"] = "deg/s"
            f.attrs["imu_rate_hz"] = float(imu.rate_hz)
    except OSError as exc:
        raise UserError(f"cannot write the IMU samples into {path}: {exc}") from exc


def read_imu(path: str | Path) -> ImuSamples:
    """The `imu/` group of a recording; UserError when it has none."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"recording {path} does not exist")
    try:
        with h5py.File(path, "r") as f:
            if IMU_GROUP not in f or not all(k in f[IMU_GROUP] for k in ("t", "acc", "gyr")):
                raise UserError(
                    f"recording {path} has no IMU samples (no imu/t, imu/acc, imu/gyr); record them with "
                    "`pcc simulate --imu` or pass a CSV with --imu FILE.csv"
                )
            g = f[IMU_GROUP]
            t = g["t"][...].astype(np.float64)
            acc = g["acc"][...].astype(np.float64)
            gyr = g["gyr"][...].astype(np.float64)
            acc_units = str(g["acc"].attrs.get("units", "m/s^2"))
            gyr_units = str(g["gyr"].attrs.get("units", "deg/s"))
            rate = f.attrs.get("imu_rate_hz")
    except OSError as exc:
        raise UserError(f"cannot read recording {path}: {exc}") from exc
    acc_factor = {"m/s^2": 1.0, "g": ACC_UNITS["g"]}.get(acc_units)
    gyr_factor = {"deg/s": 1.0, "rad/s": GYR_UNITS["rads"]}.get(gyr_units)
    if acc_factor is None or gyr_factor is None:
        raise UserError(f"recording {path}: imu units {acc_units!r}/{gyr_units!r} not understood "
                        "(expected m/s^2 or g, deg/s or rad/s)")
    if acc.ndim != 2 or acc.shape[1] != 3 or gyr.shape != acc.shape or t.shape != (len(acc),):
        raise UserError(f"recording {path}: imu/t {t.shape}, imu/acc {acc.shape}, imu/gyr {gyr.shape} "
                        "do not describe n samples of 3 axes")
    return ImuSamples(t, acc * acc_factor, gyr * gyr_factor,
                      None if rate is None else float(rate), source=f"{path}:imu/")


def _column_map(header: list[str], path: Path) -> tuple[int, float, list[int], float, list[int], float]:
    names = [h.strip().lower() for h in header]
    time_idx = [i for i, n in enumerate(names) if n in TIME_COLUMNS]
    if len(time_idx) != 1:
        raise UserError(
            f"{path}: needs exactly one time column named with its unit, one of {sorted(TIME_COLUMNS)}; "
            f"header is {header}"
        )
    t_i = time_idx[0]

    def quantity(prefix: str, units: dict[str, float], example: str) -> tuple[list[int], float]:
        found: dict[str, tuple[int, str]] = {}
        for i, n in enumerate(names):
            for axis in AXES:
                head = f"{prefix}_{axis}_"
                if n.startswith(head):
                    found[axis] = (i, n[len(head):].replace("/", "").replace("^", ""))
        if set(found) != set(AXES):
            raise UserError(f"{path}: needs columns {prefix}_x_<unit>, {prefix}_y_<unit>, {prefix}_z_<unit> "
                            f"(e.g. {example}); header is {header}")
        unit_names = {u for _, u in found.values()}
        if len(unit_names) != 1 or next(iter(unit_names)) not in units:
            raise UserError(f"{path}: {prefix} columns state units {sorted(unit_names)}; "
                            f"use one of {sorted(units)} for all three axes")
        return [found[a][0] for a in AXES], units[next(iter(unit_names))]

    acc_idx, acc_factor = quantity("acc", ACC_UNITS, "acc_x_mps2 or acc_x_g")
    gyr_idx, gyr_factor = quantity("gyr", GYR_UNITS, "gyr_x_dps or gyr_x_rads")
    return t_i, TIME_COLUMNS[names[t_i]], acc_idx, acc_factor, gyr_idx, gyr_factor


def read_imu_csv(path: str | Path) -> ImuSamples:
    """A CSV of raw samples whose header names the units; converted to s, m/s^2, deg/s."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"IMU file {path} does not exist")
    try:
        with path.open(newline="") as fh:
            header = next(csv.reader(fh), None)
            if not header:
                raise UserError(f"{path} is empty")
            t_i, t_factor, acc_idx, acc_factor, gyr_idx, gyr_factor = _column_map(header, path)
            try:
                data = np.loadtxt(fh, delimiter=",", ndmin=2, dtype=np.float64)
            except ValueError as exc:
                raise UserError(f"{path}: a row is not numeric ({exc})") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read IMU file {path}: {exc}") from exc
    if len(data) == 0 or data.shape[1] != len(header):
        raise UserError(f"{path}: {data.shape[1] if data.size else 0} values per row, header has {len(header)}")
    if not np.isfinite(data).all():
        bad = int(np.argwhere(~np.isfinite(data))[0, 0]) + 2
        raise UserError(f"{path}: line {bad} has a missing or non-finite value")
    return ImuSamples(
        t_s=data[:, t_i] * t_factor,
        acc_mps2=data[:, acc_idx] * acc_factor,
        gyr_dps=data[:, gyr_idx] * gyr_factor,
        source=str(path),
    )


def write_imu_csv(path: str | Path, imu: _HasImu, *, acc_unit: str = "mps2", gyr_unit: str = "dps") -> None:
    """Write samples as a CSV in the stated units (the inverse of `read_imu_csv`, for tests and export)."""
    acc = np.asarray(imu.acc_mps2) / ACC_UNITS[acc_unit]
    gyr = np.asarray(imu.gyr_dps) / GYR_UNITS[gyr_unit]
    header = ["t_s", *(f"acc_{a}_{acc_unit}" for a in AXES), *(f"gyr_{a}_{gyr_unit}" for a in AXES)]
    table = np.column_stack([np.asarray(imu.t_s), acc, gyr])
    np.savetxt(path, table, delimiter=",", header=",".join(header), comments="", fmt=["%.6f"] + ["%.7g"] * 6)
