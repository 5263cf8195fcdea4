"""The typed health of the whole gateway: `GET /health` and the WebSocket health message.

The acquisition's part (nodes, links, superframes) comes from `pcc.gateway.contract` as it is; the
service adds what it sees itself (positions, inference, model, calibration, clients, position log).
One pydantic model for both transports, so the OpenAPI document describes what /ws sends too.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from pcc.gateway.contract import LinkHealth, NodeHealth, SuperframeHealth
from pcc.gateway.service.pipeline.latency import MillisecondsWindow


class ActiveTransform(BaseModel):
    matrix: list[list[float]] = Field(description="[[a, b, c], [d, e, f]]: [x, y] = M @ [u, v, 1]")
    kind: str
    source: Literal["calibration", "model"]
    id: int | None
    rmse_m: float | None


class PositionsHealth(BaseModel):
    rate_hz: float = Field(description="positions published per second over the last 2 s")
    published: int
    seq: int | None = Field(description="superframe of the latest position")


class InferenceHealth(BaseModel):
    submitted: int
    processed: int
    uncharted: int = Field(0, description="epochs of an empty room: presence said nobody was there, so no chart was computed")
    skipped: int = Field(description="epochs replaced while pending: inference fell behind")
    errors: int
    last_error: str | None
    nonfinite_charts: int
    latency_ms_p50: float | None = Field(description="last report of the superframe -> chart")
    latency_ms_p99: float | None
    from_emit_ms_p50: float | None = Field(description="epoch released by the ring buffer -> chart")
    from_emit_ms_p99: float | None
    compute_ms_p50: float | None = Field(description="preprocessing and the ONNX call")
    compute_ms_p99: float | None
    threads: int
    position_ms_p50: float | None = Field(None, description="last report of the superframe -> position handed to the bus")
    position_ms_p99: float | None = None
    position_complete_ms_p50: float | None = Field(None, description="the same over superframes with every link fresh "
                                                   "(no wait for a report lost on air)")
    position_complete_ms_p99: float | None = None
    inline: bool | None = Field(None, description="the model runs inline where epochs arrive (no inference thread)")

    @classmethod
    def of(cls, worker, charts, position_ms: MillisecondsWindow, *, threads: int,
           position_complete_ms: MillisecondsWindow | None = None) -> InferenceHealth:
        """From the superframe worker's `WorkerStats`, the pipeline's `ChartStats` and the
        publisher's last report -> published windows."""
        w = worker.stats
        latency, emit, compute = (charts.latency_ms.percentiles(), charts.emit_ms.percentiles(),
                                  charts.compute_ms.percentiles())
        position = position_ms.percentiles()
        complete = position_complete_ms.percentiles() if position_complete_ms is not None else (None, None)
        return cls(submitted=w.submitted, processed=charts.processed, uncharted=charts.uncharted, skipped=w.skipped,
                   errors=w.errors, last_error=w.last_error, nonfinite_charts=charts.nonfinite_charts,
                   latency_ms_p50=latency[0], latency_ms_p99=latency[1], from_emit_ms_p50=emit[0],
                   from_emit_ms_p99=emit[1], compute_ms_p50=compute[0], compute_ms_p99=compute[1],
                   threads=threads, position_ms_p50=position[0], position_ms_p99=position[1], inline=worker.inline,
                   position_complete_ms_p50=complete[0], position_complete_ms_p99=complete[1])


class ClientsHealth(BaseModel):
    subscribers: int
    dropped_messages: int


class PositionLogHealth(BaseModel):
    enabled: bool = False
    pending: int = 0
    written: int = 0
    dropped: int = 0
    pruned: int = 0  # deleted or thinned by the retention rule (pcc.gateway.service.store.retention)
    errors: int = 0


class MeshEventsHealth(BaseModel):
    recorded: int = Field(0, description="node and link state changes written to the database")
    pending: int = 0
    errors: int = 0


class ZonesHealth(BaseModel):
    count: int = 0
    occupied: list[int] = Field(default_factory=list, description="ids of the occupied zones")
    events: dict[str, int] = Field(default_factory=dict, description="enter / exit events since start")
    events_written: int = 0
    events_pending: int = 0
    write_errors: int = 0


class MqttHealth(BaseModel):
    url: str = Field(description="the broker, without credentials")
    gateway_id: str
    connected: bool
    connects: int
    connection_errors: int
    messages_published: int
    publish_errors: int
    discovery_published: int
    last_error: str | None
    positions_sent: int
    dropped: dict[str, int] = Field(description="bus (publisher behind), disconnected (positions while the broker "
                                    "was away), buffer (events past the outage buffer)")
    position_rate_hz: float
    commands: dict[str, int] = Field(default_factory=dict, description="commands received on "
                                     "<prefix>/<id>/command/<name>, by name")


