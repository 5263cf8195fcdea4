"""One simulated world shared by all emulated nodes: each superframe's reports computed once.

The world walks the person one frame per new superframe sequence number the gateway sends
(SYNC), asks the simulator for that frame's 14 link reports, and turns them into what the chip's
registers would hold for a given CIR window: int16 accumulator taps (rounded, saturated),
FP_INDEX, FP_AMPL1-3 read back from those taps, CIR_PWR, RXPACC, STD_NOISE, LDE threshold.
A producer thread keeps a second or so of frames computed ahead, so a SYNC never waits for
the simulator.
"""

from __future__ import annotations

import csv
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from pcc.constants import SUPERFRAME_RATE_HZ
from pcc.firmware_protocol.wire.messages import MAX_TAPS, CirFlags


class ReportSource(Protocol):
    """What the world needs from the simulator (docs/ARCHITECTURE.md, `MeshSimulator`)."""

    links: list[str]
    nodes: list[Any]
    first_path_tap: int

    def walker(self, rate_hz: float = SUPERFRAME_RATE_HZ) -> Any: ...

    def reports(self, walk: Any) -> Any: ...


@dataclass
class SimFrame:
    """One frame of the simulator's output, all arrays over the links."""

    index: int
    position: np.ndarray  # (2,) metres
    cir: np.ndarray  # (L, W) complex64, first path at source.first_path_tap
    fp_index: np.ndarray  # (L,) 10.6
    rxpacc: np.ndarray
    std_noise: np.ndarray
    lde_threshold: np.ndarray
    lost: np.ndarray  # (L,) bool
    present: bool = True  # the walker is in the room (the truth row has an empty x,y otherwise)
    people: int = 1  # how many people are in the room (the walker and the others who are in)


@dataclass
class LinkRegisters:
    """A link's chip registers for one window configuration (no superframe seq, no timestamp)."""

    taps: np.ndarray  # (N, 2) int16
    fp_index: int
    fp_ampl: tuple[int, int, int]
    cir_pwr: int
    rxpacc: int
    std_noise: int
    lde_threshold: int
    window_start_tap: int
    flags: int
    lost: bool


@dataclass
class Superframe:
    seq: int
    t_wall_s: float  # time.time() at the first SYNC receipt
    frame: SimFrame
    _regs: dict  # (cir_taps, taps_before_fp) -> list[LinkRegisters]


def registers_for_window(frame: SimFrame, sim_fp_tap: int, cir_taps: int, taps_before_fp: int,
                         rng: np.random.Generator, gain: float = 1.0) -> list[LinkRegisters]:
    """Vectorised over links: the window the node would read, quantised like register 0x25.

    Taps the simulator did not model (outside its window) are filled with accumulator noise of
    the link's STD_NOISE, which is what a real window holds before the first path.
    """
    n_links, width = frame.cir.shape
    fp_tap = frame.fp_index.astype(np.int64) >> 6
    start = np.clip(fp_tap - taps_before_fp, 0, MAX_TAPS - cir_taps)
    fp_in_win = fp_tap - start
    idx = np.arange(cir_taps)[None, :] - fp_in_win[:, None] + sim_fp_tap
    valid = (idx >= 0) & (idx < width)
    sigma = frame.std_noise.astype(np.float64)[:, None]
    win = (rng.standard_normal((n_links, cir_taps)) + 1j * rng.standard_normal((n_links, cir_taps))) * sigma
    rows = np.broadcast_to(np.arange(n_links)[:, None], idx.shape)
    win[valid] = frame.cir[rows[valid], idx[valid]] * gain
    iq = np.rint(np.stack([win.real, win.imag], axis=-1))
    clipped = np.clip(iq, -32768, 32767)
    saturated = np.any(clipped != iq, axis=(1, 2))
    taps = clipped.astype(np.int16)
    mag = np.hypot(clipped[..., 0], clipped[..., 1])
    out = []
    for li in range(n_links):
        k = int(fp_in_win[li])
        amps = tuple(int(min(round(float(mag[li, k + o])), 0xFFFF)) if 0 <= k + o < cir_taps else 0
                     for o in (3, 2, 1))
        pwr = int(min(round(float((mag[li, max(k, 0) : k + 16] ** 2).sum()) / 2**17), 0xFFFF))
        flags = int(CirFlags.SATURATED) if saturated[li] else 0
        out.append(LinkRegisters(
            taps=taps[li], fp_index=int(frame.fp_index[li]), fp_ampl=amps, cir_pwr=pwr,
            rxpacc=int(frame.rxpacc[li]), std_noise=int(frame.std_noise[li]),
            lde_threshold=int(frame.lde_threshold[li]), window_start_tap=int(start[li]), flags=flags,
            lost=bool(frame.lost[li]),
        ))
    return out


class LinksAndTruth:
    """What every world shares: its links by name, and the truth file it writes under `_lock`."""

    links: list[str]
    _lock: threading.Lock
    _truth_file: Any

    def link_index(self, tx: int, rx: int) -> int | None:
        """Index of link tx-rx, or of rx-tx (the channel is reciprocal), or None."""
        for name in (f"{tx}-{rx}", f"{rx}-{tx}"):
            if name in self.links:
                return self.links.index(name)
        return None

    def flush(self) -> None:
        with self._lock:
            if self._truth_file is not None:
                self._truth_file.flush()


