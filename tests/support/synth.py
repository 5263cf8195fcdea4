"""A small synthetic recording whose CIR depends on where a person stands.

Not the simulator: a stand-in with the dataset format's shapes, so that the models' tests run
without it. Each link has a direct path at `first_path_tap` and a person-reflected bump delayed
by the excess path length |p - tx| + |p - rx| - |tx - rx| (0.3 m per tap), with a random common
phase per report and some noise. Velocity is the walk's derivative plus noise, like PDR.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pcc.dataset import NodeInfo, RecordingMeta, RecordingWriter

NODES = [
    NodeInfo(0, "transceiver", 0.0, 0.0, 1.0),
    NodeInfo(1, "transceiver", 6.0, 0.0, 1.0),
    NodeInfo(2, "transceiver", 6.0, 5.0, 1.0),
    NodeInfo(3, "transceiver", 0.0, 5.0, 1.0),
    NodeInfo(4, "receiver", 3.0, -0.5, 1.0),
    NodeInfo(5, "receiver", 3.0, 5.5, 1.0),
]
LINKS = "0-1 0-2 0-3 1-2 1-3 2-3 0-4 0-5 1-4 1-5 2-4 2-5 3-4 3-5".split()
FIRST_PATH_TAP = 10


def walk(n: int, rate_hz: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth walk inside [1, 5] x [1, 4]: a sum of slow sinusoids."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    pos = np.zeros((n, 2))
    for axis, (centre, half) in enumerate(((3.0, 2.0), (2.5, 1.5))):
        freqs = rng.uniform(0.01, 0.06, 3)
        phases = rng.uniform(0, 2 * np.pi, 3)
        wave = sum(np.sin(2 * np.pi * f * t + ph) for f, ph in zip(freqs, phases, strict=True)) / 3
        pos[:, axis] = centre + half * wave
    vel = np.gradient(pos, t, axis=0)
    return t, pos, vel


def make_recording(
    path: Path, *, seconds: float = 60.0, rate_hz: float = 40.0, seed: int = 0, velocity: bool = True, position: bool = True,
    chunk_frames: int = 4000, empty: bool = False,
) -> Path:
    """Write the recording chunk by chunk, so long ones (the memory benchmark) never sit in memory.
    `empty`: nobody in the room (no reflected bump; write it without position or velocity)."""
    n = int(seconds * rate_hz)
    rng = np.random.default_rng(seed + 100)
    t, pos, vel = walk(n, rate_hz, seed)
    noisy_vel = (vel + rng.normal(0, 0.05, vel.shape)).astype(np.float32)
    xy = {node.id: np.array([node.x, node.y]) for node in NODES}
    taps = np.arange(90)
    direct = 1000.0 * np.exp(-0.5 * ((taps - FIRST_PATH_TAP) / 1.2) ** 2)
    meta = RecordingMeta(links=LINKS, first_path_tap=FIRST_PATH_TAP, rate_hz=rate_hz, scenario="synthetic", seed=seed, nodes=NODES)
    extra = {"fp_index": ((len(LINKS),), np.uint16)}  # every window cut on a whole tap: FP_INDEX % 64 == 0
    with RecordingWriter(path, meta, with_position=position, with_velocity=velocity, chunk_frames=chunk_frames,
                         extra_datasets=extra) as writer:
        for start in range(0, n, chunk_frames):
            sl = slice(start, min(n, start + chunk_frames))
            p = pos[sl]
            m = len(p)
            cir = np.zeros((m, len(LINKS), 90), np.complex64)
            for i, link in enumerate(LINKS):
                a, b = (xy[int(s)] for s in link.split("-"))
                excess = np.linalg.norm(p - a, axis=1) + np.linalg.norm(p - b, axis=1) - np.linalg.norm(a - b)
                delay = FIRST_PATH_TAP + 1.0 + excess / 0.3
                bump = (0.0 if empty else 400.0) / (1 + excess)[:, None] * np.exp(-0.5 * ((taps[None] - delay[:, None]) / 1.5) ** 2)
                mag = direct[None] + bump + rng.normal(0, 10.0, (m, 90))
                phase = np.exp(1j * rng.uniform(0, 2 * np.pi, (m, 1)))
                cir[:, i] = (np.abs(mag) * phase).astype(np.complex64)
            arrays = {"cir": cir, "t": 1.7e9 + t[sl], "fp_index": np.full((m, len(LINKS)), 64 * 700, np.uint16)}
            if position:
                arrays["position"] = p.astype(np.float32)
            if velocity:
                arrays["velocity"] = noisy_vel[sl]
            writer.append(**arrays)
    return path
