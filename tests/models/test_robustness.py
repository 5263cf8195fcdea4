"""Robust training options and the label-free recipe score (models/robustness.py)."""

import h5py
import numpy as np
import pytest

from pcc.models.robustness import change_scenario, pdr_validation_loss, refit_scores
from pcc.models.train import TrainConfig, train
from pcc.runtime.model_dir import load_model_dir


@pytest.fixture(scope="module")
def robust_model(synth_train, tmp_path_factory):
    out = tmp_path_factory.mktemp("robust") / "m"
    train(TrainConfig(data=synth_train, out=out, epochs=2, width=4, lr=3e-3, seed=0, progress=False,
                      normalise="link_energy", augment=("gain", "shift", "noise")))
    return out


def test_options_are_recorded_in_model_json(robust_model):
    info = load_model_dir(robust_model).info
    assert info.preprocessing.kind == "link_energy"
    assert info.training.augment == ["gain", "shift", "noise"]


def test_pdr_validation_loss_never_reads_position(robust_model, synth_test, tmp_path):
    """The recipe score is the same with the truth gone or scrambled: it cannot have used it."""
    loss = pdr_validation_loss(robust_model, synth_test)
    assert np.isfinite(loss) and loss > 0
    scrambled, gone = tmp_path / "scrambled.h5", tmp_path / "gone.h5"
    for path in (scrambled, gone):
        path.write_bytes(synth_test.read_bytes())
    with h5py.File(scrambled, "a") as f:
        f["position"][...] = np.random.default_rng(3).uniform(-50, 50, f["position"].shape)
    with h5py.File(gone, "a") as f:
        del f["position"]
    assert pdr_validation_loss(robust_model, scrambled) == loss == pdr_validation_loss(robust_model, gone)


def test_refit_on_more_points_of_the_test_recording_fits_it_better(robust_model, synth_test):
    scores = refit_scores(robust_model, synth_test, ks=(3, 20))
    assert set(scores) == {"model", "k=3", "k=20"}
    assert scores["k=20"]["mae_m"] <= scores["k=3"]["mae_m"] + 0.05
    assert all(s["ce90_m"] >= s["mae_m"] * 0.5 for s in scores.values())


def test_change_scenarios_hold_one_change_each():
    for kind, n_changes in (("furniture", 1), ("door", 1), ("temperature", 6)):
        scen, session, others = change_scenario(kind)
        assert (session, others) == (0, 0) and len(scen.changes) == n_changes
        assert {c.kind for c in scen.changes} == {"furniture": {"move"}, "door": {"door"}, "temperature": {"node_gain"}}[kind]
    assert change_scenario("person")[1:] == (0, 1)
    assert change_scenario("session")[1:] == (5, 0)


def test_the_complex_residual_recipe_trains_from_an_empty_room_and_is_scored_in_another(synth_train, synth_empty,
                                                                                      synth_test, tmp_path):
    """`pcc train --normalise complex_residual --empty-room`: the training room's background lands in
    model.json; evaluation may subtract another room's instead (`--empty-room`, as the gateway does)."""
    from pcc.errors import UserError
    from pcc.models.evaluate import evaluate

    out = tmp_path / "cx"
    train(TrainConfig(data=synth_train, out=out, epochs=2, width=4, lr=3e-3, seed=0, progress=False,
                      normalise="complex_residual", empty_room=synth_empty))
    info = load_model_dir(out).info
    assert info.preprocessing.kind == "complex_residual" and info.preprocessing.first_path_tap == info.first_path_tap
    assert np.shape(info.preprocessing.background) == (len(info.links), 90, 2)
    own = evaluate(out, synth_test).summary
    same = evaluate(out, synth_test, empty_room=synth_empty).summary
    assert own["mae_m"] == same["mae_m"]  # the training room's empty room is the model's own
    # a "room" whose empty background is the walk itself: another input, another answer
    other = evaluate(out, synth_test, empty_room=synth_test).summary
    assert other["mae_m"] != own["mae_m"]
    with pytest.raises(UserError, match="--empty-room"):
        train(TrainConfig(data=synth_train, out=tmp_path / "no", epochs=1, width=4, progress=False,
                          normalise="complex_residual"))
