"""`pcc quantize`: an fp32 model directory -> its int8 twin, served by the gateway like any other.

Static QDQ quantisation with onnxruntime's own tools (`onnxruntime.quantization`): weights are
quantised per output channel ahead of time, activations with ranges measured on real inputs.
Those inputs are CIRs of a recording (the training recording, as `pcc train --int8-out` passes
it), preprocessed by the one preprocessing the gateway applies (`pcc.runtime.preprocessing`, rebuilt
from the fp32 model's `model.json`), so the ranges are those the network sees when it serves.

Torch-free: onnxruntime and onnx only (onnx is what `onnxruntime.quantization` edits graphs
with). The gateway never imports this module; it loads the result with plain onnxruntime, which
fuses the QDQ pairs into integer kernels when it builds the session.

The new directory's `model.json` is the fp32 one with `quantization` filled in (from which model,
on which data, how) and the fp32 validation metrics removed, since they describe another graph:
instead it records how far the int8 charts lie from the fp32 ones on frames of the recording that
calibration did not use.
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import onnxruntime as ort
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

from pcc.errors import UserError
from pcc.models.data import _check_file, _fp_index_of, _mask_of
from pcc.runtime.model_dir import (
    MODEL_ONNX,
    ModelDir,
    ModelInfo,
    QuantizationInfo,
    load_model_dir,
    save_model_info,
)
from pcc.runtime.onnx_session import make_session
from pcc.runtime.preprocessing import CirPreprocessor

CALIBRATION_FRAMES = 1000
CHECK_FRAMES = 500
BATCH_FRAMES = 50
# U8 activations, S8 weights: the combination onnxruntime's x86 and ARM integer kernels serve fastest.
ACTIVATION_TYPE, WEIGHT_TYPE = QuantType.QUInt8, QuantType.QInt8
# Weights in 7 bits: on x86 CPUs without VNNI (AVX2, AVX-512 before Cascade Lake) onnxruntime's U8S8
# kernels sum u8 x s8 products pairwise into int16 (VPMADDUBSW), which saturates with full-range
# weights. A model quantised on one gateway may be served on another, so every model avoids it.
# Measured on a Xeon without VNNI: a small fp network's int8 chart moved 0.36 from fp32 with 8-bit
# weights and under 0.1 with 7 (tests/models/test_training.py).
REDUCE_RANGE = True
TYPE_NAMES = {QuantType.QUInt8: "uint8", QuantType.QInt8: "int8"}
METHODS = {"minmax": CalibrationMethod.MinMax, "percentile": CalibrationMethod.Percentile,
           "entropy": CalibrationMethod.Entropy}


class TensorReader(CalibrationDataReader):
    """Preprocessed CIR tensors (N, L, taps), handed to the calibrator in batches."""

    def __init__(self, input_name: str, x: np.ndarray, batch_frames: int = BATCH_FRAMES) -> None:
        self.input_name = input_name
        self.x = np.asarray(x, np.float32)
        self.batch_frames = int(batch_frames)
        self._start = 0

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self._start >= len(self.x):
            return None
        batch = self.x[self._start : self._start + self.batch_frames]
        self._start += self.batch_frames
        return {self.input_name: batch}

    def rewind(self) -> None:
        self._start = 0


@dataclass
class QuantizeResult:
    out: Path
    info: ModelInfo
    seconds: float


def recording_tensors(info: ModelInfo, data_path: Path, frames: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    """Network inputs for `frames` of a recording (indices, or a count spread evenly over it).

    Returns (frame indices, tensors). The recording must carry every link of the model, with the
    model's window and first-path alignment: a UserError says which does not match.
    """
    meta, n = _check_file(data_path)
    missing = [link for link in info.links if link not in meta.links]
    if missing:
        raise UserError(f"recording {data_path} lacks the model's links {missing} (it has {', '.join(meta.links)})")
    if meta.first_path_tap != info.first_path_tap:
        raise UserError(f"recording {data_path} aligns the first path at window tap {meta.first_path_tap}, "
                        f"the model at tap {info.first_path_tap}")
    if np.ndim(frames) == 0:
        frames = np.unique(np.linspace(0, n - 1, min(int(frames), n)).round().astype(np.int64))
    index = np.asarray(frames, dtype=np.int64)
    with h5py.File(data_path, "r") as f:
        if f["cir"].shape[2] != info.window_taps:
            raise UserError(f"recording {data_path} has {f['cir'].shape[2]}-tap windows, the model expects {info.window_taps}")
        cir = f["cir"][index]
        mask = _mask_of(f, index, len(meta.links))
        pre = CirPreprocessor.from_model_info(info)
        fp_index = _fp_index_of(f, data_path)[index] if pre.needs_fp_index else None
    return index, pre.transform(cir, mask, input_links=meta.links, fp_index=fp_index)


def onnx_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_charts(onnx_path: Path, info: ModelInfo, x: np.ndarray) -> np.ndarray:
    session = make_session(onnx_path)
    out = [session.run([info.io.output_name], {info.io.input_name: x[s : s + 256]})[0] for s in range(0, len(x), 256)]
    return np.concatenate(out).astype(np.float64)


def chart_difference(info: ModelInfo, fp32_chart: np.ndarray, int8_chart: np.ndarray) -> np.ndarray:
    """Per frame distance between the two charts, in metres through the model's transform if any."""
    diff = int8_chart - fp32_chart
    if info.transform is not None:
        diff = diff @ np.asarray(info.transform.matrix, dtype=np.float64)[:, :2].T
    return np.linalg.norm(diff, axis=1)


