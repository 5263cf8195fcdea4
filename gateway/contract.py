"""The contract between the two halves of the gateway: what the acquisition hands the service.

The acquisition (`pcc.gateway.acquisition`) turns serial bytes into epochs; the service
(`pcc.gateway.service`) turns epochs into positions. This module is all the service knows of the
acquisition, and all a replay or a test must provide to drive the service:

- `Epoch`: one superframe's CIRs, aligned like the dataset (`pcc.dataset`): in every link's 90-tap
  window the tap at floor(FP_INDEX / 64) sits at index `first_path_tap`, so a live epoch and a
  recorded frame are the same array and go through the same preprocessing.
- `MeshSpec`: what the mesh delivers (links, window, first-path tap, rate, nodes), to check a
  model against before it serves.
- `EpochSource`: what starts and stops the epochs and reports their health; it hands each epoch
  to an `EpochSink` (the service).
- `AcquisitionHealth` (with `NodeHealth`, `LinkHealth`, `SuperframeHealth`): the typed health
  snapshot, served inside `GET /health` and the WebSocket health message.
- `MeshEvent`: a node or link state change, emitted by the acquisition where it happens.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from pydantic import BaseModel

from pcc.constants import FIRST_PATH_TAP, SUPERFRAME_RATE_HZ, WINDOW_TAPS

# Per-link diagnostics carried with every epoch (and recorded as extra datasets `diag_<name>`).
DIAG_FIELDS: dict[str, np.dtype] = {
    "fp_index": np.dtype(np.uint16),  # FP_INDEX as reported, 10.6 fixed point, absolute taps
    "fp_ampl1": np.dtype(np.uint16),
    "fp_ampl2": np.dtype(np.uint16),
    "fp_ampl3": np.dtype(np.uint16),
    "cir_pwr": np.dtype(np.uint16),
    "rxpacc": np.dtype(np.uint16),
    "std_noise": np.dtype(np.uint16),
    "lde_threshold": np.dtype(np.uint16),
    "window_start_tap": np.dtype(np.int16),
    "rx_timestamp": np.dtype(np.uint64),  # 40-bit DW1000 RX timestamp, ~15.65 ps units
}
#: all of a link's diagnostics as one record: the ring buffer copies a superframe's in one step
DIAG_DTYPE = np.dtype(list(DIAG_FIELDS.items()))


class DiagRecords(Mapping):
    """`Epoch.diag`: name -> (L,) view of one (L,) `DIAG_DTYPE` array, built per epoch at the cost
    of one copy instead of one per field (the ring buffer releases 40 epochs a second)."""

    __slots__ = ("records",)

    def __init__(self, records: np.ndarray) -> None:
        self.records = records

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.records[name]
        except ValueError:
            raise KeyError(name) from None

    def __iter__(self):
        return iter(DIAG_FIELDS)

    def __len__(self) -> int:
        return len(DIAG_FIELDS)


@dataclass(frozen=True)
class Epoch:
    """A superframe: the 14 (L) link CIRs, which of them are fresh, and their diagnostics.

    Attributes
    ----------
    seq : superframe sequence number (the SYNC's).
    t : Unix seconds of the superframe start.
    cir : (L, 90) complex64, DW1000 accumulator units, aligned to the first path.
    link_mask : (L,) bool, True where this superframe's report arrived.
    age_frames : (L,) uint16, superframes since the link's last fresh report (0 = fresh); a link
        that was never seen has the maximum value.
    usable_mask : (L,) bool, True where `cir` holds a measured window (fresh, or held by the
        missing-link policy); False where it is zeros. This is the mask to give the shared
        preprocessing, which fills the False links with the training mean profile.
    degraded : True when any link is stale beyond the hold policy (its window is zeros).
    diag : name -> (L,) array of DIAG_FIELDS, zeros for links without a fresh report.
    t_last_report_monotonic : monotonic time of the last report that went into this epoch (its
        emission time when none did), for latency measurement.
    t_emit_monotonic : when the ring buffer released it.
    complete : every link fresh.
    """

    seq: int
    t: float
    cir: np.ndarray
    link_mask: np.ndarray
    age_frames: np.ndarray
    usable_mask: np.ndarray
    degraded: bool
    diag: Mapping[str, np.ndarray]
    t_last_report_monotonic: float
    t_emit_monotonic: float

    @property
    def complete(self) -> bool:
        return bool(self.link_mask.all())

    @property
    def n_links(self) -> int:
        return int(self.link_mask.sum())


class NodeHealth(BaseModel):
    id: int
    role: str
    url: str
    state: str
    connected: bool
    state_since_s: float  # seconds in the current state
    last_seen: float | None  # Unix seconds of the last byte-stream frame from the node
    last_seen_age_s: float | None
    frames: int
    reports: int
    reports_per_s: float
    heartbeats: int
    bytes_rx: int
    bytes_tx: int
    crc_errors: int
    bytes_skipped: int
    decode_errors: int
    commands_sent: int
    commands_retransmitted: int
    nacks: int
    reconnects: int
    connect_failures: int
    lost_events: int
    firmware_version: str | None = None
    node_tx: int | None = None
    node_rx: int | None = None
    node_rx_errors: int | None = None
    node_overruns: int | None = None
    temperature_c: float | None = None
    supply_v: float | None = None
    last_error: str | None = None


class LinkHealth(BaseModel):
    link: str
    tx: int
    rx: int
    reports: int
    reports_per_s: float
    missing: int  # superframes released without this link's report
    late: int
    duplicate: int
    age_frames: int  # superframes since its last fresh report (65535: never)
    last_seen: float | None  # Unix seconds of the superframe of its last fresh report


class SuperframeHealth(BaseModel):
    rate_hz: float  # epochs released per second, over the last ~2 s
    target_rate_hz: float
    period_s: float
    seq: int | None  # last released superframe
    epochs: int
    complete: int
    degraded: int
    incomplete: int
    skipped_superframes: int  # SYNCs not sent because the loop woke a whole period late
    late_wakeups: int
    reports: int
    late_reports: int
    duplicate_reports: int
    unexpected_reports: int
    ring_overflow: int
    ring_pending: int
    callback_errors: int
    sync_lateness_ms_p50: float  # how late the SYNC rounds left after their deadline (last 2048)
    sync_lateness_ms_p99: float
    running_s: float
    # CPU seconds of the acquisition's own thread since it started, less what the epoch consumers
    # (an inline pipeline) took on it, and theirs: issue 28's "acquisition CPU per superframe"
    acquisition_cpu_s: float = 0.0
    consumers_cpu_s: float = 0.0


class AcquisitionHealth(BaseModel):
    """What the acquisition reports of itself: every node, every link, the superframes."""

    t: float  # Unix seconds of the snapshot
    running: bool
    nodes: list[NodeHealth]
    links: list[LinkHealth]
    superframe: SuperframeHealth

    def node(self, node_id: int) -> NodeHealth:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    def link(self, name: str) -> LinkHealth:
        for li in self.links:
            if li.link == name:
                return li
        raise KeyError(name)


@dataclass(frozen=True)
class MeshEvent:
    """A node's session changed state, or a link went missing or came back.

    kind "node": `subject` is the node id as text, `event` its new state (connecting, configured,
    running, lost); kind "link": `subject` is the link ("0-4"), `event` "missing" (no report for
    longer than the hold policy's `hold_frames`: its window is zeros) or "present" again.
    """

    kind: Literal["node", "link"]
    subject: str
    event: str
    t: float  # Unix seconds
    detail: dict = field(default_factory=dict)


EventCallback = Callable[[MeshEvent], None]


@dataclass(frozen=True)
class MeshSpec:
    """What the mesh delivers, to check a model against: link order, window, first-path tap, rate.

    `first_path_tap` and `rate_hz` None: not known (a hand-fed gateway in a test); the checks that
    need them are skipped and the constants of `pcc.constants` stand in where a number is needed.
    """

    links: tuple[str, ...]
    window_taps: int = WINDOW_TAPS
    first_path_tap: int | None = None
    rate_hz: float | None = None
    nodes: tuple[dict, ...] = ()  # id, role, x, y, z: for the dashboard's room plan

    @property
    def aligned_tap(self) -> int:
        """The window tap at floor(FP_INDEX / 64)."""
        return FIRST_PATH_TAP if self.first_path_tap is None else self.first_path_tap

    @property
    def frame_rate_hz(self) -> float:
        return SUPERFRAME_RATE_HZ if self.rate_hz is None else self.rate_hz

    @classmethod
    def from_config(cls, config) -> MeshSpec:
        """From a `pcc.gateway.acquisition.settings.MeshConfig`."""
        return cls(
            links=tuple(config.links),
            window_taps=int(config.radio.cir_taps),
            first_path_tap=int(config.first_path_tap),
            rate_hz=float(config.superframe_rate_hz),
            nodes=tuple({"id": n.id, "role": n.role, "x": n.x, "y": n.y, "z": n.z} for n in config.nodes),
        )


class EpochSink(Protocol):
    """Where an epoch source delivers (the service's gateway)."""

    def on_epoch(self, epoch: Epoch) -> None:
        """Never blocks: when the pipeline is behind, the newest epoch replaces an older pending one."""

    def on_epoch_waiting(self, epoch: Epoch, timeout_s: float) -> None:
        """Blocks until the pipeline has room: for a recording at full speed, where none may be skipped."""

    def on_event(self, event: MeshEvent) -> None: ...


class EpochSource(Protocol):
    """What the service needs of an acquisition (`pcc.gateway.acquisition.runner.Acquisition`) or a
    recording (`pcc.gateway.acquisition.recording_source.RecordingSource`); the service builds it
    with `source_factory(sink)`."""

    async def start(self) -> None: ...

    async def stop(self) -> None: ...

    def health(self) -> AcquisitionHealth: ...


SourceFactory = Callable[[EpochSink], EpochSource]
