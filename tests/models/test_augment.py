"""Training augmentation: seeded, bounded, and each kind does what its name says."""

import numpy as np
import pytest

from pcc.models.augment import Augmenter, parse_augment


def _x(n=64, links=3, taps=90, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, 0.5, size=(n, links, taps)).astype(np.float16)


def test_parse_keeps_canonical_order_and_refuses_unknown_kinds():
    assert parse_augment("noise, gain") == ["gain", "noise"]
    assert parse_augment("") == [] and parse_augment(None) == []
    with pytest.raises(ValueError, match="unknown augmentation warp"):
        parse_augment("gain,warp")


def test_each_kind_changes_the_batch_as_named_and_stays_in_range():
    x = _x()
    gain = Augmenter(["gain"], seed=1)(x)
    ratio = gain / np.maximum(x.astype(np.float32), 1e-6)
    # one factor per link and frame, about 1 dB
    assert np.allclose(ratio, ratio[..., :1], rtol=1e-2, atol=1e-3)
    assert 0.05 < np.std(20 * np.log10(ratio[..., 0])) < 2.0
    shifted = Augmenter(["shift"], seed=1)(x)
    xf = x.astype(np.float32)
    same = [np.array_equal(shifted[i, j], xf[i, j]) or np.array_equal(shifted[i, j, 1:], xf[i, j, :-1])
            or np.array_equal(shifted[i, j, :-1], xf[i, j, 1:]) for i in range(len(x)) for j in range(x.shape[1])]
    assert all(same) and not np.array_equal(shifted, xf)
    noisy = Augmenter(["noise"], seed=1)(x)
    assert 0 < np.abs(noisy - xf).mean() < 0.02
    for out in (gain, shifted, noisy, Augmenter(["gain", "shift", "noise"], seed=1)(x)):
        assert out.dtype == np.float32 and out.min() >= 0 and out.max() <= 1.0


def test_augmentation_is_seeded_and_leaves_its_input_alone():
    x = _x()
    before = x.copy()
    a, b = Augmenter(["gain", "shift", "noise"], seed=3), Augmenter(["gain", "shift", "noise"], seed=3)
    np.testing.assert_array_equal(a(x), b(x))
    np.testing.assert_array_equal(x, before)
    assert not Augmenter([], seed=0) and np.array_equal(Augmenter([], seed=0)(x), x.astype(np.float32))
