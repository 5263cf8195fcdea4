"""The unseen days through the gateway itself, positions as served with and without the position filter.

    nice python bench/compare_smoothing.py [--lively-model DIR] [--days 1,2,3,4]

Issue 33's unseen-day target (0.35 m MAE) at the lively end was missed by P1 with the raw chart
(bench/test_robustness.py scores the network's chart on every frame, as the paper does). A user
sees the positions the gateway serves: presence first, then the chart, then, with `--smoothing`
(PCC_SMOOTHING), the constant-velocity Kalman filter of `pcc.runtime.kalman`. This bench replays
each drawn day (1-4) of each test person (P1, P2) through `pcc replay`'s pipeline (the gateway's
own code, the door's swept area declared as docs/presence.md asks of an installer), the day's
empty room first (60 s, captured as POST /occupancy/background does), then the walker, three times (each superframe's own position, the gateway's default mean of the
last three superframes, the Kalman filter), and scores what reached the bus against the
simulator's truth: MAE and CE90 over the frames a walker was in, and the filter's cost, the lag
of the served track (the delay, in frames of 25 ms, that best lines the served positions up with
the truth). Two rooms: the office (liveliness 0.3, the shipped model) and the lively office
(liveliness 1, a model trained there: `make model SCENARIO=office-lively SHIP=0`), with the
recordings of bench/test_robustness.py (ROBUST_WORK, simulated there if missing).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pcc.dataset import Recording, read_recording, write_recording  # noqa: E402
from pcc.gateway.replay_cli import replay_recording  # noqa: E402
from pcc.gateway.service.events import PositionEvent  # noqa: E402
from pcc.models.robustness import simulate_day  # noqa: E402
from pcc.simulator import load_scenario  # noqa: E402

PEOPLE = (("P1", 1), ("P2", 2))
EMPTY_S = 60.0  # the day's empty-room recording (one simulated minute) ...
CAPTURE_S = 55.0  # ... of which the capture takes this much (presence then settles)
MAX_LAG_FRAMES = 40


def empty_then_walk(empty: Path, walk: Path, out: Path) -> Path:
    """One recording: the empty room, then the walk, on one clock (cached)."""
    if out.exists():
        return out
    a, b = read_recording(empty), read_recording(walk)
    period = 1.0 / b.meta.rate_hz
    t = np.concatenate([a.t - a.t[0], b.t - b.t[0] + len(a) * period]) + b.t[0]
    present = np.concatenate([np.zeros(len(a), bool), b.present_mask()])
    people = None if b.people is None else np.concatenate([np.zeros(len(a), b.people.dtype), b.people])
    position = np.concatenate([np.full((len(a), 2), np.nan, np.float32), b.position.astype(np.float32)])
    shared = sorted(set(a.extras) & set(b.extras))
    extras = {k: np.concatenate([a.extras[k], b.extras[k]]) for k in shared}
    write_recording(out, Recording(meta=b.meta, cir=np.concatenate([a.cir, b.cir]), t=t, position=position,
                                   extras=extras, present=present, people=people))
    return out


def lag_frames(served: np.ndarray, truth: np.ndarray) -> int:
    """The delay d (frames) minimising the mean distance between served[n] and truth[n - d]."""
    best, best_err = 0, np.inf
    for d in range(MAX_LAG_FRAMES + 1):
        s, r = served[d:], truth[: len(truth) - d]
        ok = np.isfinite(s).all(axis=1) & np.isfinite(r).all(axis=1)
        if ok.sum() < 100:
            break
        err = float(np.mean(np.linalg.norm(s[ok] - r[ok], axis=1)))
        if err < best_err:
            best, best_err = d, err
    return best


# how the served position is made from the chart: each superframe's own, the gateway's default (the
# mean of the last POSITION_AVERAGE_FRAMES superframes), the Kalman filter (`--smoothing`)
MODES = {"raw": {"average_frames": 1}, "mean": {}, "filtered": {"smoothing": True}}


def served_scores(path: Path, model: Path, *, mode: str, scenario: str) -> dict:
    events: list = []
    door = [load_scenario(scenario).door.swept_area()]  # declared, as docs/presence.md asks of an installer
    summary = asyncio.run(replay_recording(path, model, None, empty_room_s=CAPTURE_S, events=events,
                                           ignore_areas_m=door, **MODES[mode]))
    rec = read_recording(path)
    served = np.full((len(rec), 2), np.nan)
    for e in events:
        if isinstance(e, PositionEvent) and e.position.x is not None and e.position.seq < len(rec):
            served[e.position.seq] = (e.position.x, e.position.y)
    truth = rec.position.astype(np.float64)
    walk = rec.present_mask() & np.isfinite(truth).all(axis=1)
    return {"mae_m": summary.get("mae_m"), "ce90_m": summary.get("ce90_m"), "n": summary.get("n"),
            "walker_frames": int(walk.sum()), "presence_seconds_right": summary.get("presence_seconds_right"),
            "lag_frames": lag_frames(np.where(walk[:, None], served, np.nan), np.where(walk[:, None], truth, np.nan))}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, default=REPO / "models" / "pretrained", help="the office's model")
    ap.add_argument("--lively-model", type=Path, default=None, help="the lively office's (skipped when not given)")
    ap.add_argument("--robust-work", type=Path, default=REPO / "build" / "robust" / "recordings")
    ap.add_argument("--work", type=Path, default=REPO / "build" / "smoothing")
    ap.add_argument("--days", default="1,2,3,4")
    ap.add_argument("--minutes", type=float, default=3.0)
    ap.add_argument("--rooms", default="office,office-lively", help="which of the two rooms")
    args = ap.parse_args(argv)
    days = [int(d) for d in args.days.split(",")]
    wanted = set(args.rooms.split(","))
    rooms = [(name, model) for name, model in (("office", args.model), ("office-lively", args.lively_model))
             if name in wanted and model is not None]
    out: dict = {}
    for scenario, model in rooms:
        rec_dir = args.robust_work / scenario if scenario != "office" else args.robust_work
        work = args.work / scenario
        work.mkdir(parents=True, exist_ok=True)
        for person, seed in PEOPLE:
            rows: dict[str, list[dict]] = {mode: [] for mode in MODES}
            for day in days:
                walk, empty = simulate_day(rec_dir, person, seed, day, minutes=args.minutes, base=scenario)
                both = empty_then_walk(empty, walk, work / f"{person}-s{day}-empty-first.h5")
                for mode, served in rows.items():
                    served.append(served_scores(both, model, mode=mode, scenario=scenario))
            out[f"{scenario} {person}"] = {
                mode: {
                    "mae_m": round(float(np.mean([r["mae_m"] for r in rs])), 3),
                    "ce90_m": round(float(np.mean([r["ce90_m"] for r in rs])), 3),
                    "lag_ms": round(float(np.mean([r["lag_frames"] for r in rs])) * 25.0, 1),
                    "served_share": round(float(np.sum([r["n"] for r in rs]) / np.sum([r["walker_frames"] for r in rs])), 3),
                    "days": rs}
                for mode, rs in rows.items()}
            print(json.dumps({f"{scenario} {person}": {k: {kk: vv for kk, vv in v.items() if kk != "days"}
                                                     for k, v in out[f"{scenario} {person}"].items()}}), flush=True)
    print("| room, person | each superframe's own (`--average-frames 1`): MAE / CE90 (m), lag | the default, the mean "
          "of the last frames: MAE / CE90, lag | with `--smoothing`: MAE / CE90, lag |")
    print("| --- | --- | --- | --- |")
    for key, r in out.items():
        print(f"| {key} | " + " | ".join(f"{r[mode]['mae_m']:.3f} / {r[mode]['ce90_m']:.3f}, {r[mode]['lag_ms']:.0f} ms"
                                         for mode in MODES) + " |")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
