"""Recordings -> preprocessed arrays for training and evaluation, without holding complex CIR.

A 40-minute recording (96,000 superframes x 14 links x 90 taps) is 970 MB of complex64; its
preprocessed magnitudes in float16 are 240 MB. So the file is streamed in chunks twice: once to
fit the preprocessing (the global maximum and each link's mean profile), once to store the
scaled magnitudes as float16 (their [0, 1] range loses at most 2^-11 relative, far below the
CIR's noise). Peak memory stays near the float16 array plus one chunk.

Missing links: a per-frame dataset `link_mask` (N, L) bool, True for a fresh report, or `link_lost`
(the simulator's) / `lost` (N, L) bool, True for a report that never arrived, is used when the recording has one; NaN rows
count as missing either way (`pcc.runtime.preprocessing`).

The `complex_residual` kind also reads each report's FP_INDEX (`fp_index`, the simulator's, or
`diag_fp_index`, `pcc record`'s) and subtracts an empty-room background: the training day's, from
an empty-room recording (`background_from_recording`), or the model's own when evaluating.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from pcc.dataset import RecordingMeta, read_meta
from pcc.errors import UserError
from pcc.runtime.background import BackgroundError, BackgroundMean, align_reports, check_background
from pcc.runtime.preprocessing import (
    COMPLEX_RESIDUAL,
    PREPROCESSING_KIND,
    CirPreprocessor,
    PreprocessingError,
)

CHUNK_FRAMES = 4000


@dataclass
class Prepared:
    """A recording, preprocessed: what training and evaluation consume."""

    meta: RecordingMeta
    links: list[str]  # the model's links, axis 1 of x
    x: np.ndarray  # (N, L, taps) float16, preprocessed
    t: np.ndarray  # (N,) float64
    position: np.ndarray | None  # (N, 2) float32; None when absent or not asked for (label-free training)
    velocity: np.ndarray | None  # (N, 2) float32
    preprocessor: CirPreprocessor

    def __len__(self) -> int:
        return len(self.t)


def _mask_of(f: h5py.File, sel: slice, n_links: int) -> np.ndarray | None:
    if "link_mask" in f and f["link_mask"].shape[1:] == (n_links,):
        return np.asarray(f["link_mask"][sel], dtype=bool)
    for name in ("link_lost", "lost"):
        if name in f and f[name].shape[1:] == (n_links,):
            return ~np.asarray(f[name][sel], dtype=bool)
    return None


FP_INDEX_DATASETS = ("fp_index", "diag_fp_index")  # the simulator's, `pcc record`'s


def _fp_index_of(f: h5py.File, path: Path) -> h5py.Dataset:
    for name in FP_INDEX_DATASETS:
        if name in f and f[name].shape[1:] == f["cir"].shape[1:2]:
            return f[name]
    raise UserError(f"recording {path} has no per-report FP_INDEX (`fp_index` or `diag_fp_index`), which the "
                    f"complex_residual preprocessing needs; record it with `pcc record` or `pcc simulate`")


def _complex_chunks(path: Path, index: np.ndarray, chunk_frames: int, with_fp_index: bool):
    """(frames slice, complex cir of the model's links, their FP_INDEX or None, their mask) per chunk."""
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        n = min(len(f["cir"]), len(f["t"]))
        n_links = f["cir"].shape[1]
        fp = _fp_index_of(f, path) if with_fp_index else None
        for start in range(0, n, chunk_frames):
            sel = slice(start, min(n, start + chunk_frames))
            mask = _mask_of(f, sel, n_links)
            yield (sel, f["cir"][sel][:, index], None if fp is None else fp[sel][:, index],
                   None if mask is None else mask[:, index])


def _chunks(path: Path, index: np.ndarray, chunk_frames: int,
            preprocessor: CirPreprocessor) -> Iterator[tuple[slice, np.ndarray, np.ndarray | None]]:
    """(frames slice, the kind's unscaled magnitudes of the model's links, mask of those links) per chunk."""
    for sel, cir, fp, mask in _complex_chunks(path, index, chunk_frames, preprocessor.needs_fp_index):
        yield sel, preprocessor.input_magnitude(cir, fp), mask


def background_from_recording(path: str | Path, links: Sequence[str] | None = None, *,
                              chunk_frames: int = CHUNK_FRAMES) -> tuple[np.ndarray, int]:
    """An empty-room recording -> ((L, taps) complex mean aligned report of `links`, first-path tap):
    the background `complex_residual` subtracts (`pcc.runtime.background`)."""
    path = Path(path)
    meta, _ = _check_file(path)
    links, index = _link_index(path, meta, links, "empty-room recording")
    mean = None
    for _, cir, fp, mask in _complex_chunks(path, index, chunk_frames, True):
        with np.errstate(invalid="ignore"):
            aligned = align_reports(cir, fp, meta.first_path_tap)
        mean = mean or BackgroundMean(aligned.shape[1:])
        mean.add(aligned, mask)
    background = mean.mean()
    try:
        check_background(background, background.shape)
    except BackgroundError as exc:
        raise UserError(f"empty-room recording {path}: {exc}") from None
    return background, meta.first_path_tap


def _link_index(path: Path, meta: RecordingMeta, links: Sequence[str] | None, what: str) -> tuple[list[str], np.ndarray]:
    """(the model's links, default all of the recording's; their indices in the recording's link
    axis); UserError naming the links the recording lacks."""
    links = list(meta.links if links is None else links)
    missing = [link for link in links if link not in meta.links]
    if missing:
        raise UserError(f"{what} {path} lacks links {missing} (it has {meta.links})")
    return links, np.array([meta.links.index(link) for link in links], dtype=np.intp)


def _check_file(path: Path) -> tuple[RecordingMeta, int]:
    meta = read_meta(path)  # UserError for missing / unreadable files
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        if "cir" not in f or "t" not in f:
            raise UserError(f"recording {path} lacks the `cir` or `t` dataset")
        n = min(len(f["cir"]), len(f["t"]))
        if f["cir"].ndim != 3 or f["cir"].shape[1] != len(meta.links):
            raise UserError(f"recording {path}: `cir` has shape {f['cir'].shape}, expected (N, {len(meta.links)}, taps)")
    if n < 2:
        raise UserError(f"recording {path} is empty ({n} frames)")
    return meta, n


def _optional(path: Path, name: str) -> np.ndarray | None:
    return read_rows(path, name, slice(None))


def read_rows(path: str | Path, name: str, rows: slice) -> np.ndarray | None:
    """Rows `rows` of an optional (N, ...) dataset as float32 (N: the frames with both `cir` and `t`);
    None when the recording lacks it. Only those rows are read from the file: label-free training
    asks for the reference points' `position` this way and never sees the rest."""
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        if name not in f:
            return None
        n = min(len(f["cir"]), len(f["t"]))
        start, stop, _ = rows.indices(n)
        return np.asarray(f[name][start:stop], dtype=np.float32)


def prepare(
    path: str | Path,
    links: Sequence[str] | None = None,
    *,
    preprocessor: CirPreprocessor | None = None,
    chunk_frames: int = CHUNK_FRAMES,
    kind: str = PREPROCESSING_KIND,
    background: np.ndarray | None = None,
    with_position: bool = True,
) -> Prepared:
    """Read and preprocess a recording.

    links : the model's links (default: all of the recording's); UserError if the file lacks any.
    preprocessor : a fitted one (evaluation: the model's); None fits a new one (training).
    kind : the preprocessing kind a new one is fitted with (`pcc.runtime.preprocessing`).
    background : `complex_residual`: the (L, taps) empty-room background of the recording's room
        (`background_from_recording`) a new one subtracts, or the one that replaces a given
        preprocessor's (the model's training day) when evaluating in another day's room.
    with_position : False leaves `position` unread (None): channel-charting training, which may
        read only its reference points (`read_rows`).
    """
    path = Path(path)
    meta, n = _check_file(path)
    links, index = _link_index(path, meta, links, "recording")
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        n_taps = f["cir"].shape[2]
        t = np.asarray(f["t"][:n], dtype=np.float64)

    if preprocessor is None:
        if kind == COMPLEX_RESIDUAL and background is None:
            raise UserError("the complex_residual preprocessing needs an empty-room recording of the training room "
                            "(pcc train --empty-room FILE.h5)")
        try:
            preprocessor = CirPreprocessor(links=links, window_taps=n_taps, kind=kind,
                                           **({"background": background, "first_path_tap": meta.first_path_tap}
                                              if kind == COMPLEX_RESIDUAL else {}))
        except PreprocessingError as exc:
            raise UserError(f"recording {path}: {exc}") from None
        try:
            preprocessor.fit_chunks((magnitude, mask) for _, magnitude, mask in _chunks(path, index, chunk_frames, preprocessor))
        except PreprocessingError as exc:
            raise UserError(f"recording {path}: every CIR tap is zero or missing, nothing to learn from ({exc})") from exc
    elif background is not None:
        try:
            preprocessor = preprocessor.with_background(background)
        except PreprocessingError as exc:
            raise UserError(f"recording {path}: {exc}") from None

    x = np.empty((n, len(links), n_taps), np.float16)
    for sel, magnitude, mask in _chunks(path, index, chunk_frames, preprocessor):
        x[sel] = preprocessor.transform_magnitudes(magnitude, mask)
    return Prepared(
        meta=meta,
        links=links,
        x=x,
        t=t,
        position=_optional(path, "position") if with_position else None,
        velocity=_optional(path, "velocity"),
        preprocessor=preprocessor,
    )
