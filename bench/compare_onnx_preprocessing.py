"""Could the shipped model's preprocessing run inside onnxruntime instead of numpy? (issue 17)

    PYTHONPATH=. .venv/bin/python bench/compare_onnx_preprocessing.py

Builds the `complex_residual` preprocessing of models/pretrained (the FP_INDEX shift as a circular
convolution on 256 points, first-path phase, unit energy, empty-room residual, scale, clip) as an
opset-17 ONNX graph (`DFT` and elementwise operators), checks it against numpy's
(`pcc.runtime.background.align_reports`), and times both on one frame, one thread. A measurement of an
alternative, not product code: the gateway's preprocessing stays the numpy one shared with training.
Last result (docs/api.md "Third pass"): 379 us in onnxruntime against 199 us in numpy, the two
DFTs 254 us of it (profiled, which adds its own cost to every operator).
"""
import collections
import json
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto as TP
from onnx import helper as h
from onnx import numpy_helper as nh

from pcc.runtime.background import align_reports, shift_spectra
from pcc.runtime.onnx_session import SessionConfig, make_session

OUT = Path("build/onnx-preprocessing")
L, T, N = 14, 90, 256  # links, taps, and the transform length (a power of two >= 2T - 1)
OPS = [  # (operator, inputs, outputs, attributes): the graph, in order
    ("Pad", ["cir", "pads"], ["xp"], {}),
    ("DFT", ["xp"], ["X"], {"axis": 1}),
    ("Gather", ["K", "frac"], ["Kg"], {"axis": 0}),
    ("Split", ["X", "sp11"], ["Xr", "Xi"], {"axis": 2}),
    ("Split", ["Kg", "sp11"], ["Kr", "Ki"], {"axis": 2}),
    ("Mul", ["Xr", "Kr"], ["a"], {}), ("Mul", ["Xi", "Ki"], ["b"], {}), ("Sub", ["a", "b"], ["Yr"], {}),
    ("Mul", ["Xr", "Ki"], ["c"], {}), ("Mul", ["Xi", "Kr"], ["d"], {}), ("Add", ["c", "d"], ["Yi"], {}),
    ("Concat", ["Yr", "Yi"], ["Y"], {"axis": 2}),
    ("DFT", ["Y"], ["yf"], {"axis": 1, "inverse": 1}),
    ("Slice", ["yf", "s0", "sT", "ax1"], ["y"], {}),  # (L, T, 2): the window's taps
    ("ReduceSumSquare", ["y"], ["e2"], {"axes": [1, 2], "keepdims": 0}),  # (L,) energy
    ("Gather", ["y", "tap"], ["first"], {"axis": 1}),  # (L, 2) the first path
    ("Split", ["first", "sp11"], ["fr", "fi"], {"axis": 1}),
    ("Mul", ["fr", "fr"], ["fr2"], {}), ("Mul", ["fi", "fi"], ["fi2"], {}), ("Add", ["fr2", "fi2"], ["size2"], {}),
    ("Unsqueeze", ["e2", "ax1"], ["e2u"], {}),
    ("Mul", ["size2", "e2u"], ["den2"], {}), ("Sqrt", ["den2"], ["den"], {}),
    ("Div", ["fr", "den"], ["cr"], {}), ("Div", ["fi", "den"], ["ci"], {}),  # the factor: cr - i ci
    ("Split", ["y", "sp11"], ["yr3", "yi3"], {"axis": 2}),
    ("Squeeze", ["yr3", "ax2"], ["yr"], {}), ("Squeeze", ["yi3", "ax2"], ["yi"], {}),
    # aligned = (yr + i yi)(cr - i ci) = yr cr + yi ci + i (yi cr - yr ci)
    ("Mul", ["yr", "cr"], ["p1"], {}), ("Mul", ["yi", "ci"], ["p2"], {}), ("Add", ["p1", "p2"], ["ar"], {}),
    ("Mul", ["yi", "cr"], ["p3"], {}), ("Mul", ["yr", "ci"], ["p4"], {}), ("Sub", ["p3", "p4"], ["ai"], {}),
    ("Sub", ["ar", "bg_re"], ["rr"], {}), ("Sub", ["ai", "bg_im"], ["ri"], {}),
    ("Mul", ["rr", "rr"], ["rr2"], {}), ("Mul", ["ri", "ri"], ["ri2"], {}), ("Add", ["rr2", "ri2"], ["m2"], {}),
    ("Sqrt", ["m2"], ["m"], {}), ("Div", ["m", "scale"], ["ms"], {}), ("Min", ["ms", "clip"], ["mc"], {}),
    ("Unsqueeze", ["mc", "ax0"], ["out"], {}),
]


