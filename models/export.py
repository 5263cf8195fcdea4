"""One branch of the Siamese network -> `model.onnx` (opset 17, dynamic batch).

The gateway serves the ONNX file with onnxruntime and never sees torch, so the export is checked
right here: onnxruntime's output on a few real inputs must match torch's within 1e-4, or the
export fails loudly instead of shipping a model that serves something else than was evaluated.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pcc.constants import WINDOW_TAPS

OPSET = 17
INPUT_NAME = "cir"
OUTPUT_NAME = "chart"
ATOL = 1e-4


class ExportMismatchError(RuntimeError):
    """onnxruntime and torch disagree on the exported model."""


def export_onnx(net: nn.Module, path: str | Path, n_links: int, n_taps: int = WINDOW_TAPS, *, check_inputs: np.ndarray | None = None) -> Path:
    """Write `net` (eval mode, on the CPU) as ONNX and verify it against torch."""
    path = Path(path)
    net = net.to("cpu").eval()
    dummy = torch.zeros(2, n_links, n_taps, dtype=torch.float32)
    tmp = path.with_suffix(".onnx.tmp")
    with warnings.catch_warnings():
        # onnxscript (the new exporter's dependency) is not installed; the TorchScript exporter
        # is deprecated but still the one that needs nothing else, and its output is verified below.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net,
            (dummy,),
            str(tmp),
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
            opset_version=OPSET,
            dynamo=False,
        )
    if check_inputs is None:
        check_inputs = np.random.default_rng(0).random((5, n_links, n_taps), dtype=np.float32)
    max_diff = compare_onnx_torch(net, tmp, np.asarray(check_inputs, np.float32))
    if max_diff > ATOL:
        tmp.unlink(missing_ok=True)
        raise ExportMismatchError(f"onnxruntime and torch differ by {max_diff:.2e} (> {ATOL}) on the exported model")
    tmp.replace(path)
    return path


def onnx_session(path: str | Path):
    from pcc.runtime.onnx_session import make_session

    return make_session(path)


def compare_onnx_torch(net: nn.Module, onnx_path: str | Path, x: np.ndarray) -> float:
    """Largest absolute difference between torch and onnxruntime outputs on x."""
    with torch.no_grad():
        expected = net.eval()(torch.from_numpy(x)).numpy()
    got = onnx_session(onnx_path).run([OUTPUT_NAME], {INPUT_NAME: x})[0]
    return float(np.max(np.abs(expected - got)))
