"""Sessions: seeded days in the same room, each with a listed set of changes.

Session 0 is the reference room exactly as the scenario file describes it. Session N > 0 draws,
from its own seed, what a day changes in an office: every clutter point a few centimetres off,
some named objects moved (up to 0.5 m), one removed, a new one brought in, the door closed, open
or opened and closed during the recording, and per-node gain offsets (the receivers' temperature).
A scenario file can name its own changes (`[[changes]]`, the same records), applied in every
session before the drawn ones, so an experiment can sweep one change at a time.

The changes are the whole difference between sessions: the walk, the noise and every other random
stream depend on the recording's seed only, so a session-0 simulator of a scenario that lists a
session's changes gives exactly that session's recording (tests/simulator/test_session.py).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from pcc.errors import UserError
from pcc.simulator.config import (
    AddChange,
    Change,
    ClutterJitterChange,
    DoorChange,
    MoveChange,
    NodeGainChange,
    RemoveChange,
    Scatterer,
    Scenario,
)

#: what a day brings in: (name, radar cross-section m^2), typical office objects, not measured
_NEW_OBJECTS = (("chair", 0.3), ("bag", 0.1), ("cardboard box", 0.5), ("laptop", 0.2), ("coat stand", 0.4))
#: a moved object goes this far at most (m)
MAX_MOVE_M = 0.5
#: per-node gain offset of a day (dB, standard deviation): assumed, see simulator/README.md
NODE_GAIN_DB_SIGMA = 0.5


@dataclass
class Environment:
    """The room of one session: the scenario with its static changes applied, the changes
    themselves (for the recording's `environment` attribute) and what varies per report."""

    scenario: Scenario
    changes: list[Change]
    session: int
    node_gain_db: dict[int, float] = field(default_factory=dict)
    door: DoorChange | None = None

    def to_json(self) -> str:
        return json.dumps([c.model_dump() for c in self.changes])


def session_changes(scenario: Scenario, session: int) -> list[Change]:
    """The changes session `session` draws (none for session 0)."""
    if session < 0:
        raise UserError(f"--session must be >= 0, got {session}")
    if session == 0:
        return []
    rng = np.random.default_rng([int(session), 0x5E55])
    out: list[Change] = [ClutterJitterChange(kind="clutter_jitter", sigma_m=round(float(rng.uniform(0.01, 0.03)), 4),
                                             seed=int(session))]
    names = [s.name for s in scenario.scatterers]
    removed = None
    if names and rng.uniform() < 0.25:
        removed = names[int(rng.integers(len(names)))]
        out.append(RemoveChange(kind="remove", object=removed))
    for name in names:
        if name != removed and rng.uniform() < 0.4:
            r = rng.uniform(0.05, MAX_MOVE_M)
            a = rng.uniform(-np.pi, np.pi)
            out.append(MoveChange(kind="move", object=name, dx_m=round(float(r * np.cos(a)), 3),
                                  dy_m=round(float(r * np.sin(a)), 3)))
    if rng.uniform() < 0.5:
        name, rcs = _NEW_OBJECTS[int(rng.integers(len(_NEW_OBJECTS)))]
        x, y = _free_spot(scenario, rng)
        out.append(AddChange(kind="add", name=name, x=round(x, 3), y=round(y, 3),
                             z=round(float(rng.uniform(0.4, 1.2)), 3), rcs_m2=rcs))
    if scenario.door is not None:
        u = rng.uniform()
        if u < 0.4:
            out.append(DoorChange(kind="door", state="closed"))
        elif u < 0.75:
            out.append(DoorChange(kind="door", state="open", angle_deg=round(float(rng.uniform(20, 90)), 1)))
        else:
            out.append(DoorChange(kind="door", state="moving", angle_deg=round(float(rng.uniform(45, 90)), 1),
                                  toggle_every_s=round(float(rng.uniform(40, 120)), 1), seed=int(session)))
    for node in scenario.nodes:
        out.append(NodeGainChange(kind="node_gain", node=node.id,
                                  gain_db=round(float(rng.normal(0.0, NODE_GAIN_DB_SIGMA)), 3)))
    return out


def _free_spot(scenario: Scenario, rng: np.random.Generator) -> tuple[float, float]:
    """A floor spot outside the walking zone (with the clutter's margin) and away from the nodes."""
    sx, sy, _ = scenario.room.size_m
    (x0, x1), (y0, y1) = scenario.zone.x_m, scenario.zone.y_m
    m = scenario.clutter.zone_margin_m
    nodes = np.array([[n.x, n.y] for n in scenario.nodes])
    for _ in range(1000):
        p = np.array([rng.uniform(0.2, sx - 0.2), rng.uniform(0.2, sy - 0.2)])
        if x0 - m < p[0] < x1 + m and y0 - m < p[1] < y1 + m:
            continue
        if np.min(np.linalg.norm(nodes - p, axis=1)) < scenario.clutter.node_clearance_m:
            continue
        return float(p[0]), float(p[1])
    raise UserError(f"scenario {scenario.name!r}: no free spot for a new object outside the walking zone")


def apply_changes(scenario: Scenario, changes: list[Change], session: int = 0) -> Environment:
    """The room after `changes`; UserError for a change that names an unknown object or node."""
    scatterers = {s.name: s for s in scenario.scatterers}
    clutter = scenario.clutter
    sx, sy, sz = scenario.room.size_m
    node_ids = {n.id for n in scenario.nodes}
    node_gain: dict[int, float] = {}
    door = None
    for c in changes:
        if isinstance(c, (MoveChange, RemoveChange)) and c.object not in scatterers:
            raise UserError(f"scenario {scenario.name!r}: change {c.kind!r} names unknown object {c.object!r} "
                            f"(objects: {', '.join(scatterers) or 'none'})")
        if isinstance(c, MoveChange):
            s = scatterers[c.object]
            x = float(np.clip(s.x + c.dx_m, 0.05, sx - 0.05))
            y = float(np.clip(s.y + c.dy_m, 0.05, sy - 0.05))
            scatterers[c.object] = s.model_copy(update={"x": x, "y": y})
        elif isinstance(c, RemoveChange):
            del scatterers[c.object]
        elif isinstance(c, AddChange):
            if not (0 < c.x < sx and 0 < c.y < sy and 0 < c.z < sz):
                raise UserError(f"scenario {scenario.name!r}: added object {c.name!r} lies outside the room")
            scatterers[c.name] = Scatterer(name=c.name, x=c.x, y=c.y, z=c.z, rcs_m2=c.rcs_m2)
        elif isinstance(c, ClutterJitterChange):
            clutter = clutter.model_copy(update={"jitter_m": c.sigma_m, "jitter_seed": c.seed})
        elif isinstance(c, DoorChange):
            if scenario.door is None:
                raise UserError(f"scenario {scenario.name!r}: a door change needs a [door] in the scenario")
            door = c
        elif isinstance(c, NodeGainChange):
            if c.node not in node_ids:
                raise UserError(f"scenario {scenario.name!r}: change node_gain names unknown node {c.node}")
            node_gain[c.node] = node_gain.get(c.node, 0.0) + c.gain_db
    room = scenario.model_copy(update={"scatterers": list(scatterers.values()), "clutter": clutter})
    return Environment(room, list(changes), int(session), node_gain, door)


def environment(scenario: Scenario, session: int = 0) -> Environment:
    """The scenario's own changes, then those of `session`, applied."""
    return apply_changes(scenario, [*scenario.changes, *session_changes(scenario, session)], session)


def door_angle_deg(change: DoorChange | None, t_s: np.ndarray) -> np.ndarray:
    """Opening of the door at times t_s (s since the recording began); 0 = closed."""
    t = np.asarray(t_s, dtype=float)
    if change is None or change.state == "closed":
        return np.zeros_like(t)
    if change.state == "open":
        return np.full_like(t, change.angle_deg)
    # moving: toggles at seeded times (gaps of swing_s plus an exponential, mean toggle_every_s), each
    # swing a raised cosine of swing_s
    rng = np.random.default_rng([change.seed, 0xD00])
    horizon = float(t.max(initial=0.0)) + 1.0
    toggles = np.zeros(0)
    while not toggles.size or toggles[-1] < horizon:  # fixed blocks: the same times however long
        gaps = change.swing_s + rng.exponential(max(change.toggle_every_s - change.swing_s, 1e-3), size=64)
        block = (toggles[-1] if toggles.size else 0.0) + np.cumsum(gaps)
        toggles = np.concatenate([toggles, block])
    k = np.searchsorted(toggles, t, side="right")  # toggles passed
    since = t - np.where(k > 0, toggles[np.maximum(k - 1, 0)], -np.inf)
    frac = np.clip(since / change.swing_s, 0.0, 1.0)
    opening = (k % 2 == 1)
    level = np.where(opening, frac, 1.0 - frac)
    level = np.where(k == 0, 0.0, level)
    return change.angle_deg * 0.5 * (1 - np.cos(np.pi * level))
