"""A simulated recording as the nodes' registers: one export that node-host and the emulator share.

    python -m pcc.firmware_protocol.emulator.recording export walk.h5 walk.pccrec
    node-host --node-id 4 --recording walk.pccrec            # the C firmware on the host
    pcc emulate --recording walk.pccrec                      # the Python emulator, same air

`pcc simulate` writes HDF5 (CONTRACT.md); the C node-host reads none of it. The export holds,
per superframe and link, what the DW1000 registers would hold for the project's window (cir_taps
= the recording's 90 taps, taps_before_fp = its first_path_tap): the int16 accumulator window, its
start, FP_INDEX, FP_AMPL1-3 and CIR_PWR as the emulator's world reads them back from the quantised
taps (`world.registers_for_window`), RXPACC (= RXPACC_NOSAT), STD_NOISE, LDE_THRESH and whether the
frame was lost. Both ends serve these same numbers, so a gateway fed by six node-host processes
and one fed by the emulator see the same reports; superframe k plays frame k mod n_frames.

Format (little-endian), version 1::

    0   8   magic b"PCCREC01"
    8   u32 n_frames
    12  u16 n_links
    14  u16 n_taps
    16  u16 first_path_tap
    18  u8  n_nodes, u8 reserved
    20      n_nodes x (u8 id, u8 role: 0 transceiver, 1 receiver), n_links x (u8 tx, u8 rx)
    then n_frames x (f32 x, f32 y, u8 present, 3 reserved,
                     n_links x (u8 lost, u8 flags, u16 fp_index, fp_ampl1, fp_ampl2, fp_ampl3,
                                cir_pwr, rxpacc, rxpacc_nosat, std_noise, lde_threshold,
                                window_start_tap, u16 reserved, n_taps x (i16 re, i16 im)))

`flags` is the world's CIR_REPORT flags (bit 0: a tap was clipped to i16), which the emulator sends;
node-host reads real registers, which never clip, and ignores it. A `pcc simulate` file carries no LDE_THRESH; the export fills it with the simulator's detection
threshold, max(lde_noise_multiplier x STD_NOISE, lde_peak_fraction x peak) of the scenario's radio
(0 for a scenario it cannot load). The gateway reads it only into /health diagnostics.
"""

from __future__ import annotations

import argparse
import struct
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcc.firmware_protocol.emulator.world import (
    LinkRegisters,
    LinksAndTruth,
    SimFrame,
    Superframe,
    registers_for_window,
)

MAGIC = b"PCCREC01"
_HEAD = struct.Struct("<8sIHHHBx")
_FRAME_HEAD = np.dtype([("x", "<f4"), ("y", "<f4"), ("present", "u1"), ("_pad", "u1", 3)])
_FIELDS = ("fp_index", "fp_ampl1", "fp_ampl2", "fp_ampl3", "cir_pwr", "rxpacc", "rxpacc_nosat", "std_noise",
           "lde_threshold", "window_start_tap")


def _record_dtype(n_taps: int) -> np.dtype:
    return np.dtype([("lost", "u1"), ("flags", "u1"), *((f, "<u2") for f in _FIELDS), ("_r1", "<u2"),
                     ("taps", "<i2", (n_taps, 2))])


def _frame_dtype(n_links: int, n_taps: int) -> np.dtype:
    return np.dtype([("head", _FRAME_HEAD), ("links", _record_dtype(n_taps), (n_links,))])


@dataclass
class Node:
    id: int
    role: str  # "transceiver" or "receiver", as the simulator's nodes


