"""The recording file (docs/contract.md, "Dataset file"): one HDF5 file per walk.

Written by the simulator (`pcc simulate`) and the gateway's recorder (`pcc record`), read by
training, evaluation and replay. The writer appends in chunks and flushes each one in HDF5's
single-writer/multiple-reader mode, so a recording cut by Ctrl-C or a crash is still readable up
to its last flushed chunk.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import h5py
import numpy as np

from pcc.constants import WINDOW_TAPS as CIR_TAPS
from pcc.errors import UserError

FORMAT_VERSION = 1
#: the contract's optional per-frame datasets, typed fields of `Recording`
OPTIONAL_DATASETS = ("position", "velocity", "present", "people")


@dataclass(frozen=True)
class NodeInfo:
    """One UWB node of the mesh; coordinates in metres in the room frame."""

    id: int
    role: Literal["transceiver", "receiver"]
    x: float
    y: float
    z: float

    def to_dict(self) -> dict:
        return {"id": self.id, "role": self.role, "x": self.x, "y": self.y, "z": self.z}

    @classmethod
    def from_dict(cls, d: Mapping) -> NodeInfo:
        return cls(int(d["id"]), d["role"], float(d["x"]), float(d["y"]), float(d["z"]))


@dataclass
class RecordingMeta:
    """File attributes: what every reader needs to interpret `cir`."""

    links: list[str]
    first_path_tap: int
    rate_hz: float
    scenario: str
    seed: int | None
    nodes: list[NodeInfo]
    extra: dict[str, str | int | float] = field(default_factory=dict)

    @property
    def n_links(self) -> int:
        return len(self.links)


@dataclass
class Recording:
    """A recording held in memory. Optional arrays are None when the file lacks them."""

    meta: RecordingMeta
    cir: np.ndarray  # (N, L, 90) complex64, DW1000 accumulator units, aligned to the first path
    t: np.ndarray  # (N,) float64, Unix seconds of each superframe
    position: np.ndarray | None = None  # (N, 2) float32, metres (NaN while nobody is there)
    velocity: np.ndarray | None = None  # (N, 2) float32, m/s
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    present: np.ndarray | None = None  # (N,) bool: someone is in the room (None: always)
    people: np.ndarray | None = None  # (N,) uint8: how many people are in the room (None: not known)

    def __len__(self) -> int:
        return len(self.t)

    def present_mask(self) -> np.ndarray:
        """(N,) bool: the frames with someone in the room (all of them when the file has no `present`)."""
        if self.present is None:
            return np.ones(len(self), dtype=bool)
        return np.asarray(self.present, dtype=bool)


def _write_meta(f: h5py.File, meta: RecordingMeta) -> None:
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["links"] = np.array(meta.links, dtype=h5py.string_dtype())
    f.attrs["first_path_tap"] = int(meta.first_path_tap)
    f.attrs["rate_hz"] = float(meta.rate_hz)
    f.attrs["scenario"] = meta.scenario
    f.attrs["seed"] = -1 if meta.seed is None else int(meta.seed)
    f.attrs["nodes"] = json.dumps([n.to_dict() for n in meta.nodes])
    for key, value in meta.extra.items():
        f.attrs[key] = value


def _read_meta(f: h5py.File) -> RecordingMeta:
    known = {"format_version", "links", "first_path_tap", "rate_hz", "scenario", "seed", "nodes"}
    seed = int(f.attrs.get("seed", -1))
    links = [s.decode() if isinstance(s, bytes) else str(s) for s in f.attrs["links"]]
    return RecordingMeta(
        links=links,
        first_path_tap=int(f.attrs["first_path_tap"]),
        rate_hz=float(f.attrs["rate_hz"]),
        scenario=str(f.attrs.get("scenario", "")),
        seed=None if seed < 0 else seed,
        nodes=[NodeInfo.from_dict(d) for d in json.loads(f.attrs.get("nodes", "[]"))],
        extra={k: _plain(v) for k, v in f.attrs.items() if k not in known},
    )


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode()
    return value


class RecordingWriter:
    """Appends superframes to a new recording file, chunk by chunk.

    Parameters
    ----------
    path : output file; its folder must exist and be writable.
    meta : file attributes, written once at the start.
    extra_datasets : name -> (per-frame shape, dtype) of additional per-frame arrays
        (diagnostics, missing-link masks), appended alongside `cir`.
    chunk_frames : frames buffered in memory before a write and flush.
    """

    def __init__(
        self,
        path: str | Path,
        meta: RecordingMeta,
        *,
        with_position: bool = False,
        with_velocity: bool = False,
        with_present: bool = False,
        with_people: bool = False,
        extra_datasets: Mapping[str, tuple[tuple[int, ...], np.dtype | str]] | None = None,
        chunk_frames: int = 400,
    ) -> None:
        self.path = Path(path)
        self.meta = meta
        self.chunk_frames = int(chunk_frames)
        try:
            self._file = h5py.File(self.path, "w", libver="latest")
        except (OSError, ValueError) as exc:
            raise UserError(f"cannot write recording {self.path}: {exc}") from exc
        _write_meta(self._file, meta)
        n_links = meta.n_links
        specs: dict[str, tuple[tuple[int, ...], np.dtype]] = {
            "cir": ((n_links, CIR_TAPS), np.dtype(np.complex64)),
            "t": ((), np.dtype(np.float64)),
        }
        if with_position:
            specs["position"] = ((2,), np.dtype(np.float32))
        if with_velocity:
            specs["velocity"] = ((2,), np.dtype(np.float32))
        if with_present:
            specs["present"] = ((), np.dtype(np.bool_))
        if with_people:
            specs["people"] = ((), np.dtype(np.uint8))
        for name, (shape, dtype) in (extra_datasets or {}).items():
            specs[name] = (tuple(shape), np.dtype(dtype))
        self._specs = specs
        for name, (shape, dtype) in specs.items():
            self._file.create_dataset(
                name,
                shape=(0, *shape),
                maxshape=(None, *shape),
                dtype=dtype,
                chunks=(self.chunk_frames, *shape),
            )
        self._file.swmr_mode = True
        self._pending: dict[str, list[np.ndarray]] = {name: [] for name in specs}
        self._pending_frames = 0
        self.frames_written = 0

    def append(self, **arrays: np.ndarray) -> None:
        """Append a block of frames: every dataset of the file, each with the same first axis."""
        missing = set(self._specs) - set(arrays)
        unknown = set(arrays) - set(self._specs)
        if missing or unknown:
            raise ValueError(f"append needs exactly {sorted(self._specs)}; missing {sorted(missing)}, unknown {sorted(unknown)}")
        n = None
        for name, value in arrays.items():
            shape, dtype = self._specs[name]
            block = np.asarray(value, dtype=dtype).reshape((-1, *shape))
            if n is None:
                n = len(block)
            elif len(block) != n:
                raise ValueError(f"{name} has {len(block)} frames, expected {n}")
            self._pending[name].append(block)
        self._pending_frames += n or 0
        if self._pending_frames >= self.chunk_frames:
            self.flush()

    def flush(self) -> None:
        """Write what is buffered and flush it to disk: a crash after this keeps these frames."""
        if self._pending_frames == 0:
            return
        start = self.frames_written
        stop = start + self._pending_frames
        for name, blocks in self._pending.items():
            data = np.concatenate(blocks, axis=0)
            ds = self._file[name]
            ds.resize(stop, axis=0)
            ds[start:stop] = data
            blocks.clear()
        self._file.flush()
        self.frames_written = stop
        self._pending_frames = 0

    def close(self) -> None:
        if self._file.id.valid:
            self.flush()
            self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_recording(path: str | Path, recording: Recording, *, chunk_frames: int = 400) -> None:
    """Write a whole in-memory recording."""
    extras = {k: (v.shape[1:], v.dtype) for k, v in recording.extras.items()}
    with RecordingWriter(
        path,
        recording.meta,
        with_position=recording.position is not None,
        with_velocity=recording.velocity is not None,
        with_present=recording.present is not None,
        with_people=recording.people is not None,
        extra_datasets=extras,
        chunk_frames=chunk_frames,
    ) as writer:
        arrays = {"cir": recording.cir, "t": recording.t, **recording.extras}
        for name in OPTIONAL_DATASETS:
            if getattr(recording, name) is not None:
                arrays[name] = getattr(recording, name)
        writer.append(**arrays)


def _open(path: str | Path) -> h5py.File:
    path = Path(path)
    if not path.exists():
        raise UserError(f"recording {path} does not exist")
    try:
        return h5py.File(path, "r", libver="latest", swmr=True)
    except OSError as exc:
        raise UserError(f"cannot read recording {path}: not a readable HDF5 file ({exc})") from exc


def read_meta(path: str | Path) -> RecordingMeta:
    with _open(path) as f:
        return _read_meta(f)


def read_recording(path: str | Path, frames: slice | None = None) -> Recording:
    """Read a recording (or a slice of its frames) into memory."""
    sel = frames if frames is not None else slice(None)
    with _open(path) as f:
        if "cir" not in f or "t" not in f:
            raise UserError(f"recording {path} lacks the `cir` or `t` dataset")
        meta = _read_meta(f)
        n = min(len(f["cir"]), len(f["t"]))
        sel = slice(*sel.indices(n))
        optional = {name: f[name][sel] if name in f else None for name in OPTIONAL_DATASETS}
        extras = {
            name: f[name][sel]
            for name in f
            if isinstance(f[name], h5py.Dataset) and name not in {"cir", "t", *OPTIONAL_DATASETS}
            and len(f[name]) >= n
        }
        return Recording(meta=meta, cir=f["cir"][sel], t=f["t"][sel], extras=extras, **optional)


def iter_chunks(path: str | Path, chunk_frames: int = 4000) -> Iterator[Recording]:
    """Stream a long recording in slices, for readers that must not hold it all (replay)."""
    with _open(path) as f:
        n = len(f["t"])
    for start in range(0, n, chunk_frames):
        yield read_recording(path, slice(start, min(n, start + chunk_frames)))


def write_dataset(path: str | Path, name: str, data: np.ndarray, attrs: Mapping | None = None) -> None:
    """Add or replace one dataset of an existing recording (`pcc pdr` writes `velocity` this way)."""
    try:
        with h5py.File(path, "a") as f:
            if name in f:
                del f[name]
            f.create_dataset(name, data=data)
            for k, v in (attrs or {}).items():
                f[name].attrs[k] = v
    except OSError as exc:
        raise UserError(f"cannot update recording {path}: {exc}") from exc
