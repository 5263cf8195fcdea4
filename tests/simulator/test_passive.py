"""The passive signal is as weak as in reality: the person's share of the window energy."""

from __future__ import annotations

import pytest

from pcc.simulator.stats import passive_signal


@pytest.mark.parametrize("person", ["P0", "P1", "P2"])
def test_passive_signal_is_weak_but_there(person):
    r = passive_signal(person, seconds=15.0, seed=2)
    print(f"{person}: median energy of (CIR - empty-room CIR) re CIR {r.complex_db:.1f} dB "
          f"(p10 {r.complex_p10_db:.1f}, p90 {r.complex_p90_db:.1f}); magnitudes {r.magnitude_db:.1f} dB")
    assert -30.0 <= r.complex_db <= -8.0
    # the network sees magnitudes: weaker still, but not gone
    assert -40.0 <= r.magnitude_db <= r.complex_db + 1.0