def build_graph(background: np.ndarray, scale: float, clip: float, first_path_tap: int) -> onnx.ModelProto:
    spectra = shift_spectra(T, N)
    consts = {"K": np.stack([spectra.real, spectra.imag], -1).astype(np.float32), "bg_re": background.real.astype(np.float32),
              "bg_im": background.imag.astype(np.float32), "pads": np.array([0, 0, 0, 0, N - T, 0], np.int64),
              "ax0": np.array([0], np.int64), "ax1": np.array([1], np.int64), "ax2": np.array([2], np.int64),
              "s0": np.array([0], np.int64), "sT": np.array([T], np.int64), "sp11": np.array([1, 1], np.int64),
              "tap": np.array(first_path_tap, np.int64), "scale": np.array(scale, np.float32),
              "clip": np.array(clip, np.float32)}
    graph = h.make_graph([h.make_node(op, ins, outs, **attrs) for op, ins, outs, attrs in OPS], "complex_residual",
                         [h.make_tensor_value_info("cir", TP.FLOAT, [L, T, 2]),
                          h.make_tensor_value_info("frac", TP.INT64, [L])],
                         [h.make_tensor_value_info("out", TP.FLOAT, [1, L, T])],
                         [nh.from_array(value, name) for name, value in consts.items()])
    model = h.make_model(graph, opset_imports=[h.make_opsetid("", 17)])
    model.ir_version = 9
    onnx.checker.check_model(model)
    return model


def per_call_us(fn, calls: int = 3000) -> float:
    for _ in range(200):
        fn()
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    pp = json.loads(Path("models/pretrained/model.json").read_text())["preprocessing"]
    background = np.array(pp["background"])
    background = background[..., 0] + 1j * background[..., 1]
    scale, clip, tap = pp["scale"], pp.get("clip_max", 1.0), pp["first_path_tap"]
    OUT.mkdir(parents=True, exist_ok=True)
    onnx.save(build_graph(background, scale, clip, tap), str(OUT / "prep.onnx"))
    session = make_session(OUT / "prep.onnx", SessionConfig())
    rng = np.random.default_rng(0)
    cir = (rng.normal(size=(L, T)) + 1j * rng.normal(size=(L, T))).astype(np.complex64)
    fp_index = rng.integers(0, 64 * 1000, L).astype(float)
    feed = {"cir": np.stack([cir.real, cir.imag], -1).astype(np.float32), "frac": fp_index.astype(np.int64) % 64}

    def in_numpy() -> np.ndarray:
        return np.minimum(np.abs(align_reports(cir, fp_index, tap) - background) / scale, clip)

    print("max abs difference from numpy", float(np.abs(session.run(None, feed)[0][0] - in_numpy()).max()))
    print("onnxruntime graph, us a frame", round(per_call_us(lambda: session.run(None, feed)), 1))
    print("numpy (align_reports + residual), us a frame", round(per_call_us(in_numpy), 1))
    options = SessionConfig().options()
    options.enable_profiling = True
    options.profile_file_prefix = str(OUT / "profile")
    profiled = ort.InferenceSession(str(OUT / "prep.onnx"), sess_options=options, providers=["CPUExecutionProvider"])
    for _ in range(200):
        profiled.run(None, feed)
    per_op: collections.Counter = collections.Counter()
    for event in json.loads(Path(profiled.end_profiling()).read_text()):
        if event.get("cat") == "Node" and event["name"].endswith("_kernel_time"):
            per_op[event["args"]["op_name"]] += event["dur"]
    print("profiled, us a frame per operator type:", {op: round(d / 200, 1) for op, d in per_op.most_common(8)})


if __name__ == "__main__":
    main()
