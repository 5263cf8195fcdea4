"""CIR_REPORT payloads as numpy records: many reports read at once, without a message object each.

The gateway receives 560 CIR_REPORTs a second. Decoding each into a `CirReport` (a struct unpack,
a frozen dataclass of sixteen fields, an (N, 2) array copied out of the frame) and converting it
again into the ring buffer's arrays was most of the acquisition's CPU. A payload of the standard
window length has a fixed layout, so the gateway copies its bytes, as they are, into a
preallocated array of `record_dtype(n_taps)` records and reads every field of every link of a
superframe in a few vectorised steps when the superframe is released.

Both views come from the message dictionary's CIR_REPORT layout (`registry.BY_TYPE`), so they
cannot drift from PROTOCOL.md: `tests/protocol/test_cir_records.py` holds them to the codec's
`CirReport`, field by field.
"""

from __future__ import annotations

import struct
from functools import lru_cache

import numpy as np

from pcc.firmware_protocol.wire.messages import MsgType
from pcc.firmware_protocol.wire.registry import BY_TYPE

_LAYOUT = BY_TYPE[MsgType.CIR_REPORT].layout
HEAD_BYTES = _LAYOUT.head_bytes
TAP_BYTES = _LAYOUT.variable.item_bytes
_NUMPY = {"u8": "u1", "u16": "<u2", "u32": "<u4", "i16": "<i2"}
_OFFSETS = {name: offset for offset, _, name in _LAYOUT.rows()}
_TYPES = {name: wire for _, wire, name in _LAYOUT.rows()}


def _route_struct(fields: tuple[tuple[str, str], ...]) -> struct.Struct:
    """A struct that reads the named fields (in wire order) and skips the bytes between them."""
    fmt, at = "<", 0
    for name, code in fields:
        if _OFFSETS[name] > at:
            fmt += f"{_OFFSETS[name] - at}x"
        fmt += code
        at = _OFFSETS[name] + struct.calcsize("<" + code)
    return struct.Struct(fmt)


#: (superframe_seq, tx_id, rx_id, flags, n_taps) of one payload: what routes a report, in one unpack
ROUTE = _route_struct((("superframe_seq", "I"), ("tx_id", "B"), ("rx_id", "B"), ("flags", "B"), ("n_taps", "H")))


def payload_bytes(n_taps: int) -> int:
    """Bytes of a CIR_REPORT payload with `n_taps` taps (the frame adds FRAME_OVERHEAD_BYTES)."""
    return HEAD_BYTES + TAP_BYTES * n_taps


@lru_cache(maxsize=8)
def record_dtype(n_taps: int) -> np.dtype:
    """One payload with `n_taps` taps as a numpy record: every field of the layout under its own
    name (the 40-bit `rx_timestamp` as `rx_timestamp_lo` u32 and `rx_timestamp_hi` u8), `n_taps`,
    and `taps` (n_taps, 2) int16 (real, imaginary)."""
    names, formats, offsets = [], [], []
    for offset, wire, name in _LAYOUT.rows():
        if name == "rx_timestamp":  # u40: low 32 bits, then the high byte
            names += ["rx_timestamp_lo", "rx_timestamp_hi"]
            formats += ["<u4", "u1"]
            offsets += [offset, offset + 4]
        else:
            names.append(name)
            formats.append(_NUMPY[wire])
            offsets.append(offset)
    names.append("taps")
    formats.append(("<i2", (n_taps, 2)))
    offsets.append(HEAD_BYTES)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": payload_bytes(n_taps)})


def rx_timestamps(records: np.ndarray) -> np.ndarray:
    """The 40-bit RX timestamps of `records` as uint64."""
    return records["rx_timestamp_lo"].astype(np.uint64) | (records["rx_timestamp_hi"].astype(np.uint64) << np.uint64(32))


def field(records: np.ndarray, name: str) -> np.ndarray:
    """A field of the CIR_REPORT layout by its PROTOCOL.md name, for every record."""
    if name == "rx_timestamp":
        return rx_timestamps(records)
    if name not in _TYPES:
        raise KeyError(name)
    return records[name]


__all__ = ["HEAD_BYTES", "ROUTE", "TAP_BYTES", "field", "payload_bytes", "record_dtype", "rx_timestamps"]
