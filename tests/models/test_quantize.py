"""`pcc quantize`: the shipped model to int8, calibrated on a short simulated recording; bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest

from pcc.cli import main
from pcc.gateway.service.gateway import find_default_model
from pcc.runtime.model_dir import load_model_dir
from tests.support.quantized import CALIBRATION_FRAMES, simulated_recording
from tests.support.require import require_mark

REPO = Path(__file__).resolve().parents[2]
SHIPPED = find_default_model()
pytestmark = require_mark("shipped model", SHIPPED is not None, "make model writes models/pretrained/")


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory) -> Path:
    return simulated_recording(tmp_path_factory.mktemp("quant") / "p0.h5")


@pytest.fixture(scope="module")
def int8_dir(sim_recording, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("quant") / "int8"
    assert main(["quantize", "--model", str(SHIPPED), "--data", str(sim_recording), "--out", str(out),
                 "--frames", str(CALIBRATION_FRAMES)]) == 0
    return out


def test_int8_directory_says_what_it_is_and_from_what(int8_dir, sim_recording):
    fp32 = load_model_dir(SHIPPED).info
    info = load_model_dir(int8_dir).info
    q = info.quantization
    assert info.precision == "int8" and fp32.precision == "fp32"
    assert q.source_model == str(SHIPPED) and q.calibration_data == str(sim_recording) and q.calibration_frames == CALIBRATION_FRAMES
    assert (q.activation_type, q.weight_type, q.per_channel, q.reduce_range) == ("uint8", "int8", True, True)
    # same contract for the gateway: links, window, preprocessing and transform are the fp32 model's
    assert info.links == fp32.links and info.preprocessing == fp32.preprocessing and info.transform == fp32.transform
    assert info.metrics == {}  # fp32 validation figures describe another graph
    ops = {node.op_type for node in onnx.load(str(int8_dir / "model.onnx")).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    # the int8 charts lie within decimetres of the fp32 ones on frames calibration never saw
    assert 0 < q.chart_diff_mean < 0.2 and q.chart_diff_p99 < 0.6


def test_int8_draws_the_fp32_chart_on_another_person(int8_dir, tmp_path_factory):
    """Agreement relative to the chart's own spread, so that it holds whatever the shipped model's
    accuracy on the current simulator (bench/test_quantized.py asserts the MAE bound of issue 17
    on 2-minute recordings)."""
    from pcc.models.quantize import chart_difference, recording_tensors, run_charts

    info = load_model_dir(SHIPPED).info
    other = simulated_recording(tmp_path_factory.mktemp("quant") / "p1.h5", person="P1", minutes=0.25, seed=4)
    _, x = recording_tensors(info, other, 200)
    fp32, int8 = (run_charts(m / "model.onnx", info, x) for m in (SHIPPED, int8_dir))
    diff = chart_difference(info, fp32, int8)
    spread = chart_difference(info, fp32, fp32.mean(axis=0, keepdims=True))  # metres from the mean position
    assert 0 < np.median(diff) < 0.1 * np.median(spread)


def test_quantize_needs_no_torch_and_the_gateway_not_quantize():
    code = ("import sys, pcc.models.quantize, pcc.models.cli; "
            "assert 'torch' not in sys.modules, sorted(m for m in sys.modules if m.startswith('torch'))")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    code = ("import sys, pcc.gateway.api.app, pcc.gateway.cli, pcc.gateway.replay_cli, pcc.gateway.service.gateway; "
            "assert 'pcc.models.quantize' not in sys.modules and 'onnxruntime.quantization' not in sys.modules")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "Traceback" not in err[0], err
    return err[0]


def test_not_a_model_directory_is_one_line_exit_2(tmp_path, sim_recording, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["quantize", "--model", str(tmp_path / "empty"), "--data", str(sim_recording), "--out", str(tmp_path / "o")]) == 2
    assert "has no model.json" in _one_error_line(capsys)
    assert main(["quantize", "--model", str(tmp_path / "nowhere"), "--data", str(sim_recording), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in _one_error_line(capsys)
    assert not (tmp_path / "o").exists()


def test_recording_whose_links_do_not_match_is_one_line_exit_2(tmp_path, capsys):
    from pcc.dataset import NodeInfo, Recording, RecordingMeta, write_recording

    nodes = [NodeInfo(i, "transceiver", float(i), 0.0, 1.0) for i in range(3)]
    n = 50
    rec = Recording(meta=RecordingMeta(links=["0-1", "0-2", "1-2"], first_path_tap=5, rate_hz=40.0, scenario="x", seed=0,
                                       nodes=nodes),
                    cir=np.ones((n, 3, 90), np.complex64), t=np.arange(n) / 40.0)
    write_recording(tmp_path / "three.h5", rec)
    assert main(["quantize", "--model", str(SHIPPED), "--data", str(tmp_path / "three.h5"), "--out", str(tmp_path / "o")]) == 2
    line = _one_error_line(capsys)
    assert "lacks the model's links" in line and "0-3" in line
    assert not (tmp_path / "o").exists()


def test_an_int8_model_is_not_quantised_again(int8_dir, sim_recording, tmp_path, capsys):
    assert main(["quantize", "--model", str(int8_dir), "--data", str(sim_recording), "--out", str(tmp_path / "o")]) == 2
    assert "already int8" in _one_error_line(capsys)
