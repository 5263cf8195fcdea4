"""The messages of the gateway <-> node serial protocol (PROTOCOL.md, "Messages").

One frozen dataclass per message; field names and units follow PROTOCOL.md exactly, so a firmware
engineer reading the spec and a Python engineer reading this module see the same words. Values
are kept as the DW1000 reports them (raw registers: FP_INDEX in 10.6 fixed point, RXPACC before
correction); conversions live in `pcc.firmware_protocol.wire.dw1000`, in one place.

Every command from the gateway except SYNC starts with a 16-bit `seq`; the node answers it with
ACK/NACK (or INFO for HELLO) carrying the same `seq`, which is how the gateway matches answers to
retransmitted commands.

Each message is registered with its TYPE and its wire layout by the `message` decorator
(`registry.py`): the (name, codec) pairs read like the PROTOCOL.md section 5 table, in wire order,
and are all the codec knows about the message.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from pcc.firmware_protocol.wire.layout import (
    I16,
    U8,
    U16,
    U32,
    U40,
    U64,
    Bit0,
    Enum,
    Int16Pairs,
    Layout,
    Records,
    Reserved,
)
from pcc.firmware_protocol.wire.registry import message

PROTOCOL_MAJOR = 1
PROTOCOL_MINOR = 1  # 1.1: CirFlags.FINAL (PROTOCOL.md 3.4)
FINAL_SINCE_MINOR = 1  # nodes announcing an older minor never set FINAL
DW1000_DEVICE_ID = 0xDECA0130
MAX_TAPS = 1016  # accumulator length at 64 MHz PRF (992 at 16 MHz)
MAX_SLOTS = 32  # SCHEDULE n_slots, 1 ... 32


class MsgType(IntEnum):
    """Frame TYPE byte. 0x01-0x7F: gateway -> node, 0x80-0xFF: node -> gateway."""

    HELLO = 0x01
    CONFIG = 0x02
    SCHEDULE = 0x03
    SYNC = 0x04
    START = 0x05
    STOP = 0x06
    INFO = 0x81
    CIR_REPORT = 0x82
    STATUS = 0x83
    ACK = 0x84
    NACK = 0x85


class Role(IntEnum):
    TRANSCEIVER = 0
    RECEIVER = 1


class NodeState(IntEnum):
    IDLE = 0  # after reset: answers HELLO, takes CONFIG / SCHEDULE
    CONFIGURED = 1  # CONFIG and SCHEDULE applied, START accepted
    RUNNING = 2  # acts on SYNC


class NackCode(IntEnum):
    """Why a node refused a command (NACK `code`); `detail` says which field where it applies."""

    BAD_LENGTH = 1  # payload shorter than the command's layout
    BAD_PARAMETER = 2  # a field out of range; detail = field number (PROTOCOL.md tables, from 0)
    NOT_CONFIGURED = 3  # START before CONFIG and SCHEDULE
    BUSY = 4  # CONFIG or SCHEDULE while running (STOP first)
    VERSION_MISMATCH = 5  # command needs a protocol major the node does not speak
    UNKNOWN_COMMAND = 6  # a well-formed frame of a type the node does not know
    SCHEDULE_CONFLICT = 7  # no slots or too many, offsets not increasing or beyond the period, own slot reported


class CirFlags(IntEnum):
    """Bits of CirReport.flags."""

    SATURATED = 0x01  # at least one I or Q value was clipped to the int16 range
    LDE_ERROR = 0x02  # the chip's leading-edge detection failed (LDEERR); fp_index is not meaningful
    RXPACC_SATURATED = 0x04  # informational: RXPACC != RXPACC_NOSAT
    FINAL = 0x08  # protocol 1.1: the node's last CIR_REPORT of this superframe (PROTOCOL.md 3.4)


class Message:
    """Base of every protocol message (each a frozen dataclass registered with its layout)."""

    __slots__ = ()


_ACK_NACK = (MsgType.ACK, MsgType.NACK)


@message(MsgType.HELLO, ("seq", U16), ("protocol_major", U8), ("protocol_minor", U8), answer=(MsgType.INFO,))
@dataclass(frozen=True)
class Hello(Message):
    """Gateway -> node: who are you? Sent on connect and until INFO arrives."""

    seq: int
    protocol_major: int = PROTOCOL_MAJOR
    protocol_minor: int = PROTOCOL_MINOR


@message(
    MsgType.INFO, ("seq", U16), ("protocol_major", U8), ("protocol_minor", U8), ("node_id", U8),
    ("role", Enum("B", Role, strict=True)), ("fw_major", U8), ("fw_minor", U8), ("fw_patch", U8), (None, Reserved(1)),
    ("device_id", U32), ("max_taps", U16), ("eui64", U64),
)
@dataclass(frozen=True)
class Info(Message):
    """Node -> gateway: the answer to HELLO. Its layout never changes between protocol versions."""

    seq: int
    protocol_major: int
    protocol_minor: int
    node_id: int
    role: Role
    fw_major: int
    fw_minor: int
    fw_patch: int
    device_id: int = DW1000_DEVICE_ID
    max_taps: int = MAX_TAPS
    eui64: int = 0


@message(
    MsgType.CONFIG, ("seq", U16), ("channel", U8), ("prf_mhz", U8), ("preamble_length", U16), ("data_rate_kbps", U16),
    ("preamble_code", U8), ("sfd_mode", U8), ("cir_taps", U16), ("taps_before_fp", U16), answer=_ACK_NACK,
)
@dataclass(frozen=True)
class Config(Message):
    """Gateway -> node: radio and CIR-window settings (DW1000 terms, see PROTOCOL.md)."""

    seq: int
    channel: int = 3  # 1, 2, 3, 4, 5, 7
    prf_mhz: int = 64  # 16 or 64
    preamble_length: int = 128  # symbols: 64, 128, 256, 512, 1024, 1536, 2048, 4096
    data_rate_kbps: int = 6800  # 110, 850, 6800
    preamble_code: int = 9  # 1..24
    sfd_mode: int = 0  # 0 IEEE standard, 1 Decawave non-standard
    cir_taps: int = 90  # window length in accumulator taps, 1..MAX_TAPS
    taps_before_fp: int = 10  # window starts this many taps before floor(FP_INDEX / 64)


@dataclass(frozen=True)
class Slot:
    """One TX slot of the superframe, relative to SYNC receipt."""

    tx_node: int
    offset_us: int
    report: bool  # the node this SCHEDULE goes to reports this slot's CIR


@message(
    MsgType.SCHEDULE, ("seq", U16), ("superframe_period_us", U32), ("report_offset_us", U32),
    ("slots", Records(Layout(Slot, (("tx_node", U8), ("report", Bit0()), ("offset_us", U32))), count_name="n_slots",
                       max_items=MAX_SLOTS)),
    answer=_ACK_NACK,
)
@dataclass(frozen=True)
class Schedule(Message):
    """Gateway -> node: the superframe's slot table. Offsets are the same for every node; the
    `report` flags are the recipient's own (PROTOCOL.md 3.4)."""

    seq: int
    superframe_period_us: int
    report_offset_us: int  # reports start no earlier than this after SYNC
    slots: tuple[Slot, ...] = ()


