"""The firmware's C header, generated from the message dictionary: the two ends cannot drift.

    python -m pcc.firmware_protocol.wire.cheader            # rewrite firmware/proto/pcc_protocol.h
    python -m pcc.firmware_protocol.wire.cheader --check    # exit 1 when the checked-in file is stale

As Klipper's build turns its command declarations into the dictionary both ends use, this turns
`registry.py` (each TYPE, its layout in wire order, what answers it) into what the C node needs:
the protocol constants, the enums, and per message a packed-field struct, its field numbers (NACK
BAD_PARAMETER `detail`), an X-macro of its fields for generic code (the C test prints messages
with it), and `static inline` encode / decode functions written field by field from the layout.
The CRC-8 and CRC-32 tables come from the codec's own definitions. Nothing here is hand-copied
into C: `tests/firmware/test_header.py` fails when the checked-in header differs from `render()`.
"""

from __future__ import annotations

import argparse
import re
import sys
from enum import IntEnum
from pathlib import Path

from pcc.firmware_protocol.wire import codec, layout
from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.registry import BY_TYPE, MessageSpec

HEADER_PATH = Path(__file__).resolve().parents[2] / "firmware" / "proto" / "pcc_protocol.h"

_C_TYPES = {"B": "uint8_t", "H": "uint16_t", "I": "uint32_t", "Q": "uint64_t", "h": "int16_t"}
_KIND = {"B": "u8", "H": "u16", "I": "u32", "Q": "u64", "h": "i16"}


def _snake(name: str) -> str:
    """CIR_REPORT -> cir_report, NackCode -> nack_code."""
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


def _scalar(codec_: layout.FieldCodec) -> tuple[str, str, int]:
    """(C type, accessor kind, bytes) of a fixed-part field that is one integer on the wire."""
    if isinstance(codec_, layout.U40):
        return "uint64_t", "u40", 5
    if isinstance(codec_, layout.Bit0):
        return "uint8_t", "bit0", 1
    if isinstance(codec_, (layout.Int, layout.Enum)):
        return _C_TYPES[codec_.fmt], _KIND[codec_.fmt], codec_.size
    raise TypeError(f"no C mapping for field codec {codec_!r}")


def _enum(enum: type[IntEnum], prefix: str) -> list[str]:
    lines = [f"enum pcc_{_snake(enum.__name__)} {{"]
    lines += [f"    PCC_{prefix}_{e.name} = {int(e)}," for e in enum]
    return [*lines, "};", ""]


def _record_lines(cname: str, lay: layout.Layout) -> list[str]:
    """Struct, X-macro, encode and decode of a fixed layout (a message head or a record)."""
    up = cname.upper()
    struct_lines = [f"struct pcc_{cname} {{"]
    xmacro = [f"#define PCC_{up}_FIELDS(X) \\"]
    enc = [f"static inline uint16_t pcc_{cname}_encode_head(const struct pcc_{cname} *m, uint8_t *out)", "{"]
    dec = [f"static inline void pcc_{cname}_decode_head(const uint8_t *p, struct pcc_{cname} *m)", "{"]
    offset = 0
    for name, c in lay.fields:
        if name is None:  # reserved bytes: written 0, never read
            enc.append(f"    memset(out + {offset}, 0, {c.size});")
            offset += c.size
            continue
        if c.variable:
            ctype = _C_TYPES[c.fmt]
            count = c.count_name
            struct_lines.append(f"    {ctype} {count};")
            enc.append(f"    pcc_put_{_KIND[c.fmt]}(out + {offset}, m->{count});")
            dec.append(f"    m->{count} = pcc_get_{_KIND[c.fmt]}(p + {offset});")
            offset += c.size
            continue
        ctype, kind, size = _scalar(c)
        struct_lines.append(f"    {ctype} {name};")
        xmacro.append(f"    X({name}, {kind}) \\")
        enc.append(f"    pcc_put_{kind}(out + {offset}, m->{name});")
        dec.append(f"    m->{name} = pcc_get_{kind}(p + {offset});")
        offset += size
    return struct_lines, [*xmacro, ""], [*enc, f"    return {offset};", "}", ""], [*dec, "}", ""]


