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

Three answers, not two: `present` is None while the detector does not know (its first window,
or no empty room known yet and the room not moving). Without an empty room a room that moves
(windows `motion_lag_s` apart differ by more than the receiver noise allows) is occupied, and a
room static for `learn_after_s` (10 s on residuals) is learnt as the empty room: the spell fitted
as a capture of it would be (`Background.from_aligned`).

Every empty room is held to the receiver noise, the one thing measurable whoever is in the room
(half the mean square change between consecutive superframes): an empty, still room's windowed
means vary by that noise alone, a walker's by several times more. `check_empty_room` refuses a
capture that varied or moved beyond it; the detector itself re-learns (`relearn`) a background
whose spread is beyond it (captured with someone moving: it would read a walker as nobody), or
whose "empty" room keeps moving.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from pcc.constants import BANDWIDTH_HZ, FIRST_PATH_TAP, SPEED_OF_LIGHT_MPS, SUPERFRAME_RATE_HZ, TAP_PERIOD_NS
from pcc.runtime.background import AlignedReports, align_reports
from pcc.runtime.preprocessing import link_unit_energy

SD_FLOOR = 1e-4  # of a level-normalised tap: keeps a tap that never varied from dividing by zero
#: half the width of the received pulse's main lobe (1 / bandwidth, 2 ns): a reflector's path
#: changes taps this far either side of its delay
PULSE_HALF_WIDTH_TAPS = round(1e9 / BANDWIDTH_HZ / TAP_PERIOD_NS)
AREA_GRID_M = 0.05  # an ignored area is sampled this finely
AREA_HEIGHT_M = 1.0  # ... at this height: the middle of a door leaf, of a standing person
#: while the room is "empty", whether it moves beyond the noise is asked every this many superframes
#: (the share of a 10 s window needs no more than 10 a second)
MOVING_EMPTY_EVERY = 4
#: learning with FP_INDEX: the residuals are taken against the aligned reports' running mean over
#: about this long (a walker moves on in it, a still room stays on it)
LEARN_REFERENCE_TAU_S = 2.0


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
    #: no empty room known: static this long is learnt as the empty room (its spread is measured
    #: on this spell alone, so it may take longer than a rebaseline, which keeps the spread it had)
    learn_after_s: float = 5.0
    nuisance_z2: float = 9.0  # a tap that moved this far (z2) at a re-learning changes by itself ...
    nuisance_spread_taps: int = 3  # ... and so do its neighbours (a swinging door sweeps its delay)
    nuisance_max_fraction: float = 0.25  # of a link's taps at most are left out of its score
    #: an empty, still room: the spread of its windowed means over the receiver noise's share of
    #: it, upper quartile over links, stays below this (about 1.0; a walker 2-10) ...
    empty_variation_max: float = 1.6
    #: ... and so does the change between windows `motion_lag_s` apart, in the same units
    empty_motion_max: float = 2.0
    check_after_s: float = 2.0  # receiver noise measured this long before a background is judged by it
    moving_empty_s: float = 3.0  # "empty" but moving beyond the noise this long of ...
    moving_window_s: float = 10.0  # ... the last this many seconds: the background misses someone
    moving_hold_s: float = 0.5  # without an empty room: moving beyond the noise this long is someone there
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
        return cls(link_quantile=0.75, enter_score=1.8, exit_score=1.5,
                   # the room's own motions (a curtain, a fan, the tail's moving share) are faster
                   # than a body's but still slower than one superframe: an empty room's residuals
                   # vary 1.7-1.9x the receiver noise in the office, 2.6-2.9x at its lively end, a
                   # walker's 3.4-6x (docs/presence.md "Lively rooms"); the windows' motion crosses
                   # that now and then in a lively empty room, so moving takes a second in a row to count
                   empty_variation_max=3.2, empty_motion_max=3.6, moving_hold_s=1.0,
                   # an empty room learnt from 5 s of stillness misses the room's slower motions and
                   # reads them as someone: 8 of 12 simulated empty offices (seeds 3-14, 2 min each)
                   # said "present" for 0.6-12 s in all; learnt from 10 s (as a capture takes by default),
                   # 3 of 12, for 0.3-0.45 s once each, and 1 of 12 once the new empty room's
                   # reference follows the room as a plain mean at first (docs/presence.md
                   # "Learning from 10 s")
                   learn_after_s=10.0)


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


