"""Wire layouts: how a message dataclass sits in a payload, declared field by field.

A layout is the PROTOCOL.md section 5 table of one message written as code: an ordered list of
(field name, field codec) pairs in wire order. `Layout` compiles it once into one `struct.Struct`
for the fixed part plus a few fix-ups for the fields that are not one plain integer (a 40-bit
timestamp, an enum, a count-prefixed list), so decoding a message is one `unpack_from` and a
constructor call; plain layouts skip the fix-ups entirely. That is what keeps the table-driven
codec as fast as the hand-written one it replaced.

Variable parts (CIR taps, SCHEDULE slots) are field codecs too: their count sits in the fixed part
at the field's position, their items follow the fixed part. At most one per layout.

This module knows nothing of framing or of message types; `registry.py` ties a layout to a TYPE.
"""

from __future__ import annotations

import dataclasses
import operator
import struct
from collections.abc import Callable, Sequence
from enum import IntEnum
from typing import Any

import numpy as np


class PayloadError(Exception):
    """A frame with a good CRC whose payload does not follow its type's layout."""

    def __init__(self, message: str, *, length: bool = False) -> None:
        super().__init__(message)
        self.length = length


class FieldCodec:
    """One field of a layout: the struct codes it takes in the fixed part and its conversions.

    `fmt` is its share of the fixed-part struct format. A plain codec maps one struct item to the
    field value unchanged in both directions; others override `from_items` / `to_items`.
    """

    plain = False
    variable = False  # a count in the fixed part, items after it

    def __init__(self, fmt: str, wire_type: str = "") -> None:
        self.fmt = fmt
        self.size = struct.calcsize("<" + fmt)
        self.n_items = len(struct.Struct("<" + fmt).unpack(bytes(self.size)))
        self.wire_type = wire_type or _TYPE_NAMES.get(fmt, fmt)  # as PROTOCOL.md writes it: u16

    def from_items(self, items: Sequence[int]) -> Any:
        return items[0]

    def to_items(self, value: Any) -> tuple:
        return (value,)


_TYPE_NAMES = {"B": "u8", "H": "u16", "I": "u32", "Q": "u64", "h": "i16", "IB": "u40"}


class Int(FieldCodec):
    """A plain little-endian integer: `Int("H")` is a u16."""

    plain = True

    def __repr__(self) -> str:
        return self.wire_type


U8, U16, U32, U64, I16 = Int("B"), Int("H"), Int("I"), Int("Q"), Int("h")


class Reserved(FieldCodec):
    """`n` reserved bytes, written 0 and ignored on reading; it names no dataclass field."""

    def __init__(self, n_bytes: int) -> None:
        super().__init__(f"{n_bytes}x", "u8" if n_bytes == 1 else f"{n_bytes} bytes")


class U40(FieldCodec):
    """A 40-bit unsigned integer, 5 bytes low byte first (a DW1000 timestamp)."""

    def __init__(self) -> None:
        super().__init__("IB")

    def from_items(self, items: Sequence[int]) -> int:
        return items[0] | (items[1] << 32)

    def to_items(self, value: int) -> tuple:
        if not 0 <= value < 1 << 40:
            raise ValueError(f"{value} does not fit 40 bits")
        return (value & 0xFFFFFFFF, value >> 32)


class Enum(FieldCodec):
    """An integer read as `enum`; an unknown value stays a number unless `strict`, which makes it
    a PayloadError (a field whose every value must be known, such as INFO's role)."""

    def __init__(self, code: str, enum: type[IntEnum], *, strict: bool = False) -> None:
        super().__init__(code)
        self.enum = enum
        self.strict = strict
        self._known = {int(v): v for v in enum}

    def from_items(self, items: Sequence[int]) -> Any:
        v = items[0]
        known = self._known.get(v)
        if known is not None:
            return known
        if self.strict:
            allowed = ", ".join(f"{int(e)} ({e.name.lower()})" for e in self.enum)
            raise PayloadError(f"{self.enum.__name__.lower()} {v} is none of {allowed}")
        return v

    def to_items(self, value: int) -> tuple:
        return (int(value),)


class Bit0(FieldCodec):
    """A bool in bit 0 of a u8 whose other bits are 0 (read: ignored)."""

    def __init__(self) -> None:
        super().__init__("B")

    def from_items(self, items: Sequence[int]) -> bool:
        return bool(items[0] & 1)

    def to_items(self, value: bool) -> tuple:
        return (1 if value else 0,)


class Variable(FieldCodec):
    """A count-prefixed run of items: the count (`count_code`) in the fixed part, the items after it."""

    variable = True

    def __init__(self, count_code: str, item_bytes: int, count_name: str, *, max_items: int | None = None) -> None:
        super().__init__(count_code)
        self.item_bytes = item_bytes
        self.count_name = count_name  # what PROTOCOL.md calls the count: n_slots
        self.max_items = max_items

    def count(self, value: Any) -> int:
        n = len(value)
        if self.max_items is not None and n > self.max_items:
            raise ValueError(f"{n} items, at most {self.max_items}")
        return n

    def encode_items(self, value: Any) -> bytes:  # pragma: no cover - every subclass has one
        raise NotImplementedError

    def decode_items(self, payload: memoryview, offset: int, n: int) -> Any:  # pragma: no cover
        raise NotImplementedError


class Int16Pairs(Variable):
    """An (N, 2) int16 array of (real, imaginary) pairs, N in a u16 before it (CIR taps)."""

    def __init__(self) -> None:
        super().__init__("H", 4, "n_taps")

    def count(self, value: np.ndarray) -> int:
        return int(value.shape[0])

    def encode_items(self, value: np.ndarray) -> bytes:
        return value.astype("<i2", copy=False).tobytes()

    def decode_items(self, payload: memoryview, offset: int, n: int) -> np.ndarray:
        return np.frombuffer(payload, dtype="<i2", count=2 * n, offset=offset).reshape(n, 2).astype(np.int16)


