"""Bytes <-> messages: the framing of PROTOCOL.md and a streaming decoder that never raises.

Frame (all integers little-endian)::

    0  SOF0  0xA5
    1  SOF1  0x5A
    2  TYPE  u8      MsgType
    3  LEN   u16     payload length in bytes, 0..MAX_PAYLOAD
    5  HCRC  u8      CRC-8/SMBUS over TYPE, LEN (bytes 2..4)
    6  PAYLOAD       LEN bytes
    6+LEN CRC u32    CRC-32/ISO-HDLC (zlib.crc32) over bytes 2 .. 5+LEN

The header check lets a receiver reject a corrupted LEN at once instead of waiting for up to
MAX_PAYLOAD bytes; after any bad candidate the decoder drops one byte and searches for the next
SOF, so a good frame that follows damaged bytes is never lost.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

from pcc.firmware_protocol.wire import messages  # noqa: F401 - importing it registers every message
from pcc.firmware_protocol.wire.layout import PayloadError
from pcc.firmware_protocol.wire.messages import MAX_SLOTS, Message, MsgType
from pcc.firmware_protocol.wire.registry import BY_CLASS, BY_TYPE, spec_of

SOF = b"\xa5\x5a"
HEADER_BYTES = 6
TRAILER_BYTES = 4
FRAME_OVERHEAD_BYTES = HEADER_BYTES + TRAILER_BYTES
MAX_PAYLOAD = 4160  # a 1016-tap CIR_REPORT (4098 bytes) with room for appended fields
MAX_FRAME = MAX_PAYLOAD + FRAME_OVERHEAD_BYTES


def _crc8_table() -> bytes:
    table = bytearray(256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return bytes(table)


_CRC8 = _crc8_table()


def crc8_smbus(data: bytes | bytearray | memoryview) -> int:
    """CRC-8/SMBUS: poly 0x07, init 0x00, no reflection, xorout 0x00; check("123456789") = 0xF4."""
    c = 0
    for b in data:
        c = _CRC8[c ^ b]
    return c


def crc32(data: bytes | bytearray | memoryview) -> int:
    """CRC-32/ISO-HDLC (zlib, Ethernet): poly 0x04C11DB7 reflected, init/xorout 0xFFFFFFFF;
    check("123456789") = 0xCBF43926."""
    return zlib.crc32(data) & 0xFFFFFFFF


# --- payloads: the message dictionary (registry.py) holds every layout ----------------------

PAYLOAD_BYTES: dict[MsgType, int] = {MsgType(t): spec.layout.head_bytes for t, spec in BY_TYPE.items()}
"""Fixed payload bytes per TYPE; SCHEDULE adds 6 per slot, CIR_REPORT 4 per tap."""

MSG_TYPE: dict[type, MsgType] = {cls: MsgType(spec.msg_type) for cls, spec in BY_CLASS.items()}

_CIR_REPORT_LAYOUT = BY_TYPE[MsgType.CIR_REPORT].layout

#: StreamDecoder's `raw` handlers: (view of the buffer, payload offset, payload length) -> taken
RawHandler = Callable[[memoryview, int, int], bool]


def cir_report_frame_bytes(n_taps: int) -> int:
    """Bytes on the wire for one CIR_REPORT of `n_taps` taps, framing included."""
    return FRAME_OVERHEAD_BYTES + _CIR_REPORT_LAYOUT.head_bytes + _CIR_REPORT_LAYOUT.variable.item_bytes * n_taps


def frame(msg_type: int, payload: bytes) -> bytes:
    """Wrap a payload in SOF, TYPE, LEN, HCRC and CRC; exposed for tests and raw tools."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes, at most {MAX_PAYLOAD}")
    head = struct.pack("<BH", msg_type, len(payload))
    body = head + bytes((crc8_smbus(head),)) + payload
    return SOF + body + struct.pack("<I", crc32(body))


_ENCODERS = {cls: (int(spec.msg_type), spec.layout.encode) for cls, spec in BY_CLASS.items()}


def encode(msg: Message) -> bytes:
    """One whole frame for `msg`. Raises ValueError for a field that does not fit its layout."""
    entry = _ENCODERS.get(type(msg))
    if entry is None:
        spec_of(msg)  # raises the TypeError that names what it got
    msg_type, encode_payload = entry
    try:
        payload = encode_payload(msg)
    except (struct.error, ValueError) as exc:
        raise ValueError(f"{type(msg).__name__}: a field is out of range ({exc})") from None
    return frame(msg_type, payload)


# --- decoding --------------------------------------------------------------------------------

_DECODERS = {t: spec.layout.decode for t, spec in BY_TYPE.items()}


def decode_payload(msg_type: int, payload: memoryview) -> Message:
    """Parse one payload with its TYPE's layout. Bytes beyond the layout are ignored (a newer
    minor version may append fields); a payload shorter than the layout raises
    PayloadError(length=True); an unknown TYPE raises KeyError."""
    try:
        return _DECODERS[msg_type](payload)
    except PayloadError as exc:
        raise PayloadError(f"{BY_TYPE[msg_type].name}: {exc}", length=exc.length) from None