def quantize_model_dir(model_path: str | Path, data_path: str | Path, out: str | Path, *,
                       frames: int = CALIBRATION_FRAMES, method: str = "minmax", per_channel: bool = True) -> QuantizeResult:
    """Quantise `model_path` (fp32) into `out`, calibrated on `frames` frames of `data_path`."""
    import time

    t0 = time.perf_counter()
    model_path, data_path, out = Path(model_path), Path(data_path), Path(out)
    source: ModelDir = load_model_dir(model_path)  # ModelDirError (a UserError) for a non-model
    info = source.info
    if info.quantization is not None:
        raise UserError(f"model {model_path} is already int8 (quantised from {info.quantization.source_model}); "
                        "quantise its fp32 source instead")
    if method not in METHODS:
        raise UserError(f"calibration method {method!r} is unknown; use one of {', '.join(METHODS)}")
    if frames < 1:
        raise UserError(f"--frames must be at least 1, got {frames}")
    if out.resolve() == model_path.resolve():
        raise UserError(f"--out {out} is the fp32 model directory itself; choose another directory")
    cal_index, x_cal = recording_tensors(info, data_path, frames)
    # held-out frames for the agreement figure: midway between the calibration frames
    check_index = np.setdiff1d(_between(data_path, CHECK_FRAMES), cal_index)
    _, x_check = recording_tensors(info, data_path, check_index if len(check_index) else cal_index)

    with tempfile.TemporaryDirectory(prefix="pcc-quantize-") as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        quantized = Path(tmp) / MODEL_ONNX
        # shape inference and constant folding first, as onnxruntime's quantisation guide asks
        quant_pre_process(str(source.onnx_path), str(prepared), skip_symbolic_shape=False)
        quantize_static(
            str(prepared), str(quantized), TensorReader(info.io.input_name, x_cal),
            quant_format=QuantFormat.QDQ, activation_type=ACTIVATION_TYPE, weight_type=WEIGHT_TYPE,
            per_channel=per_channel, reduce_range=REDUCE_RANGE, calibrate_method=METHODS[method],
        )
        diff = chart_difference(info, run_charts(source.onnx_path, info, x_check), run_charts(quantized, info, x_check))
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(quantized, out / MODEL_ONNX)

    int8_info = info.model_copy(deep=True, update={
        "onnx_file": MODEL_ONNX,
        "metrics": {},
        "quantization": QuantizationInfo(
            activation_type=TYPE_NAMES[ACTIVATION_TYPE], weight_type=TYPE_NAMES[WEIGHT_TYPE], per_channel=per_channel,
            reduce_range=REDUCE_RANGE,
            calibrate_method=method, calibration_data=str(data_path), calibration_frames=len(x_cal),
            source_model=str(model_path), source_sha256=onnx_sha256(source.onnx_path),
            chart_diff_mean=round(float(diff.mean()), 5), chart_diff_p99=round(float(np.percentile(diff, 99)), 5),
            onnxruntime_version=ort.__version__,
        ),
    })
    save_model_info(out, int8_info)
    load_model_dir(out)  # what was written reads back
    return QuantizeResult(out=out, info=int8_info, seconds=time.perf_counter() - t0)


def _between(data_path: Path, count: int) -> np.ndarray:
    """`count` frame indices offset by half a step from `recording_tensors`' even spread."""
    _, n = _check_file(data_path)
    step = (n - 1) / max(1, count)
    return np.unique(np.minimum(n - 1, (np.arange(count) * step + step / 2).round().astype(np.int64)))