class Records(Variable):
    """A tuple of records (small dataclasses with their own layout), the count in a u8."""

    def __init__(self, layout: Layout, *, count_name: str, max_items: int) -> None:
        if layout.variable is not None:
            raise ValueError("a record cannot hold a variable part itself")
        super().__init__("B", layout.head.size, count_name, max_items=max_items)
        self.layout = layout

    def encode_items(self, value: Sequence) -> bytes:
        return b"".join(self.layout.encode(r) for r in value)

    def decode_items(self, payload: memoryview, offset: int, n: int) -> tuple:
        decode, size = self.layout.decode, self.item_bytes
        return tuple(decode(payload[offset + size * i : offset + size * (i + 1)]) for i in range(n))


class Layout:
    """The wire layout of one dataclass: `encode(obj) -> bytes`, `decode(payload) -> obj`.

    `fields` are (name, codec) pairs in wire order; a `Reserved` codec takes None as its name.
    Every dataclass field must appear exactly once (checked here, so a layout cannot silently
    forget one).
    """

    def __init__(self, cls: type, fields: Sequence[tuple[str | None, FieldCodec]]) -> None:
        self.cls = cls
        self.fields = tuple(fields)
        self.names = tuple(name for name, _ in self.fields if name is not None)
        declared = [f.name for f in dataclasses.fields(cls) if f.init]
        if sorted(self.names) != sorted(declared):
            raise ValueError(f"{cls.__name__} layout names {sorted(self.names)}, the dataclass has {sorted(declared)}")
        named = [(n, c) for n, c in self.fields if n is not None]
        variable = [i for i, (_, c) in enumerate(named) if c.variable]
        if len(variable) > 1:
            raise ValueError(f"{cls.__name__}: at most one variable part per layout")
        self.variable: Variable | None = named[variable[0]][1] if variable else None  # type: ignore[assignment]
        self.head = struct.Struct("<" + "".join(c.fmt for _, c in self.fields))
        self._get = operator.attrgetter(*self.names) if len(self.names) > 1 else (
            lambda obj, _g=operator.attrgetter(self.names[0]): (_g(obj),))
        # where each named field's items start in the unpacked tuple, and the non-plain ones
        starts, i = [], 0
        for _, c in named:
            starts.append(i)
            i += c.n_items
        special = [(k, starts[k], c) for k, (_, c) in enumerate(named) if not c.plain]
        self._special = tuple(reversed(special))  # right to left: earlier indices stay valid
        self._decode_steps = tuple((start, c.variable, c.decode_items if c.variable else c.from_items,
                                    getattr(c, "item_bytes", 0), c.n_items) for _, start, c in self._special)
        self._encode_steps = tuple((k, c.variable, c.count if c.variable else c.to_items, getattr(c, "encode_items", None))
                                   for k, _, c in self._special)
        in_order = list(self.names) == declared
        self._make: Callable = cls if in_order else (lambda *v, _n=self.names, _c=cls: _c(**dict(zip(_n, v, strict=True))))
        self._fixed_only = not special and in_order

    @property
    def head_bytes(self) -> int:
        """Bytes of the fixed part (the whole payload unless a variable part follows)."""
        return self.head.size

    def rows(self) -> list[tuple[int, str, str]]:
        """(offset, type, name) of each field of the fixed part, as PROTOCOL.md section 5 lists
        them ("reserved" for reserved bytes, the count's name for a variable part)."""
        out, offset = [], 0
        for name, codec in self.fields:
            label = codec.count_name if codec.variable else name or "reserved"
            out.append((offset, codec.wire_type, label))
            offset += codec.size
        return out

    def field_number(self, name: str) -> int:
        """The `#` of PROTOCOL.md's tables (what NACK BAD_PARAMETER puts in `detail`)."""
        return self.names.index(name)

    # -- encoding -------------------------------------------------------------------------------
    def encode(self, obj: Any) -> bytes:
        """The payload of `obj`; struct.error or ValueError for a field that does not fit."""
        values = self._get(obj)
        if not self._special:
            return self.head.pack(*values)
        items = list(values)
        tail = b""
        for k, variable, convert, encode_items in self._encode_steps:  # right to left: item k is field k
            v = items[k]
            if variable:
                items[k] = convert(v)  # the count
                tail = encode_items(v)
            else:
                items[k : k + 1] = convert(v)
        return self.head.pack(*items) + tail

    # -- decoding -------------------------------------------------------------------------------
    def decode(self, payload: memoryview | bytes) -> Any:
        """Parse a payload; bytes beyond the layout are ignored (a newer minor version may append
        fields), a payload shorter than it raises PayloadError(length=True)."""
        head = self.head
        if len(payload) < head.size:
            raise PayloadError(f"{len(payload)} payload bytes, needs {head.size}", length=True)
        items = head.unpack_from(payload)
        if self._fixed_only:
            return self._make(*items)
        values = list(items)
        size = head.size
        for start, variable, convert, item_bytes, n_items in self._decode_steps:  # right to left: `start` holds
            if variable:
                n = values[start]
                if len(payload) < size + item_bytes * n:
                    raise PayloadError(f"{len(payload)} payload bytes, {n} items need {size + item_bytes * n}", length=True)
                values[start] = convert(payload, size, n)
            else:
                values[start : start + n_items] = (convert(values[start : start + n_items]),)
        return self._make(*values)


__all__ = [
    "Bit0", "Enum", "FieldCodec", "I16", "Int", "Int16Pairs", "Layout", "PayloadError", "Records", "Reserved",
    "U16", "U32", "U40", "U64", "U8", "Variable",
]
