"""The one CIR preprocessing, shared by training and the gateway (numpy only, no torch).

From the aligned complex CIR window of each link to the network's input, as the paper does it:
the magnitude of each tap, divided by one scale, the largest magnitude in the training set, so the
training inputs lie in [0, 1]. Magnitude, because each report carries a random common phase (the
DW1000 receivers are not phase-locked), so the phase of a single tap says nothing about the
person. One global scale rather than one per link, because the relative strength of the links is
part of the fingerprint.

Rules for data the training set never showed:

* Values above the training maximum are clipped to ``clip_max`` (1.0): a saturated tap is as
  bright as anything the network knows, and an unbounded input would push it off its manifold.
* A missing link (``mask`` False: the report never arrived, or it holds NaN/inf) is replaced by
  that link's mean magnitude profile over the training set (``fill_profile``). A row of zeros
  would look like a link blocked by a wall, which the network would read as a confident but
  wrong position; the mean profile is the least informative input that is still in-distribution.

Two kinds (``model.json`` ``preprocessing.kind``):

* ``magnitude_global_max`` (the paper's, and every model before it): magnitudes over one global
  scale. The absolute level of each link is part of the input, so whatever shifts it (a node's
  gain drifting with temperature, the receiver's per-packet level control reacting to a changed
  first path) moves the input.
* ``link_energy``: each link's window first divided by its own RMS over the taps (the same
  unit-energy normalisation the presence detector and the environment score use), then by the
  training set's largest value. What is left is the *shape* of each link's impulse response (how
  the person's echo and shadow redistribute the energy between taps), which a per-link gain
  cannot change. It gives up the links' absolute strengths, which is the part a changed room and
  the level control alter.
* ``complex_residual``: each report aligned (its FP_INDEX's sub-tap phase and its first path's
  carrier phase taken out, unit energy per link, `pcc.runtime.background`), the room's empty-room
  background subtracted *in the complex domain*, and the magnitude of what is left: the
  person's own echoes and shadow. A changed day redraws the carrier phases of the static
  multipath, which a magnitude input learns as part of every position; the residual does not
  carry them (issue 12, bench/compare_background_subtraction.py). It needs each report's
  FP_INDEX and a background: the training day's is in ``model.json``, the gateway swaps in the
  one it measures in its own room (`with_background`).

Every constant lives in ``model.json`` (``PreprocessingInfo``), so the gateway rebuilds the exact
transform with ``CirPreprocessor.from_model_info(info)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from pcc.runtime.background import AlignedReports, align_reports, check_background, residual_magnitude

if TYPE_CHECKING:  # model_dir imports nothing from here; the import is only for type checkers
    from pcc.runtime.model_dir import ModelInfo, PreprocessingInfo

WINDOW_TAPS = 90
PREPROCESSING_KIND = "magnitude_global_max"  # the default, and the kind of every older model
COMPLEX_RESIDUAL = "complex_residual"
PREPROCESSING_KINDS = ("magnitude_global_max", "link_energy", COMPLEX_RESIDUAL)
BACKGROUND_DECIMALS = 7  # a background is kept to what model.json stores, so training and serving subtract the same


def link_unit_energy(magnitude: np.ndarray) -> np.ndarray:
    """(..., L, T) magnitudes -> float32, each link's window scaled to unit energy (sum of squares 1).

    A row of zeros stays zero. Shared by the `link_energy` kind, the presence detector and the
    environment score, so all three see the same level-free input.
    """
    mag = np.asarray(magnitude, dtype=np.float32)
    norm = np.sqrt(np.einsum("...t,...t->...", mag, mag))[..., None]
    return mag / np.maximum(norm, np.float32(1e-12))


class PreprocessingError(ValueError):
    """Input the preprocessing cannot interpret: wrong shape, unknown links, unfitted scale."""


class CirPreprocessor:
    """Complex CIR windows (N, L, 90) or (L, 90) -> float32 magnitudes scaled by the training max.

    Parameters
    ----------
    links : the model's links ("tx-rx"), in the order of the network's input axis 1.
    window_taps : taps per window (90).
    kind : one of PREPROCESSING_KINDS (module docstring).
    scale : the training set's largest levelled tap value (`magnitude_global_max`: magnitude in
        DW1000 accumulator units; `link_energy`: magnitude over the window's RMS); set by `fit`.
    clip_max : ceiling of the scaled magnitudes.
    fill_profile : (L, window_taps) scaled mean magnitude of each link, used for missing links.
    background : `complex_residual` only: (L, window_taps) complex, the mean aligned report of the
        empty room (`pcc.runtime.background.empty_room_background`), in the model's link order.
    first_path_tap : `complex_residual` only: the window tap the first path is aligned onto.
    """

    def __init__(
        self,
        *,
        links: Sequence[str],
        window_taps: int = WINDOW_TAPS,
        kind: str = PREPROCESSING_KIND,
        scale: float | None = None,
        clip_max: float = 1.0,
        fill_profile: np.ndarray | None = None,
        background: np.ndarray | None = None,
        first_path_tap: int | None = None,
    ) -> None:
        self.links = [str(link) for link in links]
        if not self.links:
            raise PreprocessingError("a preprocessor needs at least one link")
        if len(set(self.links)) != len(self.links):
            raise PreprocessingError(f"duplicate links in {self.links}")
        self.window_taps = int(window_taps)
        if kind not in PREPROCESSING_KINDS:
            raise PreprocessingError(f"unknown preprocessing kind {kind!r}: expected one of {', '.join(PREPROCESSING_KINDS)}")
        self.kind = kind
        self.scale = None if scale is None else float(scale)
        if self.scale is not None and not (np.isfinite(self.scale) and self.scale > 0):
            raise PreprocessingError(f"scale must be a positive finite number, got {scale}")
        self.clip_max = float(clip_max)
        if fill_profile is None:
            self.fill_profile = np.zeros((len(self.links), self.window_taps), np.float32)
        else:
            self.fill_profile = np.asarray(fill_profile, dtype=np.float32)
            expected = (len(self.links), self.window_taps)
            if self.fill_profile.shape != expected:
                raise PreprocessingError(f"fill_profile must have shape {expected}, got {self.fill_profile.shape}")
        self.background: np.ndarray | None = None
        self.first_path_tap: int | None = None
        if kind == COMPLEX_RESIDUAL:
            if background is None or first_path_tap is None:
                raise PreprocessingError("the complex_residual preprocessing needs an empty-room background and the "
                                         "first-path tap (pcc train --empty-room)")
            if not 0 <= int(first_path_tap) < self.window_taps:
                raise PreprocessingError(f"first_path_tap {first_path_tap} is outside the {self.window_taps}-tap window")
            try:
                bg = check_background(background, (len(self.links), self.window_taps))
            except ValueError as exc:
                raise PreprocessingError(str(exc)) from None
            self.background = np.round(bg, BACKGROUND_DECIMALS)
            self.first_path_tap = int(first_path_tap)

    @property
    def needs_fp_index(self) -> bool:
        """True when `transform` needs each report's FP_INDEX (`fp_index`, same shape as the mask)."""
        return self.kind == COMPLEX_RESIDUAL

    def with_background(self, background: np.ndarray) -> CirPreprocessor:
        """The same preprocessing with another room's empty-room background (model's link order):
        the gateway's own room, or `pcc evaluate --empty-room`. PreprocessingError if unusable."""
        if self.kind != COMPLEX_RESIDUAL:
            raise PreprocessingError(f"the {self.kind} preprocessing subtracts no background")
        return CirPreprocessor(links=self.links, window_taps=self.window_taps, kind=self.kind, scale=self.scale,
                               clip_max=self.clip_max, fill_profile=self.fill_profile, background=background,
                               first_path_tap=self.first_path_tap)

    # ----- construction from / to model.json -------------------------------------------------
    @classmethod
    def from_model_info(cls, info: ModelInfo) -> CirPreprocessor:
        """Rebuild the training-time preprocessing from a loaded `model.json`."""
        p = info.preprocessing
        background = None
        if p.background is not None:
            parts = np.asarray(p.background, dtype=np.float64)  # (L, taps, 2): real and imaginary parts
            if parts.ndim != 3 or parts.shape[-1] != 2:
                raise PreprocessingError(f"preprocessing.background must be (links, taps, 2) [re, im], got {parts.shape}")
            background = parts[..., 0] + 1j * parts[..., 1]
        return cls(
            links=info.links,
            window_taps=info.window_taps,
            kind=p.kind,
            scale=p.scale,
            clip_max=p.clip_max,
            fill_profile=np.asarray(p.fill_profile, dtype=np.float32),
            background=background,
            first_path_tap=p.first_path_tap,
        )

    def to_info(self) -> PreprocessingInfo:
        from pcc.runtime.model_dir import PreprocessingInfo

        if self.scale is None:
            raise PreprocessingError("the preprocessor has not been fitted: call fit() on the training CIR first")
        bg = self.background
        return PreprocessingInfo(
            kind=self.kind,
            scale=self.scale,
            clip_max=self.clip_max,
            fill_profile=np.round(self.fill_profile.astype(np.float64), 6).tolist(),
            background=None if bg is None else np.stack([bg.real, bg.imag], axis=-1).tolist(),
            first_path_tap=self.first_path_tap,
        )

    # ----- fitting ---------------------------------------------------------------------------
    def fit(self, cir: np.ndarray, mask: np.ndarray | None = None, *, input_links: Sequence[str] | None = None,
            fp_index: np.ndarray | None = None) -> CirPreprocessor:
        """Take the scale (and the missing-link fill) from training CIR; returns self."""
        return self.fit_magnitudes(self._raw_magnitude(cir, input_links, fp_index),
                                   mask=self._select_mask(mask, cir, input_links))

    def fit_magnitudes(self, magnitude: np.ndarray, mask: np.ndarray | None = None) -> CirPreprocessor:
        """`fit` from unscaled magnitudes (N, L, taps) already in the model's link order
        (`input_magnitude`'s)."""
        return self.fit_chunks([(magnitude, mask)])

    def fit_chunks(self, chunks: Iterable[tuple[np.ndarray, np.ndarray | None]]) -> CirPreprocessor:
        """`fit` from (magnitude, mask) chunks of one recording, in the model's link order.

        Training streams long recordings chunk by chunk and keeps only magnitudes, so it needs
        this entry point; the result is identical to `fit` on the whole complex data.
        """
        peak = 0.0
        sums = np.zeros((len(self.links), self.window_taps), np.float64)
        counts = np.zeros(len(self.links), np.int64)
        for magnitude, mask in chunks:
            magnitude = np.asarray(magnitude, dtype=np.float32)
            valid = self._valid_rows(magnitude, mask)
            levelled = np.where(valid[..., None], self._levelled(np.nan_to_num(magnitude, nan=0.0, posinf=0.0)), 0.0)
            peak = max(peak, float(levelled.max(initial=0.0)))
            sums += levelled.sum(axis=0)
            counts += valid.sum(axis=0)
        if not counts.any():
            raise PreprocessingError("no valid CIR rows to fit the preprocessing on")
        if not peak > 0:
            raise PreprocessingError("every CIR tap of the training data is zero: cannot scale")
        self.scale = peak
        # the mean of the scaled (and clipped: nothing is above the training peak) rows
        self.fill_profile = np.clip(sums / np.maximum(counts, 1)[:, None] / peak, 0.0, self.clip_max).astype(np.float32)
        return self

    # ----- transform -------------------------------------------------------------------------
    def transform(
        self,
        cir: np.ndarray,
        mask: np.ndarray | None = None,
        *,
        input_links: Sequence[str] | None = None,
        fp_index: np.ndarray | None = None,
    ) -> np.ndarray:
        """Complex CIR -> network input, float32 of shape (N, L, taps) (or (L, taps) for one frame).

        `input_links` names the links of `cir`'s axis 1 when they differ from the model's (a
        model trained on a subset, served by a full mesh): the model's links are picked out of it
        in the model's order. `mask` (N, L) or (L,), True for a fresh report, and `fp_index` (the
        same shape: each report's FP_INDEX, needed by `complex_residual`) are in `cir`'s link order.
        """
        single = np.ndim(cir) == 2
        magnitude = self._raw_magnitude(cir, input_links, fp_index)
        sel_mask = self._select_mask(mask, cir, input_links)
        out = self.transform_magnitudes(magnitude, sel_mask)
        return out[0] if single else out

    def transform_magnitudes(self, magnitude: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Unscaled magnitudes (N, L, taps) in the model's link order (`input_magnitude`'s) ->
        network input."""
        if self.scale is None:
            raise PreprocessingError("the preprocessor has not been fitted: call fit() on the training CIR first")
        magnitude = np.asarray(magnitude, dtype=np.float32)
        valid = self._valid_rows(magnitude, mask)
        levelled = self._levelled(np.nan_to_num(magnitude, nan=0.0, posinf=0.0, neginf=0.0))
        scaled = np.clip(levelled / np.float32(self.scale), 0.0, self.clip_max)
        if not valid.all():
            scaled = np.where(valid[..., None], scaled, self.fill_profile[None])
        return scaled.astype(np.float32, copy=False)

    __call__ = transform

    def for_frames(self, input_links: Sequence[str]) -> FramePreprocessor:
        """`transform` of one frame at a time in a fixed input link order (the gateway's hot path)."""
        return FramePreprocessor(self, input_links)

    # ----- helpers ---------------------------------------------------------------------------
    def input_magnitude(self, cir: np.ndarray, fp_index: np.ndarray | None = None,
                        aligned: np.ndarray | None = None) -> np.ndarray:
        """(N, L, taps) complex CIR of the model's links -> the unscaled magnitudes the kind scales:
        |cir|, or for `complex_residual` |aligned - background| (which needs `fp_index` (N, L)).
        `aligned`: `align_reports(cir, fp_index, first_path_tap)` when the caller has it already
        (the gateway's presence detector aligned the same reports on the same tap); the residual
        is then taken from it, by the same function."""
        if self.kind != COMPLEX_RESIDUAL:
            return np.abs(cir).astype(np.float32, copy=False)
        if aligned is not None:
            if np.shape(aligned) != np.shape(cir):
                raise PreprocessingError(f"aligned reports have shape {np.shape(aligned)}, the CIR {np.shape(cir)}")
            with np.errstate(invalid="ignore"):
                return residual_magnitude(aligned, self.background)
        if fp_index is None:
            raise PreprocessingError("the complex_residual preprocessing needs each report's FP_INDEX (the recording's "
                                     "`fp_index` or `diag_fp_index`)")
        fp_index = np.asarray(fp_index)
        if fp_index.shape != np.shape(cir)[:-1]:
            raise PreprocessingError(f"fp_index has shape {fp_index.shape}, the CIR {np.shape(cir)}: one per report")
        with np.errstate(invalid="ignore"):  # a NaN report stays NaN: a missing link, filled later
            return residual_magnitude(align_reports(cir, fp_index, self.first_path_tap), self.background)

    def _levelled(self, magnitude: np.ndarray) -> np.ndarray:
        """The kind's level handling, before the global scale: none, or each link's RMS divided out
        (`complex_residual`'s aligned reports are at unit energy already)."""
        if self.kind == "link_energy":
            return link_unit_energy(magnitude) * np.float32(np.sqrt(self.window_taps))
        return magnitude

    def link_indices(self, input_links: Sequence[str]) -> np.ndarray:
        """Indices into `input_links` of the model's links, in the model's order."""
        position = {str(link): i for i, link in enumerate(input_links)}
        missing = [link for link in self.links if link not in position]
        if missing:
            raise PreprocessingError(f"the input lacks the model's links {missing}; it has {list(input_links)}")
        return np.array([position[link] for link in self.links], dtype=np.intp)

    def _raw_magnitude(self, cir: np.ndarray, input_links: Sequence[str] | None,
                       fp_index: np.ndarray | None = None) -> np.ndarray:
        cir = np.asarray(cir)
        if cir.ndim == 2:
            cir = cir[None]
            fp_index = None if fp_index is None else np.asarray(fp_index)[None]
        if cir.ndim != 3:
            raise PreprocessingError(f"CIR must have shape (N, L, {self.window_taps}) or (L, {self.window_taps}), got {np.shape(cir)}")
        if cir.shape[2] != self.window_taps:
            raise PreprocessingError(f"CIR windows must have {self.window_taps} taps, got {cir.shape[2]}")
        if input_links is not None:
            if len(input_links) != cir.shape[1]:
                raise PreprocessingError(f"input_links names {len(input_links)} links but the CIR has {cir.shape[1]}")
            index = self.link_indices(input_links)
            cir = cir[:, index]
            fp_index = None if fp_index is None else np.asarray(fp_index)[:, index]
        elif cir.shape[1] != len(self.links):
            raise PreprocessingError(f"CIR has {cir.shape[1]} links but the model expects {len(self.links)} ({self.links})")
        return self.input_magnitude(cir, fp_index)

    def _select_mask(self, mask: np.ndarray | None, cir: np.ndarray, input_links: Sequence[str] | None) -> np.ndarray | None:
        if mask is None:
            return None
        mask = np.asarray(mask, dtype=bool)
        if mask.ndim == 1:
            mask = mask[None]
        n_in = np.shape(cir)[-2]
        if mask.shape[-1] != n_in:
            raise PreprocessingError(f"mask has {mask.shape[-1]} links but the CIR has {n_in}")
        if input_links is not None:
            mask = mask[:, self.link_indices(input_links)]
        return mask

    @staticmethod
    def _valid_rows(magnitude: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        """(N, L) True where a link's row is usable: masked fresh and entirely finite."""
        valid = np.isfinite(magnitude).all(axis=-1)
        if mask is not None:
            if mask.shape != valid.shape:
                try:
                    mask = np.broadcast_to(mask, valid.shape)
                except ValueError as exc:
                    raise PreprocessingError(f"mask shape {mask.shape} does not match the CIR's {valid.shape}") from exc
            valid = valid & mask
        return valid


class FramePreprocessor:
    """`CirPreprocessor.transform` for one (L_in, taps) frame whose links are always `input_links`.

    The same numbers as `transform` (tests/models/test_preprocessing_modeldir.py compares them),
    in a fraction of its time, which is most of the gateway's cost per frame with a small network:
    the model's link indices are looked up once, not per frame, and a frame whose links are all
    usable and finite (nearly every frame) skips the masking and NaN handling; any other frame
    takes `transform_magnitudes`, the general path.
    """

    def __init__(self, preprocessor: CirPreprocessor, input_links: Sequence[str]) -> None:
        if preprocessor.scale is None:
            raise PreprocessingError("the preprocessor has not been fitted: call fit() on the training CIR first")
        self.preprocessor = preprocessor
        self.input_links = tuple(str(link) for link in input_links)
        index = preprocessor.link_indices(self.input_links)
        identity = len(index) == len(self.input_links) and bool((index == np.arange(len(index))).all())
        self.index: np.ndarray | None = None if identity else index
        self._scale = np.float32(preprocessor.scale)
        self._clip_max = np.float32(preprocessor.clip_max)

    def __call__(self, cir: np.ndarray, mask: np.ndarray | None = None, fp_index: np.ndarray | None = None,
                 aligned: AlignedReports | None = None) -> np.ndarray:
        """(L_in, taps) complex CIR, (L_in,) mask and FP_INDEX -> (1, L_model, taps) float32 network
        input. `aligned`: the frame's reports aligned already (all L_in links; used when aligned on
        this model's first-path tap), so `complex_residual` does not align them a second time."""
        pre = self.preprocessor
        if cir.shape != (len(self.input_links), pre.window_taps):
            raise PreprocessingError(f"a frame must have shape ({len(self.input_links)}, {pre.window_taps}) "
                                     f"({len(self.input_links)} links x {pre.window_taps} taps), got {cir.shape}")
        reports = None if aligned is None or pre.kind != COMPLEX_RESIDUAL else aligned.for_tap(pre.first_path_tap)
        if self.index is not None:
            cir = cir[self.index]
            mask = None if mask is None else mask[self.index]
            fp_index = None if fp_index is None else fp_index[self.index]
            reports = None if reports is None else reports[self.index]
        if pre.kind == COMPLEX_RESIDUAL:
            magnitude = pre.input_magnitude(cir[None], None if fp_index is None else np.asarray(fp_index)[None],
                                            None if reports is None else reports[None])
        else:
            magnitude = np.abs(cir[None])
        if magnitude.dtype != np.float32:
            magnitude = magnitude.astype(np.float32)
        # magnitudes are >= 0, so their sum is finite exactly when every tap is (or the sum overflows,
        # which the general path handles too)
        if math.isfinite(float(magnitude.sum())) and (mask is None or np.count_nonzero(mask) == mask.size):
            if pre.kind == "link_energy":
                magnitude = pre._levelled(magnitude)
            np.divide(magnitude, self._scale, out=magnitude)
            return np.minimum(magnitude, self._clip_max, out=magnitude)
        return pre.transform_magnitudes(magnitude, None if mask is None else np.asarray(mask, dtype=bool)[None])
