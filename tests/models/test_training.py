"""CPU smoke training through the real CLI, evaluation through onnxruntime, and the bad inputs."""

import json

import h5py
import numpy as np
import pytest

from pcc.cli import main
from pcc.models.metrics import chart_quality
from pcc.models.train import TrainConfig, infer, train
from pcc.runtime.model_dir import load_model_dir
from tests.support.synth import make_recording


def _last_json(capsys):
    out = capsys.readouterr().out.strip().splitlines()
    return json.loads(out[-1])


def test_pcc_smoke_training_loss_falls_and_chart_beats_shuffled(synth_train, tmp_path):
    cfg = TrainConfig(data=synth_train, out=tmp_path / "m", epochs=6, width=8, lr=3e-3, seed=0, progress=False, reference_points=20)
    result = train(cfg)
    losses = [h["train_loss"] for h in result.history]
    assert losses[-1] < 0.7 * losses[0], losses
    model = load_model_dir(tmp_path / "m")
    assert model.info.transform is not None and model.info.transform.n_points == 20
    assert model.info.training.method == "pcc" and model.info.training.epochs_done == 6
    # chart quality on the training recording against a shuffled chart
    import torch

    from pcc.models.data import prepare
    from pcc.models.networks import build_network

    data = prepare(synth_train, model.info.links)
    net = build_network("lite", 14, width=8)
    net.load_state_dict(torch.load(tmp_path / "m" / "checkpoint.pt", weights_only=False)["net"])
    chart = infer(net, data.x, torch.device("cpu"))
    real = chart_quality(data.position, chart, max_points=600)
    shuffled = chart_quality(data.position, np.random.default_rng(0).permutation(chart), max_points=600)
    assert real["trustworthiness"] > shuffled["trustworthiness"] + 0.1


def test_fp_cli_train_then_evaluate_with_plot(synth_train, synth_test, tmp_path, capsys):
    out = tmp_path / "fp"
    rc = main(["train", "--data", str(synth_train), "--out", str(out), "--method", "fp", "--epochs", "3", "--width", "8", "--lr", "3e-3", "--quiet",
               "--int8-out", str(tmp_path / "fp-int8")])
    assert rc == 0
    summary = _last_json(capsys)
    assert summary["method"] == "fp" and summary["peak_rss_mb"] > 0 and summary["pairs_per_s"] > 0
    assert summary["int8"]["out"] == str(tmp_path / "fp-int8") and summary["int8"]["chart_diff_mean"] < 0.1
    rc = main(["evaluate", "--model", str(out), "--data", str(synth_test), "--plot", str(tmp_path / "e.png")])
    assert rc == 0
    ev = _last_json(capsys)
    assert ev["n"] == 1200 and 0 < ev["mae_m"] < ev["ce90_m"] < 3.0
    assert {"trustworthiness", "continuity", "kruskal_stress"} <= set(ev)
    assert (tmp_path / "e.png").stat().st_size > 10_000
    assert main(["evaluate", "--model", str(tmp_path / "fp-int8"), "--data", str(synth_test)]) == 0
    assert _last_json(capsys)["mae_m"] == pytest.approx(ev["mae_m"], abs=0.05)  # the int8 twin scores the same


def test_resume_continues_from_the_checkpoint(synth_train, tmp_path, capsys):
    args = ["train", "--data", str(synth_train), "--out", str(tmp_path / "r"), "--method", "fp", "--width", "4", "--quiet"]
    assert main([*args, "--epochs", "1"]) == 0
    assert main([*args, "--epochs", "2", "--resume"]) == 0
    assert _last_json(capsys)["epochs_done"] == 2
    history = load_model_dir(tmp_path / "r").info.training
    assert history.epochs_done == 2


def test_subset_training_serves_from_the_full_mesh(synth_train, synth_test, tmp_path, capsys):
    out = tmp_path / "st"
    assert main(["train", "--data", str(synth_train), "--out", str(out), "--links", "st_2", "--method", "fp", "--epochs", "1", "--width", "4", "--quiet"]) == 0
    assert load_model_dir(out).info.links == ["0-2", "1-2", "2-3", "2-4", "2-5"]
    assert main(["evaluate", "--model", str(out), "--data", str(synth_test)]) == 0
    assert _last_json(capsys)["links"] == 5


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_bad_input_gives_one_clear_error_line(tmp_path, capsys, synth_train):
    no_vel = make_recording(tmp_path / "novel.h5", seconds=5, velocity=False)
    no_pos = make_recording(tmp_path / "nopos.h5", seconds=5, position=False)
    cases = [
        (["--data", str(no_vel), "--method", "pcc"], "no `velocity`"),
        (["--data", str(no_pos), "--method", "fp"], "no `position`"),
        (["--data", str(tmp_path / "missing.h5")], "does not exist"),
        (["--data", str(synth_train), "--device", "cuda"], "cuda"),
    ]
    empty = tmp_path / "empty.h5"
    with h5py.File(empty, "w") as f:
        f.attrs["links"] = ["0-1"]
        f.attrs["first_path_tap"] = 10
        f.attrs["rate_hz"] = 40.0
        f.create_dataset("cir", shape=(0, 1, 90), dtype=np.complex64)
        f.create_dataset("t", shape=(0,), dtype=np.float64)
    cases.append((["--data", str(empty)], "empty"))
    # a recording with only the transceiver links lacks star st_0's receiver links
    small = tmp_path / "small.h5"
    make_recording(small, seconds=5)
    with h5py.File(small, "a") as f:
        f.attrs["links"] = f.attrs["links"][:6]
        cir = f["cir"][:, :6]
        del f["cir"]
        f.create_dataset("cir", data=cir)
    cases.append((["--data", str(small), "--links", "st_0"], "lacks links"))
    for args, message in cases:
        if "cuda" in args:
            import torch

            if torch.cuda.is_available():
                continue
        rc = main(["train", "--out", str(tmp_path / "x"), "--quiet", "--epochs", "1", *args])
        assert rc == 2, args
        line = _error_line(capsys)
        assert message in line, (args, line)
    assert main(["evaluate", "--model", str(tmp_path / "nomodel"), "--data", str(synth_train)]) == 2
    assert "does not exist" in _error_line(capsys)
