"""Does the chart survive a changed room? Test rooms one change at a time, re-calibration on k
points, and the label-free score that chooses a recipe.

Three jobs, each a pure function of recordings and a model directory (`pcc evaluate`'s path:
ONNX and the preprocessing rebuilt from `model.json`):

* `change_scenario(kind)`: the office with ONE named change (`simulator/session.py` records), so
  each kind of change is measured on its own: `furniture` (the metal cabinet, the strongest
  scatterer, moved by 0.3 m), `door` (opened to 60 degrees), `temperature` (per-node gain offsets
  of +-1 dB, twice the simulator's daily spread). `person` is the reference room with another
  walker (`others=1`); `session` a whole drawn day (everything at once).
* `refit_scores(model, recording, ks)`: MAE and CE90 with the model's own transform, and after an
  affine refit on k reference points of the recording itself (what `POST /calibrate` with k
  new points does in the gateway): how many points bring the error back. A `complex_residual`
  model subtracts the test room's own empty room (`empty_room`, from `simulate_empty_room`), as
  the gateway does once it has captured or learnt it.
* `pdr_validation_loss(model, recording)`: the Siamese loss of the chart against the PDR
  distances of a recording of the TRAINING person (cir, t and velocity only; `position` is never
  read). With a second day of the training walker wearing the foot IMU, this is how a user
  without a reference system compares recipes on a changed room; see models/README.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pcc.errors import UserError
from pcc.models import metrics
from pcc.models.data import background_from_recording, prepare
from pcc.models.distances import DEFAULT_BETA_TAU_S, DEFAULT_WINDOW_S, PairSampler
from pcc.models.evaluate import run_onnx
from pcc.models.train import fit_reference_transform, reference_indices, reference_windows
from pcc.runtime import affine
from pcc.runtime.model_dir import load_model_dir
from pcc.runtime.preprocessing import CirPreprocessor

CHANGE_KINDS = ("furniture", "door", "temperature", "person", "session")
REFIT_POINTS = (3, 5, 10, 20)
FURNITURE = ("metal cabinet", 0.3)  # object, metres moved (along x)
DOOR_ANGLE_DEG = 60.0
NODE_GAIN_DB = (1.0, -1.0, 0.5, -0.5, 1.0, -1.0)  # per node id 0..5
CHANGED_SESSION = 5  # the drawn day of the `session` kind (never a training or selection session)


def change_scenario(kind: str, base: str = "office"):
    """(scenario, session, others) of a test room with one kind of change."""
    from pcc.simulator.config import DoorChange, MoveChange, NodeGainChange, load_scenario

    scen = load_scenario(base)
    if kind == "furniture":
        name, dx = FURNITURE
        changes = [MoveChange(kind="move", object=name, dx_m=-dx, dy_m=0.0)]
    elif kind == "door":
        changes = [DoorChange(kind="door", state="open", angle_deg=DOOR_ANGLE_DEG)]
    elif kind == "temperature":
        changes = [NodeGainChange(kind="node_gain", node=n.id, gain_db=NODE_GAIN_DB[n.id % len(NODE_GAIN_DB)]) for n in scen.nodes]
    elif kind == "person":
        return scen, 0, 1
    elif kind == "session":
        return scen, CHANGED_SESSION, 0
    else:
        raise UserError(f"unknown change {kind!r}: expected one of {', '.join(CHANGE_KINDS)}")
    return scen.model_copy(update={"changes": [*scen.changes, *changes]}), 0, 0


def _simulate_cached(out: Path, scenario, person: str, minutes: float, seed: int, *, session: int, others: int,
                     pdr: bool) -> Path:
    """Write a simulated recording unless `out` already holds one."""
    from pcc.dataset import write_recording
    from pcc.simulator.recording import simulate_recording

    out = Path(out)
    if out.exists() and out.stat().st_size > 0:
        return out
    rec = simulate_recording(scenario, person, minutes, seed, pdr=pdr, session=session, others=others)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_recording(out, rec)
    return out


def simulate_change(out: Path, kind: str | None, person: str, minutes: float, seed: int, *, session: int = 0, others: int = 0,
                    base: str = "office") -> Path:
    """Write a test recording (cached: an existing file is kept). kind None: the reference room
    (`base`: a scenario, e.g. `office-lively`) in `session` with `others` walkers; otherwise
    `change_scenario(kind, base)`."""
    scen = base
    if kind is not None:
        scen, session, others = change_scenario(kind, base)
    return _simulate_cached(out, scen, person, minutes, seed, session=session, others=others, pdr=True)


def simulate_empty_room(out: Path, kind: str | None, *, session: int = 0, minutes: float = 1.0, seed: int = 100,
                        base: str = "office") -> Path:
    """The test room of `kind` (or the reference room `base` in `session`) with nobody in it: what
    the gateway captures there (cached). The `person` kind's empty room has no walker at all."""
    scen = base
    if kind is not None:
        scen, session, _ = change_scenario(kind, base)
    return _simulate_cached(out, scen, "none", minutes, seed, session=session, others=0, pdr=False)


