"""The shipped model's accuracy as docs/results.md states it, with the tolerance written beside each figure.

docs/results.md's localisation table has rows `| PCC, shipped ... | P1 | 0.162 (±0.10) | 0.279 (±0.25) | ...`:
the figure `make model` measured on a 5-minute recording, and how far a short fresh recording
may stray from it (README.md's headline table repeats the figures; `make figures` and
tests/common/test_check_figures.py hold the two to each other). The default suite re-measures
those rows (tests/models/test_pretrained.py offline, tests/gateway/api/test_e2e.py through the
gateway), so a retrained model or a changed simulator cannot leave the documents behind.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results.md"
_ROW = re.compile(r"^\| PCC, shipped[^|]*\| (P\d) \| ([\d.]+) \(±([\d.]+)\) \| ([\d.]+) \(±([\d.]+)\) \|")


@dataclass(frozen=True)
class Claim:
    person: str
    mae_m: float
    mae_tolerance_m: float
    ce90_m: float
    ce90_tolerance_m: float


def shipped_claims(results: Path = RESULTS) -> dict[str, Claim]:
    """person -> the stated figure for the shipped model in the training room."""
    out = {}
    for line in results.read_text().splitlines():
        m = _ROW.match(line)
        if m:
            out[m[1]] = Claim(m[1], float(m[2]), float(m[3]), float(m[4]), float(m[5]))
    return out
