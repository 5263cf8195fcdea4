"""How the people count was chosen: training variants side by side (docs/people.md "What was tried", issue 30).

    OMP_NUM_THREADS=1 nice python bench/compare_people_count.py --jobs 2      (about 20 minutes on two cores, 12 of them simulating)
    OMP_NUM_THREADS=1 python bench/compare_people_count.py --quick             (a smoke run, under a minute)

The data, simulated once and cached in `--cache` (default build/people-count-exploration/):

* exploration recordings: six crowd recordings of P1 and P2 coming and going (seeds 41-46,
  sessions 2-7; not the seeds 61-66 bench/test_people.py reports on), each after 10 s of its own
  empty room; their per-frame residual against that room (float32) and who was in;
* count-labelled training sessions 10-81 (`pcc.models.people.default_sets`: body variants of P0,
  every third session with three people), each one's residual against its own 10 s empty room
  (`simulate_residuals`; float16, so that windows of any length can be cut again) and who was in.

Then:

1. every variant (training sessions, window, L2 penalty) is trained with `train_count_model` and
   counts the exploration recordings (presence taken from the truth, the door's taps left out, as
   the gateway does): seconds right with one person and with two (`count_metrics`), the median and
   max delay of a reported change between one and two, and the "confident" proxy: the share of the
   two-people seconds (by majority) in which some frame has the count saying one with
   `PeopleState.one_person_confidence` >= 0.5 (`crowd_metrics`, a position published as one
   person's while two are in), with the shipped settings' `regain_s` and without (0 s);
2. for the chosen variant (48 sessions, 0.25 s windows, L2 3e-2: what models/pretrained/people.npz
   is trained with) the debouncing sweep: exit hold x entry probability x `regain_s`;
3. and where its confident two-people frames lie: the time since the true count last changed.

Prints one Markdown table per part and, as its last line, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pcc.constants import SUPERFRAME_RATE_HZ  # noqa: E402
from pcc.dataset import read_recording  # noqa: E402
from pcc.models.people import (  # noqa: E402
    STEP_FRAMES,
    PeopleTrainConfig,
    default_sets,
    door_taps,
    labelled_windows,
    residuals,
    simulate_residuals,
    train_count_model,
)
from pcc.runtime.background import align_reports, empty_room_background  # noqa: E402
from pcc.runtime.people import (  # noqa: E402
    CONFIDENT_QUALITY,
    TWO_OR_MORE,
    CountModel,
    PeopleCounter,
    PeopleSettings,
    count_metrics,
    crowd_metrics,
    pooled_seconds_right,
)
from tests.support.people import crowd_recording  # noqa: E402

#: (labelled person, the other, session, seed): the exploration recordings
CASES = [("P1", "P2", 4, 41), ("P2", "P1", 5, 42), ("P1", "P2", 6, 43), ("P2", "P1", 7, 44),
         ("P1", "P2", 2, 45), ("P2", "P1", 3, 46)]
EMPTY_S = 10.0
FIRST_SESSION = 10


@dataclass(frozen=True)
class Variant:
    sessions: int  # training sessions FIRST_SESSION .. FIRST_SESSION + sessions - 1
    window_frames: int
    l2: float

    @property
    def name(self) -> str:
        return f"{self.sessions} sessions, {self.window_frames / SUPERFRAME_RATE_HZ:g} s, l2 {self.l2:g}"


VARIANTS = [Variant(24, 20, 1e-3), Variant(24, 20, 1e-2), Variant(24, 20, 1e-4), Variant(24, 10, 1e-3),
            Variant(48, 20, 1e-3), Variant(48, 20, 1e-2), Variant(48, 20, 3e-2), Variant(48, 20, 1e-1),
            Variant(48, 10, 1e-2), Variant(48, 10, 3e-2), Variant(48, 10, 1e-1),
            Variant(72, 10, 3e-2), Variant(72, 10, 1e-1)]
CHOSEN = Variant(48, 10, 3e-2)
QUICK_VARIANTS = [Variant(2, 20, 1e-3), Variant(3, 10, 3e-2)]
QUICK_CHOSEN = QUICK_VARIANTS[-1]
SWEEP = [(exit_hold_s, enter, regain_s) for exit_hold_s in (0.2, 0.5, 1.0) for enter in (0.5, 0.7)
         for regain_s in (0.0, 1.0, 2.0)]
LAG_BINS_S = (0.5, 1.0, 2.0)  # the breakdown's bins of time since the true change


@dataclass(frozen=True)
class Data:
    """Where the cached residuals lie and how long the recordings are."""

    cache: Path
    explore_minutes: float
    train_minutes: float
    cases: tuple

    def explore_path(self, case) -> Path:
        person, other, session, seed = case
        return self.cache / "explore" / f"{person}{other}-s{session}-{seed}-{self.explore_minutes:g}min.npz"

    def train_path(self, session: int) -> Path:
        return self.cache / "train" / f"s{session}-{self.train_minutes:g}min.npz"


def simulate_explore(data: Data, case) -> str:
    """One exploration recording's residual against its own empty room (its first EMPTY_S)."""
    out = data.explore_path(case)
    if out.exists():
        return str(out)
    person, other, session, seed = case
    h5 = out.with_suffix(".h5")
    crowd_recording(h5, person, other, session=session, seed=seed, minutes=data.explore_minutes, empty_s=EMPTY_S)
    rec = read_recording(h5)
    n0 = int(round(EMPTY_S * SUPERFRAME_RATE_HZ))
    tap = rec.meta.first_path_tap
    fp = rec.extras["fp_index"]
    background = empty_room_background(align_reports(rec.cir[:n0], fp[:n0], tap))
    np.savez(out, residual=residuals(rec.cir[n0:], fp[n0:], background, tap), people=rec.people[n0:])
    h5.unlink()
    return str(out)


