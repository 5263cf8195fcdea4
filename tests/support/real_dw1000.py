"""The real DW1000 captures in ../shared/real-dw1000/ (read from there, never copied into the repo)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from tests.support.require import require

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "real-dw1000"
LOS = ["2m_loscalibration_c3.csv", "4.55m_los_c3.csv", "8.41m_los_c3.csv"]
NLOS = "12.79m_nlos_c3.csv"


def load_capture(name: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(captures, 1016) accumulator magnitudes and the register columns of one capture file."""
    path = REAL / name
    require("real-dw1000", path.exists(), f"the real DW1000 captures, expected at {REAL}")
    rows = list(csv.DictReader(path.open()))
    cols = [f"CIR{i}" for i in range(1016)]
    cir = np.array([[float(r[c]) for c in cols] for r in rows])
    num = {k: np.array([int(float(r[k])) for r in rows]) for k in
           ("FP_INDEX", "FP_AMPL1", "FP_AMPL2", "FP_AMPL3", "RXPACC", "STD_NOISE", "MAX_NOISE")}
    return cir, num
