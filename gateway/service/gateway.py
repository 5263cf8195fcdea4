"""The gateway service, assembled: where its parts are built, wired and started, and nothing else.

    epoch source --sink.on_epoch--> SuperframeWorker --SuperframePipeline.process--> SuperframeOutput
        (pipeline/superframe.py: presence -> chart -> position -> zones)
        --Publisher.deliver--> the event loop --> Bus --> /ws, SSE, MQTT
                                              \\-> position log, zone event log (the database)
    epoch source --sink.on_event--> mesh event log, Bus

`Gateway` is the composition root: it builds the parts from the settings, wires them (each is
what the routers receive through `pcc.gateway.api.deps`), starts and stops them in order, and
joins their health. The per-superframe path is `SuperframePipeline.process`, read top to bottom.
It knows the acquisition only through `pcc.gateway.contract` (it is the sources' `EpochSink`);
a recording (`pcc replay`) is one more source, so live and replayed positions come out of the
same code.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
import time

from pcc.gateway.contract import Epoch, EpochSource, MeshEvent, MeshSpec, SourceFactory
from pcc.gateway.service.bus import Bus
from pcc.gateway.service.errors import Conflict
from pcc.gateway.service.events import HealthEvent, MeshStateEvent, PositionEvent
from pcc.gateway.service.health import (
    ActiveTransform,
    ClientsHealth,
    GatewayHealth,
    InferenceHealth,
    MeshEventsHealth,
    MqttHealth,
    PositionLogHealth,
    PositionsHealth,
    ZonesHealth,
)
from pcc.gateway.service.identity import stable_gateway_id
from pcc.gateway.service.mqtt.publisher import MqttPublisher
from pcc.gateway.service.mqtt.settings import MqttSettings
from pcc.gateway.service.pipeline.calibrator import Calibrator
from pcc.gateway.service.pipeline.chart_background import ChartBackground
from pcc.gateway.service.pipeline.inference import LoadedModel
from pcc.gateway.service.pipeline.latency import LatencyHistograms
from pcc.gateway.service.pipeline.model_manager import SHIPPED_MODEL_DIR, ModelManager, find_default_model
from pcc.gateway.service.pipeline.people_count import PeopleStage, load_count_model
from pcc.gateway.service.pipeline.positions import PositionEstimator, Transform
from pcc.gateway.service.pipeline.publisher import Publisher
from pcc.gateway.service.pipeline.room_monitor import RoomMonitor, ignored_taps
from pcc.gateway.service.pipeline.superframe import SuperframePipeline
from pcc.gateway.service.pipeline.worker import SuperframeWorker
from pcc.gateway.service.room_plan import RoomPlan
from pcc.gateway.service.settings import ServeSettings
from pcc.gateway.service.store import Store
from pcc.gateway.service.store.mesh_events import MeshEventLog
from pcc.gateway.service.store.position_log import PositionLog
from pcc.gateway.service.store.retention import RetentionRule
from pcc.gateway.service.zones.geometry import ZoneTracker
from pcc.gateway.service.zones.service import ZoneService

__all__ = ["Gateway", "SHIPPED_MODEL_DIR", "find_default_model"]

log = logging.getLogger("pcc.gateway")

CAPTURE_COMMAND_S = 5.0  # how long the capture button measures the empty room


class Gateway:
    """The running service. Build it, `await start()`, feed it as an `EpochSink`, `await stop()`.

    Parameters
    ----------
    settings : the validated serve settings (the room in them resolved: `pcc.gateway.cli`).
    mesh : what the mesh delivers (links, window, first-path tap, rate), to check models against.
    source_factory : builds the epoch source given this gateway as its sink; None for a gateway
        fed by hand (tests) through `on_epoch`.
    store : an open database; by default one is opened (and migrated) from the settings.
    mqtt : the MQTT publisher's settings (docs/mqtt.md); None or without a URL: no MQTT.
    dashboard_url : where the dashboard is served (Home Assistant's link to it), when known.
    """

    def __init__(self, settings: ServeSettings, mesh: MeshSpec, *, source_factory: SourceFactory | None = None,
                 store: Store | None = None, mqtt: MqttSettings | None = None, dashboard_url: str | None = None) -> None:
        self.settings = settings
        self.mesh = mesh
        self.room_plan = RoomPlan.resolve(settings, mesh)
        self.mqtt_settings = mqtt
        self.dashboard_url = dashboard_url
        self._source_factory = source_factory
        self.store = store
        self._own_store = store is None
        rate_hz = mesh.frame_rate_hz
        self.latency = LatencyHistograms()
        self.bus = Bus(queue_size=settings.ws_queue_size)
        self.estimator = PositionEstimator(
            smoothing=settings.smoothing,
            accel_sigma_mps2=settings.kalman_accel_sigma_mps2,
            measurement_sigma_m=settings.kalman_measurement_sigma_m,
            max_speed_mps=settings.max_speed_mps,
            history_capacity=max(100, int(settings.chart_history_s * rate_hz)),
            average_frames=settings.position_average_frames,
        )
        chart_background = ChartBackground(
            n_links=len(mesh.links), n_taps=mesh.window_taps, rate_hz=rate_hz, first_path_tap=mesh.aligned_tap,
            path=settings.data_dir / "empty_room_complex.npz" if settings.keep_background else None)
        self.room = RoomMonitor(n_links=len(mesh.links), n_taps=mesh.window_taps, rate_hz=rate_hz,
                                background_path=settings.data_dir / "empty_room.npz" if settings.keep_background else None,
                                ignore=ignored_taps(self.room_plan.ignore_areas_m, mesh), chart_background=chart_background)
        self.zone_tracker = ZoneTracker()
        self.people = self._people_stage(settings, rate_hz)
        self.pipeline = SuperframePipeline(room=self.room, estimator=self.estimator, zones=self.zone_tracker,
                                           latency=self.latency, presence_detection=settings.presence_detection,
                                           people=self.people)
        self.publisher = Publisher(self.bus, self.latency, n_links=len(mesh.links))
        self.worker: SuperframeWorker = SuperframeWorker(self.pipeline.process, self.publisher.deliver)
        # built at start, once the database is open
        self.calibrator: Calibrator | None = None
        self.models: ModelManager | None = None
        self.position_log: PositionLog | None = None
        self.mesh_events: MeshEventLog | None = None
        self.zones: ZoneService | None = None
        self.mqtt: MqttPublisher | None = None
        self.source: EpochSource | None = None
        self.started_monotonic = time.monotonic()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._tasks: list[asyncio.Task] = []
        self.running = False

    @staticmethod
    def _people_stage(settings: ServeSettings, rate_hz: float) -> PeopleStage | None:
        """The people count (docs/people.md), unless switched off; without a count model, `people` is null."""
        if not settings.people_counting:
            return None
        path = settings.people_model if settings.people_model is not None else SHIPPED_MODEL_DIR / "people.npz"
        return PeopleStage(load_count_model(path), rate_hz=rate_hz)

    # ----- life cycle ----------------------------------------------------------------------
    async def start(self) -> None:
        """Database (migrated), model (checked, warmed up), background tasks, then the source.
        Any failure stops what already started and is raised (a UserError names the problem)."""
        try:
            await self._start()
        except BaseException:
            with contextlib.suppress(Exception):
                await self.stop()
            raise

    async def _start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        s = self.settings
        if self.mqtt_settings is not None and self.mqtt_settings.enabled:  # before the database: see identity.py
            gateway_id = stable_gateway_id(s.data_dir, self.mqtt_settings.gateway_id)
            self.mqtt_settings = self.mqtt_settings.resolved(gateway_id, self.dashboard_url)
        if self.store is None:
            url = s.database_url()
            if url.startswith("sqlite:///") and not s.db_url:
                s.data_dir.mkdir(parents=True, exist_ok=True)
            self.store = await asyncio.to_thread(Store, url)
        floor = self.room_plan.floor
        self.calibrator = Calibrator(self.store, self.estimator, lambda: self.model.sha256,
                                     room=tuple(floor.bounds) if floor is not None and not floor.is_empty else None,
                                     max_condition=s.calibration_max_condition)
        self.position_log = PositionLog(self.store, enabled=s.position_log, flush_s=s.position_log_flush_s,
                                        rule=RetentionRule(full_rate_s=s.position_log_full_rate_s,
                                                           downsample_s=s.position_log_downsample_s,
                                                           retention_s=s.position_log_retention_s,
                                                           prune_every_s=s.position_log_prune_every_s))
        self.mesh_events = MeshEventLog(self.store)
        self.zones = ZoneService(self.store, self.room_plan.floor, default_margin_m=s.zone_margin_m,
                                 default_dwell_s=s.zone_dwell_s, max_zones=s.max_zones, tracker=self.zone_tracker)
        await self.zones.load()
        self.publisher.bind(self._loop, position_log=self.position_log if s.position_log else None, zones=self.zones)
        self.models = ModelManager(mesh=self.mesh, store=self.store, calibrator=self.calibrator,
                                   threads=s.inference_threads, model_dir=s.model_dir, swap_in=self._swap_in)
        await self.models.load_initial()
        self.worker.start()
        self._tasks = [asyncio.create_task(self._health_loop(), name="pcc-health"),
                       asyncio.create_task(self.mesh_events.run(), name="pcc-mesh-events"),
                       asyncio.create_task(self.zones.run(s.position_log_flush_s), name="pcc-zone-events")]
        if self.mqtt_settings is not None and self.mqtt_settings.enabled:
            self.mqtt = MqttPublisher(self.mqtt_settings, self.bus, frame_rate_hz=self.mesh.frame_rate_hz,
                                      commands={"capture_empty_room": self._capture_command,
                                                "restart_acquisition": self._restart_command})
            self.zones.listeners.append(self.mqtt.set_zones)
            self.mqtt.set_zones(self.zones.zones(), self.zones.occupancy())
            await self.mqtt.start()
        if s.position_log:
            self._tasks.append(asyncio.create_task(self.position_log.run(), name="pcc-position-log"))
        if self._source_factory is not None:
            self.source = self._source_factory(self)
            await self.source.start()
        self.running = True
        self.started_monotonic = time.monotonic()

    async def stop(self) -> None:
        self.running = False
        if self.mqtt is not None:  # first: Home Assistant shows the device gone while the rest stops
            await self.mqtt.stop()  # `offline`, then a clean disconnect
            self.mqtt = None
        if self.source is not None:
            with contextlib.suppress(Exception):
                await self.source.stop()
        await asyncio.to_thread(self.worker.stop)
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks = []
        if self.store is not None:
            for part in (self.position_log, self.mesh_events, self.zones):
                if part is not None:
                    await part.flush()
            if self._own_store:
                self.store.close()

    # ----- commands (MQTT, from Home Assistant's buttons) ----------------------------------
    async def _capture_command(self, payload: str) -> None:
        """`capture_empty_room`: as `POST /occupancy/background` (payload `PRESS`, or the seconds);
        how it ended shows in the diagnostics (`capture`, and the reason when refused)."""
        if not self.settings.presence_detection:
            raise Conflict("presence detection is off: no empty room to measure")
        try:
            seconds = float(payload)
        except ValueError:
            seconds = CAPTURE_COMMAND_S
        seconds = min(max(seconds, 1.0), 120.0) if math.isfinite(seconds) else CAPTURE_COMMAND_S
        self.room.capture_background(seconds)

    async def _restart_command(self, payload: str) -> None:
        await self.restart_acquisition()

    async def restart_acquisition(self) -> None:
        """Stop the epoch source and start a new one from the same factory (the nodes' sessions
        anew), through `EpochSource` alone."""
        if self._source_factory is None or self.source is None:
            return
        log.warning("restarting the acquisition")
        with contextlib.suppress(Exception):
            await self.source.stop()
        self.source = self._source_factory(self)
        await self.source.start()

    # ----- models --------------------------------------------------------------------------
    @property
    def model(self) -> LoadedModel:
        assert self.pipeline.model is not None, "the gateway has not started"
        return self.pipeline.model

    def _swap_in(self, model: LoadedModel, transform: Transform | None) -> None:
        """Model and transform change together, between two superframes; a fast model runs inline."""
        self.pipeline.swap(model, transform)
        self.worker.inline = model.run_ms <= self.settings.inference_inline_below_ms

    # ----- the sink of the epoch source ----------------------------------------------------
    def on_epoch(self, epoch: Epoch) -> None:
        """Every superframe, from the source; never blocks."""
        self.worker.submit(epoch)

    def on_epoch_waiting(self, epoch: Epoch, timeout_s: float = 30.0) -> None:
        """A recording at full speed: wait for room instead of replacing a pending epoch."""
        self.worker.submit(epoch, block=True, timeout_s=timeout_s)

    def on_event(self, event: MeshEvent) -> None:
        """A node or link changed state: into the database and onto the bus, on the loop."""
        if threading.get_ident() == self._loop_thread:
            self._mesh_event(event)
        elif self._loop is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):  # loop closing during shutdown
                self._loop.call_soon_threadsafe(self._mesh_event, event)

    def _mesh_event(self, event: MeshEvent) -> None:
        if self.mesh_events is not None:
            self.mesh_events.record(event)
        self.bus.publish(MeshStateEvent(event))

    @property
    def latest(self) -> PositionEvent | None:
        """The last position published."""
        return self.publisher.latest

    # ----- health --------------------------------------------------------------------------
    async def _health_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.health_interval_s)
            try:
                self.bus.publish(HealthEvent(self.health()))
            except Exception as exc:  # a health snapshot failing must not end the stream
                log.warning("health snapshot failed: %s", exc)

    def health(self) -> GatewayHealth:
        """`GET /health`: the acquisition's snapshot plus what each part of the service sees."""
        acq = self.source.health() if self.source is not None else None
        transform = self.estimator.transform
        latest = self.publisher.latest
        return GatewayHealth(
            t=time.time(),
            running=self.running,
            nodes=acq.nodes if acq else [],
            links=acq.links if acq else [],
            superframe=acq.superframe if acq else None,
            positions=PositionsHealth(rate_hz=round(self.publisher.rate_hz(), 3), published=self.publisher.published,
                                      seq=latest.position.seq if latest else None),
            inference=InferenceHealth.of(self.worker, self.pipeline.stats, self.publisher.position_ms,
                                         threads=self.settings.inference_threads,
                                         position_complete_ms=self.publisher.position_complete_ms),
            model=self.pipeline.model.describe() if self.pipeline.model else None,
            calibration=ActiveTransform(**transform.to_dict()) if transform else None,
            clients=ClientsHealth(subscribers=len(self.bus.subscribers), dropped_messages=self.bus.dropped_total),
            position_log=self.position_log.health() if self.position_log else PositionLogHealth(),
            mesh_events=self.mesh_events.health() if self.mesh_events else MeshEventsHealth(),
            zones=self.zones.health() if self.zones else ZonesHealth(),
            mqtt=MqttHealth(**self.mqtt.snapshot()) if self.mqtt else None,
            occupancy={**self.room.occupancy(), "people": self.people.describe() if self.people else None},
            environment_change=self.room.environment_change(),
        )
