"""The C message layer against the Python codec, on vectors the codec writes at test time.

Every registered message, at the ends of its fields' ranges and at random values in between, is
encoded by `pcc.firmware_protocol.wire.codec`; the C decoder (firmware/tests/codec_tool.c, the
generated layouts of proto/pcc_protocol.h) must read the same field values and its encoder must
make the same bytes. Then damaged streams: the C receiver must find the same frames and count the
same statistics (PROTOCOL.md 2.3, 2.4) as the Python StreamDecoder, whatever the chunking."""

from __future__ import annotations

import random
import re
import struct

import numpy as np

from pcc.firmware_protocol.wire import codec
from pcc.firmware_protocol.wire import layout as lay
from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.registry import BY_TYPE, spec_of
from tests.support import firmware

RANDOM_PER_TYPE = 40


def _value(c: lay.FieldCodec, rng: random.Random, mode: str):
    """A field value: mode "lo" / "hi" at the ends of its range, "rand" anywhere in it."""
    if isinstance(c, lay.Enum):
        members = list(c.enum)
        if c.strict or mode != "rand":
            return members[0] if mode == "lo" else members[-1] if mode == "hi" else rng.choice(members)
        return rng.randrange(256)  # a value the enum does not name stays a number
    if isinstance(c, lay.Bit0):
        return mode == "hi" or (mode == "rand" and rng.random() < 0.5)
    if isinstance(c, lay.U40):
        return {"lo": 0, "hi": (1 << 40) - 1}.get(mode, rng.randrange(1 << 40))
    if isinstance(c, lay.Int):
        bits = 8 * c.size
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if c.fmt.islower() else (0, (1 << bits) - 1)
        return {"lo": lo, "hi": hi}.get(mode, rng.randint(lo, hi))
    if isinstance(c, lay.Int16Pairs):
        n = {"lo": 0, "hi": m.MAX_TAPS}.get(mode, rng.choice([1, 2, 90, rng.randrange(200)]))
        return np.array([[rng.randint(-32768, 32767) for _ in range(2)] for _ in range(n)], dtype=np.int16).reshape(n, 2)
    if isinstance(c, lay.Records):
        n = {"lo": 0, "hi": c.max_items}.get(mode, rng.randrange(c.max_items + 1))
        rec = c.layout
        return tuple(rec.cls(**{k: _value(fc, rng, mode) for k, fc in rec.fields if k is not None}) for _ in range(n))
    raise AssertionError(f"no vector for {c!r}")


def vectors(seed: int = 29) -> list[m.Message]:
    rng = random.Random(seed)
    out = []
    for spec in BY_TYPE.values():
        for mode in ["lo", "hi"] + ["rand"] * RANDOM_PER_TYPE:
            out.append(spec.cls(**{k: _value(c, rng, mode) for k, c in spec.layout.fields if k is not None}))
    return out


def printed(msg: m.Message) -> str:
    """What codec_tool prints for `msg`: its name, then every field in wire order."""
    spec = spec_of(msg)
    parts = [spec.name]
    for name, c in spec.layout.fields:
        if name is None:
            continue
        v = getattr(msg, name)
        if isinstance(c, lay.Records):
            parts.append("slots=[" + ",".join(f"{s.tx_node}:{int(s.report)}:{s.offset_us}" for s in v) + "]")
        elif isinstance(c, lay.Int16Pairs):
            parts.append("taps=" + v.astype("<i2").tobytes().hex())
        else:
            parts.append(f"{name}={int(v)}")
    return " ".join(parts)


def test_every_message_decodes_and_encodes_as_the_python_codec_does(host_build):
    msgs = vectors()
    frames = [codec.encode(msg) for msg in msgs]
    done = firmware.run(host_build / "codec_tool", "frames", input_text="".join(f.hex() + "\n" for f in frames))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 2 * len(msgs), (len(lines), len(msgs), lines[:4])
    for i, (msg, frame) in enumerate(zip(msgs, frames, strict=True)):
        got, got_hex = lines[2 * i], lines[2 * i + 1]
        assert got == printed(msg), f"vector {i}: C read\n{got[:300]}\nPython wrote\n{printed(msg)[:300]}"
        assert got_hex == "HEX " + frame.hex(), f"vector {i} ({spec_of(msg).name}): the C encoder made other bytes"
    print(f"{len(msgs)} vectors over {len(BY_TYPE)} message types: C and Python agree field for field, byte for byte")


