"""The message dictionary: one entry per message TYPE drives encoding, decoding and dispatch.

As in Klipper's message dictionary, a message is declared once - its TYPE byte, its dataclass,
its wire layout, what answers it - with the `message` decorator on its dataclass in
`messages.py`. The codec encodes and decodes any registered message from this table, and both
ends of the link (the emulated node, the gateway's NodeSession) dispatch through `handler_table`,
which finds the `on_<name>` method of each message they handle (`on_cir_report`, `on_hello`).
Adding a message is a MsgType member and one decorated dataclass; whoever must react to it
writes its `on_<name>` handler, and nothing else changes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from pcc.firmware_protocol.wire.layout import FieldCodec, Layout

TO_NODE_MAX_TYPE = 0x7F  # TYPE 0x01-0x7F: gateway -> node; 0x80-0xFF: node -> gateway


@dataclass(frozen=True)
class MessageSpec:
    """One row of the message dictionary (PROTOCOL.md sections 4 and 5)."""

    msg_type: IntEnum  # the frame's TYPE byte
    cls: type
    layout: Layout
    answer: tuple[IntEnum, ...] = ()  # the TYPEs that answer it (commands only)

    @property
    def name(self) -> str:
        return self.msg_type.name

    @property
    def handler(self) -> str:
        """The method name a receiver implements to handle it: `on_cir_report`."""
        return "on_" + self.msg_type.name.lower()

    @property
    def to_node(self) -> bool:
        return int(self.msg_type) <= TO_NODE_MAX_TYPE

    @property
    def is_command(self) -> bool:
        """Gateway -> node with a `seq` the answer echoes (PROTOCOL.md 3.1)."""
        return bool(self.answer)


BY_TYPE: dict[int, MessageSpec] = {}
BY_CLASS: dict[type, MessageSpec] = {}


def message(msg_type: IntEnum, *fields: tuple[str | None, FieldCodec], answer: Sequence[IntEnum] = ()) -> Callable[[type], type]:
    """Class decorator (put it above @dataclass) that registers a message and its wire layout.

    `fields` are (name, codec) pairs in wire order, as in PROTOCOL.md section 5; `answer` lists
    the TYPEs the node answers the command with.
    """

    def register(cls: type) -> type:
        if int(msg_type) in BY_TYPE:
            raise ValueError(f"TYPE 0x{int(msg_type):02X} registered twice ({BY_TYPE[int(msg_type)].cls.__name__}, {cls.__name__})")
        spec = MessageSpec(msg_type, cls, Layout(cls, fields), tuple(answer))
        BY_TYPE[int(msg_type)] = spec
        BY_CLASS[cls] = spec
        return cls

    return register


def spec_of(msg: Any) -> MessageSpec:
    try:
        return BY_CLASS[type(msg)]
    except KeyError:
        raise TypeError(f"not a protocol message: {type(msg).__name__}") from None


def handler_table(receiver: object) -> dict[type, Callable]:
    """{message class: receiver.on_<name>} for every registered message `receiver` handles.

    A method named `on_...` that names no registered message is refused (TypeError): a typo in a
    handler name would otherwise be a message silently never handled.
    """
    handlers = {spec.handler for spec in BY_TYPE.values()}
    stray = sorted(n for n in dir(type(receiver)) if n.startswith("on_") and n not in handlers)
    if stray:
        raise TypeError(f"{type(receiver).__name__} has handlers for no registered message: {', '.join(stray)}")
    table = {}
    for spec in BY_TYPE.values():
        method = getattr(receiver, spec.handler, None)
        if method is not None:
            table[spec.cls] = method
    return table


def summary(msg: Any) -> str:
    """One line for logs and the frame dump: `CIR_REPORT superframe_seq=42 ... taps=[90]`."""
    spec = spec_of(msg)
    parts = [spec.name]
    for name in spec.layout.names:
        v = getattr(msg, name)
        if hasattr(v, "shape"):
            v = list(v.shape[:1])
        elif isinstance(v, tuple):
            v = f"[{len(v)}]"
        elif isinstance(v, IntEnum):
            v = v.name
        parts.append(f"{name}={v}")
    return " ".join(parts)


__all__ = ["BY_CLASS", "BY_TYPE", "MessageSpec", "handler_table", "message", "spec_of", "summary"]