class World(LinksAndTruth):
    """Shared by all nodes of one mesh. Thread-safe: nodes call `superframe` from the I/O thread."""

    def __init__(self, source: ReportSource, *, rate_hz: float = SUPERFRAME_RATE_HZ, seed: int = 0,
                 truth_out: str | Path | None = None, chunk_frames: int = 20, ahead_frames: int = 80,
                 gain: float = 1.0) -> None:
        self.source = source
        self.links = list(source.links)
        self.rate_hz = rate_hz
        self.gain = gain
        self._rng = np.random.default_rng(seed + 0x5EED)
        self._lock = threading.Lock()
        self._cache: OrderedDict[int, Superframe] = OrderedDict()
        self._frames: queue.Queue[SimFrame] = queue.Queue(maxsize=max(ahead_frames // chunk_frames, 1))
        self._chunk = chunk_frames
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._walker = source.walker(rate_hz=rate_hz)
        self._pending: list[SimFrame] = []
        self.underruns = 0  # SYNCs that had to wait for the simulator
        self.truth: list[tuple[int, float, float, float, int]] = []  # (seq, t, x, y, people), the last 10 000
        self._truth_file = None
        self._truth_writer = None
        self._truth_flushed = 0.0
        if truth_out is not None:
            self._truth_file = open(truth_out, "w", newline="")  # noqa: SIM115 - closed in close()
            self._truth_writer = csv.writer(self._truth_file)
            self._truth_writer.writerow(["t", "x", "y", "people"])
            self._truth_file.flush()
        self._thread = threading.Thread(target=self._produce, name="pcc-emulator-world", daemon=True)
        self._thread.start()

    # -- producer ----------------------------------------------------------------------------
    def _produce(self) -> None:
        index = 0
        try:
            while not self._stop.is_set():
                walk = self._walker.next(self._chunk)
                rep = self.source.reports(walk)
                present = getattr(rep, "present", None)
                if present is None:
                    present = np.ones(len(walk.position), dtype=bool)
                people = getattr(rep, "people", None)
                if people is None:
                    people = present.astype(np.uint8)
                frames = []
                for k in range(len(walk.position)):
                    frames.append(SimFrame(
                        index=index + k, position=np.asarray(walk.position[k], dtype=np.float64),
                        cir=np.asarray(rep.cir[k]), fp_index=np.asarray(rep.fp_index[k]),
                        rxpacc=np.asarray(rep.rxpacc[k]), std_noise=np.asarray(rep.std_noise[k]),
                        lde_threshold=np.asarray(rep.lde_threshold[k]), lost=np.asarray(rep.lost[k]),
                        present=bool(present[k]), people=int(people[k]),
                    ))
                index += len(frames)
                while not self._stop.is_set():
                    try:
                        self._frames.put(frames, timeout=0.2)
                        break
                    except queue.Full:
                        continue
        except BaseException as exc:  # noqa: BLE001 - surfaced by superframe()
            self._error = exc

    def _next_frame(self) -> SimFrame:
        if not self._pending:
            try:
                self._pending = list(self._frames.get_nowait())
            except queue.Empty:
                self.underruns += 1
                while True:
                    if self._error is not None:
                        raise RuntimeError(f"the simulator failed: {self._error!r}") from self._error
                    try:
                        self._pending = list(self._frames.get(timeout=0.5))
                        break
                    except queue.Empty:
                        continue
        return self._pending.pop(0)

    # -- consumers ---------------------------------------------------------------------------
    def superframe(self, seq: int) -> Superframe:
        """The superframe `seq`; the first call for a new seq advances the walk by one frame and
        stamps (and writes) its truth at this instant."""
        with self._lock:
            sf = self._cache.get(seq)
            if sf is not None:
                return sf
            frame = self._next_frame()
            t = time.time()
            sf = Superframe(seq=seq, t_wall_s=t, frame=frame, _regs={})
            self._cache[seq] = sf
            while len(self._cache) > 256:
                self._cache.popitem(last=False)
            x, y = (float(frame.position[0]), float(frame.position[1])) if frame.present else (float("nan"),) * 2
            self.truth.append((seq, t, x, y, frame.people))
            if len(self.truth) > 10_000:
                del self.truth[:1000]
            if self._truth_writer is not None:
                # nobody in the room: an empty x,y (docs/contract.md)
                xy = [f"{x:.4f}", f"{y:.4f}"] if frame.present else ["", ""]
                self._truth_writer.writerow([f"{t:.6f}", *xy, frame.people])
                if t - self._truth_flushed >= 0.2:
                    self._truth_file.flush()
                    self._truth_flushed = t
            return sf

    def registers(self, sf: Superframe, cir_taps: int, taps_before_fp: int) -> list[LinkRegisters]:
        key = (cir_taps, taps_before_fp)
        with self._lock:
            regs = sf._regs.get(key)
            if regs is None:
                regs = registers_for_window(sf.frame, self.source.first_path_tap, cir_taps, taps_before_fp,
                                            self._rng, self.gain)
                sf._regs[key] = regs
            return regs

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            if self._truth_file is not None:
                self._truth_file.flush()
                self._truth_file.close()
                self._truth_file = None
                self._truth_writer = None
