"""The chart's error frame to frame, and what the mean of the last N superframes does to it and to zones.

    nice python bench/compare_served_mean.py [--lively-model DIR]      (about 2 minutes)

Why the gateway serves the mean of the last three superframes' charts (`position_average_frames`,
docs/results.md "Served positions: the mean of the last frames"): on the drawn days 1-4 of
bench/test_robustness.py (P1 and P2, 3-minute recordings, each day's own empty room subtracted,
the model's own transform; simulated into ROBUST_WORK when missing) the chart alone, every frame,
against the causal mean of the last N positions (N = 1: each frame's own): MAE / CE90, and the
zone events of the four quadrants of the walking zone (tests/gateway/api/test_mqtt_e2e.py's:
margin 0.3 m, dwell 1 s) against the events the same rule gives on the true path, within 1.5 s:
found (true events the positions gave) and real (events of the positions that were true). The
office with the shipped model; the lively office with `--lively-model` (a model trained there:
`make model SCENARIO=office-lively SHIP=0`). No presence here: the frames a walker was in.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pcc.models.evaluate import evaluate  # noqa: E402
from pcc.models.robustness import simulate_day  # noqa: E402
from tests.support.zones import QUADRANTS, matched, rule_events  # noqa: E402

PEOPLE = (("P1", 1), ("P2", 2))
DAYS = (1, 2, 3, 4)
FRAMES = (1, 2, 3, 4, 6, 8, 12)
ZONES = [{**zone, "id": k} for k, zone in enumerate(QUADRANTS)]
TOLERANCE_S = 1.5


def mean_of_last(xy: np.ndarray, n: int) -> np.ndarray:
    """Causal mean of the last n rows (fewer at the start)."""
    c = np.cumsum(np.vstack([np.zeros((1, 2)), xy]), axis=0)
    i = np.arange(1, len(xy) + 1)
    lo = np.maximum(i - n, 0)
    return (c[i] - c[lo]) / (i - lo)[:, None]


def zone_events(t: np.ndarray, xy: np.ndarray) -> list[tuple[int, str, float]]:
    path = [(ti, (float(p[0]), float(p[1])) if np.isfinite(p).all() else None) for ti, p in zip(t, xy, strict=True)]
    return rule_events(path, ZONES, -np.inf, -np.inf, np.inf)


def room_rows(model: Path, work: Path, scenario: str) -> dict:
    errors: dict[int, list] = {n: [] for n in FRAMES}
    zones: dict[int, list[int]] = {n: [0, 0, 0, 0] for n in FRAMES}  # found, true, real, served
    for person, seed in PEOPLE:
        for day in DAYS:
            walk, empty = simulate_day(work, person, seed, day, minutes=3.0, base=scenario)
            scored = evaluate(model, walk, empty_room=empty)  # the chart in metres, the model's transform
            xy, truth = scored.estimate_m, scored.position_m
            with h5py.File(walk, "r") as f:
                t = np.asarray(f["t"][: len(xy)], dtype=np.float64)
            walker = np.isfinite(truth).all(axis=1)
            true_events = zone_events(t, truth)
            for n in FRAMES:
                served = mean_of_last(xy, n)
                e = np.linalg.norm(served - truth, axis=1)[walker]
                errors[n].append((person, float(e.mean()), float(np.percentile(e, 90))))
                got = zone_events(t, np.where(walker[:, None], served, np.nan))
                z = zones[n]
                z[0] += matched(true_events, got, TOLERANCE_S)
                z[1] += len(true_events)
                z[2] += matched(got, true_events, TOLERANCE_S)
                z[3] += len(got)
    out = {}
    for n in FRAMES:
        row = {p: [round(float(np.mean([r[k] for r in errors[n] if r[0] == p])), 3) for k in (1, 2)] for p, _ in PEOPLE}
        f, nt, r, ng = zones[n]
        row["zones_found"], row["zones_real"] = round(f / nt, 3), round(r / ng, 3)
        out[n] = row
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, default=REPO / "models" / "pretrained", help="the office's model")
    ap.add_argument("--lively-model", type=Path, default=None, help="the lively office's (skipped when not given)")
    ap.add_argument("--robust-work", type=Path, default=REPO / "build" / "robust" / "recordings")
    args = ap.parse_args(argv)
    rooms = [("office", args.model, args.robust_work)]
    if args.lively_model is not None:
        rooms.append(("office-lively", args.lively_model, args.robust_work / "office-lively"))
    out = {}
    print("| room, N (lag) | P1 MAE / CE90 (m) | P2 MAE / CE90 (m) | quadrant events found / real |")
    print("| --- | --- | --- | --- |")
    for scenario, model, work in rooms:
        out[scenario] = rows = room_rows(model, work, scenario)
        for n, r in rows.items():
            print(f"| {scenario}, {n} ({(n - 1) * 12.5:g} ms) | {r['P1'][0]:.3f} / {r['P1'][1]:.3f} | "
                  f"{r['P2'][0]:.3f} / {r['P2'][1]:.3f} | {r['zones_found']:.3f} / {r['zones_real']:.3f} |", flush=True)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
