"""The PDR distance sampler against a hand-computed example, and its window and weights."""

import numpy as np
import pytest

from pcc.models.distances import DistanceError, PairSampler, beta_weight, cumulative_displacement


def test_cumulative_displacement_by_hand():
    # 1 s steps; velocity (1, 0) then (1, 0) then (0, 2) then (0, 2)
    t = np.array([0.0, 1.0, 2.0, 3.0])
    v = np.array([[1, 0], [1, 0], [0, 2], [0, 2]], float)
    p = cumulative_displacement(t, v)
    # trapezoids: 0 -> (1,0) -> (1.5,1) -> (1.5,3)
    np.testing.assert_allclose(p, [[0, 0], [1, 0], [1.5, 1], [1.5, 3]])


def test_pair_distances_match_hand_computed_values_and_stay_in_window():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    v = np.array([[1, 0], [1, 0], [0, 2], [0, 2]], float)
    sampler = PairSampler(t, v, window_s=2.0, beta_tau_s=1.0, seed=0)
    # hand values: d(0,2) = |(1.5, 1)| = sqrt(3.25), d(1,3) = |(0.5, 3)| = sqrt(9.25), d(0,1) = 1
    expected = {(0, 1): 1.0, (0, 2): np.sqrt(3.25), (1, 3): np.sqrt(9.25), (2, 3): 2.0, (1, 2): np.sqrt(1.25)}
    seen = set()
    for _ in range(50):
        b = sampler.pairs(np.array([0, 1, 2, 3]))
        assert (b.n != b.k).all() and (b.dt_s <= 2.0).all()
        for n, k, d, dt, beta in zip(b.n, b.k, b.distance_m, b.dt_s, b.beta, strict=True):
            key = (min(n, k), max(n, k))
            assert key != (0, 3)  # 3 s apart: outside the window
            assert d == pytest.approx(expected[key], rel=1e-6)
            assert beta == pytest.approx(1 / (1 + dt**2))
            seen.add(key)
    assert seen == set(expected)  # every in-window pair gets drawn


def test_beta_favours_short_spans():
    w = beta_weight(np.array([0.0, 5.0, 10.0]), tau_s=5.0)
    np.testing.assert_allclose(w, [1.0, 0.5, 0.2])


def test_sampler_is_uniform_within_the_window_and_seeded():
    t = np.arange(4000) / 40.0
    v = np.tile([[1.0, 0.0]], (4000, 1))
    a = PairSampler(t, v, window_s=10.0, seed=3).batch(20000)
    b = PairSampler(t, v, window_s=10.0, seed=3).batch(20000)
    np.testing.assert_array_equal(a.k, b.k)
    # straight line at 1 m/s: distance equals the time span
    np.testing.assert_allclose(a.distance_m, a.dt_s, atol=1e-3)
    inner = (a.n > 400) & (a.n < 3600)
    hist, _ = np.histogram(a.dt_s[inner], bins=10, range=(0, 10))
    assert hist.min() > 0.8 * hist.mean()


@pytest.mark.parametrize(
    ("t", "v", "message"),
    [
        ([0.0, 1.0, 1.0], [[0, 0]] * 3, "strictly increasing"),
        ([0.0, 1.0], [[0, np.nan], [0, np.nan]], "NaN in every frame"),
        ([0.0], [[0, 0]], "at least two"),
        ([0.0, 100.0], [[0, 0], [0, 0]], "no two frames"),
    ],
)
def test_bad_velocity_or_times_raise(t, v, message):
    with pytest.raises(DistanceError, match=message):
        PairSampler(np.array(t), np.array(v, float), window_s=10.0)


def test_pairs_never_cross_a_pdr_gap():
    t = np.arange(200) / 10.0
    v = np.tile([[1.0, 0.0]], (200, 1))
    v[100:110] = np.nan  # a one-second gap in the PDR
    sampler = PairSampler(t, v, window_s=5.0, seed=0)
    b = sampler.batch(20000)
    assert not np.isin(b.n, np.arange(100, 110)).any() and not np.isin(b.k, np.arange(100, 110)).any()
    assert ((b.n < 100) == (b.k < 100)).all()
    np.testing.assert_allclose(b.distance_m, b.dt_s, atol=1e-5)
    with pytest.raises(DistanceError, match="non-finite"):
        cumulative_displacement(t, v)