@message(MsgType.SYNC, ("superframe_seq", U32), ("gateway_time_us", U64))
@dataclass(frozen=True)
class Sync(Message):
    """Gateway -> node: start superframe `superframe_seq` now. Never acknowledged, never repeated."""

    superframe_seq: int
    gateway_time_us: int  # Unix microseconds when the gateway sent it (for logs and latency)


@message(MsgType.START, ("seq", U16), answer=_ACK_NACK)
@dataclass(frozen=True)
class Start(Message):
    seq: int


@message(MsgType.STOP, ("seq", U16), answer=_ACK_NACK)
@dataclass(frozen=True)
class Stop(Message):
    seq: int


_INT16 = np.dtype(np.int16)


def _taps_eq(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b))


@message(
    MsgType.CIR_REPORT, ("superframe_seq", U32), ("tx_id", U8), ("rx_id", U8), ("rx_timestamp", U40()),
    ("fp_index", U16), ("fp_ampl1", U16), ("fp_ampl2", U16), ("fp_ampl3", U16), ("cir_pwr", U16), ("rxpacc", U16),
    ("rxpacc_nosat", U16), ("std_noise", U16), ("lde_threshold", U16), ("window_start_tap", U16), ("flags", U8),
    ("taps", Int16Pairs()),  # n_taps u16, then N x (i16 real, i16 imaginary)
)
@dataclass(frozen=True, eq=False)
class CirReport(Message):
    """Node -> gateway: one received frame's accumulator window and the chip's diagnostics.

    `taps` is an (N, 2) int16 array of (real, imaginary) accumulator values exactly as read from
    register 0x25; `window_start_tap` is the accumulator index of taps[0]. Never retransmitted:
    `superframe_seq` lets the gateway count the ones that never came.
    """

    superframe_seq: int
    tx_id: int
    rx_id: int
    rx_timestamp: int  # 40-bit DW1000 RX_STAMP, units of 1/(128 * 499.2 MHz) = 15.65 ps
    fp_index: int  # FP_INDEX register, 10.6 fixed point accumulator taps
    fp_ampl1: int  # magnitude at floor(fp_index/64) + 3
    fp_ampl2: int  # ... + 2
    fp_ampl3: int  # ... + 1
    cir_pwr: int
    rxpacc: int
    rxpacc_nosat: int
    std_noise: int
    lde_threshold: int
    window_start_tap: int
    flags: int
    taps: np.ndarray = field(repr=False)  # (N, 2) int16

    def __post_init__(self) -> None:
        taps = self.taps
        if type(taps) is np.ndarray and taps.dtype == _INT16 and taps.ndim == 2 and taps.shape[1] == 2:
            return  # already (N, 2) int16, as the decoder makes it: the hot path, nothing to convert
        taps = np.asarray(taps)
        if np.iscomplexobj(taps):  # a complex window: round and clip like the chip's registers
            iq = np.rint(np.stack([taps.real, taps.imag], axis=-1).reshape(-1, 2))
            taps = np.clip(iq, -32768, 32767).astype(np.int16)
        elif taps.dtype != np.int16 or taps.ndim != 2 or taps.shape[1] != 2:
            if taps.size and (np.any(taps < -32768) or np.any(taps > 32767)):
                raise ValueError("CirReport taps must fit int16; use CirReport.from_complex to saturate")
            taps = np.ascontiguousarray(taps, dtype=np.int16).reshape(-1, 2)
        object.__setattr__(self, "taps", taps)

    @property
    def n_taps(self) -> int:
        return int(self.taps.shape[0])

    @property
    def cir(self) -> np.ndarray:
        """The window as complex64 accumulator values (I + jQ)."""
        t = self.taps.astype(np.float32)
        return (t[:, 0] + 1j * t[:, 1]).astype(np.complex64)

    @classmethod
    def from_complex(cls, cir: np.ndarray, **fields) -> CirReport:
        """Build from a complex window, rounding and clipping to int16 like the chip's registers."""
        c = np.asarray(cir)
        iq = np.stack([c.real, c.imag], axis=-1)
        clipped = np.clip(np.rint(iq), -32768, 32767)
        flags = int(fields.pop("flags", 0))
        if np.any(clipped != np.rint(iq)):
            flags |= CirFlags.SATURATED
        return cls(flags=flags, taps=clipped.astype(np.int16), **fields)

    def _key(self) -> tuple:
        return tuple(getattr(self, n) for n in _CIR_SCALARS)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CirReport):
            return NotImplemented
        return self._key() == other._key() and _taps_eq(self.taps, other.taps)

    def __hash__(self) -> int:
        return hash((self._key(), self.taps.tobytes()))


