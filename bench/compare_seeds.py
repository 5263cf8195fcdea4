"""Models of one recipe trained with different seeds, chosen by the label-free rule, then tested.

    nice python bench/compare_seeds.py --scenario office-lively --models DIR [DIR ...] [--test]

Issue 33: a chart trained in the lively office (`make model SCENARIO=office-lively SHIP=0`) missed
the 0.35 m unseen-day target for P1 by 0.02 m, within what the training seed alone moves. A user
can train a few seeds and keep one, but only by what they have without a reference system
(models/README.md "Robustness", the selection rule): each model's own validation PDR loss and
20-point fit RMSE (from its `model.json`), and the PDR loss of its chart on a walk of the training
person P0 on another day (session SELECTION_SESSION, never one of the test days; its `velocity`
only, its own empty room subtracted). The lowest other-day PDR loss wins. `--test` prints, after
the choice, every model's MAE / CE90 on the test days (bench/test_robustness.py's drawn days 1-4,
P1 and P2, their recordings reused from ROBUST_WORK), so the spread over seeds is on the record
beside the chosen one.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pcc.models.robustness import pdr_validation_loss, refit_scores, simulate_day  # noqa: E402

SELECTION_SESSION = 5  # P0's other day: not one of the test days 1-4
SELECTION_SEED = 20  # the walk's seed, as bench/compare_robustness.py's selection recording
TEST_DAYS = (1, 2, 3, 4)
TEST_PEOPLE = (("P1", 1), ("P2", 2))


def label_free(model: Path, selection: Path, empty: Path) -> dict:
    meta = json.loads((model / "model.json").read_text())
    return {"seed": meta["training"]["seed"], "val_pdr_loss": meta["metrics"]["best_val_loss"],
            "fit_rmse_m": round(meta["transform"]["rmse_m"], 4),
            "other_day_pdr_loss": round(pdr_validation_loss(model, selection, empty_room=empty), 5)}


def test_days(model: Path, work: Path, scenario: str, minutes: float) -> dict[str, tuple[float, float]]:
    """Mean MAE / CE90 over the drawn days, per test person, with the model's own transform."""
    out = {}
    for person, seed in TEST_PEOPLE:
        scores = []
        for day in TEST_DAYS:
            rec, empty = simulate_day(work, person, seed, day, minutes=minutes, base=scenario)
            s = refit_scores(model, rec, (), empty_room=empty)["model"]
            scores.append((s["mae_m"], s["ce90_m"]))
        out[person] = tuple(round(float(v), 3) for v in np.mean(scores, axis=0))
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", type=Path, nargs="+", required=True, help="model directories (one recipe, seeds apart)")
    ap.add_argument("--scenario", default="office-lively")
    ap.add_argument("--work", type=Path, default=REPO / "build" / "seeds", help="the selection recordings (cached)")
    ap.add_argument("--selection-minutes", type=float, default=3.0)
    ap.add_argument("--test", action="store_true", help="then every model on the test days (after the choice)")
    ap.add_argument("--robust-work", type=Path, default=REPO / "build" / "robust" / "recordings",
                    help="bench/test_robustness.py's recordings (ROBUST_WORK; the scenario's folder below it)")
    ap.add_argument("--test-minutes", type=float, default=3.0)
    args = ap.parse_args(argv)
    work = args.work / args.scenario
    work.mkdir(parents=True, exist_ok=True)
    selection, empty = simulate_day(work, "P0", SELECTION_SEED, SELECTION_SESSION, minutes=args.selection_minutes,
                                    base=args.scenario)
    rows = {str(m): label_free(m, selection, empty) for m in args.models}
    chosen = min(rows, key=lambda m: (rows[m]["other_day_pdr_loss"], rows[m]["seed"]))
    result: dict = {"scenario": args.scenario, "selection_session": SELECTION_SESSION, "models": rows, "chosen": chosen}
    print(f"chosen by the other-day PDR loss (label-free): {chosen}", flush=True)
    if args.test:
        robust = args.robust_work / args.scenario if args.scenario != "office" else args.robust_work
        for m in args.models:
            rows[str(m)]["test_days"] = test_days(m, robust, args.scenario, args.test_minutes)
        print("| model | seed | val PDR loss | fit RMSE (m) | other-day PDR loss | "
              + " | ".join(f"{p} days MAE / CE90 (m)" for p, _ in TEST_PEOPLE) + " |")
        print("| --- " * (5 + len(TEST_PEOPLE)) + "|")
        for m, r in rows.items():
            mark = " (chosen)" if m == chosen else ""
            days = " | ".join(f"{r['test_days'][p][0]:.3f} / {r['test_days'][p][1]:.3f}" for p, _ in TEST_PEOPLE)
            print(f"| {Path(m).name}{mark} | {r['seed']} | {r['val_pdr_loss']:.4f} | {r['fit_rmse_m']:.3f} | "
                  f"{r['other_day_pdr_loss']:.4f} | {days} |")
        for p, _ in TEST_PEOPLE:
            maes = [r["test_days"][p][0] for r in rows.values()]
            result[f"{p}_mae_over_seeds"] = {"mean": round(float(np.mean(maes)), 3), "min": min(maes), "max": max(maes)}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
