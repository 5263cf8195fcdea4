"""Recordings where people come and go, starting with the session's empty room (for the people count's
tests and bench): the first seconds are what an installer's `POST /occupancy/background` measures."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from pcc.dataset import Recording, write_recording
from pcc.simulator import simulate_recording


def crowd_recording(path: Path, person: str, other: str, *, session: int, seed: int, minutes: float,
                    empty_s: float = 10.0, others: int = 1, absent_fraction: float = 0.35,
                    others_absent_fraction: float = 0.5) -> Path:
    """`empty_s` of the session's empty room, then `minutes` of `person` and `others` walkers
    (each `other`) coming and going; written to `path` (the recording format, with `people`)."""
    empty = simulate_recording("office", None, minutes=empty_s / 60, seed=seed + 1000, pdr=False, session=session)
    walk = simulate_recording("office", person, minutes=minutes, seed=seed, pdr=False, session=session, others=others,
                              absent_fraction=absent_fraction, others_absent_fraction=others_absent_fraction,
                              other_people=[other] * others)
    write_recording(path, join(empty, walk))
    return path


def join(empty: Recording, walk: Recording) -> Recording:
    """The empty room's frames, then the walk's (its clock continues the empty room's)."""
    n0 = len(empty)
    period = float(np.median(np.diff(walk.t)))
    t = np.concatenate([empty.t - empty.t[0], empty.t[-1] - empty.t[0] + period + walk.t - walk.t[0]]) + walk.t[0]
    extras = {}
    for name, value in walk.extras.items():
        before = empty.extras.get(name)
        if before is None:  # the walkers' positions: nobody there yet
            before = np.full((n0,) + value.shape[1:], np.nan, value.dtype)
        extras[name] = np.concatenate([before, value])
    return Recording(
        meta=walk.meta, cir=np.concatenate([empty.cir, walk.cir]), t=t,
        position=np.concatenate([np.full((n0, 2), np.nan, np.float32), walk.position]),
        present=np.concatenate([np.zeros(n0, bool), walk.present]),
        people=np.concatenate([np.zeros(n0, np.uint8), walk.people]), extras=extras)


def read_truth_people(path: Path) -> np.ndarray:
    """`pcc emulate --truth-out`'s CSV as (N, 4): t, x, y (NaN while the walker is away), people."""
    with open(path, newline="") as f:
        rows = [(float(r["t"]), float(r["x"] or "nan"), float(r["y"] or "nan"), float(r["people"]))
                for r in csv.DictReader(f)]
    return np.array(rows, dtype=np.float64).reshape(-1, 4)
