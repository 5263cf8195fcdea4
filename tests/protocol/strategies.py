"""Hypothesis strategies: any valid message of the protocol."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from pcc.firmware_protocol.wire import messages as m

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
u64 = st.integers(0, 2**64 - 1)


@st.composite
def taps(draw, max_taps: int = 120):
    n = draw(st.integers(0, max_taps))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["small", "full", "edge"]))
    if kind == "small":
        v = rng.integers(-300, 300, size=(n, 2))
    elif kind == "full":
        v = rng.integers(-32768, 32768, size=(n, 2))
    else:
        v = rng.choice(np.array([-32768, -1, 0, 1, 32767, 0x5AA5 - 65536, 0x5AA5]), size=(n, 2))
    return v.astype(np.int16)


cir_reports = st.builds(
    m.CirReport,
    superframe_seq=u32, tx_id=u8, rx_id=u8, rx_timestamp=st.integers(0, 2**40 - 1), fp_index=u16,
    fp_ampl1=u16, fp_ampl2=u16, fp_ampl3=u16, cir_pwr=u16, rxpacc=u16, rxpacc_nosat=u16,
    std_noise=u16, lde_threshold=u16, window_start_tap=u16, flags=u8, taps=taps(),
)
slots = st.builds(m.Slot, tx_node=u8, offset_us=u32, report=st.booleans())

BY_CLASS = {
    m.Hello: st.builds(m.Hello, seq=u16, protocol_major=u8, protocol_minor=u8),
    m.Info: st.builds(m.Info, seq=u16, protocol_major=u8, protocol_minor=u8, node_id=u8,
                      role=st.sampled_from(m.Role), fw_major=u8, fw_minor=u8, fw_patch=u8, device_id=u32,
                      max_taps=u16, eui64=u64),
    m.Config: st.builds(m.Config, seq=u16, channel=u8, prf_mhz=u8, preamble_length=u16, data_rate_kbps=u16,
                        preamble_code=u8, sfd_mode=u8, cir_taps=u16, taps_before_fp=u16),
    m.Schedule: st.builds(m.Schedule, seq=u16, superframe_period_us=u32, report_offset_us=u32,
                          slots=st.lists(slots, max_size=32).map(tuple)),
    m.Sync: st.builds(m.Sync, superframe_seq=u32, gateway_time_us=u64),
    m.Start: st.builds(m.Start, seq=u16),
    m.Stop: st.builds(m.Stop, seq=u16),
    m.CirReport: cir_reports,
    m.Status: st.builds(m.Status, uptime_ms=u32, state=st.sampled_from(m.NodeState), tx_count=u32, rx_count=u32,
                        rx_error_count=u32, overrun_count=u32, report_count=u32, sync_count=u32,
                        temperature_cdeg=st.integers(-32768, 32767), supply_mv=u16),
    m.Ack: st.builds(m.Ack, seq=u16, cmd_type=u8),
    m.Nack: st.builds(m.Nack, seq=u16, cmd_type=u8, code=st.sampled_from(m.NackCode), detail=u16),
}
"""One strategy per registered message class (tests/protocol/test_registry.py checks it covers all)."""

messages = st.one_of(*BY_CLASS.values())