def _message(spec: MessageSpec) -> list[str]:
    name = _snake(spec.name)
    up = spec.name
    lay = spec.layout
    var = lay.variable
    struct_lines, xmacro, enc, dec = _record_lines(name, lay)
    out = [f"/* {spec.name} (0x{int(spec.msg_type):02X}): PROTOCOL.md section 5, {lay.head_bytes} bytes"
           + (f" + {var.item_bytes} per {var.count_name[2:].rstrip('s')}" if var else "") + " */",
           f"#define PCC_{up}_TYPE 0x{int(spec.msg_type):02X}u",
           f"#define PCC_{up}_HEAD_BYTES {lay.head_bytes}u"]
    for i, field_name in enumerate(lay.names):
        out.append(f"#define PCC_{up}_FIELD_{field_name.upper()} {i}u")
    if isinstance(var, layout.Records):
        rec = _snake(var.layout.cls.__name__)
        struct_lines.append(f"    struct pcc_{rec} {_variable_name(lay)}[PCC_MAX_{_variable_name(lay).upper()}];")
        out.append(f"#define PCC_{up}_ITEM_BYTES {var.item_bytes}u")
    elif isinstance(var, layout.Int16Pairs):
        struct_lines.append(f"    const uint8_t *{_variable_name(lay)}; /* n_taps x (i16 real, i16 imaginary), little-endian */")
        out.append(f"#define PCC_{up}_ITEM_BYTES {var.item_bytes}u")
    out += [*struct_lines, "};", "", *xmacro, *enc, *dec]
    out += _whole(name, up, lay)
    return out


def _variable_name(lay: layout.Layout) -> str:
    return next(n for n, c in lay.fields if n is not None and c.variable)


def _whole(name: str, up: str, lay: layout.Layout) -> list[str]:
    """encode / decode of the whole payload, the variable part included."""
    var = lay.variable
    lines = [f"/* The payload of {up}; returns its length. */"]
    if isinstance(var, layout.Int16Pairs):
        lines[0] = f"/* The fixed part of {up}; the n_taps x 4 tap bytes follow it (the caller writes them). */"
    lines += [f"static inline uint16_t pcc_{name}_encode(const struct pcc_{name} *m, uint8_t *out)", "{"]
    if isinstance(var, layout.Records):
        lines[0] = f"/* The payload of {up}; returns its length, or 0 for more items than PCC_MAX_{_variable_name(lay).upper()}. */"
        lines += [f"    if (m->{var.count_name} > PCC_MAX_{_variable_name(lay).upper()}) {{", "        return 0;", "    }"]
    lines += [f"    uint16_t n = pcc_{name}_encode_head(m, out);"]
    if isinstance(var, layout.Records):
        rec = _snake(var.layout.cls.__name__)
        vname = _variable_name(lay)
        lines += [f"    for (uint16_t i = 0; i < m->{var.count_name}; i++) {{",
                  f"        n = (uint16_t)(n + pcc_{rec}_encode_head(&m->{vname}[i], out + n));", "    }"]
    lines += ["    return n;", "}", ""]
    lines += ["/* Parse a payload of `len` bytes: 0, PCC_ERR_SHORT when it is shorter than its layout (the",
              " * fixed part, or the items its count announces), PCC_ERR_PAYLOAD for an impossible field.",
              " * Bytes beyond the layout are ignored (a newer minor version may append fields). */",
              f"static inline int pcc_{name}_decode(const uint8_t *p, uint16_t len, struct pcc_{name} *m)", "{",
              f"    if (len < PCC_{up}_HEAD_BYTES) {{", "        return PCC_ERR_SHORT;", "    }",
              f"    pcc_{name}_decode_head(p, m);"]
    if isinstance(var, layout.Records):
        rec = _snake(var.layout.cls.__name__)
        vname = _variable_name(lay)
        lines += [f"    if ((uint32_t)len < PCC_{up}_HEAD_BYTES + (uint32_t)m->{var.count_name} * PCC_{up}_ITEM_BYTES) {{",
                  "        return PCC_ERR_SHORT;", "    }",
                  f"    for (uint16_t i = 0; i < m->{var.count_name} && i < PCC_MAX_{vname.upper()}; i++) {{",
                  f"        pcc_{rec}_decode_head(p + PCC_{up}_HEAD_BYTES + i * PCC_{up}_ITEM_BYTES, &m->{vname}[i]);",
                  "    }"]
    elif isinstance(var, layout.Int16Pairs):
        vname = _variable_name(lay)
        lines += [f"    if ((uint32_t)len < PCC_{up}_HEAD_BYTES + (uint32_t)m->{var.count_name} * PCC_{up}_ITEM_BYTES) {{",
                  "        return PCC_ERR_SHORT;", "    }", f"    m->{vname} = p + PCC_{up}_HEAD_BYTES;"]
    for fname, c in lay.fields:  # a field whose every value must be known (INFO's role)
        if isinstance(c, layout.Enum) and c.strict:
            allowed = " || ".join(f"m->{fname} == {int(v)}u" for v in c.enum)
            lines += [f"    if (!({allowed})) {{", "        return PCC_ERR_PAYLOAD;", "    }"]
    return [*lines, "    return 0;", "}", ""]


