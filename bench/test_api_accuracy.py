"""Benchmark: live accuracy after a live calibration, against `pcc evaluate` offline.

    make bench   (or: .venv/bin/python -m pytest -q -m slow -s bench/test_api_accuracy.py)

`pcc emulate --truth-out` (person P1, who is never in the training data) -> `pcc serve` with the
shipped model; after PCC_BENCH_CAL_S seconds (default 30) of walking, POST /calibrate with 20
intervals taken from the emulator's truth (the true mean position over 0.2 s and that interval:
the gateway averages its own chart over the same frames); then PCC_BENCH_STREAM_S seconds
(default 30) of positions from /ws are scored against the truth. `pcc evaluate` scores the same
model on a simulated recording of P1 (with the model's own transform). Pass: the two MAEs agree
within 0.1 m. Runs with and without the Kalman smoothing (docs/results.md compares them).
PCC_TEST_MODEL=DIR uses another model directory.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from pcc.gateway.service.gateway import find_default_model
from tests.support.accuracy import live_accuracy, offline_evaluate, replay_json
from tests.support.require import require

CAL_S = float(os.environ.get("PCC_BENCH_CAL_S", "30"))
STREAM_S = float(os.environ.get("PCC_BENCH_STREAM_S", "30"))


def _model() -> Path:
    override = os.environ.get("PCC_TEST_MODEL")
    model = Path(override) if override else find_default_model()
    require("shipped-model", model is not None, "models/pretrained/ (`make model`) or PCC_TEST_MODEL")
    return model


@pytest.mark.slow
def test_streamed_mae_after_live_calibration_matches_offline_evaluation(tmp_path):
    model = _model()
    offline = offline_evaluate(model, tmp_path, "P1", minutes=1.0, seed=12)
    # the same recording through the gateway's own pipeline (ring buffer -> positions), offline,
    # each superframe's own position as `pcc evaluate` scores it (the gateway serves the mean of three)
    replayed = replay_json(tmp_path / "P1_eval.h5", model, "--average-frames", "1")
    results = {"model": str(model), "offline": {k: offline[k] for k in ("mae_m", "ce90_m", "n")},
               "replay": {k: replayed[k] for k in ("mae_m", "ce90_m", "n", "fps", "latency_ms_p50", "latency_ms_p99")}}
    for smoothing in (False, True):
        work = tmp_path / ("kalman" if smoothing else "raw")
        work.mkdir()
        results["kalman" if smoothing else "raw"] = live_accuracy(
            model, work, person="P1", seed=11, calibrate_s=CAL_S, stream_s=STREAM_S, smoothing=smoothing)
    print("\nlive accuracy: " + json.dumps(results))
    assert abs(replayed["mae_m"] - offline["mae_m"]) <= 0.02, results  # same model, same frames, same code
    raw = results["raw"]
    assert raw["rate_hz"] >= 38 and raw["live"]["n"] >= 0.9 * STREAM_S * 40, raw
    assert abs(raw["live"]["mae_m"] - offline["mae_m"]) <= 0.1, results
