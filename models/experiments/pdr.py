"""`pcc experiment pdr`: how good must the walker's dead reckoning be for the chart to learn the room?

PCC's only supervision is the PDR distance d(n, k) between two frames. Here the same P0 walk (the
same CIRs) is trained from velocities of known quality:

* `exact`: the simulator's foot velocity without sensor errors (its PDR error model set to zero);
* one error at a time on top of it: a scale error (every distance too long), a heading drift that
  grows linearly in time (the velocity turns slowly), white velocity noise;
* `simulator model`: the simulator's own foot-PDR error model (1-3 % scale, a few degrees a
  minute of drift plus a random walk, noise), what every other experiment trains from;
* `pcc pdr`: the velocity that `pcc pdr` reconstructs from the simulated raw foot IMU
  (`pcc simulate --imu`, then `pcc pdr`), i.e. the whole chain a deployment would run.

The variants share the exact recording's CIRs through HDF5 external links and hold only their own
`velocity`, so a sweep costs one simulation.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np

from pcc.models.experiments import plots
from pcc.models.experiments.runner import SEEDS, TRAIN_PERSON, Table, Workspace

SCALE_ERRORS: tuple[float, ...] = (0.03, 0.1, 0.2, 0.3)
DRIFTS_DPM: tuple[float, ...] = (3, 10, 20, 45)
NOISES_MPS: tuple[float, ...] = (0.05, 0.1, 0.2, 0.5)


def degrade_velocity(t_s: np.ndarray, velocity_mps: np.ndarray, *, scale_error: float = 0.0, drift_dpm: float = 0.0,
                     noise_mps: float = 0.0, seed: int = 0) -> np.ndarray:
    """A velocity with a known error: scaled by 1 + scale_error, turned by drift_dpm degrees a minute, plus noise."""
    heading = np.radians(drift_dpm) * (t_s - t_s[0]) / 60.0
    c, s = np.cos(heading), np.sin(heading)
    v = velocity_mps.astype(np.float64) * (1.0 + scale_error)
    out = np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)
    out += noise_mps * np.random.default_rng(seed).standard_normal(out.shape)
    return out.astype(np.float32)


def linked_recording(path: Path, base: Path, velocity_mps: np.ndarray | None) -> None:
    """A recording that reads every dataset of `base` through external links, with its own `velocity`."""
    with h5py.File(base, "r") as b, h5py.File(path, "w", libver="latest") as f:
        for key, value in b.attrs.items():
            f.attrs[key] = value
        for name in b:
            if name != "velocity" or velocity_mps is None:
                f[name] = h5py.ExternalLink(base.name, name)
        if velocity_mps is not None:
            f.create_dataset("velocity", data=velocity_mps)


def _exact_person():
    from pcc.simulator.config import PdrErrors, load_person

    zero = PdrErrors(scale_error_range=(0.0, 0.0), heading_drift_dpm_sigma=0.0, heading_random_walk_dpsm=0.0,
                     noise_swing_mps=0.0, noise_stance_mps=0.0)
    return load_person(TRAIN_PERSON).model_copy(update={"pdr": zero})


def _imu_recording(ws: Workspace, minutes: float, seed: int) -> Path:
    """P0's walk with a simulated foot IMU and `pcc pdr`'s velocity, made by the two commands themselves."""
    from pcc.models.pdr_cli import pdr
    from pcc.simulator.cli import simulate

    def write(path: Path) -> None:
        with contextlib.redirect_stdout(sys.stderr):  # their summaries are not this command's last line
            simulate.main(["--out", str(path), "--person", TRAIN_PERSON, "--minutes", f"{minutes:g}", "--seed", str(seed),
                           "--imu", "--quiet"], standalone_mode=False)
            pdr.main(["--data", str(path)], standalone_mode=False)

    return ws.make_recording(f"{TRAIN_PERSON}-{minutes:g}min-seed{seed}-pcc-pdr", write)


#: the kinds of error: key -> (table label, plot axis)
KINDS = {"scale": ("scale error", "relative scale error"), "drift": ("heading drift (deg/min)", "heading drift (deg/min)"),
         "noise": ("velocity noise (m/s)", "velocity noise sd (m/s)")}


def run(ws: Workspace, scale_errors: Sequence[float] = SCALE_ERRORS, drifts_dpm: Sequence[float] = DRIFTS_DPM,
        noises_mps: Sequence[float] = NOISES_MPS, with_imu: bool = True) -> dict:
    variants = ([("scale", 0.0, 0.0, 0.0, 0.0)]  # level 0: the exact velocity
                + [("scale", e, e, 0.0, 0.0) for e in scale_errors]
                + [("drift", d, 0.0, d, 0.0) for d in drifts_dpm]
                + [("noise", n, 0.0, 0.0, n) for n in noises_mps])
    # recordings: P1, P2, exact, its variants, P0; models: one per variant, the standard one; the IMU pair
    ws.plan(2 + len(variants) + 1 + len(variants) + 1 + (2 if with_imu else 0), "experiment pdr")
    tests = ws.test_recordings()
    minutes, seed = ws.recipe.train_minutes, SEEDS[TRAIN_PERSON]
    exact = ws.simulated_recording(_exact_person(), minutes, seed, tag="pdr-exact")
    with h5py.File(exact, "r") as f:
        t, v_exact = f["t"][...], f["velocity"][...]

    results: dict[str, dict] = {}
    rows = []
    for kind, level, scale, drift, noise in variants:
        tag = f"{kind}{level:g}" if level else ""
        name = f"pdr-{tag or 'exact'}"
        data = exact if not tag else ws.make_recording(
            f"{exact.stem}-{tag}",
            lambda p, s=scale, d=drift, n=noise: linked_recording(
                p, exact, degrade_velocity(t, v_exact, scale_error=s, drift_dpm=d, noise_mps=n, seed=seed)))
        s = ws.scores(ws.model(f"pcc-full-w10-{name}", data), tests)
        results[name] = {"kind": kind, "level": level, **s}
        rows.append([KINDS[kind][0] if tag else "exact (no PDR error)", level,
                     s["P1"]["mae_m"], s["P1"]["ce90_m"], s["P2"]["mae_m"], s["P2"]["ce90_m"]])
    standard = ws.scores(ws.standard_model("pcc", window_s=10.0), tests)
    rows.append(["simulator PDR model (default)", "1-3 %, ~3 deg/min", standard["P1"]["mae_m"], standard["P1"]["ce90_m"],
                 standard["P2"]["mae_m"], standard["P2"]["ce90_m"]])
    if with_imu:
        imu = ws.scores(ws.model("pcc-full-w10-pcc-pdr", _imu_recording(ws, minutes, seed)), tests)
        rows.append(["`pcc pdr` from the foot IMU", "gaitmap RTS Kalman", imu["P1"]["mae_m"], imu["P1"]["ce90_m"],
                     imu["P2"]["mae_m"], imu["P2"]["ce90_m"]])
    table = Table(
        "PCC accuracy against the quality of the PDR velocity it is trained from (full mesh, window 10 s; metres)",
        ["velocity", "level", "P1 MAE", "P1 CE90", "P2 MAE", "P2 CE90"], rows,
        notes=["Every row trains on the same P0 walk (the same CIRs); only `velocity` differs. One error at a time on "
               "the exact foot velocity: scale (1 + e), heading turned by drift x t, white noise per 25 ms frame. "
               "The paper trains from its own foot PDR only and does not vary it."],
    )
    ws.write_table("pdr", table)
    exact_mae = results["pdr-exact"]["P1"]["mae_m"]
    for kind, (label, axis) in KINDS.items():
        pts = [(0.0, exact_mae)] + [(r["level"], r["P1"]["mae_m"]) for r in results.values() if r["kind"] == kind and r["level"]]
        plots.lines(ws.plot_path(f"pdr-{kind}"), f"P1 MAE against the PDR's {label}", axis, "MAE (m)",
                    [plots.Series("P1, this error alone", [p[0] for p in pts], [p[1] for p in pts])],
                    references={"simulator PDR model": standard["P1"]["mae_m"],
                                **({"pcc pdr (foot IMU)": rows[-1][2]} if with_imu else {})})
    ws.close()
    return {"exact_p1_mae_m": exact_mae, "simulator_model_p1_mae_m": standard["P1"]["mae_m"],
            "pcc_pdr_p1_mae_m": rows[-1][2] if with_imu else None,
            "variants": {k: v["P1"]["mae_m"] for k, v in results.items()}}
