"""Does subtracting the empty-room background before the network make the chart survive a changed room?

    pcc experiment windows --quick --out build/experiments        (the P0 recording and plain model)
    OMP_NUM_THREADS=1 PYTHONPATH=. python bench/compare_background_subtraction.py \
        --cache build/experiments/cache/quick-lite --work build/bgsub

The idea (issue 12, "background handling"): a changed room changes the static multipath, which the
chart learnt as part of every position; the person's own disturbance is what is left after the
empty room is taken away. The gateway already keeps an empty-room background per installation
(`gateway/service/pipeline/room_monitor.py`), so at serving time the input would be this day's room subtracted.

The test, kept apart from the product until it pays: for each session s (0 the training room,
1-4 drawn days, as `pcc experiment environment`), an empty-room recording of that day gives the
mean level-normalised magnitude (`pcc.runtime.preprocessing.link_unit_energy`); every recording of that
day is rewritten as `link_unit_energy(|cir|) - background + 1` (real, positive, so the default
preprocessing sees it as a magnitude and keeps its sign). A `lite` chart is trained on P0
(session 0) so rewritten, with the quick recipe of the experiments (4 epochs, lr 1e-3), and set
beside the plain model of the same recipe and data (`pcc-full-w10` of the experiments' cache).
Position is read only by `pcc evaluate` of the test people, after training.

`--mode complex` subtracts in the complex domain instead: each report is first aligned, by the
fractional part of its FP_INDEX (the accumulator samples the pulse at another sub-tap phase in
every packet; an FFT phase ramp moves it back) and by the carrier phase of its first-path tap
(random per packet), to unit energy per link; the day's background is the mean of the empty
room so aligned, and every frame becomes `|aligned - background|`. What is left is the person's
own paths (and the shadow they cast), whose size depends on where the person is, not on the
phase of the static multipath at that delay, which the clutter's centimetre jitter redraws
every day. Without `--cache`, the P0 recording, the plain model and the session-0 test
recordings are made in `--work` with the same recipe.

The complex mode paid and is shipped as the `complex_residual` preprocessing kind
(`pcc train --normalise complex_residual --empty-room`); this benchmark keeps the experiment as it
was run, on rewritten recordings, beside the plain model of the same recipe.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np

from pcc.models.evaluate import evaluate
from pcc.models.robustness import pdr_validation_loss
from pcc.runtime.background import align_reports, empty_room_background, residual_magnitude
from pcc.runtime.preprocessing import link_unit_energy
from tests.support.procs import run_pcc

SESSIONS = (0, 1, 2, 3, 4)
FIRST_PATH_TAP = 5  # the simulated recordings' (pcc.dataset first_path_tap)
SELECTION_SESSION = 2  # the selection rule's other day of P0 (as bench/compare_robustness.py)
PEOPLE = (("P1", 1), ("P2", 2))
TEST_MINUTES = 3
QUICK = {"train_minutes": 10.0, "epochs": 4, "max_minutes": 4.0}  # the experiments' quick recipe


def recipe(epochs: int, max_minutes: float, batch_size: int | None = None) -> tuple[str, ...]:
    batch = ("--batch-size", str(batch_size)) if batch_size else ()
    return ("--epochs", str(epochs), "--lr", "1e-3", "--max-minutes", f"{max_minutes:g}", "--window-s", "10", *batch,
            "--quiet")


def _pcc(*args: str) -> None:
    r = run_pcc(*args, timeout=3600)
    if r.returncode != 0:
        sys.exit(f"pcc {' '.join(args)} failed:\n{r.stderr[-2000:]}")


def simulate(out: Path, person: str, minutes: float, seed: int, session: int, *, pdr: bool = False,
             others: int = 0) -> Path:
    if not out.exists():
        _pcc("simulate", "--out", str(out), "--person", person, "--minutes", str(minutes), "--seed", str(seed),
             "--session", str(session), "--others", str(others), *([] if pdr else ["--no-pdr"]), "--quiet")
    return out


def selection_scores(model: Path, other_day: Path) -> dict:
    """The label-free selection rule's figures (models/README.md "Robustness"): the trainer's own
    validation PDR loss, the 20-point fit RMSE, and the PDR loss on another day of P0."""
    info = json.loads((model / "model.json").read_text())
    return {"val_pdr_loss": info["metrics"].get("best_val_loss"), "ref_rmse_m": info["transform"]["rmse_m"],
            "other_day_pdr_loss": pdr_validation_loss(model, other_day)}


def empty_room(work: Path, session: int) -> np.ndarray:
    """The day's empty-room background: mean level-normalised magnitude, (L, taps)."""
    path = simulate(work / f"empty-s{session}.h5", "none", 1.0, 100 + session, session)
    with h5py.File(path) as f:
        return link_unit_energy(np.abs(f["cir"][:])).mean(axis=0)


def _chunks(n: int, size: int = 2000):
    return ((i, min(i + size, n)) for i in range(0, n, size))


def empty_room_complex(work: Path, session: int) -> np.ndarray:
    """The day's complex background: mean aligned empty-room report, (L, taps)."""
    path = simulate(work / f"empty-s{session}.h5", "none", 1.0, 100 + session, session)
    with h5py.File(path) as f:
        return empty_room_background(align_reports(f["cir"][:], f["fp_index"][:], FIRST_PATH_TAP))


