"""The room around the mesh: is anyone there, and has the room changed since the model's training?

One `RoomMonitor` per gateway, fed every epoch in the inference thread: the level-normalised
magnitudes are computed once and go to the occupancy detector (`pcc.runtime.presence`) and to a slow
running mean compared with the model's training room (`pcc.runtime.environment`). The empty-room
background is kept in the data directory, so a restart does not forget it; `capture_background`
measures it on purpose while the installer keeps the room empty. A `complex_residual` chart's
empty room (`pcc.gateway.service.chart_background`) is captured and learnt from the same frames.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import numpy as np

from pcc.errors import UserError
from pcc.gateway.contract import Epoch
from pcc.gateway.service.chart_background import ChartBackground
from pcc.runtime.environment import ENVIRONMENT_WARNING_SCORE, InputStats
from pcc.runtime.presence import (
    Background,
    PresenceDetector,
    PresenceSettings,
    PresenceState,
    area_taps,
    normalised_magnitudes,
)

log = logging.getLogger(__name__)

MAX_IGNORED_SHARE = 0.5  # of a link's taps that declared areas may reach
ENVIRONMENT_TAU_S = 60.0  # the running mean of the live room: long enough that a walk averages out


def ignore_areas_for(settings) -> list[list[tuple[float, float]]]:
    """The `presence_ignore_areas_m` setting, else the simulated scenario's door sweep, else none."""
    if settings.presence_ignore_areas_m is not None:
        return settings.presence_ignore_areas_m
    if settings.simulate:
        from pcc.simulator import load_scenario

        door = load_scenario(settings.simulate_scenario).door
        return [door.swept_area()] if door is not None else []
    return []


def ignored_taps(areas: list, mesh) -> np.ndarray | None:
    """(L, T) bool of the taps the areas' reflections reach on each of the mesh's links (None: no
    areas); UserError when an area is not a polygon or the mesh's nodes have no positions."""
    if not areas:
        return None
    from pcc.gateway.service.zones import ZoneError, polygon_from_points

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
                     first_path_tap=mesh.first_path_tap if mesh.first_path_tap is not None else 5)
    worst = int(np.argmax(taps.sum(axis=1)))
    if taps[worst].sum() > MAX_IGNORED_SHARE * mesh.window_taps:
        raise UserError(f"presence_ignore_areas_m reach {int(taps[worst].sum())} of the {mesh.window_taps} taps of link "
                        f"{mesh.links[worst]}: too much for presence to see anyone there (at most "
                        f"{int(MAX_IGNORED_SHARE * mesh.window_taps)}); mark only where something moves by itself")
    return taps


class RoomMonitor:
    def __init__(self, *, n_links: int, n_taps: int, rate_hz: float, background_path: Path | None,
                 settings: PresenceSettings | None = None, ignore: np.ndarray | None = None,
                 chart_background: ChartBackground | None = None) -> None:
        """`ignore` (L, T) bool: taps left out of the presence score (`ignored_taps`);
        `chart_background`: the complex empty room, fed while `chart_background_wanted`."""
        self.rate_hz = rate_hz
        self.first_path_tap = chart_background.first_path_tap if chart_background is not None else 5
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
        self._capture_needed = 0
        self._capture_done = threading.Event()
        self._pending_change = False
        self._input_stats: InputStats | None = None
        self._live_mean: np.ndarray | None = None
        self._live_n = 0
        self._alpha = 1.0 / (ENVIRONMENT_TAU_S * rate_hz)

    # ----- per epoch (inference thread) -----------------------------------------------------
    def update(self, epoch: Epoch) -> PresenceState:
        mag = normalised_magnitudes(epoch.cir)
        self._track_room(mag)
        fp_index = epoch.diag["fp_index"]
        capturing = self._capture_frames is not None  # read without the lock: set by one call, rarely
        if capturing:
            with self._lock:
                capturing = self._capture_frames is not None
                if capturing:  # the operator keeps the room empty meanwhile
                    self._capture_frames.append((epoch.cir.copy(), fp_index.copy()))
                    if len(self._capture_frames) >= self._capture_needed:
                        self._finish_capture()
        if capturing:
            state = PresenceState(False, 0.0, False)
        elif self.detector.background.reference is not None:  # a measured room: its residuals (issue 33)
            state = self.detector.update(epoch.cir, epoch.usable_mask, fp_index)
        else:
            state = self.detector.update_magnitudes(mag, epoch.usable_mask)
        chart_bg = self.chart_background
        if chart_bg is not None and self.chart_background_wanted:
            chart_bg.update(epoch, empty=None if self.detector.learning else not state.present)
        if self._pending_change:  # the operator's word, reported with the next superframe
            self._pending_change = False
            state = PresenceState(state.present, state.score, True)
        self.last_t = epoch.t
        if state.changed or self.t_changed is None:
            self.t_changed = epoch.t
        return state

    def _track_room(self, mag: np.ndarray) -> None:
        if self._live_mean is None:
            self._live_mean = mag.astype(np.float64)
        else:
            self._live_n += 1
            self._live_mean += max(self._alpha, 1.0 / self._live_n) * (mag - self._live_mean)

    # ----- the empty room ---------------------------------------------------------------------
    def capture_background(self, seconds: float) -> threading.Event:
        """Measure the empty room over the next `seconds`; the returned event is set when done."""
        with self._lock:
            if self.detector.present:  # said by the operator, reported at once
                self.detector.present = False
                self._pending_change = True
            self._capture_frames = []
            self._capture_needed = max(self.detector.settings.window_frames + 2, round(seconds * self.rate_hz))
            self._capture_done = threading.Event()
            if self.chart_background is not None and self.chart_background_wanted:
                self.chart_background.start_capture()
            return self._capture_done

    def _finish_capture(self) -> None:
        cir = np.stack([c for c, _ in self._capture_frames])
        fp_index = np.stack([f for _, f in self._capture_frames])
        self._capture_frames = None
        # with FP_INDEX, a residual background: presence holds in a lively room (runtime/presence.py)
        background = Background.fit(cir, self.detector.settings.window_frames, fp_index=fp_index,
                                    first_path_tap=self.first_path_tap)
        self.detector.set_background(background)
        self.detector.present = False
        if self.chart_background is not None:
            self.chart_background.finish_capture()
        if self.background_path is not None:
            try:
                self.background_path.parent.mkdir(parents=True, exist_ok=True)
                self.detector.background.save(self.background_path)  # with the taps that change by themselves
            except OSError as exc:
                log.warning("could not keep the empty-room background in %s: %s", self.background_path, exc)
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
            "present": bool(d.present),
            "t": self.last_t if self.last_t is not None else time.time(),
            "since": self.t_changed,
            "presence_score": None if d.learning else round(d.score / d.settings.enter_score, 3),
            "background": "capturing" if self.capturing else ("learning" if d.learning else "known"),
            "rebaselines": d.rebaselines,
            "ignored_taps": 0 if d.background.nuisance is None else int(d.background.nuisance.sum()),
            "chart_background": (self.chart_background.describe()
                                 if self.chart_background is not None and self.chart_background_wanted else None),
        }
