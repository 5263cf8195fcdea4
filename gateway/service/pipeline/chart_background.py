"""The room's own empty-room background for `complex_residual` charts, kept up to date while it is empty.

A `complex_residual` model subtracts the mean aligned report of the empty room (`pcc.runtime.background`).
The one in `model.json` is the training day's; a later day's room differs (furniture, doors, the
clutter's centimetre jitter redraws the static carrier phases), and the chart holds only with that
day's background subtracted (issue 12: 0.16-0.19 m on unseen days against 1.15-1.77 m for a chart
without it). So the gateway measures its own, in two ways:

* **captured**: `POST /occupancy/background` (the operator keeps the room empty): the mean of the
  captured superframes replaces the background at once.
* **learnt**: while the presence detector says the room is empty, superframes are summed in
  blocks of `BLOCK_S`. A block joins the background only once the *next* block was empty too, and
  the first block after someone leaves is dropped, because presence is decided up to a second
  late: the frames just before an entry and just after an exit may hold the person. Joined blocks
  form a running mean with time constant `TAU_S`, so the background follows a slow drift
  (temperature, a moved chair) without forgetting the room in one quiet minute. Only every
  `LEARN_EVERY_FRAMES`th empty superframe is aligned and summed: aligning a frame costs as much
  as its chart, an empty room is most of a home's day, and 25 ms apart two empty frames differ
  only by receiver noise, so the learnt mean is as good from a quarter of them (issue 17).

Until one of them is known the model's training-day background is used (`/health` says which).
The background is kept in the data directory (`empty_room_complex.npz`), so a restart keeps it.
All links of the mesh, in the mesh's order: each model picks out its own.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from pcc.runtime.background import AlignedReports, BackgroundMean, align_reports, check_background

log = logging.getLogger(__name__)

BLOCK_S = 2.0  # empty superframes summed before a block may join (longer than presence's decision delay)
TAU_S = 120.0  # running mean of the joined blocks
MIN_LEARNT_S = 4.0  # empty seconds learnt before the room's background replaces the model's (5 s captured: 0.20 m)
SAVE_EVERY_S = 60.0  # a learnt background is written at most this often
FULL_WEIGHT = round(TAU_S / BLOCK_S)
#: learning takes one empty superframe in this many (10 a second at 40 Hz: 20 a block); a
#: capture takes every one, since the operator keeps the room empty only for a few seconds
LEARN_EVERY_FRAMES = 4


def set_aside(path: Path | None) -> Path | None:
    """Move a kept background that turned out wrong to `<name>.rejected.npz` (kept for a look,
    never loaded); None when there was none."""
    if path is None or not path.is_file():
        return None
    aside = path.with_name(path.name.removesuffix(".npz") + ".rejected.npz")
    try:
        path.replace(aside)
    except OSError as exc:
        log.warning("could not move %s aside: %s", path, exc)
        return None
    return aside


class ChartBackground:
    def __init__(self, *, n_links: int, n_taps: int, first_path_tap: int, rate_hz: float, path: Path | None) -> None:
        self.shape = (n_links, n_taps)
        self.first_path_tap = first_path_tap
        self.block_frames = max(1, round(BLOCK_S * rate_hz))
        self.path = path
        self.background: np.ndarray | None = None
        self.source: str | None = None  # "captured" or "learnt"; None: not known yet
        self.version = 0  # bumped at every change, so a model sees when to take it
        self.t_updated: float | None = None
        self.learnt_blocks = 0
        self._weight = 0  # blocks' worth in the running mean, at most FULL_WEIGHT
        self._candidate: np.ndarray | None = None  # the mean learnt from scratch, before MIN_LEARNT_S
        self._block = BackgroundMean(self.shape)
        self._block_n = 0
        self._pending: np.ndarray | None = None  # the last full block, waiting for the next one
        self._drop_next = False
        self._capture: BackgroundMean | None = None
        self._saved_monotonic = 0.0
        if path is not None and path.is_file():
            self._load(path)

    # ----- per epoch (inference thread) -------------------------------------------------------
    def aligned(self, epoch, shared: AlignedReports | None = None) -> np.ndarray:
        """The epoch's reports aligned: `shared`'s (the presence detector's), if on this tap."""
        reports = None if shared is None else shared.for_tap(self.first_path_tap)
        return align_reports(epoch.cir, epoch.diag["fp_index"], self.first_path_tap) if reports is None else reports

    def update(self, epoch, *, empty: bool | None, aligned: AlignedReports | None = None) -> None:
        """One superframe; `empty`: the presence detector's word that nobody is there now (None: it
        does not know yet, it is still learning its own empty room); `aligned`: the epoch's reports
        aligned already (the presence detector's)."""
        if self._capture is not None:
            self._capture.add(self.aligned(epoch, aligned), epoch.link_mask)
            return
        if not empty:
            if self._block_n or self._pending is not None:  # (a block with no frame in it is fresh already)
                self._block, self._block_n, self._pending = BackgroundMean(self.shape), 0, None
            # after someone left; not after presence learnt a static spell as the empty room
            self._drop_next = self._drop_next or empty is False
            return
        if self._block_n % LEARN_EVERY_FRAMES == 0:
            self._block.add(self.aligned(epoch, aligned), epoch.link_mask)
        self._block_n += 1
        if self._block_n < self.block_frames:
            return
        block, self._block, self._block_n = self._block.mean(), BackgroundMean(self.shape), 0
        if self._drop_next:  # the first block after someone left
            self._drop_next = False
            return
        if self._pending is not None and np.isfinite(self._pending).all():
            self._join(self._pending)
        self._pending = block

    def _join(self, block: np.ndarray) -> None:
        """A running mean over the joined blocks: their plain mean while there are fewer than a time
        constant's worth, then exponential. A capture or a kept background counts as a full one."""
        self.learnt_blocks += 1
        self._weight = min(self._weight + 1, FULL_WEIGHT)
        base = self._candidate if self.source is None else self.background
        mean = block if base is None else base + (block - base) / self._weight
        if self.source is None and self._weight * BLOCK_S < MIN_LEARNT_S:
            self._candidate = mean
            return
        self._candidate = None
        self._set(mean, "learnt")
        if time.monotonic() - self._saved_monotonic >= SAVE_EVERY_S:
            self._save()

    # ----- the operator's capture -------------------------------------------------------------
    def start_capture(self) -> None:
        self._capture = BackgroundMean(self.shape)

    def finish_capture(self) -> None:
        capture, self._capture = self._capture, None
        if capture is None:
            return
        mean = capture.mean()
        try:
            check_background(mean, self.shape)
        except ValueError as exc:
            log.warning("empty-room capture not used for the chart: %s", exc)
            return
        self._weight = FULL_WEIGHT
        self._pending, self._drop_next = None, False
        self._set(mean, "captured")
        self._save()

    def abort_capture(self) -> None:
        """The capture was refused (the room was not empty): the background stays as it was."""
        self._capture = None

    def forget(self) -> None:
        """The presence detector gave its empty room up (it did not fit the room): what was captured
        with it, or learnt while it said "empty", may hold the person it missed. Back to the
        model's own until this room's is learnt again; the kept file is moved aside
        (`<name>.rejected.npz`), so a restart does not bring it back."""
        self._capture = None
        self._block, self._block_n, self._pending, self._drop_next = BackgroundMean(self.shape), 0, None, False
        self._candidate, self._weight = None, 0
        if self.source is None:
            return
        self.background, self.source = None, None
        self.version += 1
        self.t_updated = time.time()
        set_aside(self.path)

    def _set(self, background: np.ndarray, source: str) -> None:
        self.background = background
        self.source = source
        self.version += 1
        self.t_updated = time.time()

    # ----- persistence --------------------------------------------------------------------------
    def _save(self) -> None:
        self._saved_monotonic = time.monotonic()
        if self.path is None or self.background is None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            part = self.path.with_suffix(".part.npz")
            np.savez(part, background=self.background, source=self.source, t=self.t_updated,
                     first_path_tap=self.first_path_tap)
            part.replace(self.path)
        except OSError as exc:
            log.warning("could not keep the chart's empty-room background in %s: %s", self.path, exc)

    def _load(self, path: Path) -> None:
        try:
            with np.load(path) as f:
                background = check_background(f["background"], self.shape)
                if int(f["first_path_tap"]) != self.first_path_tap:
                    raise ValueError("aligned on another first-path tap")
                source, t = str(f["source"]), float(f["t"])
        except (OSError, ValueError, KeyError) as exc:
            log.warning("chart empty-room background %s not used (%s); learning a new one", path, exc)
            return
        self._set(background, source)
        self.t_updated = t
        self._weight = FULL_WEIGHT

    def describe(self) -> dict:
        """`/health` occupancy `chart_background`."""
        return {"source": self.source, "t": self.t_updated, "learnt_blocks": self.learnt_blocks,
                "capturing": self._capture is not None}
