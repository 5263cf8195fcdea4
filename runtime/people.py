"""How many people are in the room: 0, 1, or 2 meaning two or more (numpy only; the gateway runs it).

Why a count: the chart maps what one body does to the mesh to one position. With a second person
walking, the residual against the empty room holds both paths and the chart follows neither
(README: 0.63-0.96 m MAE instead of 0.16 m), yet it still looks like a position. The gateway has
to know when that is so, and say "two or more" instead of a confident wrong position
(docs/people.md).

What it reads: the chart's own input, each link's residual against the room's empty room in the
complex domain, `|aligned - background|` (`pcc.runtime.background`), averaged over the last
`window_frames` superframes (the shipped model: 10, 0.25 s). One body changes each link at the delays of its own echoes
and of the paths it shadows; a second body, somewhere else, changes other delays on other links,
so the residual's shape over links and taps is not one body's. A small classifier trained offline
on simulated recordings labelled only by how many people were in the room (`pcc.models.people`;
no positions) turns that shape into the probability that two or more are there:

    f   = log(1 + r / RESIDUAL_FLOOR), minus its mean over links and taps      (the shape)
          and log(mean r + LEVEL_FLOOR)                                         (the level)
    p   = sigmoid(w . (f - mean) / scale + b)

The shape carries most of the decision; the level is one feature among 1261, and the training
draws each recording's gain (and bodies of other sizes), so a big person alone does not read as
two small ones. The probability is debounced as presence is (`PeopleSettings`): two or more once
it stays above `enter_probability` for `enter_hold_s`, one again once it stays below
`exit_probability` for `exit_hold_s`. Presence says whether anyone is there at all: nobody, and
the count is 0 without a look at the residual.

The count needs this room's empty room, since the residual means nothing against another day's:
without one (`residual` None) it is None, unknown, and the caller publishes as before.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcc.constants import SUPERFRAME_RATE_HZ

#: residual (unit-energy units) where the log of the shape features bends: below it, receiver noise
RESIDUAL_FLOOR = 0.01
#: keeps the level feature finite in an empty window
LEVEL_FLOOR = 1e-4
FORMAT_VERSION = 1
TWO_OR_MORE = 2


class CountModelError(ValueError):
    """A count model file that cannot be used: missing, unreadable, or of another shape."""


def window_features(window_mean: np.ndarray, ignored: np.ndarray | None = None) -> np.ndarray:
    """(..., L, T) mean residual magnitudes over a window -> (..., L * T + 1) float64 features:
    the log shape with its mean over links and taps taken out, then the log level. `ignored`
    (L, T) bool: taps left out of both means (their own features are then left out by the model)."""
    r = np.maximum(np.asarray(window_mean, np.float64), 0.0)
    shape = np.log1p(r / RESIDUAL_FLOOR)
    if ignored is None or not np.any(ignored):
        # the means over links and taps as `ndarray.mean` takes them (the same sum over the same
        # count), without its Python layer: the gateway computes this every superframe
        n = r.shape[-2] * r.shape[-1]
        shape -= np.add.reduce(shape, axis=(-2, -1), keepdims=True) / n
        level = np.log(np.add.reduce(r, axis=(-2, -1)) / n + LEVEL_FLOOR)
    else:
        kept = ~np.asarray(ignored, bool)
        n = max(int(kept.sum()), 1)
        shape -= ((shape * kept).sum(axis=(-2, -1)) / n)[..., None, None]
        level = np.log((r * kept).sum(axis=(-2, -1)) / n + LEVEL_FLOOR)
    return np.concatenate([shape.reshape(*shape.shape[:-2], -1), level[..., None]], axis=-1)


def window_means(residual: np.ndarray, window_frames: int) -> np.ndarray:
    """(N, L, T) per-frame residuals -> (N - w + 1, L, T): the mean of every run of `window_frames`."""
    cs = np.concatenate([np.zeros((1,) + residual.shape[1:]), np.cumsum(residual, axis=0, dtype=np.float64)])
    return (cs[window_frames:] - cs[:-window_frames]) / window_frames


@dataclass(frozen=True)
class CountModel:
    """The classifier: a logistic regression on `window_features`, for the mesh's `links` in order.

    Trained by `pcc.models.people`; `save`/`load` keep it in one `.npz` (arrays and a JSON summary
    of how it was trained). `probability` is P(two or more people | someone is there)."""

    links: tuple[str, ...]
    n_taps: int
    window_frames: int
    mean: np.ndarray  # (F,) feature standardisation
    scale: np.ndarray  # (F,)
    weights: np.ndarray  # (F,)
    bias: float
    training: dict
    ignored: np.ndarray | None = None  # (L, T) bool: taps left out (`ignoring`)

    def __post_init__(self) -> None:
        n = len(self.links) * self.n_taps + 1
        for name in ("mean", "scale", "weights"):
            value = getattr(self, name)
            if np.shape(value) != (n,) or not np.isfinite(value).all():
                raise CountModelError(f"count model {name} must be {n} finite numbers ({len(self.links)} links x "
                                      f"{self.n_taps} taps + 1), got shape {np.shape(value)}")
        if not (np.all(np.asarray(self.scale) > 0) and math.isfinite(self.bias)):
            raise CountModelError("count model scale must be positive and its bias finite")
        # folded once: p = sigmoid(f . w' + b'), one dot product per evaluation
        object.__setattr__(self, "_w", np.asarray(self.weights, np.float64) / np.asarray(self.scale, np.float64))
        object.__setattr__(self, "_b", float(self.bias - np.dot(self._w, self.mean)))

    def logit(self, window_mean: np.ndarray) -> np.ndarray | float:
        """(..., L, T) window means -> the classifier's log-odds of two or more."""
        z = window_features(window_mean, self.ignored) @ self._w + self._b
        return float(z) if np.ndim(z) == 0 else z

    def ignoring(self, ignored: np.ndarray | None) -> CountModel:
        """The model with the taps `ignored` (L, T) bool left out: their features count as the
        training mean (what moves by itself there, a door, is not a second person; the presence
        detector's declared and learnt taps, docs/presence.md)."""
        if ignored is None or not np.any(ignored):
            return self
        ignored = np.asarray(ignored, bool)
        if ignored.shape != (len(self.links), self.n_taps):
            raise CountModelError(f"ignored taps must be ({len(self.links)}, {self.n_taps}), got {ignored.shape}")
        keep = np.concatenate([~ignored.reshape(-1), [True]])
        return dataclasses.replace(self, weights=np.where(keep, self.weights, 0.0), ignored=ignored)

    def probability(self, window_mean: np.ndarray) -> np.ndarray | float:
        z = self.logit(window_mean)
        # one window (the gateway's case): clipped as np.clip would, without wrapping a float in an array
        z = min(max(z, -50.0), 50.0) if isinstance(z, float) else np.clip(z, -50.0, 50.0)
        return 1.0 / (1.0 + np.exp(-z))

    def save(self, path: str | Path) -> None:
        np.savez(path, format_version=FORMAT_VERSION, links=np.array(self.links), n_taps=self.n_taps,
                 window_frames=self.window_frames, mean=self.mean, scale=self.scale, weights=self.weights,
                 bias=self.bias, training=json.dumps(self.training))

    @classmethod
    def load(cls, path: str | Path) -> CountModel:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as d:
                version = int(d["format_version"])
                if version != FORMAT_VERSION:
                    raise CountModelError(f"count model {path} has format {version}; this gateway reads {FORMAT_VERSION}")
                return cls(links=tuple(str(s) for s in d["links"]), n_taps=int(d["n_taps"]),
                           window_frames=int(d["window_frames"]), mean=np.asarray(d["mean"], np.float64),
                           scale=np.asarray(d["scale"], np.float64), weights=np.asarray(d["weights"], np.float64),
                           bias=float(d["bias"]), training=json.loads(str(d["training"])))
        except CountModelError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise CountModelError(f"count model {path} is unreadable: {exc}") from None


