"""Shared helpers: bare-physics scenario variants and a matched-filter delay estimate."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.simulator import Impairments, MeshSimulator, load_person, load_scenario


def variant(name: str = "office", *, walls: dict | None = None, order: int | None = None, scatterers: bool = True,
            clutter: bool = True, diffuse: bool | None = None, liveliness: float = 0.0):
    """The scenario with some physics switched off, to look at one effect at a time: a still room
    by default, and without the diffuse tail when the clutter is off too (unless `diffuse`)."""
    scen = load_scenario(name, liveliness=liveliness)
    room = scen.room
    if walls is not None:
        refl = {k: 0.0 for k in ("x_min", "x_max", "y_min", "y_max", "floor", "ceiling")}
        refl.update(walls)
        room = room.model_copy(update={"reflection": room.reflection.model_copy(update=refl)})
    if order is not None:
        room = room.model_copy(update={"max_order": order})
    update = {"room": room}
    if not scatterers:
        update["scatterers"] = []
    if not clutter:
        update["clutter"] = scen.clutter.model_copy(update={"count": 0})
    if not (clutter if diffuse is None else diffuse):
        update["diffuse"] = scen.diffuse.model_copy(update={"absorption": 0.0})
    return scen.model_copy(update=update)


def ideal_sim(scenario, person="P0", links=None, seed=0) -> MeshSimulator:
    return MeshSimulator(scenario, load_person(person), seed=seed, links=links, impairments=Impairments.none())


def matched_position(window: np.ndarray, sim: MeshSimulator, lo: float, hi: float) -> float:
    """Window position x (taps) whose pulse p(k - x) best explains `window` (least squares, complex
    gain), searched coarse then fine."""
    k = np.arange(window.shape[-1])

    def best(xs):
        basis = sim.pulse(k[None, :] - xs[:, None])  # (X, K)
        score = np.abs(basis @ window) ** 2 / np.sum(basis**2, axis=1)
        return float(xs[int(np.argmax(score))])

    x = best(np.arange(lo, hi, 0.05))
    return best(np.arange(x - 0.06, x + 0.06, 0.002))


@pytest.fixture(scope="session")
def office():
    return load_scenario("office")
