"""The model directory: `model.onnx` plus `model.json`, which says how to feed and read it.

Torch-free (pydantic and numpy only): the gateway reads it to build its preprocessing
(`pcc.runtime.preprocessing.CirPreprocessor.from_model_info`), to know the ONNX input and output names
and shapes, and to take the chart -> metres transform that training fitted.

`model.json` is versioned (`format_version`); a reader refuses a version it does not know rather
than guessing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pcc.constants import WINDOW_TAPS
from pcc.errors import UserError

MODEL_FORMAT_VERSION = 1
MODEL_JSON = "model.json"
MODEL_ONNX = "model.onnx"
# a model.json holds the preprocessing constants and the training record: ~100 KB for 14 links
# (a complex_residual background and input statistics included); far more is not one, and is
# refused before it is read into memory
MAX_MODEL_JSON_BYTES = 16 * 1024 * 1024


class ModelDirError(UserError):
    """A model directory that is missing, unreadable or inconsistent."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=False)


class PreprocessingInfo(_Strict):
    """Constants of `pcc.runtime.preprocessing.CirPreprocessor`."""

    kind: Literal["magnitude_global_max", "link_energy", "complex_residual"] = "magnitude_global_max"
    scale: float = Field(gt=0, description="largest levelled tap value of the training set (magnitude_global_max: "
                         "DW1000 accumulator units; link_energy: magnitude over the window's RMS)")
    clip_max: float = Field(1.0, gt=0, description="ceiling of the scaled magnitudes")
    fill_profile: list[list[float]] = Field(description="(L, window_taps) scaled mean magnitude per link, for missing links")
    background: list[list[list[float]]] | None = Field(
        None, description="complex_residual: (L, window_taps, 2) real and imaginary parts of the training day's "
        "empty-room background (mean aligned report); the gateway subtracts its own room's instead once it has one")
    first_path_tap: int | None = Field(None, ge=0, description="complex_residual: the tap the first path is aligned onto")


class TransformInfo(_Strict):
    """Chart -> metres: [x, y] = matrix @ [u, v, 1]."""

    kind: Literal["affine", "similarity"]
    matrix: list[list[float]]
    rmse_m: float = Field(ge=0, description="fit residual on its own reference points, metres")
    n_points: int = Field(ge=2)
    source: str = Field("training", description="where the reference points came from")

    @field_validator("matrix")
    @classmethod
    def _two_by_three(cls, value: list[list[float]]) -> list[list[float]]:
        if len(value) != 2 or any(len(row) != 3 for row in value):
            raise ValueError("matrix must be 2 x 3: [[a, b, c], [d, e, f]]")
        return value


class InputStatsInfo(_Strict):
    """Mean and variance of each tap's level-normalised magnitude over the training recording
    (`pcc.runtime.environment`): what the gateway compares the live room with."""

    mean: list[list[float]] = Field(description="(L, window_taps)")
    var: list[list[float]] = Field(description="(L, window_taps)")


class IoInfo(_Strict):
    """Names and shapes of the ONNX graph's tensors; None marks the dynamic batch axis."""

    input_name: str = "cir"
    output_name: str = "chart"
    input_shape: list[int | None]
    output_shape: list[int | None] = [None, 2]
    input_dtype: Literal["float32"] = "float32"


class TrainingInfo(_Strict):
    """How the model was trained: enough to reproduce it."""

    method: Literal["pcc", "fp"]
    arch: Literal["paper", "lite"]
    width: int
    epochs: int
    epochs_done: int
    window_s: float
    links_subset: str
    seed: int
    lr: float
    batch_size: int
    device: str
    data: str
    n_samples: int
    n_parameters: int
    reference_points: int
    augment: list[str] = Field(default_factory=list, description="pcc.models.augment kinds applied to training batches")
    beta_tau_s: float | None = None
    max_minutes: float | None = None
    duration_s: float = 0.0
    pairs_per_s: float | None = None
    peak_rss_mb: float | None = None
    final_loss: float | None = None
    best_epoch: int | None = Field(None, description="epoch whose weights were exported: lowest validation loss")
    torch_version: str = ""


