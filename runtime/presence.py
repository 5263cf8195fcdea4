"""Is anyone in the room? An occupancy detector from the CIRs alone (numpy only; the gateway runs it).

A body in the room changes the multipath of several links: their level-normalised magnitude
profiles move away from the empty room's. The detector keeps that empty-room background (the mean
and spread of every tap of every link, averaged over `window_frames` superframes) and scores each
superframe by how far the recent average lies from it, in units of the background's own spread:

    z2[l, k]  = ((m[l, k] - mean[l, k]) / sd[l, k]) ** 2        m: the mean of the last window
    score     = median over links of (mean over taps of z2)       ~0.8 in an empty room

The median over links lets one link disturbed by something else pass, while a person, who
shadows or reflects on several links at once, moves it. Something that moves by itself reaches
every link, though: a door swinging by itself reads as a person. The taps it reaches are left out
of the score (`Background.nuisance`): declared by the installer as floor areas whose paths'
delays the mesh's geometry gives (`area_taps`), or learnt at a re-learning (below) from the taps
that moved. Each link's
profile is divided by its own energy first, so the receiver's per-packet level control and a
node's gain drift do not count as presence.

In a lively room (issue 33: a curtain, a fan, the diffuse tail's moving share, people beyond a
wall) the level-normalised magnitudes move by themselves as much as a person moves them, and
mostly because each report's sub-tap alignment differs: the spread of the empty room then hides
the person. Given the reports' FP_INDEX, the background also keeps the empty room's mean
*aligned complex* report (`Background.reference`, `pcc.runtime.background.align_reports`: the
first path put on its tap, its phase turned to zero, unit energy per link), and the detector's
input becomes the residual magnitude |aligned - reference| of every tap: what the empty room
does not produce, in units of what it does (the same mean, spread and z2 as above), scored with
`PresenceSettings.for_residual()` (the 3rd quartile over links instead of the median). It costs
one alignment per superframe (two FFTs per link) and needs FP_INDEX; without one (`update_magnitudes`,
or a background learnt without FP_INDEX) the detector works on magnitudes as before. The
background follows the room while it is surely empty (score below `exit_score`), so a person not
yet seen is not learnt as the room.

States follow the score with hysteresis: occupied once the score stays above `enter_score` for
`enter_hold_s`, empty once it stays below `exit_score` for `exit_hold_s` (no flapping around one
threshold). The background is kept up to date while the room is empty (an exponential average
with time constant `adapt_tau_s`), and re-learnt when the room has been static (no change between
windows `motion_lag_s` apart) for `rebaseline_after_s` while the score says occupied: a moved
chair or a door left open stops reading as a person after that long. The price, documented in
docs/presence.md: a person who stays perfectly still for that long is taken for furniture.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from pcc.constants import BANDWIDTH_HZ, SPEED_OF_LIGHT_MPS, SUPERFRAME_RATE_HZ, TAP_PERIOD_NS
from pcc.runtime.background import align_reports
from pcc.runtime.preprocessing import link_unit_energy

SD_FLOOR = 1e-4  # of a level-normalised tap: keeps a tap that never varied from dividing by zero
#: half the width of the received pulse's main lobe (1 / bandwidth, 2 ns): a reflector's path
#: changes taps this far either side of its delay
PULSE_HALF_WIDTH_TAPS = round(1e9 / BANDWIDTH_HZ / TAP_PERIOD_NS)
AREA_GRID_M = 0.05  # an ignored area is sampled this finely
AREA_HEIGHT_M = 1.0  # ... at this height: the middle of a door leaf, of a standing person


@dataclass(frozen=True)
class PresenceSettings:
    """The detector's constants (stored in model.json's `presence` section when fitted offline)."""

    window_frames: int = 12  # superframes averaged before scoring (0.3 s at 40 Hz)
    enter_score: float = 1.5  # median z2 above which the room counts as occupied ...
    enter_hold_s: float = 0.1  # ... once it stayed above that long
    exit_score: float = 1.2  # below which it counts as empty ...
    exit_hold_s: float = 0.15  # ... once it stayed below that long
    adapt_tau_s: float = 60.0  # background time constant while the room is empty
    motion_lag_s: float = 2.0  # windows this far apart are compared for motion
    motion_score: float = 3.0  # median z2 of the window difference above which the room moves
    rebaseline_after_s: float = 5.0  # static this long while "occupied": learn that as empty
    nuisance_z2: float = 9.0  # a tap that moved this far (z2) at a re-learning changes by itself ...
    nuisance_spread_taps: int = 3  # ... and so do its neighbours (a swinging door sweeps its delay)
    nuisance_max_fraction: float = 0.25  # of a link's taps at most are left out of its score
    link_quantile: float = 0.5  # score and motion test: this quantile over links of their mean z2 (0.5: the median)

    def to_dict(self) -> dict:
        return dict(vars(self))

    @classmethod
    def for_residual(cls) -> PresenceSettings:
        """The constants for a residual background (`Background.reference`; issue 33). Its
        residuals are each link's own empty-room spread, so the links of an empty room score
        alike, and the 3rd quartile over links counts a person whom a quarter of the links see
        (a slight walker at the lively end is one, bench/test_presence.py), for the score and
        for the motion test (else a slow walker looks static and is learnt as the room after
        `rebaseline_after_s`, taps and all); the thresholds move up with it (the empty room's
        3rd quartile is higher than its median)."""
        return cls(link_quantile=0.75, enter_score=1.8, exit_score=1.5)


def normalised_magnitudes(cir: np.ndarray) -> np.ndarray:
    """(..., L, T) complex -> float32 magnitudes with each link's window of unit energy."""
    return link_unit_energy(np.abs(cir))


