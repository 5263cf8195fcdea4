"""Rerun the fast stated figures and fail when one moved past its tolerance: `make figures`.

Each figure names the document that states it (docs/results.md, where every figure lives with its
command and commit, or README.md's headline table, which repeats a few) and the table row there
(a regular expression whose first group is the stated number, so a document edited without
re-measuring is caught too), the command that measures it, and how far the measurement may stray.
The tolerances are listed in docs/results.md ("Checked by `make figures`"). Deterministic figures
(seeded simulations, the shipped model) get tight tolerances; timings on a shared machine get wide
ones and only fail on a collapse, not on a busy neighbour.

    .venv/bin/python bench/check_figures.py [--only NAME ...] [--work DIR]

Prints one line per figure (stated, measured, tolerance, OK/MOVED), then one JSON object; exit
status 1 when any moved, 2 when its document no longer states one.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results.md"
PCC = [sys.executable, "-m", "pcc.cli"]


@dataclass(frozen=True)
class Figure:
    name: str
    row: str  # regex anchored to one table row of `doc`; group 1 is the stated number (commas allowed)
    measure: Callable[[Path], float]
    abs_tol: float = 0.0
    rel_tol: float = 0.0
    lower_bound_only: bool = False  # timings: fail only when the measurement falls below stated * (1 - rel_tol)
    doc: Path = RESULTS  # the document that states it

    def stated(self, text: str) -> float | None:
        m = re.search(self.row, text)
        return None if m is None else float(m.group(1).replace(",", ""))

    def moved(self, stated: float, measured: float) -> bool:
        tol = max(self.abs_tol, self.rel_tol * abs(stated))
        if self.lower_bound_only:
            return measured < stated - tol
        return abs(measured - stated) > tol


def _run(cmd: list[str], work: Path) -> str:
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()[-500:]}")
    return r.stdout


@cache
def _calibration_table(work: Path) -> dict[str, float]:
    """`python -m pcc.simulator.calibration`: the simulated column of each row."""
    out = _run([sys.executable, "-m", "pcc.simulator.calibration"], work)
    rows = {}
    for line in out.splitlines():  # | statistic | 2m | 4.55m | 8.41m | LOS, all | sim LOS | blocked | sim blocked |
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0] not in rows:
            try:
                rows[cells[0]] = float(cells[5])
            except ValueError:
                continue
    return rows


def _calibration(row: str) -> Callable[[Path], float]:
    return lambda work: _calibration_table(work)[row]


@cache
def _recording(work: Path, person: str, seed: int, minutes: float, scenario: str = "office") -> Path:
    """The test recordings `models/make_model.sh` evaluates on (same person, seed, length), in the
    office or another scenario (`office-lively`: issue 33's lively end)."""
    path = work / f"{scenario}-{person}-{seed}-{minutes}.h5"
    if not path.exists():
        _run([*PCC, "simulate", "--out", str(path), "--person", person, "--minutes", str(minutes), "--seed", str(seed),
              "--scenario", scenario, "--quiet"], work)
    return path


@cache
def _evaluate(work: Path, person: str, seed: int, scenario: str = "office") -> dict:
    """`pcc evaluate` of the shipped model; outside the training room with that room's own empty
    room (one simulated minute, seed 100), as the gateway subtracts once it has captured it."""
    room = [] if scenario == "office" else ["--empty-room", str(_recording(work, "none", 100, 1.0, scenario))]
    out = _run([*PCC, "evaluate", "--model", str(ROOT / "models" / "pretrained"),
                "--data", str(_recording(work, person, seed, 5.0, scenario)), *room], work)
    return json.loads(out.strip().splitlines()[-1])


def _shipped(person: str, seed: int, key: str, scenario: str = "office") -> Callable[[Path], float]:
    return lambda work: float(_evaluate(work, person, seed, scenario)[key])


HEADLINE = " (README headline)"  # the suffix of a figure README.md repeats from docs/results.md


def _headline(metric: str, person: str) -> str:
    """README.md's headline row for `metric`, both people in one cell ("0.162 / 0.164 m"): `person`'s is group 1."""
    p1, p2 = (r"([\d.]+)", r"[\d.]+") if person == "P1" else (r"[\d.]+", r"([\d.]+)")
    return rf"\| {metric}, people never seen in training \(P1 / P2\) \| {p1} / {p2} m \|"

FIGURES = [
    Figure("simulator peak", r"\| peak \(accumulator units\) \| [^|]* \| (\d+) \(",
           _calibration("peak (accumulator units)"), rel_tol=0.02),
    Figure("simulator STD_NOISE", r"\| STD_NOISE \| [\d.]+ \| ([\d.]+) \|", _calibration("STD_NOISE"), rel_tol=0.05),
    Figure("simulator peak after FP", r"\| peak after FP_INDEX/64 \(taps\), mean / sd \| [\d.]+ / [\d.]+ \| ([\d.]+) /",
           _calibration("peak after FP_INDEX/64 (taps), mean"), abs_tol=0.05),
    Figure("simulator tail power", r"\| tail power, taps \+20\.\.\+60 \| -?[\d.]+ dB \| (-?[\d.]+) dB \|",
           _calibration("tail power, taps +20..+60 (dB re peak)"), abs_tol=0.3),
    Figure("shipped model MAE, P1", r"\| PCC, shipped `lite` model \([^)]*\) \| P1 \| ([\d.]+)[ (]",
           _shipped("P1", 1, "mae_m"), abs_tol=0.01),
    Figure("shipped model CE90, P1", r"\| PCC, shipped `lite` model \([^)]*\) \| P1 \| [\d.]+[^|]*\| ([\d.]+)[ (]",
           _shipped("P1", 1, "ce90_m"), abs_tol=0.02),
    Figure("shipped model MAE, P2", r"\| PCC, shipped `lite` model \([^)]*\) \| P2 \| ([\d.]+)[ (]",
           _shipped("P2", 2, "mae_m"), abs_tol=0.01),
    Figure("shipped model CE90, P2", r"\| PCC, shipped `lite` model \([^)]*\) \| P2 \| [\d.]+[^|]*\| ([\d.]+)[ (]",
           _shipped("P2", 2, "ce90_m"), abs_tol=0.02),
    Figure("shipped model MAE, lively office, P1", r"\| shipped model, the lively office \([^)]*\) \| P1 / P2 \| ([\d.]+) /",
           _shipped("P1", 1, "mae_m", "office-lively"), abs_tol=0.01),
    Figure("shipped model MAE, lively office, P2", r"\| shipped model, the lively office \([^)]*\) \| P1 / P2 \| [\d.]+ / ([\d.]+) \|",
           _shipped("P2", 2, "mae_m", "office-lively"), abs_tol=0.01),
    # README.md's headline table repeats them
    Figure(f"shipped model MAE, P1{HEADLINE}", _headline("MAE", "P1"), _shipped("P1", 1, "mae_m"), abs_tol=0.01, doc=README),
    Figure(f"shipped model CE90, P1{HEADLINE}", _headline("CE90", "P1"), _shipped("P1", 1, "ce90_m"), abs_tol=0.02,
           doc=README),
    Figure(f"shipped model MAE, P2{HEADLINE}", _headline("MAE", "P2"), _shipped("P2", 2, "mae_m"), abs_tol=0.01, doc=README),
    Figure(f"shipped model CE90, P2{HEADLINE}", _headline("CE90", "P2"), _shipped("P2", 2, "ce90_m"), abs_tol=0.02,
           doc=README),
]


def read_docs(figures: list[Figure]) -> dict[Path, str]:
    return {doc: doc.read_text() for doc in {f.doc for f in figures}}


def check(figures: list[Figure], texts: Mapping[Path, str], work: Path) -> tuple[list[dict], int]:
    """Each figure's stated number (from `texts`, document -> its text) against a fresh measurement."""
    rows, status = [], 0
    for fig in figures:
        doc = fig.doc.relative_to(ROOT) if fig.doc.is_relative_to(ROOT) else fig.doc
        stated = fig.stated(texts[fig.doc])
        if stated is None:
            rows.append({"figure": fig.name, "doc": str(doc), "status": "NOT STATED"})
            status = max(status, 2)
            continue
        measured = fig.measure(work)
        moved = fig.moved(stated, measured)
        tol = f"{'>=' if fig.lower_bound_only else '+-'}{max(fig.abs_tol, fig.rel_tol * abs(stated)):g}"
        rows.append({"figure": fig.name, "doc": str(doc), "stated": stated, "measured": round(measured, 4),
                     "tolerance": tol, "status": "MOVED" if moved else "OK"})
        status = max(status, 1 if moved else 0)
    return rows, status


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="figure names (substrings) to check")
    ap.add_argument("--work", type=Path, default=None, help="scratch folder for recordings (default: a temporary one)")
    args = ap.parse_args(argv)
    figures = [f for f in FIGURES if not args.only or any(s.lower() in f.name.lower() for s in args.only)]
    with tempfile.TemporaryDirectory(prefix="pcc-figures-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows, status = check(figures, read_docs(figures), work)
    for r in rows:
        print(f"{r['status']:>10}  {r['figure']} ({r['doc']}): stated {r.get('stated')}, measured {r.get('measured')}"
              f" ({r.get('tolerance', '')})")
    print(json.dumps({"figures": rows, "moved": sum(r["status"] == "MOVED" for r in rows)}))
    return status


if __name__ == "__main__":
    sys.exit(main())
