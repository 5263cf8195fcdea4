"""Does subtracting the empty-room background before the network make the chart survive a changed room?

    pcc experiment windows --quick --out build/experiments        (the P0 recording and plain model)
    OMP_NUM_THREADS=1 PYTHONPATH=. python bench/compare_background_subtraction.py \
        --cache build/experiments/cache/quick-lite --work build/bgsub

The idea (issue 12, "background handling"): a changed room changes the static multipath, which the
chart learnt as part of every position; the person's own disturbance is what is left after the
empty room is taken away. The gateway already keeps an empty-room background per installation
(`gateway/service/room.py`), so at serving time the input would be this day's room subtracted.

The test, kept apart from the product until it pays: for each session s (0 the training room,
1-4 drawn days, as `pcc experiment environment`), an empty-room recording of that day gives the
mean level-normalised magnitude (`models.preprocessing.link_unit_energy`); every recording of that
day is rewritten as `link_unit_energy(|cir|) - background + 1` (real, positive, so the default
preprocessing sees it as a magnitude and keeps its sign). A `lite` chart is trained on P0
(session 0) so rewritten, with the quick recipe of the experiments (4 epochs, lr 1e-3), and set
beside the plain model of the same recipe and data (`pcc-full-w10` of the experiments' cache).
Position is read only by `pcc evaluate` of the test people, after training.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np

from models.evaluate import evaluate
from models.preprocessing import link_unit_energy
from tests.support.procs import run_pcc

SESSIONS = (0, 1, 2, 3, 4)
PEOPLE = (("P1", 1), ("P2", 2))
TEST_MINUTES = 3


def _pcc(*args: str) -> None:
    r = run_pcc(*args, timeout=3600)
    if r.returncode != 0:
        sys.exit(f"pcc {' '.join(args)} failed:\n{r.stderr[-2000:]}")


def simulate(out: Path, person: str, minutes: float, seed: int, session: int) -> Path:
    if not out.exists():
        _pcc("simulate", "--out", str(out), "--person", person, "--minutes", str(minutes), "--seed", str(seed),
             "--session", str(session), "--no-pdr", "--quiet")
    return out


def empty_room(work: Path, session: int) -> np.ndarray:
    """The day's empty-room background: mean level-normalised magnitude, (L, taps)."""
    path = simulate(work / f"empty-s{session}.h5", "none", 1.0, 100 + session, session)
    with h5py.File(path) as f:
        return link_unit_energy(np.abs(f["cir"][:])).mean(axis=0)


def subtracted(path: Path, background: np.ndarray, work: Path) -> Path:
    out = work / f"{path.stem}-bgsub.h5"
    if not out.exists():
        part = out.with_suffix(".part.h5")
        shutil.copy(path, part)
        with h5py.File(part, "r+") as f:
            f["cir"][...] = (link_unit_energy(np.abs(f["cir"][:])) - background + 1.0).astype(np.complex64)
        part.replace(out)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, required=True, help="the experiments' cache (quick-lite)")
    ap.add_argument("--work", type=Path, required=True)
    args = ap.parse_args()
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    train_rec = args.cache / "recordings" / "P0-10min-seed0.h5"
    plain = args.cache / "models" / "pcc-full-w10"
    if not (train_rec.exists() and (plain / "model.onnx").exists()):
        sys.exit(f"run `pcc experiment windows --quick` first: {train_rec} or {plain} is missing")
    backgrounds = {s: empty_room(work, s) for s in SESSIONS}
    model = work / "model-bgsub"
    if not (model / "model.onnx").exists():
        _pcc("train", "--data", str(subtracted(train_rec, backgrounds[0], work)), "--out", str(model),
             "--epochs", "4", "--lr", "1e-3", "--max-minutes", "4", "--window-s", "10", "--quiet")
    rows = []
    print("| session | person | plain MAE / CE90 | background subtracted MAE / CE90 |\n| --- | --- | --- | --- |")
    for s in SESSIONS:
        for person, seed in PEOPLE:
            test = (args.cache / "recordings" / f"{person}-{TEST_MINUTES}min-seed{seed}.h5" if s == 0
                    else simulate(work / f"{person}-s{s}.h5", person, TEST_MINUTES, seed, s))
            a = evaluate(plain, test).summary
            b = evaluate(model, subtracted(test, backgrounds[s], work)).summary
            rows.append({"session": s, "person": person, "plain_mae_m": a["mae_m"], "plain_ce90_m": a["ce90_m"],
                         "bgsub_mae_m": b["mae_m"], "bgsub_ce90_m": b["ce90_m"]})
            print(f"| {s} | {person} | {a['mae_m']:.3f} / {a['ce90_m']:.3f} | {b['mae_m']:.3f} / {b['ce90_m']:.3f} |",
                  flush=True)
    changed = [r for r in rows if r["session"] != 0]
    summary = {"rows": rows,
               "same_room_mae_m": {k: float(np.mean([r[k] for r in rows if r["session"] == 0]))
                                   for k in ("plain_mae_m", "bgsub_mae_m")},
               "changed_room_mae_m": {k: float(np.mean([r[k] for r in changed])) for k in ("plain_mae_m", "bgsub_mae_m")}}
    (work / "result.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))


if __name__ == "__main__":
    main()
