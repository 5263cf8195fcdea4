"""The message dictionary: it covers every TYPE, every entry round-trips, PROTOCOL.md's tables are
its tables, and both ends dispatch through it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings

from pcc.firmware_protocol.emulator.node import EmulatedNode
from pcc.firmware_protocol.wire import layout as lay
from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire import registry
from pcc.firmware_protocol.wire.codec import StreamDecoder, encode
from pcc.gateway.acquisition.node_session import NodeSession

from .strategies import BY_CLASS as STRATEGIES

SPEC = Path(__file__).resolve().parents[2] / "firmware_protocol" / "PROTOCOL.md"
SCALAR_TYPES = {"u8", "u16", "u32", "u64", "i16", "u40"}


def test_the_registry_covers_every_msg_type_once():
    assert sorted(registry.BY_TYPE) == sorted(int(t) for t in m.MsgType)
    assert {spec.cls for spec in registry.BY_TYPE.values()} == set(registry.BY_CLASS)
    assert all(issubclass(cls, m.Message) for cls in registry.BY_CLASS)
    assert set(STRATEGIES) == set(registry.BY_CLASS)  # a new message gets its hypothesis strategy too


def _extreme(codec: lay.FieldCodec, high: bool):
    """A value at one end of a field codec's range, found from the codec alone."""
    if isinstance(codec, lay.Enum):
        return list(codec.enum)[-1 if high else 0]
    if isinstance(codec, lay.Bit0):
        return high
    if isinstance(codec, lay.U40):
        return (1 << 40) - 1 if high else 0
    if isinstance(codec, lay.Int):
        bits = 8 * codec.size
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if codec.fmt.islower() else (0, (1 << bits) - 1)
        return hi if high else lo
    if isinstance(codec, lay.Int16Pairs):
        return np.full((3 if high else 0, 2), 32767 if high else 0, dtype=np.int16)
    if isinstance(codec, lay.Records):
        rec = codec.layout
        one = rec.cls(**{n: _extreme(c, high) for n, c in rec.fields if n is not None})
        return (one,) * (codec.max_items if high else 0)
    raise AssertionError(f"no example for {codec!r}")


@pytest.mark.parametrize("spec", registry.BY_TYPE.values(), ids=lambda s: s.name)
@pytest.mark.parametrize("high", [False, True])
def test_every_registered_message_round_trips_at_the_ends_of_its_fields(spec, high):
    msg = spec.cls(**{n: _extreme(c, high) for n, c in spec.layout.fields if n is not None})
    frame = encode(msg)
    assert frame[2] == spec.msg_type
    assert StreamDecoder().feed(frame) == [msg]
    assert spec.layout.decode(memoryview(frame)[6:-4]) == msg


@pytest.mark.parametrize("cls", sorted(registry.BY_CLASS, key=lambda c: c.__name__))
def test_every_registered_message_round_trips(cls):
    @settings(max_examples=40, deadline=None)
    @given(STRATEGIES[cls])
    def check(msg):
        assert StreamDecoder().feed(encode(msg)) == [msg]

    check()


def test_a_layout_that_forgets_a_field_is_refused():
    with pytest.raises(ValueError, match="dataclass has"):
        lay.Layout(m.Ack, (("seq", lay.U16),))


def test_section_4_table_is_the_registry():
    text = SPEC.read_text().split("## 4. Message types")[1].split("## 5.")[0]
    rows = re.findall(r"^\| `0x([0-9A-F]{2})` \| (\w+) \| (gateway -> node|node -> gateway) \| (.*?) \|$", text, re.M)
    assert len(rows) == len(registry.BY_TYPE)
    for type_hex, name, direction, answered in rows:
        spec = registry.BY_TYPE[int(type_hex, 16)]
        assert spec.name == name
        assert spec.to_node == (direction == "gateway -> node"), name
        assert [t.name for t in spec.answer] == re.findall(r"\b[A-Z_]{3,}\b", answered), name


def _section_5_tables() -> dict[str, list[tuple[str, str, str]]]:
    """{message name: [(offset, type, field name), ...]} from every table of section 5."""
    text = SPEC.read_text().split("## 5. Payload layouts")[1].split("## 6.")[0]
    out: dict[str, list[tuple[str, str, str]]] = {}
    for part in re.split(r"^### ", text, flags=re.M)[1:]:
        heading, _, body = part.partition("\n")
        names = re.findall(r"(\w+) \(0x[0-9A-F]{2}\)", heading)
        lines = [line for line in body.splitlines() if line.startswith("|")]
        cols = [c.strip() for c in lines[0].strip("|").split("|")]
        i_off, i_type, i_field = cols.index("offset"), cols.index("type"), cols.index("field")
        for line in lines[2:]:
            cells = [c.strip() for c in line.strip("|").split("|")]
            if len(cells) != len(cols) or not re.match(r"^\d", cells[i_off]):
                break  # the next table (NACK codes) begins
            field = cells[i_field]
            name = re.match(r"\w+", field).group(0)
            for msg in names:
                if "NACK only" not in field or msg == "NACK":
                    out.setdefault(msg, []).append((cells[i_off], cells[i_type], name))
    return out


def test_section_5_tables_are_the_layouts():
    """Offsets, sizes and names of every field in PROTOCOL.md are those the codec uses."""
    tables = _section_5_tables()
    assert set(tables) == {spec.name for spec in registry.BY_TYPE.values()}
    for spec in registry.BY_TYPE.values():
        lt = spec.layout
        want = [(str(off), typ, name) for off, typ, name in lt.rows()]
        var = lt.variable
        if isinstance(var, lay.Records):  # items: "11 + 6 i"
            name = [n for n, c in lt.fields if c is var][0]
            want += [(f"{lt.head_bytes + off} + {var.item_bytes} i", typ, n) for off, typ, n in var.layout.rows()]
            assert name == "slots"
        elif isinstance(var, lay.Int16Pairs):
            want.append((str(lt.head_bytes), f"{var.item_bytes} N", "taps"))
        assert tables[spec.name] == want, spec.name
        assert all(t in SCALAR_TYPES for _, t, _ in lt.rows())


class _Stray:
    def on_cir_reports(self, msg, now):  # a typo: no such message
        pass


def test_handler_table_refuses_a_handler_for_no_message():
    with pytest.raises(TypeError, match="on_cir_reports"):
        registry.handler_table(_Stray())


def test_node_handles_every_message_to_it_and_the_session_every_message_from_it():
    to_node = {spec.handler for spec in registry.BY_TYPE.values() if spec.to_node}
    from_node = {spec.handler for spec in registry.BY_TYPE.values() if not spec.to_node}
    node_handlers = {n for n in dir(EmulatedNode) if n.startswith("on_")}
    session_handlers = {n for n in dir(NodeSession) if n.startswith("on_")}
    assert node_handlers == to_node
    assert session_handlers == from_node


def test_summary_names_the_fields_and_hides_arrays():
    rep = m.CirReport(1, 0, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 8, np.zeros((90, 2), np.int16))
    assert registry.summary(rep).endswith("flags=8 taps=[90]")
    assert registry.summary(m.Nack(3, 2, m.NackCode.BUSY)) == "NACK seq=3 cmd_type=2 code=BUSY detail=0"
