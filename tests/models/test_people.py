"""The people count's pure parts: features, the model file, the debounced counter, the metrics, and
the trainer's windows and fit (docs/people.md)."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.constants import LINKS
from pcc.models.people import (
    PeopleTrainConfig,
    body_variant,
    fit_logistic,
    labelled_windows,
    train_count_model,
)
from pcc.runtime.people import (
    CountModel,
    CountModelError,
    PeopleCounter,
    PeopleSettings,
    count_metrics,
    count_people,
    crowd_metrics,
    pooled_seconds_right,
    window_features,
)
from pcc.simulator import load_person

L, T = len(LINKS), 90
N_FEATURES = L * T + 1


def level_model(threshold_level: float = 0.05, sharpness: float = 40.0) -> CountModel:
    """A count model that reads only the level feature: P(two or more) = 0.5 at a mean residual of
    `threshold_level` (the real one reads the shape too; this makes the counter's rule visible)."""
    weights = np.zeros(N_FEATURES)
    weights[-1] = sharpness
    return CountModel(links=tuple(LINKS), n_taps=T, window_frames=40, mean=np.zeros(N_FEATURES), scale=np.ones(N_FEATURES),
                      weights=weights, bias=-sharpness * np.log(threshold_level + 1e-4), training={"test": True})


def test_features_separate_the_shape_from_the_level():
    rng = np.random.default_rng(0)
    r = rng.uniform(0, 0.2, (3, L, T))
    f = window_features(r)
    assert f.shape == (3, N_FEATURES)
    np.testing.assert_allclose(f[:, :-1].mean(axis=1), 0, atol=1e-12)  # the shape has no mean
    np.testing.assert_allclose(f[:, -1], np.log(r.mean(axis=(1, 2)) + 1e-4))
    # well above the floor, a gain moves the level and hardly the shape
    big = rng.uniform(0.5, 1.0, (L, T))
    g = window_features(big * 2.0) - window_features(big)
    assert abs(g[-1] - np.log(2.0)) < 1e-3 and np.abs(g[:-1]).max() < 0.05


def test_count_model_round_trip_and_refusals(tmp_path):
    model = level_model()
    path = tmp_path / "people.npz"
    model.save(path)
    back = CountModel.load(path)
    assert back.links == tuple(LINKS) and back.window_frames == 40 and back.training == {"test": True}
    r = np.full((L, T), 0.05)
    assert back.probability(r) == pytest.approx(0.5, abs=1e-6) == model.probability(r)
    assert model.probability(r * 2) > 0.99 and model.probability(r / 2) < 0.01
    with pytest.raises(CountModelError, match="1261 finite numbers"):
        CountModel(links=tuple(LINKS), n_taps=T, window_frames=40, mean=np.zeros(5), scale=np.ones(5), weights=np.zeros(5),
                   bias=0.0, training={})
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(CountModelError, match="unreadable"):
        CountModel.load(tmp_path / "bad.npz")
    with pytest.raises(CountModelError, match="unreadable"):
        CountModel.load(tmp_path / "missing.npz")


def test_counter_follows_presence_and_debounces_two_or_more():
    settings = PeopleSettings(enter_probability=0.5, enter_hold_s=0.25, exit_probability=0.3, exit_hold_s=0.5,
                              min_window_frames=12)
    counter = PeopleCounter(level_model(), settings)
    one, two = np.full((L, T), 0.03, np.float32), np.full((L, T), 0.09, np.float32)
    assert counter.update(None, False).people == 0  # nobody: no residual needed
    st = counter.update(one, True)
    assert st.people == 1 and st.changed and st.score is None  # someone came in; no window yet
    for _ in range(20):
        st = counter.update(one, True)
    assert st.people == 1 and 0 < st.score < 1
    said = [counter.update(two, True).people for _ in range(80)]
    first_two = said.index(2)
    # the window (1 s) has to turn, then the probability has to stay above for 0.25 s
    assert 0.25 * 40 <= first_two <= 1.0 * 40 and set(said[first_two:]) == {2}
    said = [counter.update(one, True).people for _ in range(80)]
    back = said.index(1)
    assert 0.5 * 40 <= back <= 1.5 * 40 and set(said[back:]) == {1}  # one again; no flapping
    # the empty room is not this room's (or not known): unknown, and the window starts afresh
    st = counter.update(None, True)
    assert st.people is None and st.changed and st.score is None
    assert counter.update(one, True).people == 1
    assert counter.update(one, False).people == 0


def test_back_to_one_from_two_the_position_regains_its_quality_over_regain_s():
    """A moment's dip to one while two are in must not read as a confident position (docs/people.md)."""
    settings = PeopleSettings(enter_probability=0.5, enter_hold_s=0.1, exit_probability=0.3, exit_hold_s=0.1,
                              min_window_frames=4, regain_s=2.0)
    counter = PeopleCounter(level_model(), settings)
    one, two = np.full((L, T), 0.03, np.float32), np.full((L, T), 0.09, np.float32)
    first = [counter.update(one, True) for _ in range(80)]
    assert all(st.regained == 1.0 for st in first)  # someone came into an empty room: no ramp
    assert first[-1].one_person_confidence == pytest.approx(1.0 - first[-1].probability)
    states = [counter.update(two, True) for _ in range(80)]
    assert states[-1].people == 2 and states[-1].one_person_confidence == 1.0  # no position is published anyway
    states = [counter.update(one, True) for _ in range(200)]
    back = next(i for i, st in enumerate(states) if st.people == 1)
    assert states[back].changed and states[back].regained == 0.0 and states[back].one_person_confidence == 0.0
    regained = [st.regained for st in states[back:]]
    assert regained[40] == pytest.approx(0.5) and all(np.diff(regained[:80]) > 0)  # linear over 2 s
    assert set(regained[80:]) == {1.0}
    # the count goes to nobody and someone comes in again: trusted at once, as before
    counter.update(one, False)
    assert counter.update(one, True).regained == 1.0


def test_a_lost_report_is_no_evidence():
    counter = PeopleCounter(level_model(), PeopleSettings(min_window_frames=1))
    one = np.full((L, T), 0.03, np.float32)
    for _ in range(40):
        counter.update(one, True)
    p = counter.probability
    garbage = np.full((L, T), 5.0, np.float32)  # what a lost link's row might hold
    usable = np.ones(L, bool)
    usable[3:] = False
    mixed = np.where(usable[:, None], one, garbage)
    for _ in range(40):
        counter.update(mixed, True, usable)
    assert counter.probability == pytest.approx(p, rel=1e-5) and counter.people == 1


def test_offline_count_and_its_metrics():
    rate = 40
    truth = np.repeat(np.array([0, 1, 2, 1, 0, 2]), 10 * rate)
    level = np.choose(truth, [0.0, 0.03, 0.09]).astype(np.float32)
    residual = np.broadcast_to(level[:, None, None], (len(truth), L, T))
    said, prob = count_people(residual, truth > 0, level_model())
    assert said.dtype == np.int8 and np.isnan(prob[truth == 0]).all()
    assert np.isfinite(prob[truth > 0]).mean() > 0.95  # from min_window_frames after each entry on
    m = count_metrics(truth, said)
    assert m["changes"] == 5 and m["missed_changes"] == 0
    assert all(m["per_count"][k]["right"] >= 0.9 for k in (0, 1, 2))
    delays = m["delays_s"]
    assert delays[0] == 0.0 and delays[3] == 0.0  # presence's own changes: the same frame here
    assert 0.25 <= delays[1] <= 1.0 and 0.5 <= delays[2] <= 1.5
    # pooled over recordings, weighted by the seconds known: a recording the count never knew adds nothing
    never = count_metrics(truth, np.full(len(truth), -1))
    pooled = pooled_seconds_right([m, never, m])
    assert pooled[1] == pytest.approx(m["per_count"][1]["right"]) and pooled[2] == pytest.approx(m["per_count"][2]["right"])
    assert pooled_seconds_right([never]) == {1: None, 2: None}
    # a count that never speaks: no second known, every change missed
    assert never["per_count"][1]["right"] is None and never["per_count"][1]["unknown_s"] == never["per_count"][1]["seconds"]
    assert never["missed_changes"] == 5
    # "no confident wrong position": seconds with two people and coordinates of quality >= 0.5
    has_xy = truth == 1
    c = crowd_metrics(truth, has_xy | (np.arange(len(truth)) % 400 == 0), np.full(len(truth), 0.9))
    assert c["seconds_two"] == 20 and c["confident_any"] == pytest.approx(2 / 20) and c["confident_most"] == 0.0
    assert crowd_metrics(truth, np.ones(len(truth), bool), np.full(len(truth), 0.2))["confident_any"] == 0.0


def test_training_windows_are_pure_and_labelled_by_count():
    people = np.repeat(np.array([0, 1, 2, 3, 1]), 100).astype(np.uint8)
    residual = np.broadcast_to(people[:, None, None].astype(np.float32), (len(people), L, T))
    means, labels = labelled_windows(residual, people, window_frames=40, step_frames=10)
    # windows inside one count (three people count as two or more, so 2 and 3 are one run); nobody
    # is not a window, and one across a change is left out: 7 + 17 + 7 of the 47
    assert len(labels) == 31 and set(labels.tolist()) == {1, 2}
    assert (means[labels == 1] == 1).all()
    assert ((means[labels == 2] >= 2) & (means[labels == 2] <= 3)).all()


def test_fit_finds_a_separable_rule_and_variants_differ_from_p0():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 3))
    y = (x[:, 0] - 0.5 * x[:, 2] > 0).astype(np.float32)
    w, b = fit_logistic(x, y, l2=1e-4)
    assert np.mean(((x @ w + b) > 0) == (y > 0)) > 0.98 and w[0] > 0 > w[2]
    p0 = load_person("P0")
    variants = [body_variant(p0, np.random.default_rng(k)) for k in range(20)]
    radii = [v.body.radius_m / p0.body.radius_m for v in variants]
    assert min(radii) >= 0.7 and max(radii) <= 1.35 and np.std(radii) > 0.08
    assert all(v.gait.stance_fraction == p0.gait.stance_fraction for v in variants)


