"""A short simulated recording and the shipped model quantised on it, for the int8 tests of the
models and of the gateway (quantisation takes a few seconds, so each test module does it once)."""

from __future__ import annotations

from pathlib import Path

from pcc.models.quantize import quantize_model_dir

CALIBRATION_FRAMES = 200


def simulated_recording(path: Path, *, person: str = "P0", minutes: float = 0.25, seed: int = 3) -> Path:
    from pcc.dataset import write_recording
    from pcc.simulator import load_person, load_scenario, simulate_recording

    write_recording(path, simulate_recording(load_scenario("office"), load_person(person), minutes=minutes, seed=seed,
                                             pdr=False))
    return path


def quantized(model: Path, recording: Path, out: Path) -> Path:
    quantize_model_dir(model, recording, out, frames=CALIBRATION_FRAMES)
    return out
