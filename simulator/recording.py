"""Whole recordings: walk, reports and PDR chunk by chunk, in memory or streamed to a file."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcc.constants import SUPERFRAME_RATE_HZ, WINDOW_TAPS
from pcc.dataset import Recording, RecordingMeta, RecordingWriter
from pcc.errors import UserError
from pcc.simulator.config import Person, Scenario, load_person, load_scenario
from pcc.simulator.constants import TAP_PERIOD_NS
from pcc.simulator.mesh import MeshSimulator
from pcc.simulator.motion import Walk

RATE_HZ = SUPERFRAME_RATE_HZ
#: recordings start at a fixed Unix time derived from the seed, so the same seed gives the same file
EPOCH_S = 1_700_000_000.0
CHUNK_FRAMES = 2000
#: per-frame diagnostics stored next to `cir`: name -> (per-frame shape in links, dtype)
EXTRA_DATASETS = {"link_lost": np.bool_, "fp_index": np.uint16, "rxpacc": np.uint16, "std_noise": np.uint16}


def start_time_s(seed: int) -> float:
    return EPOCH_S + 86_400.0 * (int(seed) % 10_000)


@dataclass
class Chunk:
    walk: Walk
    t: np.ndarray
    present: np.ndarray  # (n,) bool: someone is in the room (the labelled person or another)
    people: np.ndarray  # (n,) uint8: how many people are in the room
    position: np.ndarray  # (n, 2) float32: the labelled walk's position, NaN while they are away
    others_position: np.ndarray  # (n, K, 2) float32: the other walkers' positions, NaN while away
    cir: np.ndarray  # lost reports hold the link's previous window, as the gateway's buffer would
    lost: np.ndarray
    fp_index: np.ndarray
    rxpacc: np.ndarray
    std_noise: np.ndarray
    velocity: np.ndarray | None


def n_frames_for(minutes: float) -> int:
    if not np.isfinite(minutes) or minutes <= 0:
        raise UserError(f"--minutes must be a positive number, got {minutes}")
    return max(1, int(round(minutes * 60.0 * RATE_HZ)))


def iter_simulation(
    sim: MeshSimulator, n_frames: int, *, pdr: bool = True, chunk_frames: int = CHUNK_FRAMES
) -> Iterator[Chunk]:
    pdr = pdr and sim.person is not None
    walker = sim.walker(rate_hz=RATE_HZ)
    t0 = start_time_s(sim.seed)
    last = np.zeros((len(sim.links), WINDOW_TAPS), dtype=np.complex64)
    done = 0
    while done < n_frames:
        n = min(chunk_frames, n_frames - done)
        walk = walker.next(n)
        rep = sim.reports(walk)
        cir = rep.cir
        if rep.lost.any():
            # hold the last received window of a link whose report was lost
            cir = cir.copy()
            for li in np.flatnonzero(rep.lost.any(axis=0)):
                col = cir[:, li]
                idx = np.where(~rep.lost[:, li], np.arange(n), -1)
                idx = np.maximum.accumulate(idx)
                held = np.where((idx >= 0)[:, None], col[np.maximum(idx, 0)], last[li][None, :])
                cir[:, li] = held
        last = cir[-1].copy()
        position = walk.position.astype(np.float32)
        position[~rep.present] = np.nan
        others = rep.others_position.astype(np.float32)
        others[~rep.others_present] = np.nan
        people = rep.people
        yield Chunk(
            walk=walk,
            t=t0 + walk.t_s,
            present=people > 0,
            people=people,
            position=position,
            others_position=others,
            cir=cir,
            lost=rep.lost,
            fp_index=rep.fp_index,
            rxpacc=rep.rxpacc,
            std_noise=rep.std_noise,
            velocity=sim.pdr_velocity(walk) if pdr else None,
        )
        done += n


def recording_meta(sim: MeshSimulator, minutes: float) -> RecordingMeta:
    return RecordingMeta(
        links=list(sim.links),
        first_path_tap=sim.first_path_tap,
        rate_hz=RATE_HZ,
        scenario=sim.scenario.name,
        seed=sim.seed,
        nodes=list(sim.nodes),
        extra={
            "person": sim.person.name if sim.person is not None else "none",
            "source": "simulator",
            "minutes": float(minutes),
            "tap_period_ns": TAP_PERIOD_NS,
            "carrier_hz": float(sim.radio.carrier_hz),
            "session": sim.session,
            "environment": sim.environment.to_json(),
            "others": sim.n_others,
            "absent_fraction": sim.presence.absent_fraction,
            "others_absent_fraction": sim.others_absent_fraction,
            "liveliness": sim.scenario.liveliness.level,
        },
    )


def simulate_recording(
    scenario: Scenario | str,
    person: Person | str | None,
    minutes: float = 1.0,
    seed: int = 0,
    pdr: bool = True,
    *,
    session: int = 0,
    others: int = 0,
    absent_fraction: float = 0.0,
    others_absent_fraction: float = 0.0,
    other_people: Sequence[Person | str] | None = None,
    liveliness: float | None = None,
) -> Recording:
    """A whole simulated recording in memory (`pcc.dataset.Recording`); person None: nobody;
    `liveliness` another level of the room's small motions than the scenario's (0..1)."""
    sim = MeshSimulator(load_scenario(scenario, liveliness=liveliness),
                        None if person in (None, "none") else load_person(person), seed=seed,
                        session=session, others=others, absent_fraction=absent_fraction,
                        others_absent_fraction=others_absent_fraction, other_people=other_people)
    pdr = pdr and sim.person is not None
    n = n_frames_for(minutes)
    chunks = list(iter_simulation(sim, n, pdr=pdr))
    cat = lambda name: np.concatenate([getattr(c, name) for c in chunks])  # noqa: E731
    return Recording(
        meta=recording_meta(sim, minutes),
        cir=cat("cir"),
        t=cat("t"),
        position=cat("position"),
        velocity=cat("velocity") if pdr else None,
        present=cat("present"),
        people=cat("people"),
        extras={"link_lost": cat("lost"), "fp_index": cat("fp_index"), "rxpacc": cat("rxpacc"), "std_noise": cat("std_noise"),
                **({"others_position": cat("others_position")} if sim.n_others else {})},
    )


def check_output_path(path: str | Path) -> Path:
    """Fail early, before any work, when the recording cannot be written where asked."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"--out {path} is a directory, not a file")
    if not path.parent.is_dir():
        raise UserError(f"cannot write recording {path}: folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise UserError(f"cannot write recording {path}: permission denied")
    return path


def write_simulation(
    path: str | Path,
    sim: MeshSimulator,
    minutes: float,
    *,
    pdr: bool = True,
    progress: Callable[[int], None] | None = None,
    keep_walk: bool = False,
) -> Walk | None:
    """Stream a simulated recording to `path` chunk by chunk; returns the walk when asked."""
    n = n_frames_for(minutes)
    path = check_output_path(path)
    pdr = pdr and sim.person is not None
    L = len(sim.links)
    extras = {name: ((L,), dtype) for name, dtype in EXTRA_DATASETS.items()}
    if sim.n_others:
        extras["others_position"] = ((sim.n_others, 2), np.float32)
    walks = []
    with RecordingWriter(
        path, recording_meta(sim, minutes), with_position=True, with_velocity=pdr, with_present=True, with_people=True,
        extra_datasets=extras, chunk_frames=CHUNK_FRAMES,
    ) as writer:
        for chunk in iter_simulation(sim, n, pdr=pdr):
            arrays = dict(cir=chunk.cir, t=chunk.t, position=chunk.position, present=chunk.present, people=chunk.people,
                          link_lost=chunk.lost, fp_index=chunk.fp_index, rxpacc=chunk.rxpacc, std_noise=chunk.std_noise)
            if sim.n_others:
                arrays["others_position"] = chunk.others_position
            if pdr:
                arrays["velocity"] = chunk.velocity
            writer.append(**arrays)
            if keep_walk:
                walks.append(chunk.walk)
            if progress is not None:
                progress(len(chunk.t))
    return Walk.concatenate(walks) if keep_walk else None