def residual_magnitudes(aligned: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(..., L, T) aligned reports and the empty room's mean aligned report -> float32 residual
    magnitudes |aligned - reference|: the presence input of a background with a `reference`."""
    return np.abs(aligned - reference).astype(np.float32)


def windowed_means(mag: np.ndarray, window_frames: int) -> np.ndarray:
    """(N, L, T) -> (N - w + 1, L, T): the mean of every run of `window_frames` frames."""
    cs = np.cumsum(mag, axis=0, dtype=np.float64)
    cs = np.concatenate([np.zeros((1,) + mag.shape[1:]), cs])
    return ((cs[window_frames:] - cs[:-window_frames]) / window_frames).astype(np.float32)


def quantile_of_links(per_link: np.ndarray, q: float) -> np.ndarray | float:
    """The q-quantile over the last axis, linearly interpolated as np.quantile (0.5: the median,
    `median_of_links`); for one superframe's few links a sort is much faster."""
    if q == 0.5:
        return median_of_links(per_link)
    if per_link.ndim > 1:
        return np.quantile(per_link, q, axis=-1)
    ordered = np.sort(per_link)
    pos = q * (len(ordered) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return float(ordered[lo] + (pos - lo) * (ordered[hi] - ordered[lo]))


def median_of_links(per_link: np.ndarray) -> np.ndarray | float:
    """The median over the last axis; for one superframe's few links a sort is ~10x np.median."""
    if per_link.ndim > 1:
        return np.median(per_link, axis=-1)
    ordered = np.sort(per_link)
    n = len(ordered)
    return float(ordered[n // 2]) if n % 2 else float(0.5 * (ordered[n // 2 - 1] + ordered[n // 2]))


def area_taps(areas: Sequence[Polygon], link_ends: Sequence[tuple[Sequence[float], Sequence[float]]], *,
              n_taps: int, first_path_tap: int, height_m: float = AREA_HEIGHT_M,
              spread_taps: int = PULSE_HALF_WIDTH_TAPS) -> np.ndarray:
    """(L, T) bool: the taps of each link that a reflector anywhere in `areas` (floor polygons, in
    room metres) would change. `link_ends` holds each link's (tx xyz, rx xyz); the window puts the
    first path at `first_path_tap`, so a path via point p lands at its excess delay
    (|p - tx| + |rx - p| - |rx - tx|) / c after it, widened by the pulse either side.

    This is how an installer tells the detector where something moves by itself (a door that
    swings, a curtain, a fan): the room's geometry, not a recording, so it holds from the first
    swing on."""
    mask = np.zeros((len(link_ends), n_taps), bool)
    points = []
    for area in areas:
        x0, y0, x1, y1 = area.bounds
        gx, gy = np.meshgrid(np.arange(x0, x1 + AREA_GRID_M, AREA_GRID_M), np.arange(y0, y1 + AREA_GRID_M, AREA_GRID_M))
        gx, gy = gx.ravel(), gy.ravel()
        inside = shapely.contains_xy(area, gx, gy) | shapely.intersects_xy(area.boundary, gx, gy)
        points.append(np.stack([gx[inside], gy[inside], np.full(int(inside.sum()), height_m)], axis=1))
    p = np.concatenate(points) if points else np.zeros((0, 3))
    if not len(p):
        return mask
    for link, (tx, rx) in enumerate(link_ends):
        tx, rx = np.asarray(tx, float), np.asarray(rx, float)
        excess_m = np.linalg.norm(p - tx, axis=1) + np.linalg.norm(p - rx, axis=1) - np.linalg.norm(rx - tx)
        excess_taps = excess_m / SPEED_OF_LIGHT_MPS * 1e9 / TAP_PERIOD_NS
        lo = first_path_tap + int(np.floor(excess_taps.min())) - spread_taps
        hi = first_path_tap + int(np.ceil(excess_taps.max())) + spread_taps
        mask[link, max(lo, 0): max(min(hi + 1, n_taps), 0)] = True
    return mask


@dataclass
class Background:
    """The empty room: mean and spread of each tap's windowed, level-normalised magnitude, and the
    taps the room changes by itself (`nuisance`), which the score leaves out."""

    mean: np.ndarray  # (L, T) float32
    var: np.ndarray  # (L, T) float32
    #: (L, T) bool: taps something moving by itself reaches (a door that swings by itself, a
    #: curtain), declared (`area_taps`) or learnt at a re-learning; None when there are none
    nuisance: np.ndarray | None = None
    #: (L, T) complex128: the empty room's mean aligned report; when set, `mean` and `var` are
    #: those of the residual magnitudes |aligned - reference| (module docstring), else of magnitudes
    reference: np.ndarray | None = None
    first_path_tap: int = 5  # where the reports' first path sits (the alignment puts it there)

    def __post_init__(self) -> None:
        self.set_nuisance(self.nuisance)

    def set_nuisance(self, nuisance: np.ndarray | None) -> None:
        """Score each link by the mean z2 over its other taps from now on."""
        self.nuisance = None if nuisance is None or not np.any(nuisance) else np.asarray(nuisance, bool)
        if self.nuisance is None:
            self._tap_weight = None
        else:
            kept = ~self.nuisance
            self._tap_weight = (kept / np.maximum(kept.sum(axis=-1, keepdims=True), 1)).astype(np.float32)

    def copy(self) -> Background:
        return Background(self.mean.copy(), self.var.copy(), None if self.nuisance is None else self.nuisance.copy(),
                          None if self.reference is None else self.reference.copy(), self.first_path_tap)

    @classmethod
    def fit(cls, cir: np.ndarray, window_frames: int, fp_index: np.ndarray | None = None,
            first_path_tap: int = 5) -> Background:
        """From (N, L, T) CIRs of an empty room (N well above `window_frames`); with their (N, L)
        FP_INDEX, a residual background (the aligned mean report and the residuals' statistics)."""
        if len(cir) <= window_frames:
            raise ValueError(f"an empty-room background needs more than {window_frames} superframes, got {len(cir)}")
        reference = None
        if fp_index is None:
            features = normalised_magnitudes(cir)
        else:
            aligned = align_reports(cir, fp_index, first_path_tap)
            reference = aligned.mean(axis=0)
            features = residual_magnitudes(aligned, reference)
        m = windowed_means(features, window_frames)
        return cls(mean=m.mean(axis=0), var=np.maximum(m.var(axis=0), SD_FLOOR**2), reference=reference,
                   first_path_tap=int(first_path_tap))

    def score(self, m: np.ndarray, link_quantile: float = 0.5) -> np.ndarray:
        """Median (or another quantile) over links of the mean z2 over taps (the nuisance taps
        left out), for (..., L, T) windowed means."""
        return quantile_of_links(self.link_z2(m - self.mean), link_quantile)

    def link_z2(self, d: np.ndarray) -> np.ndarray:
        """(..., L, T) differences -> (..., L): each link's mean z2 over its taps that count."""
        if self._tap_weight is None:
            return np.einsum("...t,...t->...", d, d / self.var) / d.shape[-1]
        return np.einsum("...t,...t->...", d, d * (self._tap_weight / self.var))

    def learn_nuisance(self, delta: np.ndarray, settings: PresenceSettings) -> None:
        """The room changed by itself by `delta` (L, T) while nobody was there: leave the taps that
        moved, and their neighbours, out of the score, at most `nuisance_max_fraction` of each link."""
        z2 = delta.astype(np.float64) ** 2 / self.var
        moved = z2 > settings.nuisance_z2
        spread = int(settings.nuisance_spread_taps)
        if spread > 0:  # dilate along the taps: a swinging reflector sweeps a few taps of delay
            padded = np.pad(moved, ((0, 0), (spread, spread)))
            moved = np.any(np.stack([padded[:, i: i + moved.shape[1]] for i in range(2 * spread + 1)]), axis=0)
        known = np.zeros_like(moved) if self.nuisance is None else self.nuisance
        mask = moved | known
        cap = int(settings.nuisance_max_fraction * mask.shape[1])
        for link in np.flatnonzero(mask.sum(axis=1) > cap):  # the taps known before, then those that moved most
            priority = np.where(known[link], np.inf, np.where(moved[link], z2[link], -np.inf))
            mask[link] = False
            mask[link, np.argsort(-priority)[:cap]] = True
        self.set_nuisance(mask)

    def save(self, path) -> None:
        extra = {} if self.nuisance is None else {"nuisance": self.nuisance}
        if self.reference is not None:
            extra.update(reference=self.reference, first_path_tap=np.int64(self.first_path_tap))
        np.savez(path, mean=self.mean, var=self.var, **extra)

    @classmethod
    def load(cls, path) -> Background:
        with np.load(path) as data:
            nuisance = np.asarray(data["nuisance"], bool) if "nuisance" in data.files else None
            reference = np.asarray(data["reference"], np.complex128) if "reference" in data.files else None
            fpt = int(data["first_path_tap"]) if "first_path_tap" in data.files else 5
            return cls(mean=np.asarray(data["mean"], np.float32), var=np.asarray(data["var"], np.float32),
                       nuisance=nuisance, reference=reference, first_path_tap=fpt)


@dataclass(frozen=True)
class PresenceState:
    present: bool
    score: float  # the detection statistic over `enter_score`: above 1 is above the entry threshold
    changed: bool  # this superframe changed `present`


class PresenceDetector:
    """Streaming: `update(cir, usable_mask)` once per superframe, in order."""

    def __init__(self, background: Background | None, settings: PresenceSettings | None = None, *,
                 rate_hz: float = SUPERFRAME_RATE_HZ, present: bool = False,
                 shape: tuple[int, int] | None = None, ignore: np.ndarray | None = None) -> None:
        """`background` None: no empty room known yet. The detector then says occupied (the safe
        answer) and learns the room once it has been static for `rebaseline_after_s`, with the
        spread of each tap estimated from the receiver noise (half the mean square change between
        consecutive superframes, over the window).
        `ignore` (L, T) bool: taps the installer said change by themselves (`area_taps`), left out
        of the score whatever background is used. `settings` None: the constants follow the
        background's kind (`PresenceSettings.for_residual()` for a residual one), also when
        `set_background` changes it."""
        self._given_settings = settings
        self.settings = s = settings or self._settings_for(background)
        if background is None and shape is None:
            raise ValueError("a detector without a background needs the (links, taps) shape")
        n_links, n_taps = background.mean.shape if background is not None else shape
        self.learning = background is None
        if background is None:
            background = Background(np.zeros((n_links, n_taps), np.float32), np.ones((n_links, n_taps), np.float32))
            present = True
        self.ignore = None if ignore is None else np.asarray(ignore, bool)
        self.background = self._with_ignored(background.copy())
        self.rate_hz = float(rate_hz)
        self._previous: np.ndarray | None = None
        self._noise_var = np.zeros((n_links, n_taps), np.float64)
        self._noise_n = 0
        self._frames = np.zeros((s.window_frames, n_links, n_taps), np.float32)
        self._sum = np.zeros((n_links, n_taps), np.float64)
        self._window_mean = np.zeros((n_links, n_taps), np.float32)  # reused each superframe
        self._n = 0
        self._lag_frames = max(1, round(s.motion_lag_s * rate_hz))
        self._history = np.zeros((self._lag_frames, n_links, n_taps), np.float32)  # past windowed means
        self._alpha = 1.0 / max(1.0, s.adapt_tau_s * rate_hz)
        self.present = present
        self.score = 0.0
        self._above_s = 0.0
        self._below_s = 0.0
        self._static_s = 0.0
        self._static_sum: np.ndarray | float = 0.0  # windowed means of the current static run
        self._static_n = 0
        self._aligned: np.ndarray | None = None  # this superframe's aligned reports (residual background)
        self._static_aligned: np.ndarray | float = 0.0  # their sum over the current static run
        self.rebaselines = 0
        self.background_age_s = 0.0  # since the background was last (re)learnt from scratch

    @staticmethod
    def _settings_for(background: Background | None) -> PresenceSettings:
        residual = background is not None and background.reference is not None
        return PresenceSettings.for_residual() if residual else PresenceSettings()

    def set_background(self, background: Background) -> None:
        """An empty room measured on purpose (the installer left the room): use it from now on. The
        taps known to change by themselves stay left out (a door keeps swinging after a capture)."""
        if self._given_settings is None:  # the same windows and times; the score's constants follow its kind
            self.settings = self._settings_for(background)
        self.background = self._with_ignored(background.copy(), self.background.nuisance)
        self.learning = False
        self.background_age_s = 0.0
        self._static_s, self._static_sum, self._static_n = 0.0, 0.0, 0
        self._static_aligned, self._aligned = 0.0, None

    def _with_ignored(self, background: Background, carried: np.ndarray | None = None) -> Background:
        """`background` with the declared taps, and those `carried` over from the one it replaces."""
        masks = [m for m in (background.nuisance, carried, self.ignore) if m is not None]
        background.set_nuisance(np.logical_or.reduce(masks) if masks else None)
        return background

    def update(self, cir: np.ndarray, usable_mask: np.ndarray | None = None,
               fp_index: np.ndarray | None = None) -> PresenceState:
        """One superframe's (L, T) complex reports (and their (L,) FP_INDEX, which a residual
        background needs)."""
        reference = self.background.reference
        if reference is None:
            return self.update_magnitudes(normalised_magnitudes(cir), usable_mask)
        if fp_index is None:
            raise ValueError("a residual background (with a reference) needs each superframe's FP_INDEX")
        self._aligned = align_reports(cir, fp_index, self.background.first_path_tap)
        return self.update_magnitudes(residual_magnitudes(self._aligned, reference), usable_mask)

    def update_magnitudes(self, mag: np.ndarray, usable_mask: np.ndarray | None = None) -> PresenceState:
        """The same, from `normalised_magnitudes(cir)` (computed once for several consumers), or
        from the residual magnitudes `update` computes for a residual background."""
        s = self.settings
        if usable_mask is not None and (usable := np.count_nonzero(usable_mask)) < len(usable_mask):
            if 2 * usable <= len(usable_mask):
                # most links lost (a node gone, a host stall): standing in the background's values
                # they would outvote the links that see someone; this superframe tells nothing
                return PresenceState(self.present, self.score / s.enter_score, False)
            mag = np.where(np.asarray(usable_mask)[:, None], mag, self.background.mean)  # a lost link: no evidence
        if self.learning:
            self._track_noise(mag)
        slot = self._n % s.window_frames
        self._sum += mag - self._frames[slot]
        self._frames[slot] = mag
        self._n += 1
        dt = 1.0 / self.rate_hz
        self.background_age_s += dt
        if self._n < s.window_frames:
            return PresenceState(self.present, self.score / s.enter_score, False)
        m = np.divide(self._sum, s.window_frames, out=self._window_mean, casting="same_kind")
        score = float(self.background.score(m, s.link_quantile))
        self.score = score
        hslot = self._n % self._lag_frames
        # the motion test only matters while someone is there (the static-room check), so it is
        # computed after the entry/exit decision and only then; the window mean seen `lag` ago
        # is still in `_history[hslot]` until it is overwritten below
        compare_motion = self._n >= s.window_frames + self._lag_frames
        changed = self._step(score, m, dt, self._history[hslot] if compare_motion else None)
        self._history[hslot] = m
        return PresenceState(self.present, score / s.enter_score, changed)

    def _moving(self, m: np.ndarray, lagged: np.ndarray | None) -> bool:
        """Has the room changed between the window `motion_lag_s` ago and this one?"""
        if lagged is None:
            return True
        return quantile_of_links(self.background.link_z2(m - lagged), self.settings.link_quantile) > self.settings.motion_score

    def _track_noise(self, mag: np.ndarray) -> None:
        """Until a background exists: the spread of a window's mean from the receiver noise (half
        the mean square change between consecutive superframes). A lively room's own motions
        (issue 33) change the windows more than that, so it never looks static and stays
        occupied, the safe answer, until an empty room is measured."""
        if self._previous is not None:
            self._noise_n += 1
            w = 1.0 / min(self._noise_n, self.rate_hz * 10.0)
            self._noise_var += w * (0.5 * (mag - self._previous) ** 2 - self._noise_var)
            var = np.maximum(self._noise_var / self.settings.window_frames, SD_FLOOR**2)
            self.background.var[:] = var
        self._previous = mag

    def _step(self, score: float, m: np.ndarray, dt: float, lagged: np.ndarray | None) -> bool:
        s = self.settings
        self._above_s = self._above_s + dt if score > s.enter_score else 0.0
        self._below_s = self._below_s + dt if score < s.exit_score else 0.0
        was = self.present
        if not self.present and self._above_s >= s.enter_hold_s:
            self.present = True
        elif self.present and self._below_s >= s.exit_hold_s and not self.learning:  # learning: occupied until learnt
            self.present = False
        residual = self.background.reference is not None and self._aligned is not None
        if not self.present and score < s.exit_score:  # surely empty: a person not yet seen is not learnt
            bg = self.background
            bg.mean += self._alpha * (m - bg.mean)
            bg.var += self._alpha * ((m - bg.mean) ** 2 - bg.var)
            np.maximum(bg.var, SD_FLOOR**2, out=bg.var)
            if residual:  # the empty room's own slow change (temperature, a chair moved) is followed
                bg.reference += self._alpha * (self._aligned - bg.reference)
        if not self.present:
            self._static_s = 0.0
        else:
            if self._moving(m, lagged):
                self._static_s, self._static_sum, self._static_n = 0.0, 0.0, 0
                self._static_aligned = 0.0
            else:
                self._static_s += dt
                self._static_sum = self._static_sum + m
                self._static_n += 1
                if residual:
                    self._static_aligned = self._static_aligned + self._aligned
            if self._static_s >= s.rebaseline_after_s:  # a changed room, not a person: learn it
                static_mean = self._static_sum / self._static_n
                if not self.learning:  # what changed by itself will change again: leave it out
                    self.background.learn_nuisance(static_mean - self.background.mean, s)
                if residual:  # the changed room is the new reference; its residuals are the empty room's again
                    self.background.reference[:] = self._static_aligned / self._static_n
                else:
                    self.background.mean[:] = static_mean
                self._static_sum, self._static_n, self._static_aligned = 0.0, 0, 0.0
                self.learning = False
                self.present = False
                self._static_s = self._above_s = 0.0
                self.rebaselines += 1
                self.background_age_s = 0.0
        return self.present != was


def detect(cir: np.ndarray, background: Background | None, settings: PresenceSettings | None = None, *,
           rate_hz: float = SUPERFRAME_RATE_HZ, usable_mask: np.ndarray | None = None,
           ignore: np.ndarray | None = None, fp_index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Offline: run the streaming detector over (N, L, T) CIRs (and their (N, L) FP_INDEX, which a
    residual background needs) -> (present (N,) bool, score (N,))."""
    det = PresenceDetector(background, settings, rate_hz=rate_hz, shape=cir.shape[1:], ignore=ignore)
    present = np.zeros(len(cir), bool)
    score = np.zeros(len(cir), np.float32)
    for i in range(len(cir)):
        st = det.update(cir[i], None if usable_mask is None else usable_mask[i],
                        None if fp_index is None else fp_index[i])
        present[i], score[i] = st.present, st.score
    return present, score


def transitions(present: np.ndarray) -> np.ndarray:
    """Indices i where present[i] differs from present[i - 1]."""
    p = np.asarray(present, bool)
    return np.flatnonzero(p[1:] != p[:-1]) + 1


def presence_metrics(truth: np.ndarray, predicted: np.ndarray, rate_hz: float = SUPERFRAME_RATE_HZ,
                     warmup_s: float = 1.0) -> dict:
    """Seconds right (the majority state of each second, as a person would judge it), and for each
    true entry or exit the delay until the detector said the same (None when it never did before
    the next true change), plus how often the detector changed its mind (flaps). The first
    `warmup_s` are left out: the detector's first window is not full before then."""
    skip = int(round(warmup_s * rate_hz))
    truth = np.asarray(truth, bool)[skip:]
    predicted = np.asarray(predicted, bool)[skip:]
    per_s = int(round(rate_hz))
    n_s = len(truth) // per_s
    t_sec = truth[: n_s * per_s].reshape(n_s, per_s).mean(axis=1) >= 0.5
    p_sec = predicted[: n_s * per_s].reshape(n_s, per_s).mean(axis=1) >= 0.5
    changes = transitions(truth)
    bounds = list(changes) + [len(truth)]
    delays = []
    for i, start in enumerate(changes):
        target = truth[start]
        hit = np.flatnonzero(predicted[start: bounds[i + 1]] == target)
        delays.append(None if len(hit) == 0 else float(hit[0] / rate_hz))
    return {
        "seconds": int(n_s),
        "seconds_right": float(np.mean(t_sec == p_sec)) if n_s else float("nan"),
        "true_changes": int(len(changes)),
        "detected_changes": int(len(transitions(predicted))),
        "delays_s": delays,
        "max_delay_s": max((d for d in delays if d is not None), default=None),
        "missed_changes": int(sum(d is None for d in delays)),
    }
