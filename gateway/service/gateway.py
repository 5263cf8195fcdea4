"""The gateway service: epochs in, positions out, to every listener and to the database.

    epoch source --on_epoch--> InferenceWorker (inline, or a thread where the newest epoch wins):
        RoomMonitor (anyone there?) --> the chart, only if so --> PositionEstimator
        --> call_soon_threadsafe --> Bus (one bounded queue per client) --> /ws, SSE
                                 \\-> PositionLog (batched, written off the loop)
    epoch source --on_event--> MeshEventLog (node and link state changes)

`Gateway` composes the parts and owns their life cycle and the per-epoch hot path; each part has
one job and is what the routers receive (`pcc.gateway.api.deps`): `Calibrator` (reference points ->
transform), `ModelManager` (which model serves, hot swaps), `PositionLog`, `MeshEventLog`. It knows
the acquisition only through `pcc.gateway.contract`; replay drives the same object with epochs from a
recording, so live and replayed positions come out of the same code.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
import orjson

from pcc.gateway.contract import Epoch, EpochSource, EventCallback
from pcc.gateway.service.bus import Bus
from pcc.gateway.service.calibrator import Calibrator
from pcc.gateway.service.chart_background import ChartBackground
from pcc.gateway.service.db import Store
from pcc.gateway.service.health import (
    ActiveTransform,
    ClientsHealth,
    GatewayHealth,
    HealthMessage,
    InferenceHealth,
    MeshEventsHealth,
    MqttHealth,
    PositionLogHealth,
    PositionsHealth,
    ZonesHealth,
)
from pcc.gateway.service.inference import InferenceWorker, LoadedModel, MeshSpec, percentile_ms
from pcc.gateway.service.latency import LatencyHistograms
from pcc.gateway.service.mesh_events import MeshEventLog
from pcc.gateway.service.model_manager import SHIPPED_MODEL_DIR, ModelManager, find_default_model
from pcc.gateway.service.mqtt import MqttPublisher
from pcc.gateway.service.mqtt_settings import MqttSettings
from pcc.gateway.service.position_log import PositionLog
from pcc.gateway.service.positions import Position, PositionEstimator, Transform
from pcc.gateway.service.retention import RetentionRule
from pcc.gateway.service.room import RoomMonitor, ignore_areas_for, ignored_taps
from pcc.gateway.service.settings import ServeSettings
from pcc.gateway.service.zone_service import ZoneService, room_for
from pcc.gateway.service.zones import ZoneEvent
from pcc.runtime.environment import InputStats
from pcc.runtime.presence import PresenceState

__all__ = ["Gateway", "SHIPPED_MODEL_DIR", "find_default_model"]

log = logging.getLogger("pcc.gateway")

ALWAYS_PRESENT = PresenceState(present=True, score=float("nan"), changed=False)

SourceFactory = Callable[[Callable[[Epoch], None], EventCallback], EpochSource]


class Gateway:
    """The running service. Build it, `await start()`, feed `on_epoch`, `await stop()`.

    Parameters
    ----------
    settings : the validated serve settings.
    mesh : what the mesh delivers (links, window, first-path tap, rate), to check models against.
    source_factory : builds the epoch source given `on_epoch` and `on_event`; None for a gateway
        fed by hand (tests, replay) through `on_epoch`.
    store : an open database; by default one is opened (and migrated) from the settings.
    mqtt : the MQTT publisher's settings (docs/mqtt.md); None or without a URL: no MQTT.
    """

    def __init__(self, settings: ServeSettings, mesh: MeshSpec, *, source_factory: SourceFactory | None = None,
                 store: Store | None = None, mqtt: MqttSettings | None = None) -> None:
        self.settings = settings
        self.mqtt_settings = mqtt
        self.mqtt: MqttPublisher | None = None
        self.zones: ZoneService | None = None
        self.latency = LatencyHistograms()
        self.mesh = mesh
        self._source_factory = source_factory
        self.source: EpochSource | None = None
        self.store = store
        self._own_store = store is None
        self.bus = Bus(queue_size=settings.ws_queue_size)
        rate_hz = mesh.rate_hz or 40.0
        self.estimator = PositionEstimator(
            smoothing=settings.smoothing,
            accel_sigma_mps2=settings.kalman_accel_sigma_mps2,
            measurement_sigma_m=settings.kalman_measurement_sigma_m,
            max_speed_mps=settings.max_speed_mps,
            history_capacity=max(100, int(settings.chart_history_s * rate_hz)),
        )
        self.worker: InferenceWorker | None = None
        self.presence_ignore_areas = ignore_areas_for(settings)  # read once: GET /mesh serves them too
        chart_background = ChartBackground(
            n_links=len(mesh.links), n_taps=mesh.window_taps, rate_hz=rate_hz,
            first_path_tap=mesh.first_path_tap if mesh.first_path_tap is not None else 5,
            path=settings.data_dir / "empty_room_complex.npz" if settings.keep_background else None)
        self.room = RoomMonitor(n_links=len(mesh.links), n_taps=mesh.window_taps, rate_hz=rate_hz,
                                background_path=settings.data_dir / "empty_room.npz" if settings.keep_background else None,
                                ignore=ignored_taps(self.presence_ignore_areas, mesh), chart_background=chart_background)
        # built at start, once the database is open
        self.calibrator: Calibrator | None = None
        self.models: ModelManager | None = None
        self.position_log: PositionLog | None = None
        self.mesh_events: MeshEventLog | None = None
        self.latest: dict | None = None
        self.latest_text: str | None = None
        self.started_monotonic = time.monotonic()
        self.positions_published = 0
        self.nonfinite_charts = 0
        self._presence: PresenceState = ALWAYS_PRESENT  # `_presence_first`'s word on the epoch in hand
        self._occupancy_change_due = False  # an occupancy change not yet published
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: list[asyncio.Task] = []
        self._pub_times: deque[float] = deque(maxlen=400)
        self._loop_thread: int | None = None
        # last report -> position handed to the bus, the figure the pipeline is judged by
        self.position_ms: deque[float] = deque(maxlen=InferenceWorker.LATENCY_WINDOW)
        self._outbox: deque[tuple] = deque()  # positions from the inference thread, for the loop
        self._outbox_lock = threading.Lock()
        self._outbox_scheduled = False
        self.running = False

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
        if self.store is None:
            url = s.database_url()
            if url.startswith("sqlite:///") and not s.db_url:
                s.data_dir.mkdir(parents=True, exist_ok=True)
            self.store = await asyncio.to_thread(Store, url)
        self.calibrator = Calibrator(self.store, self.estimator, lambda: self.model.sha256)
        self.position_log = PositionLog(self.store, enabled=s.position_log, flush_s=s.position_log_flush_s,
                                        rule=RetentionRule(full_rate_s=s.position_log_full_rate_s,
                                                           downsample_s=s.position_log_downsample_s,
                                                           retention_s=s.position_log_retention_s,
                                                           prune_every_s=s.position_log_prune_every_s))
        self.mesh_events = MeshEventLog(self.store)
        self.models = ModelManager(mesh=self.mesh, store=self.store, calibrator=self.calibrator,
                                   threads=s.inference_threads, model_dir=s.model_dir, swap_in=self._swap_in)
        await self.models.load_initial()
        self.worker.start()
        self.zones = ZoneService(self.store, await asyncio.to_thread(room_for, s, self.mesh),
                                 default_margin_m=s.zone_margin_m, default_dwell_s=s.zone_dwell_s, max_zones=s.max_zones)
        await self.zones.load()
        self._tasks = [asyncio.create_task(self._health_loop(), name="pcc-health"),
                       asyncio.create_task(self.mesh_events.run(), name="pcc-mesh-events"),
                       asyncio.create_task(self.zones.run(s.position_log_flush_s), name="pcc-zone-events")]
        if self.mqtt_settings is not None and self.mqtt_settings.enabled:
            self.mqtt = MqttPublisher(self.mqtt_settings, self.bus, frame_rate_hz=self.mesh.rate_hz or 40.0)
            self.zones.listeners.append(self.mqtt.set_zones)
            self.mqtt.set_zones(self.zones.zones(), self.zones.occupancy())
            await self.mqtt.start()
        if s.position_log:
            self._tasks.append(asyncio.create_task(self.position_log.run(), name="pcc-position-log"))
        if self._source_factory is not None:
            self.source = self._source_factory(self.on_epoch, self.mesh_events.record)
            await self.source.start()
        self.running = True
        self.started_monotonic = time.monotonic()

    async def stop(self) -> None:
        self.running = False
        if self.source is not None:
            with contextlib.suppress(Exception):
                await self.source.stop()
        if self.worker is not None:
            await asyncio.to_thread(self.worker.stop)
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks = []
        if self.mqtt is not None:
            await self.mqtt.stop()  # `offline`, then a clean disconnect
            self.mqtt = None
        if self.store is not None:
            for part in (self.position_log, self.mesh_events, self.zones):
                if part is not None:
                    await part.flush()
            if self._own_store:
                self.store.close()

    # ----- models --------------------------------------------------------------------------
    @property
    def model(self) -> LoadedModel:
        assert self.worker is not None, "the gateway has not started"
        return self.worker.model

    def _swap_in(self, model: LoadedModel, transform: Transform | None) -> None:
        """Model and transform change together, between two epochs of the worker."""
        if self.worker is None:
            self.worker = InferenceWorker(model, self._on_result, inline_below_ms=self.settings.inference_inline_below_ms,
                                          wants_chart=self._presence_first)
        else:
            self.worker.swap(model)
        self.estimator.set_transform(transform)
        stats = model.info.input_stats
        self.room.set_model_room(InputStats.from_info(stats) if stats is not None else None)
        self.room.chart_background_wanted = model.needs_fp_index
        self._room_background_to(model)

    def _room_background_to(self, model: LoadedModel) -> None:
        """Give a complex_residual model the room's empty-room background when it has a newer one."""
        bg = self.room.chart_background
        if model.needs_fp_index and bg is not None and bg.background is not None and bg.version != model.background_version:
            model.use_room_background(bg.background, bg.source, bg.version)

    # ----- the hot path --------------------------------------------------------------------
    def on_epoch(self, epoch: Epoch) -> None:
        """Called by the acquisition for every superframe; never blocks."""
        if self.worker is not None:
            self.worker.submit(epoch)

    def _presence_first(self, epoch: Epoch) -> bool:
        """Inference thread, before the chart: is anyone there? An empty room's position is not
        reported, so its chart is not computed (`InferenceWorker` `wants_chart`)."""
        presence = self.room.update(epoch) if self.settings.presence_detection else ALWAYS_PRESENT
        if presence.changed:  # reported with this epoch's position, or the next one published
            self._occupancy_change_due = True
        self._presence = presence  # for `_on_result`, which the worker calls next for this epoch
        return presence.present

    def _on_result(self, epoch: Epoch, chart: np.ndarray | None, model: LoadedModel, t_done: float) -> None:
        """Inference thread: chart -> position -> JSON text, handed to the loop. `chart` is None
        when nobody is there (`_presence_first`)."""
        presence = self._presence
        if chart is not None and not np.isfinite(chart).all():
            self.nonfinite_charts += 1
            return
        occupancy_changed, self._occupancy_change_due = self._occupancy_change_due, False
        n_fresh = model.n_fresh(epoch.link_mask)
        self._room_background_to(model)  # from the next epoch on
        # no empty room known yet: the statistic measures against nothing, so none is reported
        score = None if (not self.settings.presence_detection or self.room.detector.learning) else presence.score
        if presence.present:
            position = self.estimator.update(
                seq=epoch.seq, t=epoch.t, chart=chart, n_fresh=n_fresh, n_links=len(model.info.links),
                degraded=bool(epoch.degraded), t_report_mono=float(epoch.t_last_report_monotonic), t_done_mono=t_done,
                t_emit_mono=float(epoch.t_emit_monotonic),
            )
            if score is not None:
                position = dataclasses.replace(position, presence_score=score)
        else:
            position = self.estimator.absent(
                seq=epoch.seq, t=epoch.t, n_fresh=n_fresh, degraded=bool(epoch.degraded),
                t_report_mono=float(epoch.t_last_report_monotonic), t_done_mono=t_done,
                t_emit_mono=float(epoch.t_emit_monotonic), presence_score=score,
            )
        message = position.to_message()
        events = self.zones.annotate(message) if self.zones is not None else []
        text = _compact_json(message)
        if chart is not None and self.worker is not None and self.worker.stats.compute_ms:  # this epoch's, appended just before
            self.latency.inference.observe(self.worker.stats.compute_ms[-1] / 1e3)
        if threading.get_ident() == self._loop_thread:  # inline inference on the loop: publish now
            self._publish(position, message, text, events, occupancy_changed)
            return
        # From another thread: one wake-up of the loop per batch, not per position. While the loop
        # has not yet taken what is waiting, later positions join it (in order) without another
        # write to the loop's self-pipe, which cost as much as the Kalman filter and the JSON.
        with self._outbox_lock:
            self._outbox.append((position, message, text, events, occupancy_changed))
            if self._outbox_scheduled:
                return
            self._outbox_scheduled = True
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # loop closing during shutdown
                loop.call_soon_threadsafe(self._publish_outbox)

    def _publish_outbox(self) -> None:
        with self._outbox_lock:
            waiting = list(self._outbox)
            self._outbox.clear()
            self._outbox_scheduled = False
        for item in waiting:
            self._publish(*item)

    def _publish(self, position: Position, message: dict, text: str, events: list[ZoneEvent] | None = None,
                 occupancy_changed: bool = False) -> None:
        self.latest = message
        self.latest_text = text
        self.positions_published += 1
        now = time.monotonic()
        self._pub_times.append(now)
        self.latency.pipeline.observe(max(0.0, now - position.t_report_mono))
        self.position_ms.append((now - position.t_report_mono) * 1e3)
        if occupancy_changed:
            self.bus.publish("occupancy", {"type": "occupancy", "present": position.present, "t": position.t})
        if events and self.zones is not None:
            self.zones.publish(events, self.bus)
        self.bus.publish_text("position", text)
        if self.position_log is not None and position.present:
            self.position_log.append(position)

    def position_rate_hz(self) -> float:
        times = self._pub_times
        if len(times) < 2:
            return 0.0
        now = time.monotonic()
        recent = [t for t in times if now - t <= 2.0]
        if len(recent) < 2 or now - recent[-1] > 1.0:
            return 0.0
        return (len(recent) - 1) / (recent[-1] - recent[0]) if recent[-1] > recent[0] else 0.0

    # ----- health --------------------------------------------------------------------------
    async def _health_loop(self) -> None:
        while True:
            await asyncio.sleep(self.settings.health_interval_s)
            try:
                message = HealthMessage(**dict(self.health()))
                self.bus.publish_text("health", message.model_dump_json())
            except Exception as exc:  # a health snapshot failing must not end the stream
                log.warning("health snapshot failed: %s", exc)

    def health(self) -> GatewayHealth:
        """`GET /health`: the acquisition's snapshot plus what the service sees."""
        acq = self.source.health() if self.source is not None else None
        stats = self.worker.stats if self.worker else None
        lat = list(stats.latency_ms) if stats else []
        transform = self.estimator.transform
        return GatewayHealth(
            t=time.time(),
            running=self.running,
            nodes=acq.nodes if acq else [],
            links=acq.links if acq else [],
            superframe=acq.superframe if acq else None,
            positions=PositionsHealth(rate_hz=round(self.position_rate_hz(), 3), published=self.positions_published,
                                      seq=self.latest["seq"] if self.latest else None),
            inference=InferenceHealth(
                submitted=stats.submitted if stats else 0,
                processed=stats.processed if stats else 0,
                uncharted=stats.uncharted if stats else 0,
                skipped=stats.skipped if stats else 0,
                errors=stats.errors if stats else 0,
                last_error=stats.last_error if stats else None,
                nonfinite_charts=self.nonfinite_charts,
                latency_ms_p50=_round(percentile_ms(lat, 50)),
                latency_ms_p99=_round(percentile_ms(lat, 99)),
                from_emit_ms_p50=_round(percentile_ms(list(stats.emit_ms), 50)) if stats else None,
                from_emit_ms_p99=_round(percentile_ms(list(stats.emit_ms), 99)) if stats else None,
                compute_ms_p50=_round(percentile_ms(list(stats.compute_ms), 50)) if stats else None,
                compute_ms_p99=_round(percentile_ms(list(stats.compute_ms), 99)) if stats else None,
                threads=self.settings.inference_threads,
                position_ms_p50=_round(percentile_ms(list(self.position_ms), 50)),
                position_ms_p99=_round(percentile_ms(list(self.position_ms), 99)),
                inline=self.worker.inline if self.worker else None,
            ),
            model=self.worker.model.describe() if self.worker else None,
            calibration=ActiveTransform(**transform.to_dict()) if transform else None,
            clients=ClientsHealth(subscribers=len(self.bus.subscribers), dropped_messages=self.bus.dropped_total),
            position_log=self.position_log.health() if self.position_log else PositionLogHealth(),
            mesh_events=self.mesh_events.health() if self.mesh_events else MeshEventsHealth(),
            zones=self.zones.health() if self.zones else ZonesHealth(),
            mqtt=MqttHealth(**self.mqtt.snapshot()) if self.mqtt else None,
            occupancy=self.room.occupancy(),
            environment_change=self.room.environment_change(),
        )


def _compact_json(message: dict) -> str:
    """The position message as compact JSON text: orjson, a tenth of the standard encoder's cost
    on the hot path (numpy scalars included; a chart that is not finite never gets here)."""
    return orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY).decode()


def _round(value: float | None, digits: int = 3) -> float | None:
    return None if value is None else round(value, digits)
