"""Zones: named polygons in room metres, checked once, then tested against every position.

Pure: no I/O, no clock. The HTTP layer validates a zone with `check_zone` before anything is
stored (each refusal is one sentence for a 422), and the inference thread feeds every position
to a `ZoneTracker`, which says which zones are occupied and when someone entered or left one.

Geometry is shapely 2 (GEOS): validity, area, coverage by the room and the point-in-polygon test
are the library's, not hand-written. The areas the tracker tests are prepared once per zone
(`shapely.prepare`), so a test costs a few microseconds.

Enter/exit hysteresis (per zone, `margin_m` and `dwell_s`)
----------------------------------------------------------
A position estimate wanders by a few decimetres around the truth, so a person standing on a zone's
edge would otherwise flicker in and out forty times a second. The tracker keeps one state per zone,
occupied or not, and changes it only on evidence that lasts:

* an unoccupied zone becomes occupied (`enter`) once the positions have stayed inside the zone
  shrunk by `margin_m` (at least `margin_m` inside its edge) for `dwell_s` without a break;
* an occupied zone becomes free (`exit`) once the positions have stayed outside the zone grown
  by `margin_m` (at least `margin_m` beyond its edge) for `dwell_s` without a break. A position
  without coordinates (nobody present, or no calibration yet) counts as outside every zone.

A position in the band of width 2 x `margin_m` around the edge, or one on the occupied side,
breaks the run. The event's `t` is the time of the superframe that completed the run (so it
lags the crossing by `dwell_s`); `dwell_s = 0` and `margin_m = 0` give the raw polygon test.
Defaults: 0.2 m (about the chart's error after calibration) and 1.0 s.

Held while two or more people are in the room (`update(..., held=True)`): no one position says
where each of them is, so no zone changes state and none starts a run; every zone's occupancy is
unknown (None) until one person is left, then the rule above resumes from the states as they were
(docs/people.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from pcc.gateway.service.errors import InvalidRequest
from pcc.gateway.service.events import ZoneEvent

DEFAULT_MARGIN_M = 0.2
DEFAULT_DWELL_S = 1.0
MAX_VERTICES = 256
MAX_NAME_LENGTH = 64
#: areas and distances below this count as zero (a micrometre, in room metres)
_EPS_M = 1e-6


class ZoneError(InvalidRequest, ValueError):
    """A zone the gateway refuses; the message says what is wrong (the API answers 422 with it)."""


def room_polygon(size_x_m: float, size_y_m: float) -> Polygon:
    """The floor of a box room [0, size_x] x [0, size_y] (the simulator's scenarios are boxes)."""
    return shapely.box(0.0, 0.0, float(size_x_m), float(size_y_m))


def polygon_from_points(points: Sequence[Sequence[float]], what: str = "room") -> Polygon:
    """A simple polygon from [[x, y], ...] (a room or a zone); ZoneError naming `what` if it is not one."""
    if len(points) > MAX_VERTICES:
        raise ZoneError(f"{what}: {len(points)} vertices, at most {MAX_VERTICES} are allowed")
    coords: list[tuple[float, float]] = []
    for i, p in enumerate(points):
        if len(p) != 2:
            raise ZoneError(f"{what}: vertex {i} has {len(p)} coordinates; give [x, y] in metres")
        x, y = float(p[0]), float(p[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ZoneError(f"{what}: vertex {i} is not finite ({p[0]}, {p[1]}); coordinates must be numbers in metres")
        coords.append((x, y))
    if len(coords) > 1 and coords[0] == coords[-1]:
        coords.pop()  # a closed ring given explicitly
    distinct = set(coords)
    if len(distinct) < 3:
        raise ZoneError(f"{what}: degenerate polygon, it has {len(distinct)} distinct vertices and needs at least 3")
    if _on_one_line(coords):
        raise ZoneError(f"{what}: degenerate polygon, its vertices lie on one line (area 0)")
    poly = Polygon(coords)
    if not shapely.is_valid(poly):
        raise ZoneError(f"{what}: self-intersecting polygon, its edges cross or touch "
                        f"({shapely.is_valid_reason(poly)}); give the vertices in order around the outline")
    return poly


def _on_one_line(coords: list[tuple[float, float]]) -> bool:
    """All vertices on one straight line (to a micrometre over the polygon's size)."""
    pts = np.asarray(coords, dtype=np.float64)
    singular = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    return bool(singular[1] <= _EPS_M * max(1.0, float(singular[0])))


def check_zone(name: str, points: Sequence[Sequence[float]], *, room: BaseGeometry | None,
               margin_m: float = DEFAULT_MARGIN_M, dwell_s: float = DEFAULT_DWELL_S,
               other_names: Iterable[str] = ()) -> Polygon:
    """Validate a zone; return its polygon or raise ZoneError with the reason.

    `other_names` are the names of the other stored zones (a name is unique, ignoring case and
    surrounding spaces); `room` is the room's floor polygon (None: no room known, no check).
    """
    clean = name.strip()
    if not clean:
        raise ZoneError("name: a zone needs a non-empty name")
    if len(clean) > MAX_NAME_LENGTH:
        raise ZoneError(f"name: at most {MAX_NAME_LENGTH} characters")
    if clean.casefold() in {n.strip().casefold() for n in other_names}:
        raise ZoneError(f"name: a zone named {clean!r} exists already; zone names must be unique")
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise ZoneError(f"margin_m: must be a finite number >= 0, got {margin_m}")
    if not (math.isfinite(dwell_s) and dwell_s >= 0):
        raise ZoneError(f"dwell_s: must be a finite number >= 0, got {dwell_s}")
    poly = polygon_from_points(points, "polygon")
    if room is not None and not room.buffer(_EPS_M).covers(poly):
        outside = poly.difference(room)
        bx0, by0, bx1, by1 = room.bounds
        raise ZoneError(f"polygon: {outside.area:.3g} m^2 of the zone lie outside the room "
                        f"(x {bx0:g}..{bx1:g} m, y {by0:g}..{by1:g} m)")
    if margin_m > 0 and poly.buffer(-margin_m).is_empty:
        raise ZoneError(f"margin_m: the zone is narrower than twice its margin ({margin_m:g} m), so nobody "
                        f"could ever be counted inside it; draw it larger or lower margin_m")
    return poly


@dataclass(frozen=True, eq=False)
class Zone:
    """A stored zone with its prepared test areas (build with `Zone.build`)."""

    id: int
    name: str
    polygon: tuple[tuple[float, float], ...]
    margin_m: float = DEFAULT_MARGIN_M
    dwell_s: float = DEFAULT_DWELL_S
    enter_area: BaseGeometry = field(default=None, repr=False)  # type: ignore[assignment]
    exit_area: BaseGeometry = field(default=None, repr=False)  # type: ignore[assignment]

    @classmethod
    def build(cls, id: int, name: str, polygon: Sequence[Sequence[float]], *, margin_m: float = DEFAULT_MARGIN_M,
              dwell_s: float = DEFAULT_DWELL_S) -> Zone:
        poly = polygon_from_points(polygon, "polygon")
        enter = poly.buffer(-margin_m) if margin_m > 0 else poly
        exit_ = poly.buffer(margin_m) if margin_m > 0 else poly
        shapely.prepare(enter)
        shapely.prepare(exit_)
        return cls(int(id), name.strip(), tuple((float(x), float(y)) for x, y in polygon), float(margin_m),
                   float(dwell_s), enter, exit_)

    def to_dict(self) -> dict:
        return {"id": self.id, "name": self.name, "polygon": [list(p) for p in self.polygon],
                "margin_m": self.margin_m, "dwell_s": self.dwell_s}


@dataclass
class _State:
    occupied: bool = False
    run_since_t: float | None = None  # start of the current run towards the other state


class ZoneTracker:
    """Debounced occupancy of every zone, one position at a time (the module docstring's rule).

    `set_zones` may be called from another thread than `update`: it replaces one reference, which
    `update` picks up at its next call. A zone keeps its state across an update of its geometry.
    All zones are tested in one vectorised shapely call per position (about 20 us for 10 zones).
    """

    def __init__(self, zones: Sequence[Zone] = ()) -> None:
        self._states: dict[int, _State] = {}
        self.held = False  # two or more people: every zone's occupancy unknown
        self.set_zones(zones)

    @property
    def zones(self) -> tuple[Zone, ...]:
        return self._set[0]

    def set_zones(self, zones: Sequence[Zone]) -> None:
        zones = tuple(zones)
        # one vectorised contains_xy over all zones per position (a scalar call costs ~10 us each)
        enter = np.array([z.enter_area for z in zones], dtype=object)
        exit_ = np.array([z.exit_area for z in zones], dtype=object)
        self._set = (zones, enter, exit_)  # one reference: `update` in another thread sees all or nothing

    def occupancy(self) -> dict[int, bool | None]:
        """Zone id -> occupied, for every current zone (None: unknown, while held)."""
        states = self._states
        if self.held:
            return {z.id: None for z in self._set[0]}
        return {z.id: bool(states.get(z.id) and states[z.id].occupied) for z in self._set[0]}

    def update(self, t: float, xy: tuple[float, float] | None, *,
               held: bool = False) -> tuple[list[int] | None, list[ZoneEvent]]:
        """Feed one position (None: nobody there, or no coordinates); returns the ids of the
        occupied zones after it and the enter/exit events it completed. `held`: two or more
        people, the zones keep their states and their occupancy is unknown (None, no events)."""
        zones, enter_areas, exit_areas = self._set
        states = self._states
        self.held = bool(held)
        if held:
            for state in states.values():
                state.run_since_t = None
            return None, []
        if len(states) > len(zones):  # forget zones that were removed
            ids = {z.id for z in zones}
            for stale in [k for k in states if k not in ids]:
                del states[stale]
        events: list[ZoneEvent] = []
        occupied: list[int] = []
        if not zones:
            return occupied, events
        have_xy = xy is not None and math.isfinite(xy[0]) and math.isfinite(xy[1])
        if have_xy:
            in_enter = shapely.contains_xy(enter_areas, xy[0], xy[1])
            in_exit = shapely.contains_xy(exit_areas, xy[0], xy[1])
        for i, zone in enumerate(zones):
            state = states.get(zone.id)
            if state is None:
                state = states[zone.id] = _State()
            if state.occupied:
                towards_change = not (have_xy and in_exit[i])
            else:
                towards_change = have_xy and bool(in_enter[i])
            if not towards_change:
                state.run_since_t = None
            else:
                if state.run_since_t is None or t < state.run_since_t:
                    state.run_since_t = t
                if t - state.run_since_t >= zone.dwell_s:
                    state.occupied = not state.occupied
                    state.run_since_t = None
                    events.append(ZoneEvent(zone.id, zone.name, "enter" if state.occupied else "exit", float(t)))
            if state.occupied:
                occupied.append(zone.id)
        return occupied, events
