"""Request and response models of the HTTP API; their JSON schema is the OpenAPI document."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from pcc.gateway.service.health import ActiveTransform


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class PositionOut(BaseModel):
    """One superframe's position (also each SSE event and each /ws position message)."""

    type: Literal["position"] = "position"
    seq: int
    t: float = Field(description="Unix seconds of the superframe")
    x: float | None = Field(description="metres, room frame; null until a transform is known, while nobody is "
                            "there and while two or more people are (`people` 2, docs/people.md)")
    y: float | None
    chart: list[float] | None = Field(description="[u, v], the network's chart coordinates; null while nobody is there "
                                      "and while two or more people are")
    calibrated: bool
    n_links: int = Field(description="links with a fresh report in this superframe")
    quality: float = Field(ge=0, le=1)
    degraded: bool
    latency_ms: float = Field(description="last report of the superframe -> position computed")
    t_report_mono: float = Field(description="CLOCK_MONOTONIC seconds of the superframe's last report")
    t_emit_mono: float = Field(description="CLOCK_MONOTONIC seconds when the acquisition released the epoch")
    present: bool = Field(True, description="someone is in the room (false: x, y and chart are null)")
    presence_score: float | None = Field(None, description="occupancy statistic over its entry threshold (above 1: above it)")
    people: int | None = Field(None, ge=0, le=2, description="people in the room: 0, 1, or 2 meaning two or more "
                               "(docs/people.md); null while no empty room is known")
    people_score: float | None = Field(None, description="the counter's statistic over its threshold for two or more "
                                       "(above 1: above it); null while nobody is there or no empty room is known")
    zones: list[int] | None = Field(default_factory=list, description="ids of the zones occupied after this position "
                                    "(debounced: docs/mqtt.md, 'Zones'); null while unknown (two or more people)")


class ChartPoint(_In):
    """A reference position with the chart coordinates measured there."""

    x: float = Field(description="metres")
    y: float = Field(description="metres")
    chart: list[float] = Field(min_length=2, max_length=2, description="[u, v]")


class IntervalPoint(_In):
    """A reference position where the person stood from t_start to t_end (Unix seconds): the
    gateway averages the chart positions it produced in that interval."""

    x: float
    y: float
    t_start: float
    t_end: float


class CalibrateRequest(_In):
    points: list[ChartPoint | IntervalPoint] = Field(min_length=1, max_length=1000)
    kind: Literal["affine", "similarity"] = "affine"


class CalibrateResponse(BaseModel):
    id: int
    kind: str
    matrix: list[list[float]] = Field(description="[[a, b, c], [d, e, f]]: [x, y] = M @ [u, v, 1]")
    rmse_m: float
    n_points: int
    residuals_m: list[float]


class CalibrationRecord(BaseModel):
    id: int
    created_t: float
    kind: str
    matrix: list[list[float]]
    rmse_m: float
    n_points: int
    residuals_m: list[float]
    points: list[dict[str, Any]]
    model_hash: str | None
    active: bool


class CalibrationOut(BaseModel):
    active: ActiveTransform | None = Field(description="the transform in use; null = uncalibrated")
    history: list[CalibrationRecord]


class ModelSwapRequest(_In):
    path: str = Field(min_length=1, max_length=4096, description="a model directory on the gateway's filesystem")


class ModelOut(BaseModel):
    active: dict[str, Any]
    registry: list[dict[str, Any]]


class MeshOut(BaseModel):
    links: list[str]
    nodes: list[dict[str, Any]]
    window_taps: int
    rate_hz: float | None
    room: list[list[float]] | None = Field(None, description="the floor outline [[x, y], ...] in metres (the one "
                                           "zones are checked against); null when unknown")
    walk_zone: list[list[float]] | None = Field(None, description="the walking zone's outline [[x, y], ...] in "
                                                "metres; null when unknown")
    presence_ignore_areas: list[list[list[float]]] = Field(
        default_factory=list, description="floor areas [[[x, y], ...], ...] whose reflections do not count as "
                                          "presence (a door's sweep: the presence_ignore_areas_m setting)")


class LoggedPosition(BaseModel):
    t: float
    x: float | None
    y: float | None
    calibrated: bool
    quality: float


class PositionLogOut(BaseModel):
    start: float
    end: float
    total: int = Field(description="positions the log holds in [start, end]")
    positions: list[LoggedPosition] = Field(description="at most max_points of them, evenly spaced, oldest first")


class ErrorOut(BaseModel):
    detail: str


class ZoneIn(_In):
    """A zone: a simple polygon in room metres, inside the room, with a unique name."""

    name: str = Field(max_length=64, description="unique, ignoring case and surrounding spaces")
    polygon: list[list[float]] = Field(max_length=256, description="[[x, y], ...] in metres, in order around the outline")
    margin_m: float | None = Field(None, ge=0, le=10, description="enter needs this far inside the edge, exit this far "
                                   "outside (default: the zone_margin_m setting, 0.2 m)")
    dwell_s: float | None = Field(None, ge=0, le=3600, description="for this long without a break "
                                  "(default: the zone_dwell_s setting, 1 s)")


class ZoneOut(BaseModel):
    id: int
    name: str
    polygon: list[list[float]]
    margin_m: float
    dwell_s: float
    occupied: bool | None = Field(description="null while unknown: two or more people in the room (docs/people.md)")


class ZoneEventOut(BaseModel):
    """Someone entered or left a zone (also on /ws and SSE, and on MQTT `<prefix>/<id>/event`)."""

    type: Literal["zone"] = "zone"
    zone: int
    name: str
    event: Literal["enter", "exit"]
    t: float = Field(description="Unix seconds of the superframe that completed the dwell")


class OccupancyOut(BaseModel):
    present: bool | None = Field(description="someone is in the room (the latest position's `present`); null while "
                                             "the presence detector does not know yet, or before the first position")
    t: float | None = Field(description="Unix seconds of the latest position")
    presence_score: float | None = Field(None, description="the detector's statistic over its entry threshold")
    people: int | None = Field(None, ge=0, le=2, description="people in the room: 0, 1, or 2 meaning two or more; null "
                               "while no empty room is known (docs/people.md)")
    people_score: float | None = Field(None, description="the counter's statistic over its threshold for two or more")
    zones: dict[str, bool | None] = Field(description="zone id -> occupied; null while unknown (two or more people)")