def test_train_count_model_on_two_kinds_of_window():
    rng = np.random.default_rng(2)
    one = rng.uniform(0.0, 0.02, (60, L, T)).astype(np.float32)
    two = one.copy()
    two[:, 5:9, 30:40] += 0.3  # the other body's paths
    windows = [(np.concatenate([one, two]), np.r_[np.ones(60, int), np.full(60, 2)])]
    model = train_count_model(windows, PeopleTrainConfig(gain_draws=2, l2=1e-2))
    assert model.training["windows_one"] == 60 and model.training["windows_two_or_more"] == 60
    assert (model.probability(two) > 0.9).all() and (model.probability(one) < 0.1).all()


def test_ignored_taps_are_no_evidence():
    rng = np.random.default_rng(3)
    weights = rng.normal(0, 0.05, N_FEATURES)
    model = CountModel(links=tuple(LINKS), n_taps=T, window_frames=20, mean=np.zeros(N_FEATURES),
                       scale=np.ones(N_FEATURES), weights=weights, bias=0.0, training={})
    door = np.zeros((L, T), bool)
    door[:, 40:52] = True  # what a door's swing reaches on every link
    quiet = rng.uniform(0.0, 0.02, (L, T))
    swinging = quiet.copy()
    swinging[:, 40:52] += 0.5
    assert abs(model.logit(swinging) - model.logit(quiet)) > 0.1  # seen: the door changes the answer
    masked = model.ignoring(door)
    assert masked.logit(swinging) == pytest.approx(masked.logit(quiet), abs=1e-9)  # left out: it does not
    assert model.ignoring(None) is model and model.ignoring(np.zeros((L, T), bool)) is model
    with pytest.raises(CountModelError, match="ignored taps must be"):
        model.ignoring(np.ones((3, 3), bool))
    counter = PeopleCounter(model, PeopleSettings(min_window_frames=1), ignored=door)
    for _ in range(5):
        counter.update(quiet.astype(np.float32), True)
    p = counter.probability
    for _ in range(25):
        counter.update(swinging.astype(np.float32), True)
    assert counter.probability == pytest.approx(p, abs=1e-6)