class RecordingExport:
    """An export read into memory (a structured numpy array over its frames)."""

    def __init__(self, path: str | Path) -> None:
        data = Path(path).read_bytes()
        if len(data) < _HEAD.size or data[:8] != MAGIC:
            raise ValueError(f"{path}: not a recording export (magic {MAGIC!r} expected)")
        _, n_frames, n_links, n_taps, first_path_tap, n_nodes = _HEAD.unpack_from(data)
        off = _HEAD.size
        nodes = np.frombuffer(data, "u1", 2 * n_nodes, off).reshape(-1, 2)
        off += 2 * n_nodes
        pairs = np.frombuffer(data, "u1", 2 * n_links, off).reshape(-1, 2)
        off += 2 * n_links
        dtype = _frame_dtype(n_links, n_taps)
        if len(data) - off != n_frames * dtype.itemsize:
            raise ValueError(f"{path}: {len(data)} bytes, the header announces {off + n_frames * dtype.itemsize}")
        self.frames = np.frombuffer(data, dtype, n_frames, off)
        self.n_taps = int(n_taps)
        self.first_path_tap = int(first_path_tap)
        self.links = [f"{int(t)}-{int(r)}" for t, r in pairs]
        self.nodes = [Node(int(i), "receiver" if role else "transceiver") for i, role in nodes]

    def __len__(self) -> int:
        return len(self.frames)

    def registers(self, index: int) -> list[LinkRegisters]:
        """Frame `index mod n_frames` as the world's per-link registers."""
        rec = self.frames[index % len(self.frames)]["links"]
        return [LinkRegisters(
            taps=np.array(r["taps"], dtype=np.int16), fp_index=int(r["fp_index"]),
            fp_ampl=(int(r["fp_ampl1"]), int(r["fp_ampl2"]), int(r["fp_ampl3"])), cir_pwr=int(r["cir_pwr"]),
            rxpacc=int(r["rxpacc"]), std_noise=int(r["std_noise"]), lde_threshold=int(r["lde_threshold"]),
            window_start_tap=int(r["window_start_tap"]),
            flags=int(r["flags"]),
            lost=bool(r["lost"]),
        ) for r in rec]

    def sim_frame(self, index: int) -> SimFrame:
        """Frame `index mod n_frames` as the world's simulator frame (the stored window as its CIR)."""
        f = self.frames[index % len(self.frames)]
        rec = f["links"]
        taps = rec["taps"].astype(np.float32)
        fp_tap = rec["fp_index"].astype(np.int64) >> 6
        # a window the export clipped (fp_tap < first_path_tap) is shifted back into first-path alignment
        shift = (fp_tap - rec["window_start_tap"].astype(np.int64)) - self.first_path_tap
        cir = (taps[..., 0] + 1j * taps[..., 1]).astype(np.complex64)
        for li in np.flatnonzero(shift):
            cir[li] = np.roll(cir[li], -int(shift[li]))
        present = bool(f["head"]["present"])
        return SimFrame(index=int(index), position=np.array([f["head"]["x"], f["head"]["y"]], dtype=np.float64),
                        cir=cir, fp_index=rec["fp_index"].copy(), rxpacc=rec["rxpacc"].copy(),
                        std_noise=rec["std_noise"].copy(), lde_threshold=rec["lde_threshold"].copy(),
                        lost=rec["lost"].astype(bool), present=present)


class RecordingWorld(LinksAndTruth):
    """The emulator's world (world.World's interface) played from an export: superframe k is frame
    k mod n_frames whatever order the SYNCs come in, so it matches node-host's air exactly."""

    def __init__(self, export: RecordingExport, *, truth_out: str | Path | None = None) -> None:
        self.export = export
        self.source = export  # links, nodes and first_path_tap, as EmulatedMesh reads them
        self.links = list(export.links)
        self.underruns = 0
        self.truth: list[tuple[int, float, float, float]] = []
        self._lock = threading.Lock()
        self._cache: dict[int, Superframe] = {}
        self._rng = np.random.default_rng(0x5EED)
        self._truth_file = open(truth_out, "w") if truth_out is not None else None  # noqa: SIM115 - close()
        if self._truth_file is not None:
            self._truth_file.write("t,x,y\n")

    def superframe(self, seq: int) -> Superframe:
        with self._lock:
            sf = self._cache.get(seq)
            if sf is None:
                frame = self.export.sim_frame(seq)
                sf = Superframe(seq=seq, t_wall_s=time.time(), frame=frame, _regs={})
                self._cache[seq] = sf
                if len(self._cache) > 256:
                    del self._cache[min(self._cache)]
                x, y = (float(frame.position[0]), float(frame.position[1])) if frame.present else (float("nan"),) * 2
                self.truth.append((seq, sf.t_wall_s, x, y))
                if len(self.truth) > 10_000:
                    del self.truth[:1000]
                if self._truth_file is not None:
                    xy = f"{x:.4f},{y:.4f}" if frame.present else ","
                    self._truth_file.write(f"{sf.t_wall_s:.6f},{xy}\n")
            return sf

    def registers(self, sf: Superframe, cir_taps: int, taps_before_fp: int) -> list[LinkRegisters]:
        """The stored registers for the export's own window; another window is cut from the stored
        taps as the world would (taps it does not hold are noise of the link's STD_NOISE)."""
        key = (cir_taps, taps_before_fp)
        with self._lock:
            regs = sf._regs.get(key)
            if regs is None:
                if key == (self.export.n_taps, self.export.first_path_tap):
                    regs = self.export.registers(sf.seq)
                else:
                    regs = registers_for_window(sf.frame, self.export.first_path_tap, cir_taps, taps_before_fp, self._rng)
                sf._regs[key] = regs
            return regs

    def close(self) -> None:
        with self._lock:
            if self._truth_file is not None:
                self._truth_file.close()
                self._truth_file = None