@dataclass(frozen=True)
class PeopleSettings:
    """The count's debouncing (docs/people.md): like presence's, two thresholds and two holds."""

    enter_probability: float = 0.7  # two or more once P(two or more) stays above this ...
    enter_hold_s: float = 0.1  # ... this long
    exit_probability: float = 0.3  # one again once it stays below this ...
    exit_hold_s: float = 0.2  # ... this long
    min_window_frames: int = 10  # after an entry, the count speaks once this many superframes are in its window
    #: back to one from two or more, one person's positions regain their quality over this long:
    #: while two are in, the count dips to one now and then for a moment (one body hidden behind
    #: the other, or far from every link), and a position published then would be a confident
    #: wrong one (docs/people.md); one who is really alone again is tracked meanwhile, less trusted
    regain_s: float = 2.0


@dataclass(frozen=True)
class PeopleState:
    people: int | None  # 0, 1, 2 (two or more); None: unknown (no empty room of this room)
    score: float | None  # P(two or more) over `enter_probability`: above 1 is above it; None when not computed
    changed: bool  # this superframe changed `people`
    probability: float | None = None  # P(two or more) itself (None when not computed)
    regained: float = 1.0  # 0 .. 1: how far one person's quality has come back since the count left two (`regain_s`)

    @property
    def one_person_confidence(self) -> float:
        """How far a position of one person can be trusted as one person's: 1 - P(two or more)
        while the count says one (1 when it was not computed), times `regained`. Multiplies the
        position's quality, so a second body coming in lowers it before the count turns, and a
        moment's dip to one while two are in does not read as a confident position (docs/people.md)."""
        if self.people != 1:
            return 1.0
        return (1.0 if self.probability is None else 1.0 - self.probability) * self.regained


