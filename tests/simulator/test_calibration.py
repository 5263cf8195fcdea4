"""The simulator's line-of-sight windows against real DW1000 captures (../shared/real-dw1000/)."""

from __future__ import annotations

import pytest

from pcc.simulator.calibration import REAL_DIR, comparison_table, load_real, los_stats, shape_rms, simulated
from tests.support.require import require_mark

pytestmark = require_mark("real-dw1000", (REAL_DIR / "4.55m_los_c3.csv").exists(),
                          f"the real DW1000 captures, expected at {REAL_DIR}")


@pytest.fixture(scope="module")
def both():
    return los_stats(load_real()), los_stats(simulated(frames=60, seed=1))


def test_real_captures_are_what_their_readme_says():
    w = load_real()
    assert w.mag.shape == (220, 90)
    real = los_stats(w)
    assert 40.0 <= real.peak_to_noise_db <= 50.0
    assert 1.0 <= real.peak_after_fp_taps <= 3.0  # "a couple of taps after the first path"
    assert real.rxpacc == pytest.approx(118, abs=1)


def test_simulated_line_of_sight_windows_look_like_real_ones(both):
    real, sim = both
    print("\n" + comparison_table(real, sim))
    assert abs(sim.peak_after_fp_taps - real.peak_after_fp_taps) < 0.5
    assert abs(sim.peak_after_fp_std_taps - real.peak_after_fp_std_taps) < 0.6
    assert abs(sim.main_lobe_taps - real.main_lobe_taps) < 1.5
    assert abs(sim.peak_to_noise_db - real.peak_to_noise_db) < 3.0
    assert abs(sim.peak_acc / real.peak_acc - 1.0) < 0.25
    assert abs(sim.std_noise_acc / real.std_noise_acc - 1.0) < 0.25
    assert abs(sim.rxpacc - real.rxpacc) < 2.0
    assert abs(sim.tail_level_db - real.tail_level_db) < 6.0
    assert sim.tail_slope_db_per_ns < 0 and abs(sim.tail_slope_db_per_ns - real.tail_slope_db_per_ns) < 0.3
    assert shape_rms(real, sim) < 0.15