def _records() -> list[str]:
    """Records (SCHEDULE's slots) come before the messages that hold them."""
    out = []
    seen = set()
    for spec in BY_TYPE.values():
        var = spec.layout.variable
        if isinstance(var, layout.Records) and var.layout.cls not in seen:
            seen.add(var.layout.cls)
            name = _snake(var.layout.cls.__name__)
            struct_lines, xmacro, enc, dec = _record_lines(name, var.layout)
            out += [f"/* One item of a count-prefixed list, {var.layout.head_bytes} bytes */",
                    f"#define PCC_{name.upper()}_BYTES {var.layout.head_bytes}u",
                    *struct_lines, "};", "", *xmacro, *enc, *dec]
    return out


def _table(values: list[int], ctype: str, name: str, per_line: int, width: int) -> list[str]:
    lines = [f"static const {ctype} {name}[256] = {{"]
    for i in range(0, 256, per_line):
        lines.append("    " + " ".join(f"0x{v:0{width}X}u," for v in values[i : i + per_line]))
    return [*lines, "};", ""]


def _crc32_table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        table.append(c)
    return table


def render() -> str:
    """The whole header text."""
    commands = [s for s in BY_TYPE.values() if s.is_command]
    lines = [
        "/* GENERATED by `python -m pcc.firmware_protocol.wire.cheader` from firmware_protocol/wire/registry.py:",
        " * do not edit. tests/firmware/test_header.py fails when this file is stale.",
        " * The message layouts of PROTOCOL.md section 5, little-endian, packed; see that file for meanings. */",
        "#ifndef PCC_PROTOCOL_H",
        "#define PCC_PROTOCOL_H",
        "",
        "#include <stdint.h>",
        "#include <string.h>",
        "",
        f"#define PCC_PROTOCOL_MAJOR {m.PROTOCOL_MAJOR}u",
        f"#define PCC_PROTOCOL_MINOR {m.PROTOCOL_MINOR}u",
        f"#define PCC_FINAL_SINCE_MINOR {m.FINAL_SINCE_MINOR}u",
        f"#define PCC_DW1000_DEVICE_ID 0x{m.DW1000_DEVICE_ID:08X}u",
        f"#define PCC_MAX_TAPS {m.MAX_TAPS}u",
        f"#define PCC_MAX_SLOTS {m.MAX_SLOTS}u",
        f"#define PCC_SOF0 0x{codec.SOF[0]:02X}u",
        f"#define PCC_SOF1 0x{codec.SOF[1]:02X}u",
        f"#define PCC_HEADER_BYTES {codec.HEADER_BYTES}u",
        f"#define PCC_TRAILER_BYTES {codec.TRAILER_BYTES}u",
        f"#define PCC_MAX_PAYLOAD {codec.MAX_PAYLOAD}u",
        f"#define PCC_MAX_FRAME {codec.MAX_FRAME}u",
        f"#define PCC_TO_NODE_MAX_TYPE 0x{0x7F:02X}u /* TYPE 0x01-0x7F: gateway -> node */",
        "#define PCC_SEQ_AFTER_RESET 0xFFFFu /* INFO sent unprompted after reset (PROTOCOL.md 3.2) */",
        "#define PCC_ERR_SHORT (-1)   /* payload shorter than its layout */",
        "#define PCC_ERR_PAYLOAD (-2) /* a field outside the values its layout allows */",
        "",
        *_enum(m.MsgType, "MSG"),
        *_enum(m.NackCode, "NACK"),
        *_enum(m.NodeState, "STATE"),
        *_enum(m.Role, "ROLE"),
        *_enum(m.CirFlags, "CIR"),
        "/* Little-endian field access (the wire is little-endian whatever the CPU is). */",
        "static inline void pcc_put_u8(uint8_t *p, uint8_t v) { p[0] = v; }",
        "static inline void pcc_put_bit0(uint8_t *p, uint8_t v) { p[0] = v ? 1u : 0u; }",
        "static inline void pcc_put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }",
        "static inline void pcc_put_i16(uint8_t *p, int16_t v) { pcc_put_u16(p, (uint16_t)v); }",
        "static inline void pcc_put_u32(uint8_t *p, uint32_t v) { pcc_put_u16(p, (uint16_t)v); pcc_put_u16(p + 2, (uint16_t)(v >> 16)); }",
        "static inline void pcc_put_u40(uint8_t *p, uint64_t v) { pcc_put_u32(p, (uint32_t)v); p[4] = (uint8_t)(v >> 32); }",
        "static inline void pcc_put_u64(uint8_t *p, uint64_t v) { pcc_put_u32(p, (uint32_t)v); pcc_put_u32(p + 4, (uint32_t)(v >> 32)); }",
        "static inline uint8_t pcc_get_u8(const uint8_t *p) { return p[0]; }",
        "static inline uint8_t pcc_get_bit0(const uint8_t *p) { return (uint8_t)(p[0] & 1u); }",
        "static inline uint16_t pcc_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }",
        "static inline int16_t pcc_get_i16(const uint8_t *p) { return (int16_t)pcc_get_u16(p); }",
        "static inline uint32_t pcc_get_u32(const uint8_t *p) { return pcc_get_u16(p) | ((uint32_t)pcc_get_u16(p + 2) << 16); }",
        "static inline uint64_t pcc_get_u40(const uint8_t *p) { return pcc_get_u32(p) | ((uint64_t)p[4] << 32); }",
        "static inline uint64_t pcc_get_u64(const uint8_t *p) { return pcc_get_u32(p) | ((uint64_t)pcc_get_u32(p + 4) << 32); }",
        "",
        *_records(),
    ]
    for spec in BY_TYPE.values():
        lines += _message(spec)
    lines += ["/* The dictionary: X(NAME, name, is_command) for every TYPE, in TYPE order. */",
              "#define PCC_MESSAGES(X) \\"]
    lines += [f"    X({s.name}, {_snake(s.name)}, {1 if s.is_command else 0}) \\" for s in sorted(BY_TYPE.values(), key=lambda s: int(s.msg_type))]
    lines += ["", f"#define PCC_N_COMMANDS {len(commands)}u", ""]
    lines += ["/* CRC-8/SMBUS (poly 0x07) and CRC-32/ISO-HDLC (poly 0x04C11DB7 reflected): PROTOCOL.md 2.1 */"]
    lines += _table(list(codec._CRC8), "uint8_t", "pcc_crc8_table", 16, 2)
    lines += _table(_crc32_table(), "uint32_t", "pcc_crc32_table", 8, 8)
    lines += ["#endif /* PCC_PROTOCOL_H */", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when the file differs from the dictionary")
    parser.add_argument("--out", type=Path, default=HEADER_PATH)
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text() if args.out.exists() else ""
        if current != text:
            print(f"{args.out} is stale: run `python -m pcc.firmware_protocol.wire.cheader`", file=sys.stderr)
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