class ChartBackgroundHealth(BaseModel):
    source: Literal["captured", "learnt"] | None = Field(
        description="the room's own empty room for the chart: captured (POST /occupancy/background) or learnt while "
        "empty; null until one is known (the model's training day is subtracted meanwhile)")
    t: float | None = Field(description="Unix seconds of its last update")
    learnt_blocks: int = Field(description="2 s blocks of empty room learnt since the gateway started")
    capturing: bool


class CaptureHealth(BaseModel):
    state: Literal["capturing", "done", "refused"] = Field(
        description="the last empty-room capture: running, taken, or refused because the room was not empty")
    t: float = Field(description="Unix seconds: when it started (capturing) or ended")
    seconds: float
    reason: str | None = Field(description="refused: what was not like an empty room (what moved)")
    variation: float | None = Field(description="spread of the captured windows over the receiver noise's (upper "
                                                "quartile over links; about 1 in an empty room)")
    motion: float | None = Field(description="change between windows 2 s apart over the noise's, likewise")


class PeopleHealth(BaseModel):
    people: int | None = Field(description="0, 1, or 2 (two or more); null while unknown (no empty room of this room)")
    probability: float | None = Field(description="the classifier's P(two or more) over the last second")
    counting: bool = Field(description="a count model is loaded")


class OccupancyHealth(BaseModel):
    present: bool | None = Field(description="null while the detector does not know (no empty room known and the "
                                             "room not moving, or its first 0.3 s)")
    t: float
    since: float | None = Field(description="Unix seconds of the last change")
    presence_score: float | None = Field(description="detection statistic over the entry threshold (above 1: above it); "
                                                "null while no empty room is known")
    background: Literal["learning", "capturing", "known"] = Field(
        description="learning: no empty room known yet (first static spell is learnt); capturing: POST /occupancy/background running")
    rebaselines: int = Field(description="times a static changed room was re-learnt as empty")
    relearns: int = Field(0, description="empty rooms given up because they did not fit the receiver noise "
                                         "(captured with someone moving, or an 'empty' room that kept moving)")
    problem: str | None = Field(None, description="while the empty room is learnt again after one was given up: why")
    relearn_reason: str | None = Field(None, description="why the last empty room was given up (kept after re-learning)")
    noise_ratio: float | None = Field(None, description="the empty room's spread over the receiver noise's, upper "
                                                        "quartile over links (about 1; above 1.6 it is given up)")
    capture: CaptureHealth | None = Field(None, description="the last POST /occupancy/background (or button press)")
    ignored_taps: int = Field(0, description="CIR taps (all links) left out of the presence score: those the "
                                             "presence_ignore_areas_m reach and those that changed at a re-learning")
    chart_background: ChartBackgroundHealth | None = Field(
        None, description="complex_residual models: the chart's empty room (docs/presence.md); null for other models")
    people: PeopleHealth | None = Field(None, description="the people count (docs/people.md); null when switched off")


class EnvironmentChange(BaseModel):
    score: float | None = Field(description="live room against the model's training room; null until known")
    threshold: float
    warning: bool
    message: str | None


class RefusalsHealth(BaseModel):
    """`GET /health` `refused` (filled by the API, pcc.gateway.api.refusals): connections, subscribers and requests the gateway turned away."""

    connections: int = Field(description="connections closed with 503 at once: max_connections were open")
    idle_closed: int = Field(description="connections closed for sending nothing within request_timeout_s")
    subscribers: dict[str, int] = Field(description="WebSocket (close 1013) and SSE (503) clients past their caps")
    requests: dict[str, int] = Field(description="requests refused, by reason (docs/security.md)")


class GatewayHealth(BaseModel):
    """`GET /health`."""

    t: float = Field(description="Unix seconds of the snapshot")
    running: bool
    nodes: list[NodeHealth] = Field(description="empty for a gateway without a live mesh (replay)")
    links: list[LinkHealth]
    superframe: SuperframeHealth | None
    positions: PositionsHealth
    inference: InferenceHealth
    model: dict[str, Any] | None = Field(description="the model in use (path, sha256, links, ...)")
    calibration: ActiveTransform | None = Field(description="the transform in use; null = uncalibrated")
    clients: ClientsHealth
    position_log: PositionLogHealth
    mesh_events: MeshEventsHealth
    zones: ZonesHealth = Field(default_factory=ZonesHealth)
    mqtt: MqttHealth | None = Field(None, description="null without --mqtt-url")
    occupancy: OccupancyHealth
    environment_change: EnvironmentChange
    refused: RefusalsHealth | None = Field(None, description="what the HTTP side turned away (GET /health only)")


class HealthMessage(GatewayHealth):
    """The WebSocket health message: `GatewayHealth` tagged with its type."""

    type: Literal["health"] = "health"

