"""The shipped model's accuracy as README.md claims it, with the tolerance written beside each figure.

README's localisation table has rows `| PCC, shipped ... | P1 | 0.268 (±0.15) | 0.472 (±0.30) | ...`:
the figure `make model` measured on a 5-minute recording, and how far a short fresh recording
may stray from it. The default suite re-measures those rows (tests/models/test_pretrained.py
offline, tests/gateway/api/test_e2e.py through the gateway), so a retrained model or a changed
simulator cannot leave the README behind.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
_ROW = re.compile(r"^\| PCC, shipped[^|]*\| (P\d) \| ([\d.]+) \(±([\d.]+)\) \| ([\d.]+) \(±([\d.]+)\) \|")


@dataclass(frozen=True)
class Claim:
    person: str
    mae_m: float
    mae_tolerance_m: float
    ce90_m: float
    ce90_tolerance_m: float


def shipped_claims(readme: Path = README) -> dict[str, Claim]:
    """person -> the README's claim for the shipped model in the training room."""
    out = {}
    for line in readme.read_text().splitlines():
        m = _ROW.match(line)
        if m:
            out[m[1]] = Claim(m[1], float(m[2]), float(m[3]), float(m[4]), float(m[5]))
    return out
