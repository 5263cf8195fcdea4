"""The shipped model (models/pretrained/): small, self-describing, servable without torch."""

import subprocess
import sys
from pathlib import Path

PRETRAINED = Path(__file__).resolve().parents[2] / "models" / "pretrained"

SERVE_WITHOUT_TORCH = f"""
import sys
import numpy as np
import onnxruntime as ort
from pcc.runtime.model_dir import load_model_dir
from pcc.runtime.preprocessing import CirPreprocessor
from pcc.runtime.affine import apply
m = load_model_dir({str(PRETRAINED)!r})
pre = CirPreprocessor.from_model_info(m.info)
rng = np.random.default_rng(0)
cir = (rng.normal(size=(7, len(m.info.links), 90)) * pre.scale * 0.2).astype(np.complex64)
mask = np.ones((7, len(m.info.links)), bool)
mask[0, 3] = False
fp_index = rng.integers(0, 2**16, size=mask.shape) if pre.needs_fp_index else None  # complex_residual needs it
x = pre.transform(cir, mask, fp_index=fp_index)
s = ort.InferenceSession(str(m.onnx_path), providers=["CPUExecutionProvider"])
chart = s.run([m.info.io.output_name], {{m.info.io.input_name: x}})[0]
xy = apply(np.array(m.info.transform.matrix), chart)
assert xy.shape == (7, 2) and np.isfinite(xy).all()
print("torch" in sys.modules)
"""


def test_shipped_model_is_small_and_describes_its_training():
    from pcc.runtime.model_dir import load_model_dir

    model = load_model_dir(PRETRAINED)
    size = sum(p.stat().st_size for p in PRETRAINED.iterdir() if p.is_file())
    assert size < 5 * 1024 * 1024
    info = model.info
    assert info.transform is not None and info.transform.kind == "affine" and info.transform.n_points == 20
    t = info.training
    assert (t.method, t.arch, t.window_s, t.links_subset) == ("pcc", "lite", 10.0, "full")
    assert len(info.links) == 14 and info.io.input_shape == [None, 14, 90]
    assert "val_mae_m" in info.metrics


def test_shipped_model_serves_through_onnxruntime_without_torch():
    out = subprocess.run([sys.executable, "-c", SERVE_WITHOUT_TORCH], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_shipped_model_meets_its_stated_figures_on_a_fresh_recording(tmp_path):
    """P1 and P2, one minute each, seeds the stated figures never used, scored by `pcc evaluate`
    (ONNX, the gateway's preprocessing): within the tolerance docs/results.md writes beside each figure."""
    import json

    from tests.stated_figures import shipped_claims

    claims = shipped_claims()
    assert set(claims) == {"P1", "P2"}, "docs/results.md's localisation table lost its shipped-model rows"
    for person, seed in (("P1", 41), ("P2", 42)):
        data = tmp_path / f"{person}.h5"
        pcc = [sys.executable, "-m", "pcc.cli"]
        subprocess.run([*pcc, "simulate", "--out", str(data), "--person", person, "--minutes", "1", "--seed", str(seed),
                        "--no-pdr", "--quiet"], check=True, capture_output=True, timeout=300)
        out = subprocess.run([*pcc, "evaluate", "--model", str(PRETRAINED), "--data", str(data)], check=True,
                             capture_output=True, text=True, timeout=300)
        got = json.loads(out.stdout.strip().splitlines()[-1])
        c = claims[person]
        print(person, got["mae_m"], got["ce90_m"], "docs/results.md:", c)
        assert abs(got["mae_m"] - c.mae_m) <= c.mae_tolerance_m, (person, got, c)
        assert abs(got["ce90_m"] - c.ce90_m) <= c.ce90_tolerance_m, (person, got, c)
