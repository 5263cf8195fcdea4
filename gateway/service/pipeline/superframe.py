"""One superframe's path, top to bottom: epoch -> presence -> people -> chart -> position -> zones.

    epoch --RoomMonitor.update--> presence: is anyone there?
          --LoadedModel.epoch_tensor--> the chart's input, only if someone is
          --PeopleStage.update--> how many: 0, 1, two or more (from that input; docs/people.md)
          --LoadedModel.run_tensor--> chart, only for one person (an empty room's, or two people's, is not computed)
          --PositionEstimator--> position: metres once calibrated, smoothing, quality
          --ZoneTracker--> the zones it is in, and who entered or left one (held while two or more)
          = SuperframeOutput, which the publisher puts on the bus (`pipeline.publisher`)

`SuperframePipeline.process` runs on the superframe worker (inline, or its thread) and does no
I/O. `swap` changes the model and its transform together, between two superframes.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from pcc.gateway.contract import Epoch
from pcc.gateway.service.events import OccupancyEvent, Position, PositionEvent, ZoneEvent
from pcc.gateway.service.pipeline.inference import LoadedModel
from pcc.gateway.service.pipeline.latency import LatencyHistograms, MillisecondsWindow
from pcc.gateway.service.pipeline.people_count import PeopleStage
from pcc.gateway.service.pipeline.positions import PositionEstimator, Transform
from pcc.gateway.service.pipeline.room_monitor import RoomMonitor
from pcc.gateway.service.zones.geometry import ZoneTracker
from pcc.runtime.environment import InputStats
from pcc.runtime.people import PeopleState
from pcc.runtime.presence import PresenceState

ALWAYS_PRESENT = PresenceState(present=True, score=float("nan"), changed=False)


@dataclass(frozen=True)
class SuperframeOutput:
    position: PositionEvent
    zone_events: tuple[ZoneEvent, ...]
    occupancy: OccupancyEvent | None  # presence or the count changed with this superframe (or the last one published)


@dataclass
class ChartStats:
    processed: int = 0  # charts computed
    uncharted: int = 0  # nobody there (presence said so): no chart
    nonfinite_charts: int = 0  # charts with NaN or inf: no position
    latency_ms: MillisecondsWindow = field(default_factory=MillisecondsWindow)  # last report -> chart
    compute_ms: MillisecondsWindow = field(default_factory=MillisecondsWindow)  # preprocessing + onnxruntime alone
    emit_ms: MillisecondsWindow = field(default_factory=MillisecondsWindow)  # epoch released by the ring buffer -> chart


class SuperframePipeline:
    """`process(epoch)` -> `SuperframeOutput` (None for a chart that is not finite).

    Parameters
    ----------
    room : presence, the environment score and the chart's empty room, fed every epoch.
    estimator : chart -> position.
    zones : the zone tracker the zone service keeps up to date with the zone set.
    presence_detection : False: everyone is always present (the `presence_detection` setting).
    people : the people count (None: not counted, `people` stays null).
    """

    def __init__(self, *, room: RoomMonitor, estimator: PositionEstimator, zones: ZoneTracker,
                 latency: LatencyHistograms, presence_detection: bool = True, people: PeopleStage | None = None) -> None:
        self.room = room
        self.estimator = estimator
        self.zones = zones
        self.latency = latency
        self.presence_detection = bool(presence_detection)
        self.people = people
        self.model: LoadedModel | None = None
        self.stats = ChartStats()
        self._occupancy_change_due = False  # a presence change not yet published

    def swap(self, model: LoadedModel, transform: Transform | None) -> None:
        """Serve `model` with `transform` from the next superframe on (reference swaps)."""
        self.model = model
        self.estimator.set_transform(transform)
        stats = model.info.input_stats
        self.room.set_model_room(InputStats.from_info(stats) if stats is not None else None)
        self.room.chart_background_wanted = model.needs_fp_index
        self._room_background_to(model)

    # ----- the path ----------------------------------------------------------------------------
    def process(self, epoch: Epoch) -> SuperframeOutput | None:
        model = self.model
        assert model is not None, "no model swapped in"
        presence = self._presence(epoch)
        t_start = time.monotonic()
        # the chart's input from the reports presence aligned already (None: it aligns them itself)
        aligned = self.room.aligned_reports(epoch) if self.presence_detection else None
        tensor = model.epoch_tensor(epoch, aligned) if presence.present is True else None
        people = self._people(model, tensor, presence, epoch)
        crowded = people.people is not None and people.people >= 2
        chart = self._chart(model, epoch, tensor, t_start) if tensor is not None and not crowded else None
        if chart is not None and not np.isfinite(chart).all():
            self.stats.nonfinite_charts += 1
            return None
        if chart is not None and self.presence_detection:
            self.room.note_chart(epoch.t, chart)  # does presence keep losing someone the chart follows?
        self._room_background_to(model)  # from the next superframe on
        position = self._position(epoch, model, chart, presence, people, crowded)
        zones, zone_events = self.zones.update(position.t, position.xy, held=crowded)
        occupancy = None
        if self._occupancy_change_due:
            occupancy = OccupancyEvent(position.present, position.t, position.people, position.people_score)
        self._occupancy_change_due = False
        return SuperframeOutput(PositionEvent(position, None if zones is None else tuple(zones)), tuple(zone_events),
                                occupancy)

    def _presence(self, epoch: Epoch) -> PresenceState:
        presence = self.room.update(epoch) if self.presence_detection else ALWAYS_PRESENT
        if presence.changed:  # published with this superframe's position, or the next one published
            self._occupancy_change_due = True
        return presence

    def _people(self, model: LoadedModel, tensor: np.ndarray | None, presence: PresenceState,
                epoch: Epoch) -> PeopleState:
        """The count from the chart's input; a change is published like presence's."""
        if self.people is None:
            return PeopleState(None, None, False)
        people = self.people.update(model, tensor, presence.present, epoch.usable_mask,
                                    ignored=self.room.detector.background.nuisance if self.presence_detection else None)
        if people.changed:
            self._occupancy_change_due = True
        return people

    @staticmethod
    def _with_people(position: Position, people: PeopleState, presence_score: float | None = None) -> Position:
        """The count on the position; one person's quality times 1 - P(two or more) (docs/people.md);
        `presence_score`, when given, replaces the position's (one copy of the position, not two)."""
        changes = {} if presence_score is None else {"presence_score": presence_score}
        if people.people is not None or people.score is not None:
            changes.update(people=people.people, people_score=people.score,
                           quality=position.quality * people.one_person_confidence)
        return dataclasses.replace(position, **changes) if changes else position

    def _chart(self, model: LoadedModel, epoch: Epoch, tensor: np.ndarray, t_start: float) -> np.ndarray:
        """The network on the epoch's input (`t_start`: when its preprocessing began)."""
        chart = np.asarray(model.run_tensor(tensor)[0], dtype=np.float64)
        t_done = time.monotonic()
        s = self.stats
        s.processed += 1
        s.latency_ms.append((t_done - epoch.t_last_report_monotonic) * 1e3)
        s.compute_ms.append((t_done - t_start) * 1e3)
        s.emit_ms.append((t_done - epoch.t_emit_monotonic) * 1e3)
        self.latency.inference.observe(t_done - t_start)
        return chart

    def _position(self, epoch: Epoch, model: LoadedModel, chart: np.ndarray | None, presence: PresenceState,
                  people: PeopleState, crowded: bool = False) -> Position:
        if chart is None:
            self.stats.uncharted += 1
        n_fresh = model.n_fresh(epoch.link_mask)
        # no empty room known yet: the statistic measures against nothing, so none is reported
        score = None if (not self.presence_detection or self.room.detector.learning) else presence.score
        t_done = time.monotonic()
        if presence.present is not True or crowded:  # nobody, not known, or two or more whom no one position describes
            return self._with_people(self.estimator.absent(present=presence.present,
                seq=epoch.seq, t=epoch.t, n_fresh=n_fresh, degraded=bool(epoch.degraded),
                t_report_mono=float(epoch.t_last_report_monotonic), t_done_mono=t_done,
                t_emit_mono=float(epoch.t_emit_monotonic), presence_score=score), people)
        position = self.estimator.update(
            seq=epoch.seq, t=epoch.t, chart=chart, n_fresh=n_fresh, n_links=len(model.info.links),
            degraded=bool(epoch.degraded), t_report_mono=float(epoch.t_last_report_monotonic), t_done_mono=t_done,
            t_emit_mono=float(epoch.t_emit_monotonic))
        return self._with_people(position, people, score)

    def _room_background_to(self, model: LoadedModel) -> None:
        """Give a complex_residual model the room's empty-room background when it has a newer one."""
        bg = self.room.chart_background
        if not model.needs_fp_index or bg is None or bg.version == model.background_version:
            return
        if bg.background is not None:
            model.use_room_background(bg.background, bg.source, bg.version)
        elif model.background_source != "model":  # given up (`ChartBackground.forget`)
            model.use_model_background(bg.version)
