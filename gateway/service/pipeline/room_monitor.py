"""The room around the mesh: is anyone there, and has the room changed since the model's training?

One `RoomMonitor` per gateway, fed every epoch in the inference thread: the level-normalised
magnitudes are computed once and go to the occupancy detector (`pcc.runtime.presence`) and to a slow
running mean compared with the model's training room (`pcc.runtime.environment`). The empty-room
background is kept in the data directory, so a restart does not forget it; `capture_background`
measures it on purpose while the installer keeps the room empty. A `complex_residual` chart's
empty room (`pcc.gateway.service.pipeline.chart_background`) is captured and learnt from the same frames.

A capture is an empty room only if it looks like one (`pcc.runtime.presence.check_empty_room`: it
varied and moved by the receiver noise alone); otherwise it is refused, the old background stays
and nothing is written. A kept background is held to the receiver noise too, while it is used:
when the detector gives it up (`PresenceDetector.relearn`), its file and the chart's are moved
aside (`*.rejected.npz`) and both are learnt again.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from pcc.constants import FIRST_PATH_TAP
from pcc.errors import UserError
from pcc.gateway.contract import Epoch
from pcc.gateway.service.errors import Conflict
from pcc.gateway.service.pipeline.chart_background import ChartBackground, set_aside
from pcc.runtime.background import AlignedReports
from pcc.runtime.environment import ENVIRONMENT_WARNING_SCORE, InputStats
from pcc.runtime.presence import (
    Background,
    FlipWatch,
    PresenceDetector,
    PresenceSettings,
    PresenceState,
    area_taps,
    fit_empty_room,
    normalised_magnitudes,
)

log = logging.getLogger(__name__)

MAX_IGNORED_SHARE = 0.5  # of a link's taps that declared areas may reach
ENVIRONMENT_TAU_S = 60.0  # the running mean of the live room: long enough that a walk averages out


def ignored_taps(areas: list, mesh) -> np.ndarray | None:
    """(L, T) bool of the taps the areas' reflections reach on each of the mesh's links (None: no
    areas); UserError when an area is not a polygon or the mesh's nodes have no positions."""
    if not areas:
        return None
    from pcc.gateway.service.zones.geometry import ZoneError, polygon_from_points

    try:
        polygons = [polygon_from_points(a, f"presence_ignore_areas_m[{i}]") for i, a in enumerate(areas)]
    except ZoneError as exc:
        raise UserError(f"invalid serve settings: {exc}") from None
    where = {int(n["id"]): (float(n["x"]), float(n["y"]), float(n["z"])) for n in mesh.nodes
             if all(n.get(k) is not None for k in ("x", "y", "z"))}
    ends = []
    for link in mesh.links:
        a, b = (int(i) for i in link.split("-"))
        if a not in where or b not in where:
            raise UserError(f"presence_ignore_areas_m needs the positions of the mesh's nodes (x, y, z in the mesh "
                            f"config); link {link} has a node without one")
        ends.append((where[a], where[b]))
    taps = area_taps(polygons, ends, n_taps=mesh.window_taps,
                     first_path_tap=mesh.first_path_tap if mesh.first_path_tap is not None else FIRST_PATH_TAP)
    worst = int(np.argmax(taps.sum(axis=1)))
    if taps[worst].sum() > MAX_IGNORED_SHARE * mesh.window_taps:
        raise UserError(f"presence_ignore_areas_m reach {int(taps[worst].sum())} of the {mesh.window_taps} taps of link "
                        f"{mesh.links[worst]}: too much for presence to see anyone there (at most "
                        f"{int(MAX_IGNORED_SHARE * mesh.window_taps)}); mark only where something moves by itself")
    return taps


@dataclass(frozen=True)
class CaptureResult:
    """The last empty-room capture (`POST /occupancy/background`, the Home Assistant button)."""

    state: Literal["capturing", "done", "refused"]
    t: float  # Unix seconds: when it started (capturing), or ended
    seconds: float
    reason: str | None = None  # refused: what was not like an empty room
    variation: float | None = None  # `EmptyRoomCheck` figures (about 1.0 in an empty, still room)
    motion: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


