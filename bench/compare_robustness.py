"""Compare training recipes for a chart that survives a changed room (models/README.md, "Robustness").

    nice python bench/compare_robustness.py --work build/robust [--train-minutes 12] [--epochs 5]

Simulates (cached in WORK) the training person P0 in session 0 (and session 1 for the two-session
recipe), a selection recording of P0 in session 2 (its PDR velocity only), and the test people P1
and P2 in session 0 (same room) and in sessions 5 and 6 (never seen), also with another walker.
Trains each recipe with `pcc train` (one at a time, one thread), writes the label-free selection
scores of every recipe to WORK/selection.json BEFORE any test recording is scored, then prints
the comparison as a Markdown table and, as its last line, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pcc.models.evaluate import evaluate  # noqa: E402
from pcc.models.robustness import concat_recordings, pdr_validation_loss, simulate_change  # noqa: E402

AUG = "gain,shift,noise"
MANY_DAYS = tuple(s for s in range(19) if s not in (2, 5, 6))  # 16 days, none of the selection's or the tests'

RECIPES = {  # name -> (pcc train options, training sessions)
    "magnitude (old)": ([], (0,)),
    "link_energy": (["--normalise", "link_energy"], (0,)),
    "link_energy + augment": (["--normalise", "link_energy", "--augment", AUG], (0,)),
    "magnitude + augment": (["--augment", AUG], (0,)),
    "link_energy, 2 sessions": (["--normalise", "link_energy"], (0, 1)),
    "link_energy + augment, 2 sessions": (["--normalise", "link_energy", "--augment", AUG], (0, 1)),
    "magnitude, 4 sessions": ([], (0, 1, 3, 4)),  # days the selection (2) and the tests (5, 6) never use
    "magnitude, 16 sessions": ([], MANY_DAYS),
    "link_energy, 16 sessions": (["--normalise", "link_energy"], MANY_DAYS),
}
TEST_SESSIONS = (5, 6)
SELECTION_SESSION = 2


def train(work: Path, name: str, options: list[str], data: Path, epochs: int, threads: int, batch_size: int) -> dict:
    out = work / f"models-b{batch_size}" / name.replace(" ", "_").replace(",", "").replace("+", "plus").replace("(", "").replace(")", "")
    if (out / "model.json").exists() and (out / "train.json").exists():
        return json.loads((out / "train.json").read_text())
    cmd = ["nice", str(ROOT / ".venv/bin/pcc"), "train", "--data", str(data), "--out", str(out), "--arch", "lite",
           "--window-s", "10", "--epochs", str(epochs), "--batch-size", str(batch_size), "--lr", "1e-3", "--threads", str(threads), "--seed", "0", "--quiet", *options]
    print("==", " ".join(cmd), file=sys.stderr, flush=True)
    res = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    if res.returncode != 0:
        raise SystemExit(f"training {name} failed:\n{res.stderr[-2000:]}")
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    summary["model"] = str(out)
    (out / "train.json").write_text(json.dumps(summary))
    return summary


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=ROOT / "build/robust")
    ap.add_argument("--train-minutes", type=float, default=12.0)
    ap.add_argument("--test-minutes", type=float, default=3.0)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch-size", type=int, default=32, help="pairs per step: small, so a short budget still takes many steps")
    ap.add_argument("--recipes", default=";".join(RECIPES), help="names of RECIPES, separated by ;")
    args = ap.parse_args()
    work = args.work
    rec = work / "recordings"
    m = args.train_minutes
    p0 = simulate_change(rec / f"P0-s0-{m:g}min.h5", None, "P0", m, 0)
    half = [simulate_change(rec / f"P0-s0-{m / 2:g}min.h5", None, "P0", m / 2, 0),
            simulate_change(rec / f"P0-s1-{m / 2:g}min.h5", None, "P0", m / 2, 10, session=1)]
    two = concat_recordings(half, rec / f"P0-s0s1-{m:g}min.h5")
    by_sessions = {(0,): p0, (0, 1): two}
    selection = simulate_change(rec / f"P0-s{SELECTION_SESSION}-sel.h5", None, "P0", args.test_minutes, 20, session=SELECTION_SESSION)

    chosen = [r.strip() for r in args.recipes.split(";") if r.strip()]
    models = {}
    for name in chosen:
        options, sessions = RECIPES[name]
        if sessions not in by_sessions:  # the same minutes of P0, split evenly over the days
            parts = [simulate_change(rec / f"P0-s{s}-{m / len(sessions):g}min.h5", None, "P0", m / len(sessions),
                                     10 * s, session=s) for s in sessions]
            by_sessions[sessions] = concat_recordings(parts, rec / f"P0-{'s'.join(['', *map(str, sessions)])}-{m:g}min.h5")
        models[name] = train(work, name, options, by_sessions[sessions], args.epochs, args.threads, args.batch_size)

    # the selection scores, label-free, written before any test recording is read
    sel = {name: {"val_pdr_loss": s.get("best_val_loss"), "ref_rmse_m": s.get("transform_rmse_m"),
                  "other_day_pdr_loss": round(pdr_validation_loss(s["model"], selection), 5)} for name, s in models.items()}
    (work / "selection.json").write_text(json.dumps(sel, indent=1))

    tm = args.test_minutes
    tests = {}
    for person, seed in (("P1", 1), ("P2", 2)):
        tests[(person, "same")] = [simulate_change(rec / f"{person}-s0.h5", None, person, tm, seed)]
        tests[(person, "unseen")] = [simulate_change(rec / f"{person}-s{s}.h5", None, person, tm, seed, session=s) for s in TEST_SESSIONS]
        tests[(person, "unseen+other")] = [simulate_change(rec / f"{person}-s{TEST_SESSIONS[0]}-o1.h5", None, person, tm, seed,
                                                           session=TEST_SESSIONS[0], others=1)]
    rows = []
    for name, s in models.items():
        row = {"recipe": name, **sel[name]}
        for (person, cond), paths in tests.items():
            evs = [evaluate(s["model"], p).summary for p in paths]
            row[f"{person} {cond}"] = (round(float(np.mean([e["mae_m"] for e in evs])), 3), round(float(np.mean([e["ce90_m"] for e in evs])), 3))
        rows.append(row)
    (work / "comparison.json").write_text(json.dumps(rows, indent=1))
    cols = [f"{p} {c}" for p in ("P1", "P2") for c in ("same", "unseen", "unseen+other")]
    print("| recipe | val PDR loss | 20-point fit RMSE (m) | PDR loss, P0 other day | " + " | ".join(f"{c} MAE / CE90 (m)" for c in cols) + " |")
    print("| --- " * (4 + len(cols)) + "|")
    for r in rows:
        cells = [f"{r[c][0]:.3f} / {r[c][1]:.3f}" for c in cols]
        print(f"| {r['recipe']} | {r['val_pdr_loss']} | {r['ref_rmse_m']} | {r['other_day_pdr_loss']} | " + " | ".join(cells) + " |")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
