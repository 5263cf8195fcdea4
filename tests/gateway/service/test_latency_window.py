"""The latency windows behind /health's p50 and p99: the last N values, their percentiles as numpy's."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.gateway.service.pipeline.latency import MillisecondsWindow


def test_an_empty_window_has_no_percentiles():
    w = MillisecondsWindow(4)
    assert len(w) == 0 and w.percentiles() == (None, None)
    assert w.values().size == 0


def test_the_window_keeps_the_last_values_and_their_percentiles():
    rng = np.random.default_rng(0)
    values = rng.exponential(5.0, 2500)
    w = MillisecondsWindow(2000)
    for v in values[:700]:
        w.append(v)
    assert len(w) == 700
    assert w.percentiles() == tuple(round(float(p), 3) for p in np.percentile(values[:700], [50, 99]))
    for v in values[700:]:
        w.append(v)
    assert len(w) == 2000
    np.testing.assert_array_equal(w.values(), values[-2000:])  # oldest first, after wrapping
    assert w.percentiles((50, 90, 99), digits=2) == tuple(round(float(p), 2)
                                                          for p in np.percentile(values[-2000:], [50, 90, 99]))


def test_a_window_holds_at_least_one_value():
    with pytest.raises(ValueError, match="at least one"):
        MillisecondsWindow(0)