class RoomMonitor:
    def __init__(self, *, n_links: int, n_taps: int, rate_hz: float, background_path: Path | None,
                 settings: PresenceSettings | None = None, ignore: np.ndarray | None = None,
                 chart_background: ChartBackground | None = None) -> None:
        """`ignore` (L, T) bool: taps left out of the presence score (`ignored_taps`);
        `chart_background`: the complex empty room, fed while `chart_background_wanted`."""
        self.rate_hz = rate_hz
        self.first_path_tap = chart_background.first_path_tap if chart_background is not None else FIRST_PATH_TAP
        self.chart_background = chart_background
        self.chart_background_wanted = False  # set while a complex_residual model serves
        self.background_path = background_path
        background = None
        if background_path is not None and background_path.is_file():
            try:
                background = Background.load(background_path)
                if background.mean.shape != (n_links, n_taps):
                    log.warning("empty-room background %s is for another mesh; learning a new one", background_path)
                    background = None
            except (OSError, ValueError, KeyError) as exc:
                log.warning("empty-room background %s unreadable (%s); learning a new one", background_path, exc)
        self.detector = PresenceDetector(background, settings, rate_hz=rate_hz, shape=(n_links, n_taps), ignore=ignore)
        self.t_changed: float | None = None
        self.last_t: float | None = None
        self._lock = threading.Lock()
        self._capture_frames: list[np.ndarray] | None = None
        self._capture_fresh: list[np.ndarray] = []
        self._capture_seen = 0  # superframes since the capture started, lost links or not
        self._capture_needed = 0
        self._capture_done = threading.Event()
        self.capture: CaptureResult | None = None
        self._relearns_seen = 0
        self.flips = FlipWatch()
        self._input_stats: InputStats | None = None
        self._live_mean: np.ndarray | None = None
        self._live_n = 0
        self._alpha = 1.0 / (ENVIRONMENT_TAU_S * rate_hz)
        self._aligned_epoch: Epoch | None = None  # the last epoch `update` saw (`aligned_reports`)
        self._last_present: bool | None = None  # what `update` returned last

    # ----- per epoch (inference thread) -----------------------------------------------------
    def update(self, epoch: Epoch) -> PresenceState:
        mag = normalised_magnitudes(epoch.cir)
        self._track_room(mag)
        d = self.detector
        fp_index = epoch.diag["fp_index"]
        # with FP_INDEX the detector works on residuals, which a lively room moves less (issue 33)
        state = d.update(epoch.cir, epoch.usable_mask, fp_index, epoch.link_mask, magnitudes=mag)
        self._aligned_epoch = epoch
        capturing = self._capture_frames is not None  # read without the lock: set by one call, rarely
        # while the operator captures the empty room, nobody is there to lose: a lively room's
        # flips then relearnt it and aborted the capture (issue 33)
        if state.changed and not d.learning and not capturing:
            self.flips.flip(epoch.t, state.present)
            if self.flips.suspect:
                d.relearn(f"presence lost a walker {len(self.flips.flips)} times within {self.flips.window_s:g} s "
                          f"while the chart went on where it was")
                state = PresenceState(d.present, state.score, True)
        if d.relearns != self._relearns_seen:
            self._gave_up_background()
        if capturing:
            # while the operator has the empty room measured, presence is not decided: the lively
            # office's empty room read as "present" in most of a capture (issue 33, docs/presence.md)
            state = PresenceState(None, state.score, False)
            with self._lock:
                if self._capture_frames is not None:  # the operator keeps the room empty meanwhile
                    self._capture_seen += 1
                    if np.all(epoch.usable_mask):  # a lost link's window is zeros: no empty room
                        self._capture_frames.append((epoch.cir.copy(), np.array(fp_index, copy=True)))
                        self._capture_fresh.append(np.asarray(epoch.link_mask, bool))
                    if len(self._capture_frames) >= self._capture_needed and self._finish_capture():
                        state = PresenceState(False, state.score, False)
                    elif self._capture_frames is not None and self._capture_seen >= 2 * self._capture_needed:
                        self._refuse_capture(f"links were lost in {self._capture_seen - len(self._capture_frames)} "
                                             f"of {self._capture_seen} superframes")
        chart_bg = self.chart_background
        if chart_bg is not None and self.chart_background_wanted:
            # only superframes presence is sure are empty teach the chart its empty room
            chart_bg.update(epoch, empty=True if d.confident_empty else (False if state.present else None),
                            aligned=d.last_aligned)
        self.last_t = epoch.t
        # `changed` of what is reported, which a capture overrides: the detector's own is of its verdict
        state = PresenceState(state.present, state.score, bool(state.present != self._last_present))
        self._last_present = state.present
        if state.changed or self.t_changed is None:
            self.t_changed = epoch.t
        return state

    def aligned_reports(self, epoch: Epoch) -> AlignedReports | None:
        """`epoch`'s reports as the presence detector aligned them in `update(epoch)`, for the
        chart's preprocessing (one alignment a superframe, not two); None when the detector took
        the magnitude path, or when `epoch` is not the one `update` saw last."""
        return self.detector.last_aligned if epoch is self._aligned_epoch else None

    def _track_room(self, mag: np.ndarray) -> None:
        if self._live_mean is None:
            self._live_mean = mag.astype(np.float64)
        else:
            self._live_n += 1
            self._live_mean += max(self._alpha, 1.0 / self._live_n) * (mag - self._live_mean)

    def note_chart(self, t: float, chart) -> None:
        """The chart of a superframe someone was in (for `FlipWatch`)."""
        self.flips.chart(t, chart)

    def _gave_up_background(self) -> None:
        """The detector gave its empty room up. The chart gives up its own too, unless the
        operator captured it (POST /occupancy/background, checked then) and the detector's reason
        was how it decided, not what the capture held: in a lively room a drawn day's presence can
        lose a walker and relearn, and the chart, back on the training day's empty room, was then
        0.3-1.2 m worse (issue 33, docs/presence.md). Neither file is loaded again."""
        self._relearns_seen = self.detector.relearns
        self.flips.reset()
        log.warning("presence: %s; learning the empty room again", self.detector.problem)
        set_aside(self.background_path)
        chart = self.chart_background
        if chart is None or self._capture_frames is not None:  # a capture under way decides the chart's
            return
        if chart.source == "captured" and not self.detector.problem_was_capture:
            log.warning("the chart keeps the empty room captured for it: presence gave its own up for how it "
                        "decided, not for what the capture held")
            return
        chart.forget()

    # ----- the empty room ---------------------------------------------------------------------
    def capture_background(self, seconds: float) -> threading.Event:
        """Measure the empty room over the next `seconds`; the returned event is set when done
        (`capture` says whether it was taken or refused). Conflict while one is running."""
        with self._lock:
            if self._capture_frames is not None:
                raise Conflict("an empty-room capture is running already; wait for it to end")
            self._capture_frames, self._capture_fresh, self._capture_seen = [], [], 0
            self._capture_needed = max(self.detector.settings.window_frames + 2, round(seconds * self.rate_hz))
            self._capture_done = threading.Event()
            self.capture = CaptureResult("capturing", time.time(), round(self._capture_needed / self.rate_hz, 3))
            if self.chart_background is not None and self.chart_background_wanted:
                self.chart_background.start_capture()
            return self._capture_done

    def _finish_capture(self) -> bool:
        """Take the captured frames as the empty room if they look like one (True), else refuse
        them: the old background stays, nothing is written. With FP_INDEX the background is a
        residual one (presence holds in a lively room, runtime/presence.py), and the capture is
        judged on the same residuals (its aligned reports against their own mean)."""
        cir = np.stack([c for c, _ in self._capture_frames])
        fp_index = np.stack([f for _, f in self._capture_frames])
        fresh = np.stack(self._capture_fresh)
        self._capture_frames, self._capture_fresh = None, []
        d = self.detector
        background, check = fit_empty_room(cir, fp_index, d.residual_settings,
                                           first_path_tap=self.first_path_tap, rate_hz=self.rate_hz, fresh=fresh,
                                           ignore=d.background.nuisance)
        seconds = round(len(cir) / self.rate_hz, 3)
        if not check.ok:
            self._refuse_capture(f"not an empty room: {check.reason}", seconds, check.variation, check.motion)
            return False
        d.set_background(background)
        d.present = False
        if self.chart_background is not None:
            self.chart_background.finish_capture()
        if self.background_path is not None:
            try:
                self.background_path.parent.mkdir(parents=True, exist_ok=True)
                d.background.save(self.background_path)  # with the taps that change by themselves
            except OSError as exc:
                log.warning("could not keep the empty-room background in %s: %s", self.background_path, exc)
        self.capture = CaptureResult("done", time.time(), seconds, None, check.variation, check.motion)
        self._capture_done.set()
        return True

    def _refuse_capture(self, reason: str, seconds: float | None = None, variation: float | None = None,
                        motion: float | None = None) -> None:
        """The old background stays and nothing is written; `capture` says why."""
        log.warning("empty-room capture refused: %s", reason)
        self._capture_frames, self._capture_fresh = None, []
        seconds = round(self._capture_seen / self.rate_hz, 3) if seconds is None else seconds
        self.capture = CaptureResult("refused", time.time(), seconds, reason, variation, motion)
        if self.chart_background is not None:
            self.chart_background.abort_capture()
        self._capture_done.set()

    @property
    def capturing(self) -> bool:
        return self._capture_frames is not None

    # ----- the model's room -------------------------------------------------------------------
    def set_model_room(self, stats: InputStats | None) -> None:
        self._input_stats = stats

    def environment_change(self) -> dict:
        """`GET /health` `environment_change`: None score when the model has no training statistics."""
        stats, live = self._input_stats, self._live_mean
        enough = self._live_n >= ENVIRONMENT_TAU_S * self.rate_hz / 4  # a quarter of the time constant
        score = stats.score(live) if stats is not None and live is not None and enough else None
        warning = score is not None and score > ENVIRONMENT_WARNING_SCORE
        message = ("the room differs from the model's training room: add reference points "
                   "(POST /calibrate) or retrain")
        chart_bg = self.chart_background
        if self.chart_background_wanted and chart_bg is not None:
            # a complex_residual chart follows a changed room once it subtracts this room's empty
            # room (models/README.md "Robustness"): the warning asks for that, and only until then
            warning = warning and chart_bg.source is None
            message = ("the room differs from the model's training room and its empty room is not known yet: "
                       "POST /occupancy/background while nobody is there (or wait until it is learnt)")
        return {
            "score": None if score is None else round(score, 4),
            "threshold": ENVIRONMENT_WARNING_SCORE,
            "warning": warning,
            "message": message if warning else None,
        }

    def occupancy(self) -> dict:
        d = self.detector
        return {
            "present": d.present,
            "t": self.last_t if self.last_t is not None else time.time(),
            "since": self.t_changed,
            "presence_score": None if d.learning else round(d.score / d.settings.enter_score, 3),
            "background": "capturing" if self.capturing else ("learning" if d.learning else "known"),
            "rebaselines": d.rebaselines,
            "relearns": d.relearns,
            "problem": d.problem if d.learning else None,
            "relearn_reason": d.problem,
            "noise_ratio": d.variation,
            "capture": None if self.capture is None else self.capture.to_dict(),
            "ignored_taps": 0 if d.background.nuisance is None else int(d.background.nuisance.sum()),
            "chart_background": (self.chart_background.describe()
                                 if self.chart_background is not None and self.chart_background_wanted else None),
        }
