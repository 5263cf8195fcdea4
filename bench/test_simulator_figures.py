"""The simulator's README figures, printed by `make bench`: calibration against the real DW1000
captures, the passive-signal share per person and the foot-PDR errors over 10 s."""

from __future__ import annotations

import pytest

from pcc.simulator.calibration import REAL_DIR, comparison_table, load_real, los_stats, shape_rms, simulated
from pcc.simulator.stats import passive_signal, pdr_errors
from tests.support.require import require


@pytest.mark.slow
def test_print_calibration_table():
    require("real-dw1000", (REAL_DIR / "4.55m_los_c3.csv").exists(), f"the real DW1000 captures, expected at {REAL_DIR}")
    real, sim = los_stats(load_real()), los_stats(simulated(frames=200))
    print("\n" + comparison_table(real, sim))
    assert shape_rms(real, sim) < 0.15


@pytest.mark.slow
def test_print_passive_signal_and_pdr_errors():
    print("\n| person | passive median complex (dB) | passive median magnitude (dB) | PDR 10 s error vs foot / body (m) |")
    for person in ("P0", "P1", "P2"):
        p = passive_signal(person, seconds=60.0, seed=0)
        e = pdr_errors(person, minutes=5.0, seed=0)
        print(f"| {person} | {p.complex_db:.1f} | {p.magnitude_db:.1f} | {e['foot_median_m']:.2f} / {e['body_median_m']:.2f} |")
        assert -30.0 <= p.complex_db <= -8.0
