"""`pcc simulate`: one simulated recording (docs/contract.md)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from pcc.errors import UserError


def _attach_imu(path: Path, walk, person, seed: int, t0: float) -> None:
    try:
        from pcc.simulator.foot_imu import simulate_foot_imu
    except ImportError as exc:
        raise UserError(f"--imu needs the foot-IMU simulator (pcc.simulator.foot_imu), which is not available: {exc}") from exc
    import h5py
    import numpy as np

    try:
        imu = simulate_foot_imu(walk, person, rate_hz=200.0, seed=seed)
    except ValueError as exc:
        raise UserError(f"--imu: {exc}") from exc
    try:
        with h5py.File(path, "a") as f:
            grp = f.require_group("imu")
            for name in ("t", "acc", "gyr"):
                if name in grp:
                    del grp[name]
            grp.create_dataset("t", data=t0 + np.asarray(imu.t_s, dtype=np.float64))
            grp.create_dataset("acc", data=np.asarray(imu.acc_mps2, dtype=np.float32))
            grp.create_dataset("gyr", data=np.asarray(imu.gyr_dps, dtype=np.float32))
            f.attrs["imu_rate_hz"] = 200.0
    except OSError as exc:
        raise UserError(f"cannot add the IMU to {path}: {exc}") from exc


def scene_person(person: str, *, imu: bool = False):
    """--person: a person, or None for `none` (an empty room, which has no foot IMU)."""
    from pcc.simulator.config import load_person

    if person.lower() == "none":
        if imu:
            raise UserError("--imu needs someone wearing it: it cannot go with --person none")
        return None
    return load_person(person)


@click.command(name="simulate")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="output recording (.h5)")
@click.option("--person", default="P0", show_default=True, help="P0, P1, P2, a person .toml file, or none (an empty room)")
@click.option("--minutes", type=float, default=1.0, show_default=True, help="length of the walk")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--scenario", default="office", show_default=True, help="scenario name or .toml file")
@click.option("--no-pdr", is_flag=True, help="leave out the foot-PDR `velocity`")
@click.option("--imu", is_flag=True, help="also store a simulated foot IMU (200 Hz) in the `imu/` group")
@click.option("--plot", "plot", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="draw room, nodes, links, path and a CIR waterfall to this PNG")
@click.option("--session", type=int, default=0, show_default=True,
              help="the day: 0 the reference room; others move, add or remove objects, open doors, shift gains")
@click.option("--others", type=int, default=0, show_default=True, help="more walkers, never in `position`")
@click.option("--absent-fraction", "absent_fraction", type=float, default=0.0, show_default=True,
              help="fraction of the time the person is out of the room (leaves and comes back)")
@click.option("--others-absent-fraction", "others_absent_fraction", type=float, default=0.0, show_default=True,
              help="the same for each of the other walkers (each on its own schedule); `people` counts who is in")
@click.option("--liveliness", type=float, default=None,
              help="how much the empty room moves by itself, 0 (still) .. 1 (the lively end); default: the scenario's")
@click.option("--quiet", is_flag=True, help="no progress bar")
def simulate(out: Path, person: str, minutes: float, seed: int, scenario: str, no_pdr: bool, imu: bool,
             plot: Path | None, session: int, others: int, absent_fraction: float, others_absent_fraction: float,
             liveliness: float | None,
             quiet: bool) -> None:
    """Simulate a person walking through the passive UWB mesh; write the recording to OUT."""
    from pcc.simulator.config import load_scenario
    from pcc.simulator.mesh import MeshSimulator
    from pcc.simulator.recording import check_output_path, n_frames_for, start_time_s, write_simulation

    n = n_frames_for(minutes)
    if seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")
    check_output_path(out)
    scen = load_scenario(scenario, liveliness=liveliness)
    pers = scene_person(person, imu=imu)
    if plot is not None and not plot.parent.exists():
        raise UserError(f"--plot {plot}: folder {plot.parent} does not exist")
    if imu:
        try:
            import pcc.simulator.foot_imu  # noqa: F401
        except ImportError as exc:
            raise UserError(f"--imu needs the foot-IMU simulator (pcc.simulator.foot_imu), which is not available: {exc}") from exc
    sim = MeshSimulator(scen, pers, seed=seed, session=session, others=others, absent_fraction=absent_fraction,
                        others_absent_fraction=others_absent_fraction)
    t_start = time.perf_counter()
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="frame", desc="simulate", file=sys.stderr, mininterval=1.0, disable=None)
    try:
        walk = write_simulation(out, sim, minutes, pdr=not no_pdr, progress=bar.update if bar else None,
                                keep_walk=imu or plot is not None)
    finally:
        if bar is not None:
            bar.close()
    wall_s = time.perf_counter() - t_start
    if imu:
        _attach_imu(out, walk, pers, seed, start_time_s(seed))
    if plot is not None:
        from pcc.simulator.plot import plot_recording

        plot_recording(out, plot, scen, walk if pers is not None else None)  # nobody: no walk to draw
    sim_s = n / 40.0
    click.echo(f"wrote {out}: {n} superframes x {len(sim.links)} links ({sim_s:.0f} s simulated in "
               f"{wall_s:.1f} s, {sim_s / wall_s:.1f} simulated s per wall s)")