def _lde_threshold(scenario: str, std_noise: np.ndarray, cir: np.ndarray) -> np.ndarray:
    """The simulator's LDE threshold rule (simulator/mesh.py, `_detect`) on the stored window."""
    try:
        from pcc.simulator import load_scenario

        radio = load_scenario(scenario).radio
    except Exception:  # noqa: BLE001 - an unknown scenario: no threshold to report
        return np.zeros(std_noise.shape, np.uint16)
    peak = np.abs(cir).max(axis=-1)
    thr = np.maximum(radio.lde_noise_multiplier * std_noise.astype(np.float64), radio.lde_peak_fraction * peak)
    return np.clip(np.rint(thr), 0, 65535).astype(np.uint16)


def export(h5_path: str | Path, out_path: str | Path, *, frames: int | None = None) -> int:
    """Write the export of a `pcc simulate` recording (its first `frames` frames); returns how many."""
    from pcc.dataset import read_recording

    rec = read_recording(h5_path, slice(0, frames) if frames else None)
    meta = rec.meta
    n, n_links, n_taps = rec.cir.shape
    need = ("link_lost", "fp_index", "rxpacc", "std_noise")
    missing = [k for k in need if k not in rec.extras]
    if missing:
        raise ValueError(f"{h5_path} lacks {', '.join(missing)}: export a recording written by `pcc simulate`")
    lost = np.asarray(rec.extras["link_lost"], bool)
    std_noise = np.asarray(rec.extras["std_noise"], np.uint16)
    lde = _lde_threshold(meta.scenario, std_noise, rec.cir)
    position = rec.position if rec.position is not None else np.full((n, 2), np.nan, np.float32)
    present = rec.present_mask()
    out = np.zeros(n, _frame_dtype(n_links, n_taps))
    rng = np.random.default_rng(0x5EED)
    for k in range(n):
        frame = SimFrame(index=k, position=position[k], cir=rec.cir[k], fp_index=np.asarray(rec.extras["fp_index"][k]),
                         rxpacc=np.asarray(rec.extras["rxpacc"][k]), std_noise=std_noise[k], lde_threshold=lde[k],
                         lost=lost[k])
        regs = registers_for_window(frame, meta.first_path_tap, n_taps, meta.first_path_tap, rng)
        head = out[k]["head"]
        head["x"], head["y"] = (0.0, 0.0) if not present[k] else (float(position[k][0]), float(position[k][1]))
        head["present"] = bool(present[k])
        links = out[k]["links"]
        for li, r in enumerate(regs):
            row = links[li]
            row["lost"] = r.lost
            row["flags"] = r.flags
            for name, value in zip(_FIELDS, (r.fp_index, *r.fp_ampl, r.cir_pwr, r.rxpacc, r.rxpacc, r.std_noise,
                                              r.lde_threshold, r.window_start_tap), strict=True):
                row[name] = value
            row["taps"] = r.taps
    pairs = [tuple(int(v) for v in link.split("-")) for link in meta.links]
    nodes = [(int(nd.id), 1 if nd.role == "receiver" else 0) for nd in meta.nodes]
    with open(out_path, "wb") as f:
        f.write(_HEAD.pack(MAGIC, n, n_links, n_taps, meta.first_path_tap, len(nodes)))
        f.write(bytes(v for pair in nodes for v in pair))
        f.write(bytes(v for pair in pairs for v in pair))
        f.write(out.tobytes())
    return n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="export a `pcc simulate` recording for node-host and `pcc emulate`")
    sub = parser.add_subparsers(dest="command", required=True)
    ex = sub.add_parser("export", help="HDF5 recording -> register export")
    ex.add_argument("recording", type=Path)
    ex.add_argument("out", type=Path)
    ex.add_argument("--frames", type=int, default=None, help="only the first N superframes")
    args = parser.parse_args(argv)
    n = export(args.recording, args.out, frames=args.frames)
    print(f"wrote {args.out}: {n} superframes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
