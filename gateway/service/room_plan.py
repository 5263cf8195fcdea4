"""The room, resolved once at start from the settings: where zones may be, what the dashboard
draws, and where something moves by itself.

* `floor`: the room's floor polygon in room metres. Zones are checked against it and the
  dashboard draws it: the `room_polygon_m` setting, else the nodes' outline grown by
  `NODE_OUTLINE_MARGIN_M` (a real mesh's nodes hang on or near the walls), else unknown.
* `walk_zone_m`: the area people walk in (the dashboard's calibration spots), or unknown.
* `ignore_areas_m`: areas where something moves by itself (a door's sweep); presence leaves out
  the CIR taps their reflections reach (`pipeline.room_monitor.ignored_taps`).

`pcc serve --simulate` fills these settings from the simulated scenario before the service starts
(`pcc.gateway.cli`); the service itself never asks the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import shapely
from shapely.geometry.base import BaseGeometry

from pcc.errors import UserError
from pcc.gateway.contract import MeshSpec
from pcc.gateway.service.zones.geometry import ZoneError, polygon_from_points

#: a real mesh's nodes hang on or near the walls: the room is taken as their outline grown by this
NODE_OUTLINE_MARGIN_M = 1.0


@dataclass(frozen=True)
class RoomPlan:
    floor: BaseGeometry | None
    walk_zone_m: list[list[float]] | None
    ignore_areas_m: list[list[tuple[float, float]]]

    @classmethod
    def resolve(cls, settings, mesh: MeshSpec) -> RoomPlan:
        """From `ServeSettings` (`room_polygon_m`, `walk_zone_m`, `presence_ignore_areas_m`) and the
        mesh's node positions; UserError for a room polygon that is not one."""
        walk = [[float(x), float(y)] for x, y in settings.walk_zone_m] if settings.walk_zone_m else None
        return cls(floor=_floor(settings, mesh), walk_zone_m=walk,
                   ignore_areas_m=list(settings.presence_ignore_areas_m or []))

    def outline(self) -> list[list[float]] | None:
        """[[x, y], ...] around the floor's exterior (the closing point dropped), for the dashboard."""
        room = self.floor
        if room is None or room.is_empty or not hasattr(room, "exterior"):
            return None
        return [[round(float(x), 4), round(float(y), 4)] for x, y in list(room.exterior.coords)[:-1]]


def _floor(settings, mesh: MeshSpec) -> BaseGeometry | None:
    if settings.room_polygon_m:
        try:
            return polygon_from_points(settings.room_polygon_m, "room_polygon_m")
        except ZoneError as exc:
            raise UserError(f"invalid serve settings: {exc}") from None
    points = shapely.multipoints([(float(n["x"]), float(n["y"])) for n in mesh.nodes]) if mesh.nodes else None
    if points is None or shapely.convex_hull(points).area <= 0:
        return None
    return shapely.convex_hull(points).buffer(NODE_OUTLINE_MARGIN_M, join_style="mitre")