def simulate_day(work: Path, person: str, seed: int, session: int, *, minutes: float,
                 base: str = "office") -> tuple[Path, Path]:
    """One drawn day's walk of `person` and that day's empty room, cached in `work` under the names
    bench/test_robustness.py gives them (`P1-s3-3min.h5`, `empty-s3.h5`), so other benches reuse its
    recordings: (walk, empty room)."""
    empty = simulate_empty_room(work / f"empty-s{session}.h5", None, session=session, base=base)
    walk = simulate_change(work / f"{person}-s{session}-{minutes:g}min.h5", None, person, minutes, seed,
                           session=session, base=base)
    return walk, empty


def _chart(model_dir: str | Path, data_path: str | Path, *, with_position: bool, empty_room: str | Path | None = None):
    model = load_model_dir(model_dir)
    pre = CirPreprocessor.from_model_info(model.info)
    background = None
    if empty_room is not None and pre.needs_fp_index:
        background, _ = background_from_recording(empty_room, model.info.links)
    data = prepare(data_path, model.info.links, preprocessor=pre, background=background, with_position=with_position)
    return model, data, run_onnx(model, data.x)


def refit_scores(model_dir: str | Path, data_path: str | Path, ks=REFIT_POINTS, *,
                 empty_room: str | Path | None = None) -> dict[str, dict[str, float]]:
    """{"model": {mae_m, ce90_m}, "k=3": {...}, ...}: the model's transform, then affine refits on
    k reference points (each +-0.25 s, spread over the recording as surveyed points would be),
    scored on every frame of the recording. `empty_room`: the test room empty, whose background a
    complex_residual model subtracts instead of its training day's (ignored by other kinds)."""
    model, data, chart = _chart(model_dir, data_path, with_position=True, empty_room=empty_room)
    if data.position is None or model.info.transform is None:
        raise UserError(f"{data_path} needs `position` and {model_dir} a transform to be scored")
    position = data.position.astype(np.float64)
    finite = np.isfinite(position).all(axis=1)

    def score(matrix) -> dict[str, float]:
        err = metrics.position_errors_m(affine.apply(np.asarray(matrix), chart)[finite], position[finite])
        mae, ce90 = metrics.mae_ce90(err)
        return {"mae_m": round(mae, 4), "ce90_m": round(ce90, 4)}

    out = {"model": score(model.info.transform.matrix)}
    for k in ks:
        windows = reference_windows(data.t, reference_indices(len(chart), k))
        fit = fit_reference_transform(chart, windows, [position[w] for w in windows])
        out[f"k={k}"] = score(fit.matrix)
    return out


def pdr_validation_loss(model_dir: str | Path, data_path: str | Path, *, pairs: int = 8192, seed: int = 1,
                        window_s: float = DEFAULT_WINDOW_S, beta_tau_s: float = DEFAULT_BETA_TAU_S,
                        empty_room: str | Path | None = None) -> float:
    """The training loss, beta * (|f(x_n) - f(x_k)| - d_PDR(n, k))^2 averaged over seeded pairs, of
    the served chart on a recording with `velocity`; reads cir, t and velocity, never `position`
    (`empty_room` as `refit_scores`: the recording's room, empty, label-free too)."""
    _, data, chart = _chart(model_dir, data_path, with_position=False, empty_room=empty_room)
    if data.velocity is None:
        raise UserError(f"{data_path} has no `velocity`: the PDR validation loss needs the walker's foot PDR")
    batch = PairSampler(data.t, data.velocity, window_s=window_s, beta_tau_s=beta_tau_s, seed=seed).batch(pairs)
    chart_distance = np.linalg.norm(chart[batch.n] - chart[batch.k], axis=1)
    return float(np.mean(batch.beta * (chart_distance - batch.distance_m) ** 2))


def concat_recordings(paths: list[Path], out: Path, gap_s: float = 60.0) -> Path:
    """One training recording from several: each next one's clock starts gap_s after the last
    frame, longer than any pair window, so no PDR pair spans two days."""
    from pcc.dataset import Recording, read_recording, write_recording

    if out.exists():
        return out
    recs = [read_recording(p) for p in paths]
    t, offset = [], 0.0
    for r in recs:
        t.append(r.t - r.t[0] + offset)
        offset = t[-1][-1] + gap_s
    t0 = recs[0].t[0]
    cat = lambda name: np.concatenate([getattr(r, name) for r in recs])  # noqa: E731
    write_recording(out, Recording(meta=recs[0].meta, cir=cat("cir"), t=np.concatenate(t) + t0, position=cat("position"),
                                   velocity=cat("velocity")))
    return out


def main(argv: list[str] | None = None) -> int:
    """`python -m pcc.models.robustness concat OUT IN1 IN2 ...`: several days of the training walker as one training recording."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m pcc.models.robustness", description=main.__doc__)
    ap.add_argument("command", choices=["concat"])
    ap.add_argument("out", type=Path)
    ap.add_argument("inputs", type=Path, nargs="+")
    args = ap.parse_args(argv)
    print(concat_recordings(args.inputs, args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