class QuantizationInfo(_Strict):
    """How an int8 model was made from its fp32 source (`pcc quantize`, `pcc.models.quantize`).

    Absent from an fp32 model's `model.json`; a reader that predates it refuses int8 directories
    (extra keys are forbidden), which is the safe failure: it would not know to look for the QDQ
    nodes in the graph.
    """

    dtype: Literal["int8"] = "int8"
    scheme: Literal["static_qdq"] = "static_qdq"
    activation_type: Literal["int8", "uint8"]
    weight_type: Literal["int8", "uint8"]
    per_channel: bool
    reduce_range: bool = Field(False, description="weights in 7 bits (no saturation on x86 without VNNI); "
                               "False in models quantised before it was recorded")
    calibrate_method: str
    calibration_data: str = Field(description="recording whose CIRs calibrated the activation ranges")
    calibration_frames: int = Field(ge=1)
    source_model: str = Field(description="the fp32 model directory it was quantised from")
    source_sha256: str = Field(description="sha256 of the fp32 model.onnx")
    chart_diff_mean: float | None = Field(None, description="mean |int8 - fp32| chart distance on held-out frames of the "
                                          "calibration recording, in metres when the model has a transform, else chart units")
    chart_diff_p99: float | None = None
    onnxruntime_version: str = ""


class ModelInfo(_Strict):
    """The whole of `model.json`."""

    format_version: int = MODEL_FORMAT_VERSION
    created_utc: str = ""
    onnx_file: str = MODEL_ONNX
    links: list[str] = Field(min_length=1)
    window_taps: int = WINDOW_TAPS
    first_path_tap: int = Field(ge=0)
    rate_hz: float | None = None
    preprocessing: PreprocessingInfo
    io: IoInfo
    transform: TransformInfo | None = None
    training: TrainingInfo | None = None
    metrics: dict[str, float] = Field(default_factory=dict, description="on the validation data")
    input_stats: InputStatsInfo | None = Field(None, description="the training room, for the environment-change score")
    quantization: QuantizationInfo | None = Field(None, description="set for an int8 model: how and from what")

    @property
    def precision(self) -> str:
        """"int8" for a quantised model, else "fp32"."""
        return self.quantization.dtype if self.quantization is not None else "fp32"

    @field_validator("format_version")
    @classmethod
    def _known_version(cls, value: int) -> int:
        if value != MODEL_FORMAT_VERSION:
            raise ValueError(f"format_version {value} is not supported (this code reads version {MODEL_FORMAT_VERSION})")
        return value

    @model_validator(mode="after")
    def _shapes_agree(self) -> ModelInfo:
        n_links = len(self.links)
        if len(self.preprocessing.fill_profile) != n_links or any(len(r) != self.window_taps for r in self.preprocessing.fill_profile):
            raise ValueError(f"preprocessing.fill_profile must be {n_links} x {self.window_taps}")
        expected = [None, n_links, self.window_taps]
        if list(self.io.input_shape) != expected:
            raise ValueError(f"io.input_shape must be {expected} for {n_links} links, got {self.io.input_shape}")
        if self.first_path_tap >= self.window_taps:
            raise ValueError(f"first_path_tap {self.first_path_tap} is outside the {self.window_taps}-tap window")
        return self


@dataclass(frozen=True)
class ModelDir:
    """A loaded model directory: its folder, its parsed `model.json`, the ONNX file path."""

    path: Path
    info: ModelInfo

    @property
    def onnx_path(self) -> Path:
        return self.path / self.info.onnx_file


def load_model_dir(path: str | Path) -> ModelDir:
    """Read and validate a model directory; a `ModelDirError` names what is wrong."""
    path = Path(path)
    if not path.is_dir():
        raise ModelDirError(f"model directory {path} does not exist")
    json_path = path / MODEL_JSON
    if not json_path.is_file():
        raise ModelDirError(f"model directory {path} has no {MODEL_JSON}")
    size = json_path.stat().st_size
    if size > MAX_MODEL_JSON_BYTES:
        raise ModelDirError(f"{json_path} is {size} bytes, more than a model.json holds ({MAX_MODEL_JSON_BYTES}): refused unread")
    try:
        raw = json.loads(json_path.read_text())
    except RecursionError:
        raise ModelDirError(f"{json_path} is nested too deeply to be a model.json") from None
    except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError, an int of 5000 digits
        raise ModelDirError(f"cannot read {json_path}: {str(exc)[:300]}") from exc
    if not isinstance(raw, dict):
        raise ModelDirError(f"{json_path} is invalid at (top level): a JSON object is expected, not {type(raw).__name__}")
    try:
        info = ModelInfo.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])[:200] or "(top level)"
        raise ModelDirError(f"{json_path} is invalid at {where}: {first['msg'][:300]} ({exc.error_count()} error(s))") from exc
    model_dir = ModelDir(path=path, info=info)
    if not model_dir.onnx_path.is_file():
        raise ModelDirError(f"model directory {path} has no {info.onnx_file}")
    return model_dir


def save_model_info(path: str | Path, info: ModelInfo) -> Path:
    """Write `model.json` into the directory (created if needed), atomically via a temporary file."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    target = path / MODEL_JSON
    tmp = target.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(info.model_dump(mode="json"), indent=1) + "\n")
    tmp.replace(target)
    return target
