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

`--mode complex` subtracts in the complex domain instead: each report is first aligned, by the
fractional part of its FP_INDEX (the accumulator samples the pulse at another sub-tap phase in
every packet; an FFT phase ramp moves it back) and by the carrier phase of its first-path tap
(random per packet), to unit energy per link; the day's background is the mean of the empty
room so aligned, and every frame becomes `|aligned - background|`. What is left is the person's
own paths (and the shadow they cast), whose size depends on where the person is, not on the
phase of the static multipath at that delay, which the clutter's centimetre jitter redraws
every day. Without `--cache`, the P0 recording, the plain model and the session-0 test
recordings are made in `--work` with the same recipe.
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
RECIPE = ("--epochs", "4", "--lr", "1e-3", "--max-minutes", "4", "--window-s", "10", "--quiet")  # the quick recipe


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


def aligned(cir: np.ndarray, fp_index: np.ndarray, first_path_tap: int = 5) -> np.ndarray:
    """(N, L, T) reports -> complex128, each moved by its FP_INDEX's fractional tap, turned to the
    phase of its first-path tap and scaled to unit energy per link (see the module docstring)."""
    n_taps = cir.shape[-1]
    frac = (np.asarray(fp_index, np.float64) % 64.0) / 64.0  # (N, L) FP_INDEX is 10.6 fixed point
    k = np.fft.fftfreq(4 * n_taps)
    spectrum = np.fft.fft(cir.astype(np.complex128), n=4 * n_taps, axis=-1)
    x = np.fft.ifft(spectrum * np.exp(2j * np.pi * k * frac[..., None]), axis=-1)[..., :n_taps]
    first = x[..., first_path_tap]
    x /= np.where(np.abs(first) > 0, first / np.maximum(np.abs(first), 1e-30), 1.0)[..., None]
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-30)


def _chunks(n: int, size: int = 2000):
    return ((i, min(i + size, n)) for i in range(0, n, size))


def empty_room_complex(work: Path, session: int) -> np.ndarray:
    """The day's complex background: mean aligned empty-room report, (L, taps)."""
    path = simulate(work / f"empty-s{session}.h5", "none", 1.0, 100 + session, session)
    with h5py.File(path) as f:
        return aligned(f["cir"][:], f["fp_index"][:]).mean(axis=0)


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
                    x = aligned(f["cir"][a:b], f["fp_index"][a:b])
                    f["cir"][a:b] = np.abs(x - background).astype(np.complex64)
        part.replace(out)
    return out


def own_cache(work: Path) -> Path:
    """The quick recipe's P0 recording, plain model and session-0 tests, made here."""
    cache = work / "cache"
    (cache / "recordings").mkdir(parents=True, exist_ok=True)
    train_rec = cache / "recordings" / "P0-10min-seed0.h5"
    if not train_rec.exists():
        _pcc("simulate", "--out", str(train_rec), "--person", "P0", "--minutes", "10", "--seed", "0", "--quiet")
    for person, seed in PEOPLE:
        simulate(cache / "recordings" / f"{person}-{TEST_MINUTES}min-seed{seed}.h5", person, TEST_MINUTES, seed, 0)
    plain = cache / "models" / "pcc-full-w10"
    if not (plain / "model.onnx").exists():
        _pcc("train", "--data", str(train_rec), "--out", str(plain), *RECIPE)
    return cache


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=None, help="the experiments' cache (quick-lite); default: made in --work")
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--mode", choices=("magnitude", "complex"), default="magnitude",
                    help="subtract level-normalised magnitudes, or aligned complex reports")
    args = ap.parse_args()
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    cache = args.cache or own_cache(work)
    train_rec = cache / "recordings" / "P0-10min-seed0.h5"
    plain = cache / "models" / "pcc-full-w10"
    if not (train_rec.exists() and (plain / "model.onnx").exists()):
        sys.exit(f"run `pcc experiment windows --quick` first: {train_rec} or {plain} is missing")
    mode = args.mode
    background_of = empty_room if mode == "magnitude" else empty_room_complex
    backgrounds = {s: background_of(work, s) for s in SESSIONS}
    model = work / ("model-bgsub" if mode == "magnitude" else "model-cxsub")
    if not (model / "model.onnx").exists():
        _pcc("train", "--data", str(subtracted(train_rec, backgrounds[0], work, mode)), "--out", str(model), *RECIPE)
    rows = []
    print("| session | person | plain MAE / CE90 | background subtracted MAE / CE90 |\n| --- | --- | --- | --- |")
    for s in SESSIONS:
        for person, seed in PEOPLE:
            test = (args.cache / "recordings" / f"{person}-{TEST_MINUTES}min-seed{seed}.h5" if s == 0
                    else simulate(work / f"{person}-s{s}.h5", person, TEST_MINUTES, seed, s))
            a = evaluate(plain, test).summary
            b = evaluate(model, subtracted(test, backgrounds[s], work, mode)).summary
            rows.append({"session": s, "person": person, "plain_mae_m": a["mae_m"], "plain_ce90_m": a["ce90_m"],
                         "bgsub_mae_m": b["mae_m"], "bgsub_ce90_m": b["ce90_m"]})
            print(f"| {s} | {person} | {a['mae_m']:.3f} / {a['ce90_m']:.3f} | {b['mae_m']:.3f} / {b['ce90_m']:.3f} |",
                  flush=True)
    changed = [r for r in rows if r["session"] != 0]
    summary = {"rows": rows,
               "same_room_mae_m": {k: float(np.mean([r[k] for r in rows if r["session"] == 0]))
                                   for k in ("plain_mae_m", "bgsub_mae_m")},
               "changed_room_mae_m": {k: float(np.mean([r[k] for r in changed])) for k in ("plain_mae_m", "bgsub_mae_m")}}
    (work / f"result-{mode}.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}))


if __name__ == "__main__":
    main()