def median_of_links(per_link: np.ndarray) -> np.ndarray | float:
    """The median over the last axis; for one superframe's few links a sort is ~10x np.median."""
    if per_link.ndim > 1:
        return np.median(per_link, axis=-1)
    ordered = np.sort(per_link)
    n = len(ordered)
    return float(ordered[n // 2]) if n % 2 else float(0.5 * (ordered[n // 2 - 1] + ordered[n // 2]))


def quantile_of_links(per_link: np.ndarray, q: float) -> np.ndarray | float:
    """The q-quantile over the last axis, linearly interpolated as np.quantile (0.5: the median,
    `median_of_links`); for one superframe's few links a sort is much faster."""
    if q == 0.5:
        return median_of_links(per_link)
    if per_link.ndim > 1:
        return np.quantile(per_link, q, axis=-1)
    ordered = np.sort(np.asarray(per_link, np.float64))
    pos = q * (len(ordered) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return float(ordered[lo] + (pos - lo) * (ordered[hi] - ordered[lo]))


def upper_quartile_of_links(per_link: np.ndarray) -> float:
    """The 75th percentile over links: a walker moves a few links a lot, the receiver noise all of
    them a little, so the upper quartile separates them where the median would not."""
    return float(quantile_of_links(np.asarray(per_link, np.float64), 0.75))


def consecutive_noise_var(mag: np.ndarray, fresh: np.ndarray | None = None) -> np.ndarray:
    """(N, L, T) magnitudes -> (L, T): the receiver noise's variance of one superframe, half the
    mean square change between consecutive ones (a body moves too little in 25 ms to count).
    `fresh` (N, L) bool: only pairs where both reports of the link arrived (a held report repeats
    the last one and would read as no noise at all)."""
    d2 = np.diff(mag.astype(np.float64), axis=0) ** 2
    if fresh is None:
        return (0.5 * d2.mean(axis=0)).astype(np.float32)
    both = (fresh[1:] & fresh[:-1]).astype(np.float64)[:, :, None]
    n = np.maximum(both.sum(axis=0), 1.0)
    return (0.5 * (d2 * both).sum(axis=0) / n).astype(np.float32)


@dataclass(frozen=True)
class EmptyRoomCheck:
    """How much a stretch of superframes varied and moved beyond the receiver noise (about 1.0
    each in an empty, still room), and why it is not an empty room (None: it is one)."""

    variation: float
    motion: float | None  # None: too short to compare windows `motion_lag_s` apart
    reason: str | None

    @property
    def ok(self) -> bool:
        return self.reason is None


def check_empty_room(mag: np.ndarray, settings: PresenceSettings, *, rate_hz: float = SUPERFRAME_RATE_HZ,
                     fresh: np.ndarray | None = None, ignore: np.ndarray | None = None) -> EmptyRoomCheck:
    """Do (N, L, T) normalised magnitudes look like a still, empty room? Their windowed means may
    vary by the receiver noise alone (`empty_variation_max`), and windows `motion_lag_s` apart may
    differ by no more (`empty_motion_max`); `ignore` (L, T): taps that move by themselves (a
    declared door), left out as the score leaves them out."""
    w = settings.window_frames
    noise_window = np.maximum(consecutive_noise_var(mag, fresh) / w, SD_FLOOR**2)
    weights = _tap_weights(ignore, mag.shape[1:])
    m = windowed_means(mag, w)
    variation = upper_quartile_of_links(_link_mean(m.var(axis=0) / noise_window, weights))
    lag = max(1, round(settings.motion_lag_s * rate_hz))
    motion = None
    if len(m) > lag:
        d = m[lag:] - m[:-lag]
        motion = upper_quartile_of_links(_link_mean((d * d).mean(axis=0) / (2.0 * noise_window), weights))
    reasons = []
    if variation > settings.empty_variation_max:
        reasons.append(f"the CIRs varied {variation:.1f}x as much as the receiver noise allows in an empty room "
                       f"(at most {settings.empty_variation_max:g}x)")
    if motion is not None and motion > settings.empty_motion_max:
        reasons.append(f"echoes moved: windows {settings.motion_lag_s:g} s apart differed {motion:.1f}x the noise "
                       f"(at most {settings.empty_motion_max:g}x)")
    return EmptyRoomCheck(round(variation, 3), None if motion is None else round(motion, 3),
                          "; ".join(reasons) or None)


def fit_empty_room(cir: np.ndarray, fp_index: np.ndarray, settings: PresenceSettings, *,
                   first_path_tap: int = FIRST_PATH_TAP, rate_hz: float = SUPERFRAME_RATE_HZ,
                   fresh: np.ndarray | None = None, ignore: np.ndarray | None = None) -> tuple[Background, EmptyRoomCheck]:
    """A capture of the empty room, (N, L, T) CIRs and their (N, L) FP_INDEX -> its residual
    background, and whether it looks like an empty room: judged on the same residuals (the aligned
    reports against their own mean) that the detector will score, with `settings`' limits."""
    background = Background.fit(cir, settings.window_frames, fp_index=fp_index, first_path_tap=first_path_tap)
    features = residual_magnitudes(align_reports(cir, fp_index, first_path_tap), background.reference)
    return background, check_empty_room(features, settings, rate_hz=rate_hz, fresh=fresh, ignore=ignore)


def _tap_weights(ignore: np.ndarray | None, shape) -> np.ndarray | None:
    """(L, T) weights that average each link over the taps that count (None: all of them)."""
    if ignore is None or not np.any(ignore):
        return None
    kept = ~np.asarray(ignore, bool)
    return (kept / np.maximum(kept.sum(axis=-1, keepdims=True), 1)).astype(np.float32)


def _link_mean(x: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
    """(..., L, T) -> (..., L): the mean over each link's taps that count (without weights, the
    sum over the count as `ndarray.mean` takes it, less its Python layer: it runs every superframe)."""
    return np.add.reduce(x, axis=-1) / x.shape[-1] if weights is None else (x * weights).sum(axis=-1)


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
    first_path_tap: int = FIRST_PATH_TAP  # where the reports' first path sits (the alignment puts it there)

    def __post_init__(self) -> None:
        self.set_nuisance(self.nuisance)

    def set_nuisance(self, nuisance: np.ndarray | None) -> None:
        """Score each link by the mean z2 over its other taps from now on."""
        self.nuisance = None if nuisance is None or not np.any(nuisance) else np.asarray(nuisance, bool)
        self._tap_weight = _tap_weights(self.nuisance, self.mean.shape)

    def copy(self) -> Background:
        return Background(self.mean.copy(), self.var.copy(), None if self.nuisance is None else self.nuisance.copy(),
                          None if self.reference is None else self.reference.copy(), self.first_path_tap)

    @classmethod
    def fit(cls, cir: np.ndarray, window_frames: int, fp_index: np.ndarray | None = None,
            first_path_tap: int = FIRST_PATH_TAP) -> Background:
        """From (N, L, T) CIRs of an empty room (N well above `window_frames`); with their (N, L)
        FP_INDEX, a residual background (the aligned mean report and the residuals' statistics)."""
        if len(cir) <= window_frames:
            raise ValueError(f"an empty-room background needs more than {window_frames} superframes, got {len(cir)}")
        if fp_index is not None:
            return cls.from_aligned(align_reports(cir, fp_index, first_path_tap), window_frames, first_path_tap)
        m = windowed_means(normalised_magnitudes(cir), window_frames)
        return cls(mean=m.mean(axis=0), var=np.maximum(m.var(axis=0), SD_FLOOR**2), first_path_tap=int(first_path_tap))

    @classmethod
    def from_aligned(cls, aligned: np.ndarray, window_frames: int, first_path_tap: int = FIRST_PATH_TAP) -> Background:
        """A residual background from (N, L, T) aligned reports of an empty room (`align_reports`):
        their mean is the reference, and the residuals' windowed means against it give the mean
        and spread (against the final mean, not a running one: a slow change within the stretch
        is part of the spread the detector will see)."""
        reference = aligned.mean(axis=0, dtype=np.complex128)
        m = windowed_means(residual_magnitudes(aligned, reference), window_frames)
        return cls(mean=m.mean(axis=0), var=np.maximum(m.var(axis=0), SD_FLOOR**2), reference=reference,
                   first_path_tap=int(first_path_tap))

    def score(self, m: np.ndarray, link_quantile: float = 0.5) -> np.ndarray:
        """Median (or another quantile) over links of the mean z2 over taps (the nuisance taps
        left out), for (..., L, T) windowed means."""
        return quantile_of_links(self.link_z2(m - self.mean), link_quantile)

    def link_mean(self, x: np.ndarray) -> np.ndarray:
        """(..., L, T) -> (..., L): each link's mean over its taps that count."""
        return _link_mean(x, self._tap_weight)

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
            fpt = int(data["first_path_tap"]) if "first_path_tap" in data.files else FIRST_PATH_TAP
            return cls(mean=np.asarray(data["mean"], np.float32), var=np.asarray(data["var"], np.float32),
                       nuisance=nuisance, reference=reference, first_path_tap=fpt)


@dataclass(frozen=True)
class PresenceState:
    present: bool | None  # None: the detector does not know yet (learning, or its first window)
    score: float  # the detection statistic over `enter_score`: above 1 is above the entry threshold
    changed: bool  # this superframe changed `present`


class PresenceDetector:
    """Streaming: `update(cir, usable_mask)` once per superframe, in order."""

    def __init__(self, background: Background | None, settings: PresenceSettings | None = None, *,
                 rate_hz: float = SUPERFRAME_RATE_HZ, shape: tuple[int, int] | None = None,
                 ignore: np.ndarray | None = None) -> None:
        """`background` None: no empty room known yet. The detector then does not know (`present`
        None) until the room moves (occupied) or has been static for `rebaseline_after_s` (learnt
        as the empty room), with the spread of each tap estimated from the receiver noise. `ignore`
        (L, T) bool: taps the installer said change by themselves (`area_taps`), left out of the
        score whatever background is used. A background given here is held to the receiver noise
        once `check_after_s` of it is measured (`relearn` when it fails). `settings` None: the
        constants follow the background's kind (`PresenceSettings.for_residual()` for a residual
        one), also when `set_background` or `relearn` changes it."""
        self._given_settings = settings
        self.settings = s = settings or self._settings_for(background)
        if background is None and shape is None:
            raise ValueError("a detector without a background needs the (links, taps) shape")
        n_links, n_taps = background.mean.shape if background is not None else shape
        self.shape = (n_links, n_taps)
        self.ignore = None if ignore is None else np.asarray(ignore, bool)
        self.learning = background is None
        self.background = self._with_ignored(background.copy() if background is not None else self._blank())
        self.rate_hz = float(rate_hz)
        self._previous: np.ndarray | None = None
        self._previous_fresh: np.ndarray | None = None
        self._noise_var = np.zeros((n_links, n_taps), np.float32)  # of one superframe
        self._noise_n = 0
        self._diff = np.zeros((n_links, n_taps), np.float32)  # scratch for the noise update
        self._frames = np.zeros((s.window_frames, n_links, n_taps), np.float32)
        self._sum = np.zeros((n_links, n_taps), np.float64)
        self._window_mean = np.zeros((n_links, n_taps), np.float32)  # reused each superframe
        self._n = 0
        self._lag_frames = max(1, round(s.motion_lag_s * rate_hz))
        self._history = np.zeros((self._lag_frames, n_links, n_taps), np.float32)  # past windowed means
        self._alpha = 1.0 / max(1.0, s.adapt_tau_s * rate_hz)
        #: superframes behind the background's reference and mean while it follows the empty room:
        #: one learnt from a short spell is followed as a plain mean of the empty superframes
        #: until it has `adapt_tau_s` of them (inf: a given or captured one, followed at the time
        #: constant). Its spread is not: learnt only from what scored below the exit, a spread
        #: followed that fast shrinks onto itself
        self._adapt_n = float("inf")
        self._check_every = max(1, round(rate_hz))  # the background's spread is judged once a second
        self._moving_alpha = 1.0 / max(1.0, s.moving_window_s * rate_hz)
        self._moving_s = 0.0  # how long the room has been moving beyond the noise (while learning)
        self.present: bool | None = None
        self.score = 0.0
        self._above_s = 0.0
        self._below_s = 0.0
        self._static_s = 0.0
        self._static_sum: np.ndarray | float = 0.0  # windowed means of the current static run
        self._static_n = 0
        self.moving_empty = 0.0  # share of the last `moving_window_s` "empty" but moving beyond the noise
        self.variation: float | None = None  # the background's spread over the receiver noise (last check)
        self._aligned: np.ndarray | None = None  # this superframe's aligned reports (residual background)
        #: what the last `update` aligned (None: it took the magnitude path), for the superframe's
        #: other consumers (`AlignedReports`)
        self.last_aligned: AlignedReports | None = None
        self._static_aligned: np.ndarray | float = 0.0  # their sum over the current static run (a rebaseline's)
        #: learning with FP_INDEX: the current static run's aligned reports (complex64, the first
        #: `_spell_n`), from which the empty room is fitted once the run is long enough
        #: (`Background.from_aligned`); one buffer (4 MB at 10 s), held only during a static run
        #: while learning: let go when the room moves (a walker who never leaves costs no memory)
        self._spell: np.ndarray | None = None
        self._spell_n = 0
        #: learning with FP_INDEX: the running mean aligned report the residuals are taken against
        #: until an empty room is known (a blank background has no reference)
        self._learn_reference: np.ndarray | None = None
        self._learn_alpha = 1.0 / max(1.0, LEARN_REFERENCE_TAU_S * rate_hz)
        self._learn_n = 0
        self.rebaselines = 0
        self.relearns = 0  # backgrounds given up because they did not fit the receiver noise
        self.problem: str | None = None  # why the last one was given up
        # the last one was given up for what it held (captured with someone moving), not for how
        # the detector decided with it (a room that kept moving while "empty", a walker lost)
        self.problem_was_capture = False
        self.background_age_s = 0.0  # since the background was last (re)learnt from scratch

    def _blank(self) -> Background:
        return Background(np.zeros(self.shape, np.float32), np.ones(self.shape, np.float32))

    @staticmethod
    def _settings_for(background: Background | None) -> PresenceSettings:
        residual = background is not None and background.reference is not None
        return PresenceSettings.for_residual() if residual else PresenceSettings()

    def settings_for(self, background: Background | None) -> PresenceSettings:
        """The constants this detector scores `background` with: those given, else its kind's
        (the windows and times are the same for both kinds)."""
        return self._given_settings or self._settings_for(background)

    @property
    def residual_settings(self) -> PresenceSettings:
        """The constants for a residual background (an empty-room capture is judged by them)."""
        return self._given_settings or PresenceSettings.for_residual()

    def _follow_settings(self, background: Background | None) -> None:
        self.settings = self.settings_for(background)

    def set_background(self, background: Background) -> None:
        """An empty room measured on purpose (the installer left the room): use it from now on. The
        taps known to change by themselves stay left out (a door keeps swinging after a capture)."""
        self._follow_settings(background)
        self.background = self._with_ignored(background.copy(), self.background.nuisance)
        self.learning = False
        self.background_age_s = 0.0
        self._adapt_n = float("inf")
        self.moving_empty = 0.0
        self._static_s, self._static_sum, self._static_n = 0.0, 0.0, 0
        self._static_aligned, self._aligned = 0.0, None
        self._spell, self._spell_n = None, 0
        self._learn_reference = None
        self._previous = None  # the noise is measured on the new background's features from now on

    def relearn(self, reason: str, *, capture_wrong: bool = False) -> None:
        """Give the empty room up (it does not fit this room: `reason`) and learn a new one, as
        without one: not knowing until the room moves or is learnt. The taps known to move by
        themselves stay left out. `capture_wrong`: the empty room itself held someone (its spread),
        rather than the decisions made with it failing (`problem_was_capture`)."""
        self._follow_settings(None)
        self.background = self._with_ignored(self._blank(), self.background.nuisance)
        self._previous = None
        self._learn_reference = None
        if self._noise_n:
            self.background.var[:] = np.maximum(self._noise_var / self.settings.window_frames, SD_FLOOR**2)
        self.learning = True
        self.present = None
        self.moving_empty = 0.0
        self._static_s, self._static_sum, self._static_n = 0.0, 0.0, 0
        self._static_aligned, self._aligned = 0.0, None
        self._spell, self._spell_n = None, 0
        self._above_s = self._below_s = 0.0
        self.relearns += 1
        self.problem = reason
        self.problem_was_capture = capture_wrong
        self.background_age_s = 0.0

    def _with_ignored(self, background: Background, carried: np.ndarray | None = None) -> Background:
        """`background` with the declared taps, and those `carried` over from the one it replaces."""
        masks = [m for m in (background.nuisance, carried, self.ignore) if m is not None]
        background.set_nuisance(np.logical_or.reduce(masks) if masks else None)
        return background

    def update(self, cir: np.ndarray, usable_mask: np.ndarray | None = None,
               fp_index: np.ndarray | None = None, fresh_mask: np.ndarray | None = None,
               magnitudes: np.ndarray | None = None) -> PresenceState:
        """One superframe's (L, T) complex reports (and their (L,) FP_INDEX, which a residual
        background needs); `magnitudes`: their `normalised_magnitudes`, when the caller has them
        already (used on the magnitude path instead of computing them again). What it aligned is
        `last_aligned` until the next call."""
        reference = self.background.reference
        self.last_aligned = None
        if reference is None and (fp_index is None or not self.learning):
            mag = normalised_magnitudes(cir) if magnitudes is None else magnitudes
            return self.update_magnitudes(mag, usable_mask, fresh_mask)
        if fp_index is None:
            raise ValueError("a residual background (with a reference) needs each superframe's FP_INDEX")
        self._aligned = align_reports(cir, fp_index, self.background.first_path_tap)
        self.last_aligned = AlignedReports(self._aligned, int(self.background.first_path_tap))
        if reference is None:  # learning: against the running mean, with the residual constants
            if self._learn_reference is None:
                self._learn_reference = self._aligned.copy()
                self._learn_n = 1
                self._follow_settings(Background(self.background.mean, self.background.var, reference=self._aligned))
            else:  # the mean so far, then a running one
                self._learn_n += 1
                alpha = max(self._learn_alpha, 1.0 / self._learn_n)
                self._learn_reference += alpha * (self._aligned - self._learn_reference)
            reference = self._learn_reference
        return self.update_magnitudes(residual_magnitudes(self._aligned, reference), usable_mask, fresh_mask)

    def update_magnitudes(self, mag: np.ndarray, usable_mask: np.ndarray | None = None,
                          fresh_mask: np.ndarray | None = None) -> PresenceState:
        """The same, from `normalised_magnitudes(cir)` (computed once for several consumers), or
        from the residual magnitudes `update` computes for a residual background; `fresh_mask` (L,) bool: the links whose report arrived this superframe (the receiver
        noise is measured on those; default: the usable ones)."""
        s = self.settings
        if fresh_mask is not None and 2 * np.count_nonzero(fresh_mask) <= len(fresh_mask):
            # most reports late (a host stall, the mesh behind): held windows repeat what was seen,
            # and what arrives late after them lands in the wrong windows; this superframe tells nothing
            self._previous = None
            return PresenceState(self.present, self.score / s.enter_score, False)
        if usable_mask is not None and (usable := np.count_nonzero(usable_mask)) < len(usable_mask):
            # most links lost (or any, while no background stands in for them)
            if 2 * usable <= len(usable_mask) or self.learning:
                # a node gone, a host stall: standing in the background's values the lost links
                # would outvote those that see someone (and there is no background to stand in
                # while learning); this superframe tells nothing
                self._previous = None
                return PresenceState(self.present, self.score / s.enter_score, False)
            mag = np.where(np.asarray(usable_mask)[:, None], mag, self.background.mean)  # a lost link: no evidence
        self._track_noise(mag, fresh_mask if fresh_mask is not None else usable_mask)
        slot = self._n % s.window_frames
        self._sum += mag - self._frames[slot]
        self._frames[slot] = mag
        self._n += 1
        dt = 1.0 / self.rate_hz
        self.background_age_s += dt
        if self._n < s.window_frames:
            return PresenceState(self.present, self.score / s.enter_score, False)
        m = np.divide(self._sum, s.window_frames, out=self._window_mean, casting="same_kind")
        hslot = self._n % self._lag_frames
        # the window mean seen `lag` ago is still in `_history[hslot]` until it is overwritten below
        lagged = self._history[hslot] if self._n >= s.window_frames + self._lag_frames else None
        was = self.present
        if self.learning:
            self._learn_step(m, dt, lagged)
        else:
            self.score = float(self.background.score(m, s.link_quantile))
            self._step(self.score, m, dt, lagged)
            self._check_background(m, lagged)
        self._history[hslot] = m
        return PresenceState(self.present, self.score / s.enter_score, self.present != was)

    # ----- the receiver noise, and what is held to it -------------------------------------------
    def _track_noise(self, mag: np.ndarray, fresh: np.ndarray | None) -> None:
        """The variance of one superframe's receiver noise, per tap (time constant 10 s); until a
        background exists, also the spread of a window's mean in the empty room."""
        previous, previous_fresh = self._previous, self._previous_fresh
        self._previous_fresh = None if fresh is None else np.asarray(fresh, bool)
        if previous is None:
            self._previous = np.array(mag, np.float32)
            return
        self._noise_n += 1
        w = 1.0 / min(self._noise_n, self.rate_hz * 10.0)
        d = np.subtract(mag, previous, out=self._diff, casting="same_kind")
        np.multiply(d, d, out=d)
        d *= 0.5
        d -= self._noise_var
        if fresh is not None:  # a held report repeats the last one: no noise to learn from
            both = np.asarray(fresh, bool) & (previous_fresh if previous_fresh is not None else True)
            if not both.all():
                d *= both[:, None]
        d *= w
        self._noise_var += d
        previous[...] = mag  # the buffer is ours: kept for the next superframe
        if self.learning:
            self.background.var[:] = np.maximum(self._noise_var / self.settings.window_frames, SD_FLOOR**2)

    @property
    def noise_known(self) -> bool:
        return self._noise_n >= self.settings.check_after_s * self.rate_hz

    def _noise_window_var(self) -> np.ndarray:
        return np.maximum(self._noise_var / self.settings.window_frames, SD_FLOOR**2)

    def _noise_motion(self, m: np.ndarray, lagged: np.ndarray) -> float:
        """How much the windows `motion_lag_s` apart differ, in units of what the noise alone gives."""
        d = m - lagged
        return upper_quartile_of_links(self.background.link_mean(d * d / (2.0 * self._noise_window_var())))

    def _check_background(self, m: np.ndarray, lagged: np.ndarray | None) -> None:
        """Hold the empty room to the receiver noise: its spread (once a second), and, while the
        room is "empty", whether it keeps moving (a background that misses someone)."""
        s = self.settings
        if not self.noise_known:
            return
        if self.present is False and lagged is not None and self._n % MOVING_EMPTY_EVERY == 0:
            moving = self._noise_motion(m, lagged) > s.empty_motion_max
            self.moving_empty += MOVING_EMPTY_EVERY * self._moving_alpha * (float(moving) - self.moving_empty)
            if self.moving_empty * s.moving_window_s >= s.moving_empty_s:
                self.relearn(f"the empty room kept moving ({self.moving_empty * s.moving_window_s:.1f} of the last "
                             f"{s.moving_window_s:g} s beyond the receiver noise): it misses someone")
                return
        if self._n % self._check_every == 0:
            ratio = self.background.link_mean(self.background.var / self._noise_window_var())
            self.variation = round(upper_quartile_of_links(ratio), 3)
            if self.variation > s.empty_variation_max:
                self.relearn(f"the empty room's spread is {self.variation:.1f}x the receiver noise (at most "
                             f"{s.empty_variation_max:g}x): it was captured with someone moving", capture_wrong=True)

    # ----- the state ----------------------------------------------------------------------------
    def _moving(self, m: np.ndarray, lagged: np.ndarray | None) -> bool:
        """Has the room changed between the window `motion_lag_s` ago and this one?"""
        if lagged is None:
            return True
        s = self.settings
        return quantile_of_links(self.background.link_z2(m - lagged), s.link_quantile) > s.motion_score

    def _learn_step(self, m: np.ndarray, dt: float, lagged: np.ndarray | None) -> None:
        """No empty room known: a room that moves (beyond the receiver noise, `moving_hold_s` in a
        row) is occupied; one that did not move at all for `rebaseline_after_s` is learnt."""
        if lagged is None or not self.noise_known:
            return
        moving = self._noise_motion(m, lagged) > self.settings.empty_motion_max
        self._moving_s = self._moving_s + dt if moving else 0.0
        if self._moving_s >= self.settings.moving_hold_s:
            self.present = True
        # any window that moved ends the static spell: a walker's slow part is not learnt as the room
        self._static_step(m, dt, lagged, moving=moving)

    def _step(self, score: float, m: np.ndarray, dt: float, lagged: np.ndarray | None) -> None:
        s = self.settings
        self._above_s = self._above_s + dt if score > s.enter_score else 0.0
        self._below_s = self._below_s + dt if score < s.exit_score else 0.0
        if self.present is None:  # the first full window of a known room: decided at once
            self.present = score > s.enter_score
        elif self.present is not True and self._above_s >= s.enter_hold_s:
            self.present = True
        elif self.present is not False and self._below_s >= s.exit_hold_s:
            self.present = False
        if self.present is False:
            if score < s.exit_score:  # surely empty: a person not yet seen is not learnt
                bg = self.background
                self._adapt_n += 1
                alpha = max(self._alpha, 1.0 / self._adapt_n)
                bg.mean += alpha * (m - bg.mean)
                bg.var += self._alpha * ((m - bg.mean) ** 2 - bg.var)
                np.maximum(bg.var, SD_FLOOR**2, out=bg.var)
                if bg.reference is not None and self._aligned is not None:
                    # the empty room's own slow change (temperature, a chair moved) is followed
                    bg.reference += alpha * (self._aligned - bg.reference)
            self._static_s = 0.0
        elif self.present:
            self._static_step(m, dt, lagged)

    def _static_step(self, m: np.ndarray, dt: float, lagged: np.ndarray | None, moving: bool | None = None) -> None:
        """Occupied but static for `rebaseline_after_s` (or not known, and static for
        `learn_after_s`): a changed room, not a person; learn it as the empty room."""
        s = self.settings
        residual = self._aligned is not None and (self.background.reference is not None
                                                  or self._learn_reference is not None)
        if self._moving(m, lagged) if moving is None else moving:
            self._static_s, self._static_sum, self._static_n = 0.0, 0.0, 0
            self._static_aligned = 0.0
            self._spell, self._spell_n = None, 0
            return
        self._static_s += dt
        self._static_sum = self._static_sum + m
        self._static_n += 1
        if residual and self.learning:  # the spell's reports themselves, for `Background.from_aligned`
            self._keep_for_spell(self._aligned)
        elif residual:  # their sum: a rebaseline's new reference
            self._static_aligned = self._static_aligned + self._aligned
        if self._static_s < (s.learn_after_s if self.learning else s.rebaseline_after_s):
            return
        static_mean = self._static_sum / self._static_n
        if not self.learning:  # what changed by itself will change again: leave it out
            self.background.learn_nuisance(static_mean - self.background.mean, s)
        if residual and self.learning:  # learnt: the static run fitted as a capture of it would be
            learnt = Background.from_aligned(self._spell[: self._spell_n], s.window_frames,
                                             self.background.first_path_tap)
            np.maximum(learnt.var, self.background.var, out=learnt.var)  # never below the receiver noise
            self.background = self._with_ignored(learnt, self.background.nuisance)
            self._learn_reference = None
            self._adapt_n = float(self._spell_n)
        elif residual:  # the changed room is the new reference; its residuals are the empty room's again
            self.background.reference[:] = self._static_aligned / self._static_n
        else:
            self.background.mean[:] = static_mean
        self._static_sum, self._static_n, self._static_aligned = 0.0, 0, 0.0
        self._spell, self._spell_n = None, 0
        self.learning = False
        # someone who walked in as the spell ended is not part of it: one clean entry, no OFF first
        self.score = float(self.background.score(m, s.link_quantile))
        self.present = self.score > s.enter_score
        self._static_s = self._above_s = 0.0
        self.rebaselines += 1
        self.background_age_s = 0.0
        self.moving_empty = 0.0

    def _keep_for_spell(self, aligned: np.ndarray) -> None:
        if self._spell is None:
            s = self.settings
            frames = int(np.ceil(s.learn_after_s * self.rate_hz)) + 2
            self._spell = np.empty((frames, *self.shape), np.complex64)
        if self._spell_n < len(self._spell):
            self._spell[self._spell_n] = aligned
            self._spell_n += 1

    @property
    def confident_empty(self) -> bool:
        """Nobody there beyond doubt: an empty room known and fitting, the score below the exit
        threshold, and nothing moving beyond the receiver noise lately. The chart's empty room is
        learnt only from such superframes (one wrong "empty" must not leak a walker into it)."""
        return (self.present is False and not self.learning and self.score < self.settings.exit_score
                and self.moving_empty * self.settings.moving_window_s < 0.5)


class FlipWatch:
    """Presence losing a walker: short absences after which the chart goes on where it was.

    A person who leaves is away for longer than `max_absence_s`, and comes back by the door; a
    detector whose empty room is wrong drops a walker for a second and picks them up again where
    the chart last had them. `flip(...)` is told each change of presence and `chart(...)` each
    chart; `suspect` turns true once `count` such absences fell within `window_s`. The chart's
    units are the model's own, so "where it was" is measured against the chart's own spread over
    the recent presences (within `max_jump` spreads).
    """

    def __init__(self, *, max_absence_s: float = 2.0, window_s: float = 30.0, count: int = 3,
                 max_jump: float = 0.5, spread_n: int = 400) -> None:
        self.max_absence_s, self.window_s, self.count, self.max_jump = max_absence_s, window_s, count, max_jump
        self._charts: list[tuple[float, float]] = []
        self._spread_n = spread_n
        self._last: tuple[float, float] | None = None
        self._gone_t: float | None = None
        self._gone_at: tuple[float, float] | None = None
        self._returned = False
        self.flips: list[float] = []  # times of the short absences the chart went on through

    def flip(self, t: float, present: bool | None) -> None:
        if present is False:
            self._gone_t, self._gone_at, self._returned = t, self._last, False
        elif present is True and self._gone_t is not None:
            self._returned = t - self._gone_t <= self.max_absence_s
            if not self._returned:
                self._gone_t = None
        else:
            self._gone_t = None

    def chart(self, t: float, uv) -> None:
        u, v = float(uv[0]), float(uv[1])
        if self._returned and self._gone_at is not None and len(self._charts) >= 20:
            spread = float(np.hypot(*np.std(np.asarray(self._charts), axis=0)))
            if np.hypot(u - self._gone_at[0], v - self._gone_at[1]) <= self.max_jump * max(spread, 1e-9):
                self.flips.append(t)
        self._returned, self._gone_t = False, None
        self._last = (u, v)
        self._charts.append(self._last)
        if len(self._charts) > self._spread_n:
            del self._charts[: len(self._charts) - self._spread_n]

    @property
    def suspect(self) -> bool:
        if self.flips and self.flips[-1] - self.flips[0] > self.window_s:
            self.flips = [t for t in self.flips if t >= self.flips[-1] - self.window_s]
        return len(self.flips) >= self.count

    def reset(self) -> None:
        self.flips.clear()
        self._gone_t, self._returned = None, False


def detect(cir: np.ndarray, background: Background | None, settings: PresenceSettings | None = None, *,
           rate_hz: float = SUPERFRAME_RATE_HZ, usable_mask: np.ndarray | None = None,
           ignore: np.ndarray | None = None, fp_index: np.ndarray | None = None,
           known_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Offline: run the streaming detector over (N, L, T) CIRs (and their (N, L) FP_INDEX, which a
    residual background needs) -> (present (N,) bool, score (N,)).
    A superframe the detector does not know about counts as present while it learns its empty room
    (the safe answer), as empty before its first window with one. `known_out` (N,) bool, when
    given, is filled with where it knew (what the gateway reports as `present`, not null)."""
    det = PresenceDetector(background, settings, rate_hz=rate_hz, shape=cir.shape[1:], ignore=ignore)
    present = np.zeros(len(cir), bool)
    score = np.zeros(len(cir), np.float32)
    for i in range(len(cir)):
        st = det.update(cir[i], None if usable_mask is None else usable_mask[i],
                        None if fp_index is None else fp_index[i])
        present[i], score[i] = det.learning if st.present is None else st.present, st.score
        if known_out is not None:
            known_out[i] = st.present is not None
    return present, score


def transitions(present: np.ndarray) -> np.ndarray:
    """Indices i where present[i] differs from present[i - 1]."""
    p = np.asarray(present, bool)
    return np.flatnonzero(p[1:] != p[:-1]) + 1


def presence_metrics(truth: np.ndarray, predicted: np.ndarray, rate_hz: float = SUPERFRAME_RATE_HZ,
                     warmup_s: float = 1.0, known: np.ndarray | None = None) -> dict:
    """Seconds right (the majority state of each second, as a person would judge it), and for each
    true entry or exit the delay until the detector said the same (None when it never did before
    the next true change), plus how often the detector changed its mind (flaps). The first
    `warmup_s` are left out: the detector's first window is not full before then. `known` (N,)
    bool: where the detector knew (`present` not None); the seconds it mostly did not are left out
    of the seconds right and counted in `unknown_s`, and its answers carry over them (from the
    last known one, or the first one at the start), so that not knowing is no change of mind."""
    skip = int(round(warmup_s * rate_hz))
    truth = np.asarray(truth, bool)[skip:]
    predicted = np.asarray(predicted, bool)[skip:]
    per_s = int(round(rate_hz))
    n_s = len(truth) // per_s
    known_sec = np.ones(n_s, bool)
    if known is not None:
        known = np.asarray(known, bool)[skip:]
        known_sec = known[: n_s * per_s].reshape(n_s, per_s).mean(axis=1) >= 0.5
        if known.any():  # carry the known answers over the unknown stretches
            idx = np.where(known, np.arange(len(known)), -1)
            idx = np.maximum.accumulate(idx)
            idx[idx < 0] = np.flatnonzero(known)[0]
            predicted = predicted[idx]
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
        "seconds_right": float(np.mean((t_sec == p_sec)[known_sec])) if known_sec.any() else float("nan"),
        "unknown_s": int(n_s - known_sec.sum()),
        "true_changes": int(len(changes)),
        "detected_changes": int(len(transitions(predicted))),
        "delays_s": delays,
        "max_delay_s": max((d for d in delays if d is not None), default=None),
        "missed_changes": int(sum(d is None for d in delays)),
    }
