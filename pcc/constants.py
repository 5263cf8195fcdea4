"""What every stage of the data flow shares: the mesh's links, the CIR window, the superframe rate.

The simulator, the protocol, the gateway and the models all quote these; changing one here changes
it everywhere (ARCHITECTURE.md, "Constants"). Figures particular to one stage (the simulator's
physics, the protocol's framing) stay in that stage's own constants.
"""

from __future__ import annotations

#: Channel 3 bandwidth (DW1000 User Manual v2.18, table 34); the 64 MHz PRF accumulator samples at
#: twice this rate.
BANDWIDTH_HZ = 499.2e6
#: In vacuum (and, to 0.03 %, in air): path lengths to delays.
SPEED_OF_LIGHT_MPS = 299_792_458.0
#: Accumulator tap period: 1 / (2 x 499.2 MHz) = 1.0016 ns (DW1000 User Manual 7.2.37).
TAP_PERIOD_NS = 1e9 / (2.0 * BANDWIDTH_HZ)
#: FP_INDEX is 10.6 fixed point: accumulator taps x 64.
FP_INDEX_SCALE = 64
#: Samples per window the mesh reports for each link (docs/contract.md: `cir` is (N, L, 90)).
WINDOW_TAPS = 90
#: The window index of the tap at floor(FP_INDEX / 64): the taps before it show the noise floor and
#: a first path that LDE placed late (docs/contract.md `first_path_tap`).
FIRST_PATH_TAP = 5
#: Superframes (one CIR of every link) per second.
SUPERFRAME_RATE_HZ = 40.0
#: Nodes of the paper's mesh: 0-3 transceivers, 4-5 receivers.
N_NODES = 6
#: The paper's 14 links, tx-rx, in the order of the dataset's axis 1: the 6 transceiver pairs, then
#: the 8 transceiver -> receiver links.
LINKS: tuple[str, ...] = (
    "0-1", "0-2", "0-3", "1-2", "1-3", "2-3",
    "0-4", "0-5", "1-4", "1-5", "2-4", "2-5", "3-4", "3-5",
)  # fmt: skip
