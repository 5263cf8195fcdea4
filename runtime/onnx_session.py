"""The one place onnxruntime sessions are built: the gateway, evaluation, export checks, quantisation.

Torch-free (onnxruntime only). The defaults are what the gateway serves with, chosen from
`bench/test_quantized.py::test_session_options` (figures in models/README.md): one intra-op
thread (`PCC_INFERENCE_THREADS`; on the shared cores a second thread made three of the four
models slower, only the int8 `paper` faster), sequential execution, every graph optimisation (`ORT_ENABLE_ALL`: it is what fuses an int8
model's QuantizeLinear/DequantizeLinear pairs into integer kernels; with `basic` the int8 `lite`
ran 8 times slower), the CPU memory arena and memory patterns on (one frame always has the same
shapes, so each run reuses the last one's buffers; off, every model was slower), and, when there
are several intra-op threads, no spinning between runs (spinning threads burn the cores that
the acquisition and the clients need: slower for all four models measured).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import onnxruntime as ort

OPT_LEVELS = {
    "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
    "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
    "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
    "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
}


@dataclass(frozen=True)
class SessionConfig:
    """onnxruntime session options, by name (so a benchmark can sweep them)."""

    threads: int = 1
    opt_level: str = "all"
    cpu_mem_arena: bool = True
    mem_pattern: bool = True
    spinning: bool = False  # intra-op threads spin between runs (only matters with threads > 1)

    def options(self) -> ort.SessionOptions:
        options = ort.SessionOptions()
        options.intra_op_num_threads = max(1, int(self.threads))
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.graph_optimization_level = OPT_LEVELS[self.opt_level]
        options.enable_cpu_mem_arena = self.cpu_mem_arena
        options.enable_mem_pattern = self.mem_pattern
        options.add_session_config_entry("session.intra_op.allow_spinning", "1" if self.spinning else "0")
        options.log_severity_level = 3
        return options


def make_session(path: str | Path, config: SessionConfig | None = None) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), sess_options=(config or SessionConfig()).options(),
                                providers=["CPUExecutionProvider"])