_CIR_SCALARS = (
    "superframe_seq", "tx_id", "rx_id", "rx_timestamp", "fp_index", "fp_ampl1", "fp_ampl2",
    "fp_ampl3", "cir_pwr", "rxpacc", "rxpacc_nosat", "std_noise", "lde_threshold",
    "window_start_tap", "flags",
)


@message(
    MsgType.STATUS, ("uptime_ms", U32), ("state", Enum("B", NodeState)), ("tx_count", U32), ("rx_count", U32),
    ("rx_error_count", U32), ("overrun_count", U32), ("report_count", U32), ("sync_count", U32),
    ("temperature_cdeg", I16), ("supply_mv", U16),
)
@dataclass(frozen=True)
class Status(Message):
    """Node -> gateway: heartbeat, at least once a second, whatever the state."""

    uptime_ms: int
    state: NodeState
    tx_count: int  # UWB frames transmitted
    rx_count: int  # UWB frames received with good CRC
    rx_error_count: int  # PHR / CRC / SFD-timeout errors on the radio
    overrun_count: int  # reports dropped because the serial TX buffer was full
    report_count: int  # CIR_REPORTs queued for the serial link
    sync_count: int  # SYNCs acted on
    temperature_cdeg: int  # 0.01 degC, signed
    supply_mv: int


@message(MsgType.ACK, ("seq", U16), ("cmd_type", U8))
@dataclass(frozen=True)
class Ack(Message):
    seq: int
    cmd_type: int


@message(MsgType.NACK, ("seq", U16), ("cmd_type", U8), ("code", Enum("B", NackCode)), ("detail", U16))
@dataclass(frozen=True)
class Nack(Message):
    seq: int
    cmd_type: int
    code: NackCode
    detail: int = 0


__all__ = [
    "Ack", "CirFlags", "CirReport", "Config", "DW1000_DEVICE_ID", "FINAL_SINCE_MINOR", "Hello", "Info", "MAX_SLOTS", "MAX_TAPS",
    "Message", "MsgType", "Nack", "NackCode", "NodeState", "PROTOCOL_MAJOR", "PROTOCOL_MINOR",
    "Role", "Schedule", "Slot", "Start", "Status", "Stop", "Sync",
]