class PeopleCounter:
    """Streaming: `update(residual, present, usable)` once per superframe, in order.

    `residual` (L, T): this superframe's `|aligned - background|` against this room's empty room
    (None: none is known, the count is unknown); `present`: the presence detector's word."""

    def __init__(self, model: CountModel, settings: PeopleSettings | None = None, *,
                 rate_hz: float = SUPERFRAME_RATE_HZ, ignored: np.ndarray | None = None) -> None:
        self.base_model = model
        self.model = model.ignoring(ignored)
        self.settings = settings or PeopleSettings()
        self.rate_hz = float(rate_hz)
        shape = (len(model.links), model.n_taps)
        self._frames = np.zeros((model.window_frames,) + shape, np.float32)
        self._sum = np.zeros(shape, np.float64)
        self._n = 0  # frames in the window (at most window_frames)
        self._slot = 0
        self._last: np.ndarray | None = None  # each link's last usable row, for a lost report
        self.people: int | None = None
        self.probability: float | None = None
        self._above_s = 0.0
        self._below_s = 0.0
        self._one_again_frames: int | None = None  # superframes since the count fell from two to one (None: not since)

    def set_ignored(self, ignored: np.ndarray | None) -> None:
        """Leave out these (L, T) taps from now on (`CountModel.ignoring`)."""
        self.model = self.base_model.ignoring(ignored)

    def reset(self) -> None:
        """Forget the window (nobody there, or the residual changed meaning: a new empty room)."""
        self._frames[:] = 0.0
        self._sum[:] = 0.0
        self._n = self._slot = 0
        self._last = None
        self.probability = None
        self._above_s = self._below_s = 0.0

    def update(self, residual: np.ndarray | None, present: bool | None, usable: np.ndarray | None = None) -> PeopleState:
        """`present` None (presence does not know yet): the count does not know either."""
        was = self.people
        if present is False:
            if self._n:
                self.reset()
            self.people = 0
        elif residual is None:
            if self._n:
                self.reset()
            self.people = None
        else:
            if self.people in (None, 0):
                self.people = 1  # someone came in: one, until the residual says otherwise
            self._add(residual, usable)
            if self._n >= self.settings.min_window_frames:
                self.probability = float(self.model.probability(self._sum / self._n))
                self._step(self.probability)
        p = self.probability if self.people else None
        return PeopleState(self.people, self.score, self.people != was, p, self._regained(was))

    def _regained(self, was: int | None) -> float:
        """`PeopleState.regained` of this superframe (the count is `self.people`, was `was`)."""
        if self.people != 1:
            self._one_again_frames = None
        elif was == TWO_OR_MORE:
            self._one_again_frames = 0
        elif self._one_again_frames is not None:
            self._one_again_frames += 1
        regain_frames = self.settings.regain_s * self.rate_hz
        if self._one_again_frames is None or self._one_again_frames >= regain_frames:
            self._one_again_frames = None
            return 1.0
        return self._one_again_frames / regain_frames

    @property
    def score(self) -> float | None:
        """P(two or more) over the entry threshold (None until computed)."""
        p = self.probability
        return None if p is None or self.people in (None, 0) else p / self.settings.enter_probability

    def _add(self, residual: np.ndarray, usable: np.ndarray | None) -> None:
        row = np.asarray(residual, np.float32)
        if usable is not None and not np.all(usable):
            # a lost report is no evidence: the link keeps its last usable row
            held = self._last if self._last is not None else np.zeros_like(row)
            row = np.where(np.asarray(usable, bool)[:, None], row, held)
        if not np.isfinite(row).all():
            row = np.nan_to_num(row, nan=0.0, posinf=0.0, neginf=0.0)
        self._last = row
        w = self.model.window_frames
        self._sum += row - self._frames[self._slot]
        self._frames[self._slot] = row
        self._slot = (self._slot + 1) % w
        self._n = min(self._n + 1, w)

    def _step(self, p: float) -> None:
        s, dt = self.settings, 1.0 / self.rate_hz
        self._above_s = self._above_s + dt if p > s.enter_probability else 0.0
        self._below_s = self._below_s + dt if p < s.exit_probability else 0.0
        if self.people == 1 and self._above_s >= s.enter_hold_s:
            self.people = TWO_OR_MORE
        elif self.people == TWO_OR_MORE and self._below_s >= s.exit_hold_s:
            self.people = 1