def subtracted(path: Path, background: np.ndarray, work: Path, mode: str = "magnitude") -> Path:
    out = work / f"{path.stem}-{'bgsub' if mode == 'magnitude' else 'cxsub'}.h5"
    if not out.exists():
        part = out.with_suffix(".part.h5")
        shutil.copy(path, part)
        with h5py.File(part, "r+") as f:
            if mode == "magnitude":
                f["cir"][...] = (link_unit_energy(np.abs(f["cir"][:])) - background + 1.0).astype(np.complex64)
            else:
                for a, b in _chunks(len(f["cir"])):
                    x = align_reports(f["cir"][a:b], f["fp_index"][a:b], FIRST_PATH_TAP)
                    f["cir"][a:b] = residual_magnitude(x, background).astype(np.complex64)
        part.replace(out)
    return out


def training_recording(cache: Path, minutes: float) -> Path:
    return cache / "recordings" / f"P0-{minutes:g}min-seed0.h5"


def own_cache(work: Path, minutes: float, options: tuple[str, ...]) -> Path:
    """The recipe's P0 recording, plain model and session-0 tests, made here."""
    cache = work / "cache"
    (cache / "recordings").mkdir(parents=True, exist_ok=True)
    train_rec = training_recording(cache, minutes)
    if not train_rec.exists():
        _pcc("simulate", "--out", str(train_rec), "--person", "P0", "--minutes", f"{minutes:g}", "--seed", "0", "--quiet")
    for person, seed in PEOPLE:
        simulate(cache / "recordings" / f"{person}-{TEST_MINUTES}min-seed{seed}.h5", person, TEST_MINUTES, seed, 0)
    plain = cache / "models" / "pcc-full-w10"
    if not (plain / "model.onnx").exists():
        _pcc("train", "--data", str(train_rec), "--out", str(plain), *options)
    return cache


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=None, help="the experiments' cache (quick-lite); default: made in --work")
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--mode", choices=("magnitude", "complex"), default="magnitude",
                    help="subtract level-normalised magnitudes, or aligned complex reports")
    ap.add_argument("--train-minutes", type=float, default=QUICK["train_minutes"], help="of P0")
    ap.add_argument("--epochs", type=int, default=QUICK["epochs"])
    ap.add_argument("--max-minutes", type=float, default=QUICK["max_minutes"], help="wall time of each training")
    ap.add_argument("--batch-size", type=int, default=None, help="pairs per step (default: pcc train's)")
    args = ap.parse_args()
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    options = recipe(args.epochs, args.max_minutes, args.batch_size)
    cache = args.cache or own_cache(work, args.train_minutes, options)
    train_rec = training_recording(cache, args.train_minutes)
    plain = cache / "models" / "pcc-full-w10"
    if not (train_rec.exists() and (plain / "model.onnx").exists()):
        sys.exit(f"run `pcc experiment windows --quick` first: {train_rec} or {plain} is missing")
    mode = args.mode
    background_of = empty_room if mode == "magnitude" else empty_room_complex
    backgrounds = {s: background_of(work, s) for s in SESSIONS}
    model = work / ("model-bgsub" if mode == "magnitude" else "model-cxsub")
    if not (model / "model.onnx").exists():
        _pcc("train", "--data", str(subtracted(train_rec, backgrounds[0], work, mode)), "--out", str(model), *options)
    # the selection rule's figures, label-free, before any test recording is read
    other_day = simulate(work / f"P0-s{SELECTION_SESSION}-sel.h5", "P0", TEST_MINUTES, 20, SELECTION_SESSION, pdr=True)
    selection = {"plain": selection_scores(plain, other_day),
                 mode: selection_scores(model, subtracted(other_day, backgrounds[SELECTION_SESSION], work, mode))}
    print("| model | val PDR loss | 20-point fit RMSE (m) | PDR loss, P0 other day |\n| --- | --- | --- | --- |")
    for name, sel in selection.items():
        print(f"| {name} | {sel['val_pdr_loss']:.4f} | {sel['ref_rmse_m']:.3f} | {sel['other_day_pdr_loss']:.4f} |", flush=True)
    rows = []
    print("| session | person | plain MAE / CE90 | background subtracted MAE / CE90 |\n| --- | --- | --- | --- |")
    for s, others in [(s, 0) for s in SESSIONS] + [(1, 1)]:
        for person, seed in PEOPLE:
            test = (cache / "recordings" / f"{person}-{TEST_MINUTES}min-seed{seed}.h5" if s == 0
                    else simulate(work / f"{person}-s{s}{'-others' if others else ''}.h5", person, TEST_MINUTES, seed, s,
                                  others=others))
            a = evaluate(plain, test).summary
            b = evaluate(model, subtracted(test, backgrounds[s], work, mode)).summary
            label = f"{s} + another walker" if others else str(s)
            rows.append({"session": s, "others": others, "person": person, "plain_mae_m": a["mae_m"],
                         "plain_ce90_m": a["ce90_m"], "bgsub_mae_m": b["mae_m"], "bgsub_ce90_m": b["ce90_m"]})
            print(f"| {label} | {person} | {a['mae_m']:.3f} / {a['ce90_m']:.3f} | {b['mae_m']:.3f} / {b['ce90_m']:.3f} |",
                  flush=True)
    changed = [r for r in rows if r["session"] != 0 and not r["others"]]
    summary = {"selection": selection, "rows": rows,
               "same_room_mae_m": {k: float(np.mean([r[k] for r in rows if r["session"] == 0]))
                                   for k in ("plain_mae_m", "bgsub_mae_m")},
               "changed_room_mae_m": {k: float(np.mean([r[k] for r in changed])) for k in ("plain_mae_m", "bgsub_mae_m")}}
    (work / f"result-{mode}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))


if __name__ == "__main__":
    main()
