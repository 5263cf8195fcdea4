"""Channel-charting training is label-free: `position` is read at the reference points only.

Pair sampling takes `velocity`, the exported epoch is chosen by the velocity-pair validation loss,
and the truth enters at the K reference windows of the affine fit. The held-out split's positions
are read after all that, for the validation figures in model.json; changing them (or any position
outside the reference windows) must not change the model.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from pcc.models.train import TrainConfig, reference_indices, reference_windows, train
from pcc.runtime.model_dir import load_model_dir
from tests.support.h5reads import record_reads

REFERENCE_POINTS = 20


def _cfg(data, out, **options) -> TrainConfig:
    return TrainConfig(data=data, out=out, epochs=2, width=4, lr=3e-3, seed=0, progress=False,
                       reference_points=REFERENCE_POINTS, threads=1, **options)


def _split(cfg: TrainConfig, t: np.ndarray) -> tuple[int, list[slice]]:
    n_train = len(t) - int(cfg.val_fraction * len(t))
    return n_train, reference_windows(t, reference_indices(n_train, REFERENCE_POINTS))


@pytest.mark.parametrize("recipe", ["plain", "complex_residual"])
def test_pcc_training_reads_position_only_at_the_reference_windows_and_the_held_out_split(synth_train, synth_empty,
                                                                                          tmp_path, recipe):
    # the shipped recipe also reads an empty-room recording, which has no position to read
    options = {"normalise": "complex_residual", "empty_room": synth_empty} if recipe != "plain" else {}
    cfg = _cfg(synth_train, tmp_path / "m", **options)
    with record_reads() as reads:
        train(cfg)
    with h5py.File(synth_train) as f:
        t = f["t"][...]
    n_train, windows = _split(cfg, t)
    assert len(windows) == REFERENCE_POINTS
    read = reads.rows("/position")
    in_reference = np.zeros(len(t), bool)
    for w in windows:
        in_reference[w] = True
    training_rows_read = read[read < n_train]
    assert len(training_rows_read) > 0 and in_reference[training_rows_read].all()
    assert len(training_rows_read) == in_reference.sum()
    assert all(w.stop - w.start <= 21 for w in windows)  # +-0.25 s at 40 Hz each
    assert "/velocity" in reads.names()


def test_the_model_does_not_change_when_the_truth_outside_the_references_does(synth_train, tmp_path):
    """Positions outside the reference windows replaced by noise: the same weights, epoch and transform."""
    scrambled = tmp_path / "scrambled.h5"
    scrambled.write_bytes(synth_train.read_bytes())
    cfg_a, cfg_b = _cfg(synth_train, tmp_path / "a"), _cfg(scrambled, tmp_path / "b")
    with h5py.File(scrambled, "a") as f:
        t, pos = f["t"][...], f["position"][...]
        _, windows = _split(cfg_b, t)
        keep = np.zeros(len(t), bool)
        for w in windows:
            keep[w] = True
        noise = np.random.default_rng(5).uniform(-50, 50, pos.shape).astype(pos.dtype)
        f["position"][...] = np.where(keep[:, None], pos, noise)
    train(cfg_a)
    train(cfg_b)
    a, b = load_model_dir(tmp_path / "a").info, load_model_dir(tmp_path / "b").info
    assert (tmp_path / "a" / "model.onnx").read_bytes() == (tmp_path / "b" / "model.onnx").read_bytes()
    assert a.training.best_epoch == b.training.best_epoch
    np.testing.assert_allclose(a.transform.matrix, b.transform.matrix, rtol=0, atol=0)
    # the validation figures do read the held-out truth: they are a report and they moved
    assert a.metrics["val_mae_m"] != b.metrics["val_mae_m"]
