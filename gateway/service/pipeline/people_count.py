"""The people count in the superframe path: the chart's own input in, 0, 1 or two or more out.

    presence --present--> PeopleStage.update(model, tensor) --PeopleState--> the position's rule:
        two or more: no coordinates, quality 0, zones held (docs/people.md)

The count reads the residual the chart reads (`pcc.runtime.people`): a `complex_residual`
model's network input is each link's `|aligned - background|` over the model's scale, so the
residual costs nothing more than one multiplication. It means something only against this room's
empty room: while the model still subtracts its training day's (`background_source` "model"), or
for a model that reads plain magnitudes or other links than the count model's, the count is
unknown (None) and positions are published as before.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pcc.gateway.service.pipeline.inference import LoadedModel
from pcc.runtime.people import (
    CountModel,
    CountModelError,
    PeopleCounter,
    PeopleSettings,
    PeopleState,
    links_match,
)

log = logging.getLogger(__name__)

UNKNOWN = PeopleState(people=None, score=None, changed=False)
ROOM_BACKGROUNDS = ("captured", "learnt")  # a model's background_source that is this room's


def load_count_model(path: Path | None) -> CountModel | None:
    """The count model at `path`, or None (with a warning) when there is none to read."""
    if path is None or not path.is_file():
        log.warning("no people count model at %s: people are not counted", path)
        return None
    try:
        return CountModel.load(path)
    except CountModelError as exc:
        log.warning("%s: people are not counted", exc)
        return None


class PeopleStage:
    """One counter per gateway, fed every superframe in the inference thread."""

    def __init__(self, model: CountModel | None, *, rate_hz: float, settings: PeopleSettings | None = None) -> None:
        self.counter = PeopleCounter(model, settings, rate_hz=rate_hz) if model is not None else None
        self._background_version: int | None = None
        self._ignored: np.ndarray | None = None  # the presence detector's mask in use

    def residual(self, chart_model: LoadedModel, tensor: np.ndarray | None) -> np.ndarray | None:
        """(L, T) `|aligned - background|` from the chart's input, or None where it means nothing here."""
        if tensor is None or self.counter is None or chart_model.background_source not in ROOM_BACKGROUNDS:
            return None
        if not links_match(self.counter.model, chart_model.info.links):
            return None
        if chart_model.background_version != self._background_version:  # a new empty room: a new residual
            self._background_version = chart_model.background_version
            self.counter.reset()
        return tensor[0] * np.float32(chart_model.preprocessor.scale)

    def update(self, chart_model: LoadedModel, tensor: np.ndarray | None, present: bool | None,
               usable: np.ndarray | None, ignored: np.ndarray | None = None) -> PeopleState:
        """`ignored` (L_mesh, T): the taps presence leaves out (a door that swings by itself: docs/presence.md)."""
        if self.counter is None:
            return UNKNOWN
        if ignored is not self._ignored:  # a new mask (declared at start, or learnt at a re-learning)
            self._ignored = ignored
            self.counter.set_ignored(None if ignored is None else np.asarray(ignored)[chart_model.mesh_index])
        residual = self.residual(chart_model, tensor) if present is True else None
        if usable is not None:
            usable = usable[chart_model.mesh_index]  # the model's links, in its order
        return self.counter.update(residual, present, usable)

    def describe(self) -> dict:
        """`GET /health` `occupancy.people`: what the count is and what it rests on."""
        c = self.counter
        if c is None:
            return {"people": None, "probability": None, "counting": False}
        return {"people": c.people, "probability": None if c.probability is None else round(c.probability, 4),
                "counting": True}