@dataclass
class DecoderStats:
    """What the decoder saw; all counters only grow. Part of the API (gateway /health)."""

    frames_ok: int = 0  # frames with good CRCs that became messages
    bytes_in: int = 0
    bytes_skipped: int = 0  # bytes that were not part of a good frame
    header_errors: int = 0  # SOF found but HCRC wrong
    crc_errors: int = 0  # header good, frame CRC wrong
    length_errors: int = 0  # LEN over MAX_PAYLOAD, or payload shorter than its type's layout
    unknown_type: int = 0  # good frame of a TYPE this codec does not know (skipped whole)
    payload_errors: int = 0  # good frame whose payload breaks its layout (e.g. bad enum)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class StreamDecoder:
    """Feed it any chunks of a byte stream; it returns the messages of every good frame.

    Holds at most one incomplete frame (MAX_FRAME bytes) between calls, and never raises on
    any input: a damaged frame costs that frame only.
    """

    def __init__(self, on_unknown=None, on_short=None, raw: Mapping[int, RawHandler] | None = None) -> None:
        """`on_unknown(type, payload)` is called for each good frame of an unknown TYPE and
        `on_short(type, payload)` for one of a known TYPE whose payload is shorter than its layout
        (a node NACKs both); exceptions they raise are not caught.

        `raw`: TYPE -> handler(view, offset, length) for the frames its caller reads without a
        message object (the gateway's CIR reports, `pcc.firmware_protocol.wire.cir_records`). It
        sees a good frame's payload in place (`view[offset:offset + length]`, valid only during
        the call) and returns True when it took it; False sends the frame down the ordinary path
        (decoded, checked against its layout, counted) as if there were no handler. Framing, CRCs,
        resynchronisation and every counter are the same either way: a frame taken counts in
        `frames_ok`."""
        self._buf = bytearray()
        self.stats = DecoderStats()
        self._on_unknown = on_unknown
        self._on_short = on_short
        self._raw = dict(raw or {})

    @property
    def buffered_bytes(self) -> int:
        return len(self._buf)

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Message]:
        self.stats.bytes_in += len(chunk)
        buf = self._buf
        buf += chunk
        out: list[Message] = []
        stats = self.stats
        pos = 0
        n = len(buf)
        find = buf.find
        decoders = _DECODERS
        raw = self._raw
        view = memoryview(buf)  # released before the buffer is trimmed (a view pins its size)
        try:
            while True:
                i = find(SOF, pos)
                if i < 0:
                    # keep a trailing SOF0: it may be the start of a frame split across chunks
                    keep = 1 if n > pos and buf[n - 1] == SOF[0] else 0
                    stats.bytes_skipped += n - pos - keep
                    pos = n - keep
                    break
                stats.bytes_skipped += i - pos
                pos = i
                if n - i < HEADER_BYTES:
                    break
                mtype = buf[i + 2]
                length = buf[i + 3] | (buf[i + 4] << 8)
                if _CRC8[_CRC8[_CRC8[mtype] ^ buf[i + 3]] ^ buf[i + 4]] != buf[i + 5]:
                    stats.header_errors += 1
                    stats.bytes_skipped += 1
                    pos = i + 1
                    continue
                if length > MAX_PAYLOAD:
                    stats.length_errors += 1
                    stats.bytes_skipped += 1
                    pos = i + 1
                    continue
                end = i + HEADER_BYTES + length + TRAILER_BYTES
                if end > n:
                    break
                if zlib.crc32(view[i + 2 : end - 4]) != int.from_bytes(view[end - 4 : end], "little"):
                    stats.crc_errors += 1
                    stats.bytes_skipped += 1
                    pos = i + 1
                    continue
                handler = raw.get(mtype) if raw else None
                if handler is not None and handler(view, i + HEADER_BYTES, length):
                    stats.frames_ok += 1
                    pos = end
                    continue
                payload = bytes(view[i + HEADER_BYTES : end - 4])  # immutable: the buffer is trimmed below
                decode = decoders.get(mtype)
                if decode is None:
                    stats.unknown_type += 1
                    stats.bytes_skipped += end - i
                    if self._on_unknown is not None:
                        self._on_unknown(mtype, payload)
                    pos = end
                    continue
                try:
                    out.append(decode(memoryview(payload)))
                    stats.frames_ok += 1
                except PayloadError as exc:
                    if exc.length:
                        stats.length_errors += 1
                        if self._on_short is not None:
                            self._on_short(mtype, payload)
                    else:
                        stats.payload_errors += 1
                    stats.bytes_skipped += end - i
                except Exception:  # noqa: BLE001 - a good CRC with an impossible payload
                    stats.payload_errors += 1
                    stats.bytes_skipped += end - i
                pos = end
        finally:
            view.release()
        if pos:
            del buf[:pos]
        return out


def decode_all(data: bytes) -> list[Message]:
    """Decode a complete byte string (tests, files)."""
    return StreamDecoder().feed(data)


__all__ = [
    "DecoderStats", "FRAME_OVERHEAD_BYTES", "MAX_FRAME", "MAX_PAYLOAD", "MAX_SLOTS", "MSG_TYPE", "PAYLOAD_BYTES",
    "PayloadError", "RawHandler", "SOF", "StreamDecoder",
    "cir_report_frame_bytes", "crc32", "crc8_smbus", "decode_all", "decode_payload", "encode", "frame",
]
