"""Physical and DW1000 constants, in one place so every module and test quotes the same numbers."""

from __future__ import annotations

from pcc.constants import (  # noqa: F401 - re-exported
    BANDWIDTH_HZ,
    FP_INDEX_SCALE,
    SPEED_OF_LIGHT_MPS,
    TAP_PERIOD_NS,
    WINDOW_TAPS,
)

#: DW1000 channel 3 centre frequency (DW1000 User Manual v2.18, table 34).
CARRIER_HZ = 4_492.8e6
#: Accumulator length at 64 MHz PRF.
ACCUMULATOR_TAPS = 1016
WAVELENGTH_M = SPEED_OF_LIGHT_MPS / CARRIER_HZ
