"""The room as the dashboard draws it: the floor outline and the walking zone, in room metres.

The outline is the one the zones are checked against (`zone_service.room_for`: the setting, the
simulated scenario's room, or the nodes' outline grown by 1 m); the walking zone is the
`walk_zone_m` setting, else the simulated scenario's, else unknown (None).
"""

from __future__ import annotations

from shapely.geometry.base import BaseGeometry


def outline_of(room: BaseGeometry | None) -> list[list[float]] | None:
    """[[x, y], ...] around a polygon's exterior (the closing point dropped)."""
    if room is None or room.is_empty or not hasattr(room, "exterior"):
        return None
    return [[round(float(x), 4), round(float(y), 4)] for x, y in list(room.exterior.coords)[:-1]]


def walk_zone_for(settings) -> list[list[float]] | None:
    if settings.walk_zone_m:
        return [[float(x), float(y)] for x, y in settings.walk_zone_m]
    if settings.simulate:
        from pcc.simulator import load_scenario

        zone = load_scenario(settings.simulate_scenario).zone
        (x0, x1), (y0, y1) = zone.x_m, zone.y_m
        return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    return None
