"""Walks for the PDR tests: the simulator's own walker, and a standing 'walk' for noise figures."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcc.simulator import MeshSimulator, load_person, load_scenario


@dataclass
class StillWalk:
    t_s: np.ndarray
    position: np.ndarray


def sim_walk(seconds: float = 30.0, person: str = "P0", seed: int = 3):
    p = load_person(person)
    sim = MeshSimulator(load_scenario("office"), p, seed=seed)
    return sim, p, sim.walker(rate_hz=40.0).next(int(round(seconds * 40.0)))


def still_walk(seconds: float = 20.0) -> StillWalk:
    t = np.arange(int(seconds * 40)) / 40.0
    return StillWalk(t, np.zeros((len(t), 2)))


def window_errors(t_s: np.ndarray, v_pdr: np.ndarray, position: np.ndarray, window_s: float = 10.0,
                  step_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """|integrated PDR displacement| vs |true displacement| per window, as a share of the distance walked.

    Returns (errors, distances); windows under 1 m walked are left out (a % of nothing).
    """
    rate = 1.0 / float(np.median(np.diff(t_s)))
    n = int(round(window_s * rate))
    step = int(round(step_s * rate))
    disp = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (v_pdr[1:] + v_pdr[:-1]) * np.diff(t_s)[:, None], axis=0)])
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(position, axis=0), axis=1))])
    errs, dists = [], []
    for a in range(0, len(t_s) - n, step):
        b = a + n
        walked = path[b] - path[a]
        if walked < 1.0:
            continue
        d_pdr = np.linalg.norm(disp[b] - disp[a])
        d_true = np.linalg.norm(position[b] - position[a])
        errs.append(abs(d_pdr - d_true) / walked)
        dists.append(walked)
    return np.asarray(errs), np.asarray(dists)
