"""The model that draws the chart: load a model directory, check it against the mesh, warm it up.

* **A model is refused before it serves, never after.** `load_model` validates `model.json`
  (`pcc.runtime.model_dir`), checks it against the mesh the gateway runs (the model's links must all
  exist, the CIR window and the first-path tap must be the same as the mesh delivers, the
  normalisation constants must be finite), builds the onnxruntime session, checks the graph's
  input and output against `model.json`, and warms it up: a model that fails any step raises a
  `ModelError` naming the step, and whatever was serving keeps serving.
* **Timed at load.** The median single-frame run after the warm-up (`run_ms`) decides whether the
  model runs inline where epochs arrive or on the superframe worker's thread (`pipeline.worker`).
* `LoadedModel.epoch_chart` is the one per-superframe call: the trainer's preprocessing
  (`pcc.runtime.preprocessing`) and the onnxruntime session.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnxruntime as ort

from pcc.errors import UserError
from pcc.gateway.contract import Epoch, MeshSpec
from pcc.runtime.background import AlignedReports
from pcc.runtime.model_dir import ModelDirError, ModelInfo, load_model_dir
from pcc.runtime.onnx_session import SessionConfig, make_session
from pcc.runtime.preprocessing import CirPreprocessor, PreprocessingError

WARMUP_RUNS = 3
TIMED_RUNS = 10  # after the warm-up: the median is `run_ms`, which decides inline or threaded


class ModelError(UserError):
    """A model directory the gateway refuses: unreadable, corrupt, or not made for this mesh."""


def model_sha256(model_dir: Path, onnx_path: Path) -> str:
    """Identity of a model: its graph and its `model.json` together (the calibration depends on both)."""
    h = hashlib.sha256()
    for path in (onnx_path, model_dir / "model.json"):
        h.update(path.read_bytes())
    return h.hexdigest()


def check_against_mesh(info: ModelInfo, mesh: MeshSpec, where: str) -> None:
    """Refuse a model whose inputs the mesh cannot supply (raises ModelError)."""
    missing = [link for link in info.links if link not in mesh.links]
    if missing:
        raise ModelError(
            f"model {where} needs links {missing} that this mesh does not have (mesh links: {', '.join(mesh.links)})"
        )
    if info.window_taps != mesh.window_taps:
        raise ModelError(f"model {where} expects {info.window_taps}-tap CIR windows, the mesh delivers {mesh.window_taps}")
    if mesh.first_path_tap is not None and info.first_path_tap != mesh.first_path_tap:
        raise ModelError(
            f"model {where} was trained with the first path at window tap {info.first_path_tap}, "
            f"the mesh aligns it at tap {mesh.first_path_tap}"
        )
    if mesh.rate_hz is not None and info.rate_hz is not None and abs(info.rate_hz - mesh.rate_hz) > 0.01 * mesh.rate_hz:
        raise ModelError(f"model {where} was trained at {info.rate_hz} Hz superframes, the mesh runs at {mesh.rate_hz} Hz")
    profile = np.asarray(info.preprocessing.fill_profile, dtype=np.float64)
    if not (np.isfinite(info.preprocessing.scale) and np.isfinite(profile).all()):
        raise ModelError(f"model {where} has non-finite normalisation constants in model.json")


@dataclass
class LoadedModel:
    """A checked, warmed-up model, ready for one epoch at a time."""

    path: Path
    info: ModelInfo
    sha256: str
    session: ort.InferenceSession
    preprocessor: CirPreprocessor
    mesh_links: tuple[str, ...]
    input_name: str
    output_name: str
    warmup_ms: float = 0.0
    run_ms: float = 0.0  # median single-frame run after the warm-up
    loaded_t: float = field(default_factory=time.time)

    def __post_init__(self) -> None:
        # looked up once per model, not per frame (the per-frame cost of a small network is mostly Python)
        self.frame_preprocessor = self.preprocessor.for_frames(self.mesh_links)
        self.mesh_index = self.preprocessor.link_indices(self.mesh_links)  # the model's links in the mesh's order
        self._all_mesh_links = bool(np.array_equal(self.mesh_index, np.arange(len(self.mesh_links))))
        self.needs_fp_index = self.preprocessor.needs_fp_index
        # complex_residual: whose empty room is subtracted, "model" (the training day) until the room's is known
        self.background_source: str | None = "model" if self.needs_fp_index else None
        self.background_version = 0

    def use_room_background(self, background: np.ndarray, source: str, version: int) -> None:
        """Subtract this room's (L_mesh, taps) empty-room background from now on (complex_residual
        models; others ignore it). One attribute is replaced, so the worker sees the old or the new."""
        if not self.needs_fp_index:
            return
        pre = self.preprocessor.with_background(np.asarray(background)[self.mesh_index])
        self.frame_preprocessor = pre.for_frames(self.mesh_links)
        self.background_source, self.background_version = source, version

    def use_model_background(self, version: int) -> None:
        """Back to the training day's empty room (the room's was given up as wrong)."""
        if not self.needs_fp_index:
            return
        self.frame_preprocessor = self.preprocessor.for_frames(self.mesh_links)
        self.background_source, self.background_version = "model", version

    def n_fresh(self, link_mask: np.ndarray) -> int:
        """How many of the model's links are fresh in this epoch."""
        return int(np.count_nonzero(link_mask if self._all_mesh_links else link_mask[self.mesh_index]))

    def tensor(self, cir: np.ndarray, link_mask: np.ndarray | None, fp_index: np.ndarray | None = None,
               aligned: AlignedReports | None = None) -> np.ndarray:
        """The network input for one epoch: (1, L_model, taps) float32 (the trainer's preprocessing);
        `fp_index` (L_mesh,): each report's FP_INDEX, which complex_residual models need;
        `aligned`: the epoch's reports aligned already (`RoomMonitor.aligned_reports`)."""
        return self.frame_preprocessor(cir, link_mask, fp_index, aligned)

    def run_tensor(self, x: np.ndarray) -> np.ndarray:
        return self.session.run([self.output_name], {self.input_name: x})[0]

    def chart(self, cir: np.ndarray, link_mask: np.ndarray | None, fp_index: np.ndarray | None = None) -> np.ndarray:
        """Chart coordinates (2,) float64 of one epoch."""
        return np.asarray(self.run_tensor(self.tensor(cir, link_mask, fp_index))[0], dtype=np.float64)

    def epoch_tensor(self, epoch: Epoch, aligned: AlignedReports | None = None) -> np.ndarray:
        """`tensor` of an epoch: its usable links (fresh, or held by the missing-link policy; the
        preprocessing fills the rest) and, where the model needs it, each report's FP_INDEX;
        `aligned`: this epoch's reports aligned by the presence detector (the same numbers as
        aligning them here: tests/gateway/service/test_preprocessing_parity.py)."""
        return self.tensor(epoch.cir, epoch.usable_mask, epoch.diag["fp_index"] if self.needs_fp_index else None,
                           aligned if self.needs_fp_index else None)

    def epoch_chart(self, epoch: Epoch) -> np.ndarray:
        """Chart coordinates (2,) float64 of an epoch (`epoch_tensor`)."""
        return np.asarray(self.run_tensor(self.epoch_tensor(epoch))[0], dtype=np.float64)

    def describe(self) -> dict:
        training = self.info.training
        return {
            "path": str(self.path),
            "sha256": self.sha256,
            "links": list(self.info.links),
            "window_taps": self.info.window_taps,
            "arch": training.arch if training else None,
            "method": training.method if training else None,
            "n_parameters": training.n_parameters if training else None,
            "precision": self.info.precision,
            "quantized_from": self.info.quantization.source_model if self.info.quantization else None,
            "has_transform": self.info.transform is not None,
            "preprocessing": self.info.preprocessing.kind,
            "background": self.background_source,
            "warmup_ms": round(self.warmup_ms, 3),
            "run_ms": round(self.run_ms, 4),
            "loaded_t": self.loaded_t,
        }