def damaged_stream(rng: random.Random, n_pieces: int = 600) -> bytes:
    """Good frames, and everything PROTOCOL.md 2.3 says a receiver must survive, interleaved."""
    msgs = vectors(seed=rng.randrange(1 << 30))
    parts = []
    for _ in range(n_pieces):
        kind = rng.random()
        frame = codec.encode(rng.choice(msgs))
        if kind < 0.45:
            parts.append(frame)
        elif kind < 0.55:  # garbage, with false SOFs in it
            junk = bytearray(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
            for _ in range(rng.randrange(3)):
                j = rng.randrange(len(junk))
                junk[j : j + 2] = codec.SOF
            parts.append(bytes(junk))
        elif kind < 0.70:  # one flipped bit anywhere
            b = bytearray(frame)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            parts.append(bytes(b))
        elif kind < 0.78:  # cut short
            parts.append(frame[: rng.randrange(1, len(frame))])
        elif kind < 0.84:  # an unknown TYPE
            parts.append(codec.frame(rng.choice([0x07, 0x40, 0x7F, 0x86, 0xFF]), bytes(rng.randrange(8))))
        elif kind < 0.90:  # a known TYPE, a payload shorter than its layout
            t = rng.choice(list(BY_TYPE))
            need = BY_TYPE[t].layout.head_bytes
            if need:
                parts.append(codec.frame(t, bytes(rng.randrange(need))))
        elif kind < 0.94:  # an impossible field: INFO with role 7
            payload = bytearray(codec.encode(m.Info(1, 1, 1, 3, m.Role.RECEIVER, 0, 1, 0))[6:-4])
            payload[5] = 7
            parts.append(codec.frame(m.MsgType.INFO, bytes(payload)))
        elif kind < 0.97:  # longer than its layout: accepted, the rest ignored
            parts.append(codec.frame(frame[2], frame[6:-4] + bytes(rng.randrange(1, 9))))
        else:  # a claimed length over MAX_PAYLOAD with a good header CRC
            head = struct.pack("<BH", 0x82, codec.MAX_PAYLOAD + 1 + rng.randrange(100))
            parts.append(codec.SOF + head + bytes((codec.crc8_smbus(head),)))
    return b"".join(parts)


_STATS = re.compile(r"(\w+)=(\d+)")


def test_the_receiver_finds_what_the_python_decoder_finds_in_damaged_streams(host_build, tmp_path):
    rng = random.Random(2029)
    for trial in range(3):
        data = damaged_stream(rng)
        path = tmp_path / f"stream{trial}.bin"
        path.write_bytes(data)
        for chunk in (1, 13, 4096):
            dec = codec.StreamDecoder()
            want = []
            for i in range(0, len(data), chunk):
                want += [int(codec.MSG_TYPE[type(msg)]) for msg in dec.feed(data[i : i + chunk])]
            done = firmware.run(host_build / "codec_tool", "stream", str(path), str(chunk))
            assert done.returncode == 0, done.stderr
            lines = done.stdout.splitlines()
            got = [int(line.split()[1]) for line in lines if line.startswith("FRAME ")]
            stats = dict((k, int(v)) for k, v in _STATS.findall(lines[-1]))
            assert got == want, f"trial {trial}, chunks of {chunk}: {len(got)} frames in C, {len(want)} in Python"
            expected = {**dec.stats.as_dict(), "buffered": dec.buffered_bytes}
            assert stats == expected, f"trial {trial}, chunks of {chunk}:\nC      {stats}\nPython {expected}"
        print(f"stream {trial}: {len(data)} bytes, {len(want)} good frames, stats {dec.stats.as_dict()}")