def simulate_train(data: Data, spec) -> str:
    out = data.train_path(spec.session)
    if not out.exists():
        res, people = simulate_residuals(spec)
        np.savez(out, residual=res.astype(np.float16), people=people)
    return str(out)


def _simulate(job) -> str:
    kind, data, what = job
    return simulate_explore(data, what) if kind == "explore" else simulate_train(data, what)


@lru_cache(maxsize=1)
def explore_data(data: Data) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for case in data.cases:
        z = np.load(data.explore_path(case))
        out.append((z["residual"], z["people"]))
    return out


def run_counter(residual: np.ndarray, people: np.ndarray, model: CountModel,
                settings: PeopleSettings) -> tuple[np.ndarray, np.ndarray]:
    """The streaming counter with the truth's presence and the door's taps left out: what it says
    (-1 unknown) and `one_person_confidence`, frame by frame."""
    counter = PeopleCounter(model, settings, ignored=door_taps())
    said = np.zeros(len(residual), np.int8)
    confidence = np.ones(len(residual), np.float32)
    for i in range(len(residual)):
        st = counter.update(residual[i], bool(people[i] > 0))
        said[i] = -1 if st.people is None else st.people
        confidence[i] = st.one_person_confidence
    return said, confidence


def confident(said: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Frames with a position published as one person's (the count says one, quality >= 0.5)."""
    return (said == 1) & (confidence >= CONFIDENT_QUALITY)


def evaluate(model: CountModel, data: Data, settings: PeopleSettings) -> dict:
    """Seconds right (one, two), the 1 <-> 2 changes' delays and the confident proxy, all recordings."""
    metrics = []
    delays, missed, conf_s, two_s = [], 0, 0, 0
    for residual, people in explore_data(data):
        said, confidence = run_counter(residual, people, model, settings)
        m = count_metrics(people, said)
        metrics.append(m)
        d = [x for x, kind in zip(m["delays_s"], m["change_kinds"], strict=True) if kind == "count"]
        delays += [x for x in d if x is not None]
        missed += sum(x is None for x in d)
        c = crowd_metrics(people, said == 1, np.where(said == 1, confidence, 0.0))
        if c["seconds_two"]:
            two_s += c["seconds_two"]
            conf_s += int(round(c["confident_any"] * c["seconds_two"]))
    right = pooled_seconds_right(metrics)
    return {"one_right": right[1] or 0.0, "two_right": right[2] or 0.0,
            "changes": len(delays) + missed, "missed": missed,
            "change_median_s": float(np.median(delays)) if delays else None,
            "change_max_s": float(np.max(delays)) if delays else None,
            "confident_two_s": conf_s, "two_s": two_s, "confident": conf_s / two_s if two_s else None}


def train(variant: Variant, data: Data) -> CountModel:
    windows = []
    for s in range(FIRST_SESSION, FIRST_SESSION + variant.sessions):
        z = np.load(data.train_path(s))
        windows.append(labelled_windows(z["residual"].astype(np.float32), z["people"], variant.window_frames, STEP_FRAMES))
    cfg = PeopleTrainConfig(sets=default_sets(variant.sessions, data.train_minutes, FIRST_SESSION),
                            window_frames=variant.window_frames, l2=variant.l2)
    return train_count_model(windows, cfg, ignored=door_taps())


def train_and_evaluate(job) -> dict:
    variant, data = job
    t0 = time.perf_counter()
    model = train(variant, data)
    train_s = time.perf_counter() - t0
    shipped = PeopleSettings()
    row = {**asdict(variant), "name": variant.name, "train_s": round(train_s, 1),
           "windows_one": model.training["windows_one"], "windows_two_or_more": model.training["windows_two_or_more"],
           **evaluate(model, data, shipped)}
    row["confident_no_regain"] = evaluate(model, data, replace(shipped, regain_s=0.0))["confident"]
    row["model"] = model
    return row


def sweep_row(job) -> dict:
    (exit_hold_s, enter, regain_s), model, data = job
    settings = PeopleSettings(exit_hold_s=exit_hold_s, enter_probability=enter, regain_s=regain_s)
    return {"exit_hold_s": exit_hold_s, "enter_probability": enter, "regain_s": regain_s,
            **evaluate(model, data, settings)}


def breakdown(model: CountModel, data: Data, regain_s: float) -> dict:
    """Truth-two frames with a confident position, by the time since the true count last changed."""
    edges = np.array([0.0, *LAG_BINS_S, np.inf])
    counts = np.zeros(len(edges) - 1, np.int64)
    for residual, people in explore_data(data):
        said, confidence = run_counter(residual, people, model, PeopleSettings(regain_s=regain_s))
        truth = np.minimum(people.astype(np.int64), TWO_OR_MORE)
        frames = np.flatnonzero((truth == TWO_OR_MORE) & confident(said, confidence))
        changes = np.flatnonzero(truth[1:] != truth[:-1]) + 1
        last = np.searchsorted(changes, frames, side="right") - 1
        lag_s = np.where(last >= 0, (frames - changes[np.maximum(last, 0)]) / SUPERFRAME_RATE_HZ, np.inf)
        counts += np.histogram(lag_s, bins=edges)[0]
    return {"regain_s": regain_s, "frames": int(counts.sum()), "by_lag": counts.tolist()}


def pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def secs(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1, help="processes simulating / training at once")
    ap.add_argument("--cache", type=Path, default=ROOT / "build" / "people-count-exploration")
    ap.add_argument("--quick", action="store_true", help="a smoke run: 2 recordings, 3 sessions of 1 minute, 2 variants")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.quick:
        data = Data(args.cache, 1.0, 1.0, tuple(CASES[:2]))
        variants, chosen = QUICK_VARIANTS, QUICK_CHOSEN
    else:
        data = Data(args.cache, 5.0, 5.0, tuple(CASES))
        variants, chosen = VARIANTS, CHOSEN
    (data.cache / "explore").mkdir(parents=True, exist_ok=True)
    (data.cache / "train").mkdir(parents=True, exist_ok=True)
    sets = default_sets(max(v.sessions for v in variants), data.train_minutes, FIRST_SESSION)
    jobs = [("explore", data, c) for c in data.cases] + [("train", data, s) for s in sets]
    with ProcessPoolExecutor(args.jobs) as pool:
        for path in pool.map(_simulate, jobs):
            print("cached", path, file=sys.stderr, flush=True)
    sim_s = time.perf_counter() - t0

    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(train_and_evaluate, [(v, data) for v in variants]))
    model = next(r["model"] for r in rows if r["sessions"] == chosen.sessions and r["window_frames"] == chosen.window_frames
                 and r["l2"] == chosen.l2)
    for r in rows:
        del r["model"]
    shipped = PeopleSettings()
    print(f"\n## Variants (exploration recordings: {len(data.cases)} x {data.explore_minutes:g} min; "
          f"count settings as shipped, regain {shipped.regain_s:g} s)\n")
    print("| variant | windows one / two+ | seconds right, 1 person | 2 people | 1 <-> 2 changes (missed) "
          "| delay median / max (s) | confident two-people seconds, regain 0 s | regain "
          f"{shipped.regain_s:g} s | training (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['name']} | {r['windows_one']} / {r['windows_two_or_more']} | {pct(r['one_right'])} | {pct(r['two_right'])} "
              f"| {r['changes']} ({r['missed']}) | {secs(r['change_median_s'])} / {secs(r['change_max_s'])} "
              f"| {pct(r['confident_no_regain'])} | {pct(r['confident'])} ({r['confident_two_s']} of {r['two_s']} s) "
              f"| {r['train_s']:.0f} |")

    with ProcessPoolExecutor(args.jobs) as pool:
        sweep = list(pool.map(sweep_row, [(s, model, data) for s in SWEEP]))
    print(f"\n## Debouncing of the chosen variant ({chosen.name})\n")
    print("| exit hold (s) | enter probability | regain (s) | seconds right, 1 person | 2 people "
          "| delay median (s) | confident two-people seconds |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in sweep:
        print(f"| {r['exit_hold_s']:g} | {r['enter_probability']:g} | {r['regain_s']:g} | {pct(r['one_right'])} "
              f"| {pct(r['two_right'])} | {secs(r['change_median_s'])} | {pct(r['confident'])} |")

    parts = [breakdown(model, data, regain) for regain in (0.0, shipped.regain_s)]
    bins = [f"{a:g}-{b:g} s" for a, b in zip((0.0, *LAG_BINS_S), (*LAG_BINS_S, np.inf), strict=True)]
    bins[-1] = f"{LAG_BINS_S[-1]:g} s or later"
    print("\n## Confident two-people frames of the chosen variant, by time since the true change\n")
    print(f"| regain (s) | frames | {' | '.join(bins)} |")
    print("| --- | --- |" + " --- |" * len(bins))
    for b in parts:
        print(f"| {b['regain_s']:g} | {b['frames']} | " + " | ".join(str(n) for n in b["by_lag"]) + " |")

    print(json.dumps({"quick": args.quick, "explore_minutes": data.explore_minutes, "recordings": len(data.cases),
                      "train_minutes": data.train_minutes, "chosen": asdict(chosen), "variants": rows, "sweep": sweep,
                      "breakdown": {"bins": bins, "rows": parts}, "simulate_s": round(sim_s, 1),
                      "seconds": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    main()
