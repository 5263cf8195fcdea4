"""Settings of the gateway service (everything `pcc serve` needs beyond the mesh).

Same layering as the mesh configuration (`pcc.gateway.acquisition.settings`): the `[serve]` table of the TOML file,
then `PCC_*` environment variables, then command-line options, each winning over the one before.
Validated once here; a bad value is refused at start with a message that names it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from pcc.gateway.event_loop import EventLoopChoice
from pcc.gateway.settings_file import load_table_settings


class ServeSettings(BaseSettings):
    """The gateway service. Environment: `PCC_DB_URL`, `PCC_MODEL_DIR`, `PCC_API_TOKEN`, ..."""

    model_config = SettingsConfigDict(env_prefix="PCC_", extra="forbid", frozen=True, allow_inf_nan=False)

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    data_dir: Path = Field(Path("data"), description="where the default SQLite file lives")
    db_url: str | None = Field(None, description="SQLAlchemy URL; default sqlite:///<data_dir>/pcc.db")
    model_dir: Path | None = Field(None, description="model directory; default: the last active one in the database")
    api_token: str | None = Field(None, repr=False, description="when set, mutating endpoints need `Authorization: Bearer <token>`")
    read_token: str | None = Field(None, repr=False, description="reads positions, health, history; needed (or the "
                                   "API token) for every read when listening beyond loopback (pcc.gateway.api.access)")
    public_read: bool = Field(False, description="beyond loopback, serve reads without a token (the operator's choice)")
    ssl_certfile: Path | None = Field(None, description="TLS certificate (PEM): uvicorn serves https and wss")
    ssl_keyfile: Path | None = Field(None, description="TLS private key (PEM), with ssl_certfile")
    cors_origins: list[str] = Field(default_factory=list, description="origins allowed by CORS; empty: none (closed)")
    auth_max_failures: int = Field(10, ge=1, description="wrong tokens per client address within auth_window_s before 429")
    auth_max_failures_global: int = Field(100, ge=1, description="wrong tokens from all addresses together within "
                                          "auth_window_s before every address that has not shown a right token "
                                          "within the last hour gets 429 (docs/security.md)")
    auth_window_s: float = Field(60.0, gt=0)
    allowed_hosts: list[str] = Field(default_factory=list, description="Host names (beyond loopback names, IP "
                                     "literals and this machine's name) a browser may reach the gateway by; "
                                     "'*.example' for sub-domains, '*' for any: a DNS rebinding guard")

    max_connections: int = Field(512, ge=16, le=1_000_000, description="open connections before new ones get 503 "
                                 "at once (lowered to fit the descriptor limit, less 128 for the gateway's own)")
    max_header_bytes: int = Field(16 * 1024, ge=1024, le=1024 * 1024, description="request line and headers "
                                  "above this get 431 before the rest is read")
    max_headers: int = Field(100, ge=8, le=10_000, description="header fields above this get 431")
    request_timeout_s: float = Field(10.0, gt=0, le=600, description="a request's headers and body must arrive "
                                     "within this of the connection waiting for it (408; slowloris)")
    idle_timeout_s: float = Field(5.0, gt=0, le=3600, description="a kept-alive connection idle this long is closed")
    ws_max_message_bytes: int = Field(4096, ge=256, le=16 * 1024 * 1024, description="a WebSocket message from a "
                                      "client above this closes it (1009): clients send one auth message")
    ws_auth_timeout_s: float = Field(5.0, gt=0, le=60, description="a /ws client without a header token must send "
                                     "its auth message within this (else close 1008)")
    ws_max_clients: int = Field(128, ge=0, le=100_000, description="WebSocket clients at once; past it close 1013 "
                                "(MQTT is for broker-scale fan-out)")
    sse_max_clients: int = Field(32, ge=0, le=100_000, description="SSE streams at once; past it 503")
    simulate: bool = False
    simulate_person: str = "P1"
    simulate_scenario: str = "office"
    simulate_seed: int = 0

    gil_switch_interval_s: float = Field(0.0005, gt=0, le=0.1, description="sys.setswitchinterval for serve: "
                                         "how long the inference thread may wait for the GIL (Python's default is 5 ms)")
    event_loop: EventLoopChoice = Field("auto", description="the event loop of the service's and the acquisition's "
                                        "threads: uvloop's where it is installed ('auto'), 'uvloop', or asyncio's own "
                                        "'asyncio' (pcc.gateway.event_loop)")
    inference_threads: int = Field(1, ge=1, le=64, description="onnxruntime intra-op threads")
    inference_inline_below_ms: float = Field(1.0, ge=0, le=25.0, description="run a model whose single-frame run "
                                             "takes at most this inline where the epoch arrives (no thread hand-over); "
                                             "0: always on the inference thread")
    position_average_frames: int = Field(3, ge=1, le=40, description="the chart served (and its position) is the "
                                         "mean of this many consecutive superframes' (3: 25 ms of lag); 1: each "
                                         "superframe's own; not used with smoothing")
    smoothing: bool = Field(False, description="constant-velocity Kalman filter on the positions (replaces the mean)")
    kalman_accel_sigma_mps2: float = Field(1.0, gt=0)
    kalman_measurement_sigma_m: float = Field(0.25, gt=0)
    max_speed_mps: float = Field(2.5, gt=0)
    chart_history_s: float = Field(3600.0, gt=0, description="chart positions kept for calibration intervals")

    ws_queue_size: int = Field(64, ge=1, le=100_000, description="messages queued per WebSocket / SSE client")
    health_interval_s: float = Field(0.5, gt=0, le=1.0, description="health messages on /ws (at least 1/s)")
    send_buffer_bytes: int = Field(65536, ge=0, description="kernel send buffer per client (0: autotuning up to 4 MB)")
    max_body_bytes: int = Field(64 * 1024, ge=1024, description="request bodies above this get 413")
    max_calibration_points: int = Field(1000, ge=3)
    calibration_max_condition: float = Field(100.0, gt=1, description="largest condition number of a fitted "
                                             "transform's linear part (ratio of its two scales); above it 422")

    presence_detection: bool = Field(True, description="occupancy from the CIRs; off: always present (x, y never null)")
    keep_background: bool = Field(True, description="keep the empty-room background in <data_dir>/empty_room.npz")
    people_counting: bool = Field(True, description="count the people in the room (0, 1, two or more: docs/people.md); "
                                  "with two or more, positions carry no coordinates and zones are held")
    people_model: Path | None = Field(None, description="the count's classifier (.npz, `python -m pcc.models.people`); "
                                      "default: the shipped models/pretrained/people.npz")
    presence_ignore_areas_m: list[list[tuple[float, float]]] | None = Field(
        None, description="floor areas [[[x, y], ...], ...] in metres where something moves by itself (a door's "
                          "swing, a curtain): the CIR taps their reflections reach do not count as presence "
                          "(docs/presence.md); default: the simulated scenario's door, else none")
    position_log: bool = True
    position_log_flush_s: float = Field(1.0, gt=0)
    position_log_retention_s: float = Field(86400.0, ge=0, description="0 keeps every position")
    position_log_full_rate_s: float = Field(3600.0, ge=0, description="the newest rows kept at full rate "
                                            "(pcc.gateway.service.store.retention)")
    position_log_downsample_s: float = Field(1.0, ge=0, description="older rows: one per this many seconds "
                                             "(0: all until the retention)")
    position_log_prune_every_s: float = Field(60.0, gt=0, description="data time between two prunes")

    room_polygon_m: list[tuple[float, float]] | None = Field(
        None, description="the room's floor outline [[x, y], ...] in metres; zones must lie inside it (default: the "
                          "simulated scenario's room, else the mesh nodes' outline grown by 1 m)")
    walk_zone_m: list[tuple[float, float]] | None = Field(
        None, description="the walking zone's outline [[x, y], ...] in metres, drawn by the dashboard and used for its "
                          "calibration spots (default: the simulated scenario's zone, else none)")
    zone_margin_m: float = Field(0.2, ge=0, description="default enter/exit margin of a new zone (docs/mqtt.md)")
    zone_dwell_s: float = Field(1.0, ge=0, description="default enter/exit dwell time of a new zone")
    max_zones: int = Field(100, ge=1, le=10_000)

    def database_url(self) -> str:
        if self.db_url:
            return self.db_url
        return f"sqlite:///{(self.data_dir / 'pcc.db').resolve()}"


def load_serve_settings(path: str | Path | None = None, **overrides: Any) -> ServeSettings:
    """File `[serve]` table, then `PCC_*` environment, then `overrides` (None values ignored)."""
    return load_table_settings(ServeSettings, path, "serve", overrides)