def load_model(path: str | Path, mesh: MeshSpec, *, threads: int = 1) -> LoadedModel:
    """Read, check, build and warm up a model directory; ModelError says what is wrong."""
    path = Path(path)
    try:
        model_dir = load_model_dir(path)
    except ModelDirError as exc:
        raise ModelError(str(exc)) from exc
    except (OSError, ValueError) as exc:  # a name too long, a NUL byte, no permission
        raise ModelError(f"cannot read model directory {str(path)[:200]!r}: {exc}") from exc
    info = model_dir.info
    check_against_mesh(info, mesh, str(path))
    try:
        preprocessor = CirPreprocessor.from_model_info(info)
    except PreprocessingError as exc:
        raise ModelError(f"model {path}: bad preprocessing constants in model.json: {exc}") from exc

    try:
        session = make_session(model_dir.onnx_path, SessionConfig(threads=threads))
    except Exception as exc:  # onnxruntime raises its own classes (InvalidProtobuf, Fail, ...) for corrupt files
        raise ModelError(f"{model_dir.onnx_path} is not a usable ONNX model: {str(exc).strip().splitlines()[0][:300]}") from exc

    inputs = {i.name: i for i in session.get_inputs()}
    outputs = {o.name: o for o in session.get_outputs()}
    if info.io.input_name not in inputs:
        raise ModelError(f"{model_dir.onnx_path} has no input {info.io.input_name!r} (model.json io.input_name); it has {sorted(inputs)}")
    if info.io.output_name not in outputs:
        raise ModelError(f"{model_dir.onnx_path} has no output {info.io.output_name!r}; it has {sorted(outputs)}")
    graph_shape = list(inputs[info.io.input_name].shape)
    want = [len(info.links), info.window_taps]
    if len(graph_shape) != 3 or [d if isinstance(d, int) else None for d in graph_shape[1:]] not in (want, [None, None]):
        raise ModelError(f"{model_dir.onnx_path} input shape {graph_shape} does not match model.json's [N, {want[0]}, {want[1]}]")

    model = LoadedModel(
        path=path,
        info=info,
        sha256=model_sha256(path, model_dir.onnx_path),
        session=session,
        preprocessor=preprocessor,
        mesh_links=tuple(mesh.links),
        input_name=info.io.input_name,
        output_name=info.io.output_name,
    )
    # Warm-up: the first run allocates and plans; do it now so the first real frame is not slow,
    # and so a graph that only fails at run time is refused here rather than on the live stream.
    x = np.asarray(info.preprocessing.fill_profile, dtype=np.float32)[None]
    t0 = time.perf_counter()
    try:
        for _ in range(WARMUP_RUNS):
            out = model.run_tensor(x)
    except Exception as exc:
        raise ModelError(f"{model_dir.onnx_path} fails to run: {str(exc).strip().splitlines()[0][:300]}") from exc
    model.warmup_ms = (time.perf_counter() - t0) * 1e3 / WARMUP_RUNS
    runs_ms = []
    for _ in range(TIMED_RUNS):
        t0 = time.perf_counter()
        model.run_tensor(x)
        runs_ms.append((time.perf_counter() - t0) * 1e3)
    model.run_ms = float(np.median(runs_ms))
    out = np.asarray(out)
    if out.shape != (1, 2):
        raise ModelError(f"{model_dir.onnx_path} returns shape {list(out.shape)} for one frame, expected [1, 2] (chart u, v)")
    if not np.isfinite(out).all():
        raise ModelError(f"{model_dir.onnx_path} returns non-finite chart coordinates on the mean training input")
    return model
