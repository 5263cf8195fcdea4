"""Writes live epochs into the dataset format (`pcc.dataset`), and reads them back as epochs.

The HDF5 work happens in a writer thread: the event loop only hands over references to the epochs,
so a flush (a few hundred kB every `chunk_frames` superframes) never delays a SYNC. Each chunk is
flushed in SWMR mode by `RecordingWriter`, so a recording cut by Ctrl-C, a kill or a power cut is
readable up to its last flushed chunk.

Besides the contract's `cir` and `t`, a recording holds per frame `link_mask` (L,) bool (fresh
reports), `degraded` bool, `seq` int64 and the per-link diagnostics `diag_<name>` (L,); the file
attribute `hold_frames` records the missing-link policy, so `replay_epochs` rebuilds the live
epochs exactly.
"""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pcc.dataset import NodeInfo, RecordingMeta, RecordingWriter, read_recording
from pcc.gateway.acquisition.ring_buffer import epochs_from_recording
from pcc.gateway.acquisition.settings import MeshConfig
from pcc.gateway.contract import DIAG_FIELDS, Epoch


def recording_meta(config: MeshConfig, *, scenario: str = "live") -> RecordingMeta:
    nodes = [NodeInfo(n.id, n.role, n.x, n.y, n.z) for n in config.nodes]
    return RecordingMeta(
        links=list(config.links),
        first_path_tap=config.first_path_tap,
        rate_hz=config.superframe_rate_hz,
        scenario=scenario,
        seed=None,
        nodes=nodes,
        extra={
            "source": "pcc record",
            "hold_frames": int(config.timing.hold_frames),
            "mesh_config": json.dumps(config.model_dump(mode="json", exclude={"node_urls"})),
        },
    )


class EpochRecorder:
    """`write(epoch)` from the loop; `close()` flushes and closes (also on exceptions).

    Parameters
    ----------
    path : the new recording; an existing file is replaced (callers refuse that if they must).
    config : the mesh, for the file's attributes.
    chunk_frames : superframes per flushed chunk (40 = one second at 40 Hz: at most a second of
        data is lost in a crash).
    """

    def __init__(self, path: str | Path, config: MeshConfig, *, chunk_frames: int = 40, scenario: str = "live") -> None:
        n_links = len(config.links)
        extra = {
            "link_mask": ((n_links,), np.dtype(bool)),
            "degraded": ((), np.dtype(bool)),
            "seq": ((), np.dtype(np.int64)),
        }
        for name, dt in DIAG_FIELDS.items():
            extra[f"diag_{name}"] = ((n_links,), dt)
        self.path = Path(path)
        self._writer = RecordingWriter(
            self.path, recording_meta(config, scenario=scenario), extra_datasets=extra, chunk_frames=chunk_frames
        )
        self.chunk_frames = chunk_frames
        self._q: queue.Queue[list[Epoch] | None] = queue.Queue()
        self._batch: list[Epoch] = []
        self.frames_queued = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        self._closed = False

    @property
    def frames_written(self) -> int:
        return self._writer.frames_written

    def write(self, epoch: Epoch) -> None:
        if self._closed:
            return
        self._batch.append(epoch)
        self.frames_queued += 1
        if len(self._batch) >= self.chunk_frames:
            self._q.put(self._batch)
            self._batch = []

    __call__ = write  # so a recorder can be an acquisition listener directly

    def _run(self) -> None:
        while True:
            batch = self._q.get()
            if batch is None:
                return
            try:
                self._append(batch)
                self._writer.flush()
            except BaseException as exc:  # noqa: BLE001 - reported by close()
                self.error = exc
                return

    def _append(self, batch: list[Epoch]) -> None:
        arrays = {
            "cir": np.stack([e.cir for e in batch]),
            "t": np.array([e.t for e in batch], dtype=np.float64),
            "link_mask": np.stack([e.link_mask for e in batch]),
            "degraded": np.array([e.degraded for e in batch], dtype=bool),
            "seq": np.array([e.seq for e in batch], dtype=np.int64),
        }
        for name in DIAG_FIELDS:
            arrays[f"diag_{name}"] = np.stack([e.diag[name] for e in batch])
        self._writer.append(**arrays)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._batch:
            self._q.put(self._batch)
            self._batch = []
        self._q.put(None)
        self._thread.join()
        self._writer.close()
        if self.error is not None:
            raise RuntimeError(f"recording {self.path} failed: {self.error}") from self.error

    def __enter__(self) -> EpochRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def recording_diag(extras: dict) -> dict[str, np.ndarray]:
    """The per-report diagnostics of a recording: `pcc record`'s `diag_<name>`, else the same
    field as the simulator writes it (`fp_index`, `rxpacc`, `std_noise`), so a simulated
    recording replays with the FP_INDEX the complex_residual preprocessing needs."""
    diag = {}
    for name in DIAG_FIELDS:
        for key in (f"diag_{name}", name):
            if key in extras and np.ndim(extras[key]) == 2:
                diag[name] = extras[key]
                break
    return diag


def replay_epochs(path: str | Path) -> Iterator[Epoch]:
    """The epochs of a recording, rebuilt through the ring buffer as the live run built them.

    Uses the recording's `link_mask`, `seq`, diagnostics and `hold_frames` when it has them (a
    `pcc record` file); a simulated one marks the reports that never arrived in `link_lost`, which
    are not fed to the ring buffer, so the hold policy applies as live; without either every link
    is fresh.
    """
    rec = read_recording(path)
    mask = rec.extras.get("link_mask")
    if mask is None and "link_lost" in rec.extras:
        mask = ~np.asarray(rec.extras["link_lost"], dtype=bool)
    yield from epochs_from_recording(
        rec.cir,
        rec.t,
        link_mask=mask,
        seq=rec.extras.get("seq"),
        diag=recording_diag(rec.extras),
        hold_frames=int(rec.meta.extra.get("hold_frames", 3)),
    )
