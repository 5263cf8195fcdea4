"""Figures docs/results.md quotes: how weak the passive signal is, how fast the simulator runs.

    python -m pcc.simulator.stats passive [--seconds 60] [--seed 0]   # per person, both energies
    python -m pcc.simulator.stats pdr [--minutes 5] [--seed 0]        # foot-PDR errors over 10 s
    python -m pcc.simulator.stats speed [--minutes 2]                 # simulated s per wall s
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcc.simulator.mesh import MeshSimulator


@dataclass
class PassiveSignal:
    """Median over frames and links of the person's share of the window energy, in dB.

    complex_db: |CIR - empty-room CIR|^2 / |CIR|^2, before the per-report phase and noise;
    magnitude_db: (|CIR| - |empty-room CIR|)^2 / |CIR|^2: what a network fed magnitudes sees.
    """

    complex_db: float
    magnitude_db: float
    complex_p10_db: float
    complex_p90_db: float
    frames: int


def passive_signal(person: str = "P0", seconds: float = 60.0, seed: int = 0, scenario: str = "office") -> PassiveSignal:
    sim = MeshSimulator(scenario, person, seed=seed)
    walk = sim.walker().next(int(seconds * 40))
    rep = sim.reports(walk, with_clean=True)
    total = np.sum(np.abs(rep.clean) ** 2, axis=2)
    cplx = np.sum(np.abs(rep.clean - rep.empty) ** 2, axis=2) / total
    mag = np.sum((np.abs(rep.clean) - np.abs(rep.empty)) ** 2, axis=2) / total
    db = 10 * np.log10(cplx)
    return PassiveSignal(
        complex_db=float(np.median(db)),
        magnitude_db=float(10 * np.log10(np.median(mag))),
        complex_p10_db=float(np.percentile(db, 10)),
        complex_p90_db=float(np.percentile(db, 90)),
        frames=len(walk),
    )


def pdr_errors(person: str = "P0", minutes: float = 5.0, seed: int = 0, window_s: float = 10.0) -> dict[str, float]:
    """Integrated foot-PDR error over `window_s` windows: against the true foot displacement (what
    foot-PDR studies report) and against the body's (what a user of `velocity` meets)."""
    sim = MeshSimulator("office", person, seed=seed)
    walk = sim.walker().next(int(minutes * 60 * 40))
    v = sim.pdr_velocity(walk).astype(float)
    foot = sim._pdr.foot_velocity_
    n = int(window_s * 40)
    starts = np.arange(0, len(walk) - n, n // 2)
    est = np.array([v[s : s + n].sum(axis=0) / 40 for s in starts])
    true_foot = np.array([foot[s : s + n].sum(axis=0) / 40 for s in starts])
    true_body = walk.position[starts + n] - walk.position[starts]
    e_foot = np.linalg.norm(est - true_foot, axis=1)
    e_body = np.linalg.norm(est - true_body, axis=1)
    return {
        "foot_median_m": float(np.median(e_foot)), "foot_p90_m": float(np.percentile(e_foot, 90)),
        "body_median_m": float(np.median(e_body)), "body_p90_m": float(np.percentile(e_body, 90)),
        "scale_error_pct": 100 * (sim._pdr.scale - 1.0),
        "heading_drift_dpm": float(np.degrees(sim._pdr.drift_rad_per_s) * 60),
    }


def speed(minutes: float = 2.0, person: str = "P0", seed: int = 0) -> tuple[float, float]:
    """(wall seconds, simulated seconds per wall second) of writing a recording to a temp file."""
    from pcc.simulator.recording import write_simulation

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        sim = MeshSimulator("office", person, seed=seed)
        write_simulation(Path(tmp) / "speed.h5", sim, minutes)
        wall_s = time.perf_counter() - t0
    return wall_s, minutes * 60.0 / wall_s


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m pcc.simulator.stats")
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("passive")
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=0)
    d = sub.add_parser("pdr")
    d.add_argument("--minutes", type=float, default=5.0)
    d.add_argument("--seed", type=int, default=0)
    s = sub.add_parser("speed")
    s.add_argument("--minutes", type=float, default=2.0)
    args = ap.parse_args(argv)
    if args.what == "passive":
        print("| person | median complex (dB) | p10..p90 complex (dB) | median magnitude (dB) |")
        print("| --- | --- | --- | --- |")
        for person in ("P0", "P1", "P2"):
            r = passive_signal(person, args.seconds, args.seed)
            print(f"| {person} | {r.complex_db:.1f} | {r.complex_p10_db:.1f} .. {r.complex_p90_db:.1f} | {r.magnitude_db:.1f} |")
    elif args.what == "pdr":
        print("| person | scale error | heading drift | 10 s error vs foot: median (p90) | vs body: median (p90) |")
        print("| --- | --- | --- | --- | --- |")
        for person in ("P0", "P1", "P2"):
            r = pdr_errors(person, args.minutes, args.seed)
            print(f"| {person} | {r['scale_error_pct']:+.1f} % | {r['heading_drift_dpm']:+.1f} deg/min | "
                  f"{r['foot_median_m']:.2f} ({r['foot_p90_m']:.2f}) m | {r['body_median_m']:.2f} ({r['body_p90_m']:.2f}) m |")
    else:
        wall_s, rate = speed(args.minutes)
        print(f"{args.minutes} min ({args.minutes * 2400:.0f} superframes x 14 links) in {wall_s:.1f} s: "
              f"{rate:.1f} simulated s per wall s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