def count_people(residual: np.ndarray, present: np.ndarray, model: CountModel, settings: PeopleSettings | None = None,
                 *, rate_hz: float = SUPERFRAME_RATE_HZ, usable: np.ndarray | None = None,
                 ignored: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Offline: the streaming counter over (N, L, T) residuals and (N,) presence -> (people (N,)
    int8, -1 for unknown; P(two or more) (N,), NaN where not computed)."""
    counter = PeopleCounter(model, settings, rate_hz=rate_hz, ignored=ignored)
    people = np.zeros(len(residual), np.int8)
    prob = np.full(len(residual), np.nan, np.float32)
    for i in range(len(residual)):
        st = counter.update(residual[i], bool(present[i]), None if usable is None else usable[i])
        people[i] = -1 if st.people is None else st.people
        if counter.probability is not None and st.people:
            prob[i] = counter.probability
    return people, prob


def count_metrics(truth: np.ndarray, predicted: np.ndarray, rate_hz: float = SUPERFRAME_RATE_HZ,
                  warmup_s: float = 1.0) -> dict:
    """Seconds with the right count per true count (the majority of each second, 2 meaning two or
    more, as a person would judge it), and for each true change of the count the delay until the
    count said the same (None when it did not before the next change). Seconds the count mostly
    did not know (-1: no empty room known yet, or presence not known) are left out of the seconds
    right and counted in each count's `unknown_s`, as `presence_metrics` does."""
    skip = int(round(warmup_s * rate_hz))
    truth = np.minimum(np.asarray(truth, np.int64)[skip:], TWO_OR_MORE)
    predicted = np.asarray(predicted, np.int64)[skip:]
    per_s = int(round(rate_hz))
    n_s = len(truth) // per_s

    def majority(x: np.ndarray) -> np.ndarray:
        blocks = x[: n_s * per_s].reshape(n_s, per_s) + 1  # -1 (unknown) -> 0
        return np.array([np.bincount(b, minlength=4).argmax() for b in blocks], np.int64) - 1

    t_sec, p_sec = majority(truth), majority(predicted)
    changes = np.flatnonzero(truth[1:] != truth[:-1]) + 1
    bounds = list(changes) + [len(truth)]
    delays: list[float | None] = []
    for i, start in enumerate(changes):
        hit = np.flatnonzero(predicted[start: bounds[i + 1]] == truth[start])
        delays.append(None if len(hit) == 0 else float(hit[0] / rate_hz))
    # "count": between one and two or more (the count's own decision); "presence": to or from nobody
    kinds = ["presence" if truth[c] == 0 or truth[c - 1] == 0 else "count" for c in changes]
    per_count = {}
    for k in range(TWO_OR_MORE + 1):
        sel = t_sec == k
        known = sel & (p_sec >= 0)
        per_count[k] = {"seconds": int(sel.sum()), "unknown_s": int(sel.sum() - known.sum()),
                        "right": float(np.mean(p_sec[known] == k)) if known.any() else None}
    return {"seconds": int(n_s), "per_count": per_count, "changes": int(len(changes)), "delays_s": delays,
            "change_kinds": kinds, "missed_changes": int(sum(d is None for d in delays))}


def pooled_seconds_right(metrics: Iterable[dict], counts: Sequence[int] = (1, 2)) -> dict[int, float | None]:
    """The seconds right per true count over several recordings' `count_metrics`, each weighted by
    the seconds the count knew (None for a count no recording knew)."""
    right = {k: 0.0 for k in counts}
    known = {k: 0 for k in counts}
    for m in metrics:
        for k in counts:
            pc = m["per_count"][k]
            n = pc["seconds"] - pc["unknown_s"]
            if n:
                right[k] += pc["right"] * n
                known[k] += n
    return {k: right[k] / known[k] if known[k] else None for k in counts}


#: a position "published as confident": coordinates, and at least this quality (most links fresh)
CONFIDENT_QUALITY = 0.5


def crowd_metrics(truth_people: np.ndarray, has_xy: np.ndarray, quality: np.ndarray,
                  rate_hz: float = SUPERFRAME_RATE_HZ, warmup_s: float = 1.0) -> dict:
    """Of the seconds with two or more people in (by majority), the share in which some position
    was published as confident (coordinates and quality >= CONFIDENT_QUALITY), and the share in
    which most were: the "no confident wrong position" figure (issue 30: at most 5 %)."""
    skip = int(round(warmup_s * rate_hz))
    per_s = int(round(rate_hz))
    truth = np.minimum(np.asarray(truth_people, np.int64)[skip:], TWO_OR_MORE)
    confident = (np.asarray(has_xy, bool) & (np.asarray(quality, float) >= CONFIDENT_QUALITY))[skip:]
    n_s = len(truth) // per_s
    t_sec = np.array([np.bincount(b, minlength=3).argmax() for b in truth[: n_s * per_s].reshape(n_s, per_s)])
    c_sec = confident[: n_s * per_s].reshape(n_s, per_s)
    two = t_sec == TWO_OR_MORE
    return {"seconds_two": int(two.sum()),
            "confident_any": float(c_sec[two].any(axis=1).mean()) if two.any() else None,
            "confident_most": float((c_sec[two].mean(axis=1) > 0.5).mean()) if two.any() else None}


def links_match(model: CountModel, links: Sequence[str]) -> bool:
    """The count model reads exactly these links in this order (the chart's input)."""
    return tuple(links) == model.links
