"""The codec against PROTOCOL.md: round trips, chunking, damage, resynchronisation, bounded memory."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pcc.firmware_protocol.wire import codec
from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.bandwidth import markdown_table
from pcc.firmware_protocol.wire.codec import MAX_FRAME, StreamDecoder, encode

from .strategies import messages

SPEC = Path(__file__).resolve().parents[2] / "firmware_protocol" / "PROTOCOL.md"
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(messages)
def test_every_message_round_trips(msg):
    out = StreamDecoder().feed(encode(msg))
    assert out == [msg]
    assert type(out[0]) is type(msg)


@FAST
@given(st.lists(messages, min_size=1, max_size=12), st.data())
def test_any_chunking_decodes_the_same(msgs, data):
    stream = b"".join(encode(x) for x in msgs)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=20)))
    dec = StreamDecoder()
    out = []
    prev = 0
    for c in [*cuts, len(stream)]:
        out += dec.feed(stream[prev:c])
        prev = c
    assert out == msgs
    assert dec.stats.bytes_skipped == 0 and dec.stats.frames_ok == len(msgs)
    assert dec.buffered_bytes == 0


def _damage(frame: bytes, kind: str, data) -> bytes:
    b = bytearray(frame)
    if kind == "flip":
        for _ in range(data.draw(st.integers(1, 4))):
            i = data.draw(st.integers(0, len(b) - 1))
            b[i] ^= 1 << data.draw(st.integers(0, 7))
        if bytes(b) == frame:  # two flips cancelled out
            b[0] ^= 1
    elif kind == "insert":
        i = data.draw(st.integers(1, len(b) - 1))
        b[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    else:  # delete
        i = data.draw(st.integers(0, len(b) - 1))
        n = data.draw(st.integers(1, min(8, len(b) - i)))
        del b[i : i + n]
    return bytes(b)


@FAST
@given(st.lists(messages, min_size=2, max_size=8), st.data(), st.sampled_from(["flip", "insert", "delete"]))
def test_damage_loses_only_the_damaged_frame(msgs, data, kind):
    frames = [encode(x) for x in msgs]
    j = data.draw(st.integers(0, len(frames) - 1))
    frames[j] = _damage(frames[j], kind, data)
    # inserted bytes that hold a sync word (A5 5A after the SOF) leave an intact frame behind them
    assume(StreamDecoder().feed(frames[j] + bytes(MAX_FRAME)) != [msgs[j]])
    stream = b"".join(frames) + bytes(MAX_FRAME)  # the line goes on: settles any claimed frame
    chunk = data.draw(st.integers(1, 512))
    dec = StreamDecoder()
    out = []
    for k in range(0, len(stream), chunk):
        out += dec.feed(stream[k : k + chunk])
    assert out == msgs[:j] + msgs[j + 1 :]
    assert dec.stats.bytes_skipped > 0


@FAST
@given(st.lists(messages, min_size=1, max_size=6), st.lists(st.binary(max_size=300), min_size=7, max_size=7))
def test_garbage_between_frames_costs_nothing(msgs, garbage):
    stream = b"".join(g + encode(x) for g, x in zip(garbage, msgs, strict=False)) + garbage[-1]
    dec = StreamDecoder()
    assert dec.feed(stream) == msgs


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=600), max_size=10))
def test_random_bytes_never_raise_and_memory_stays_bounded(chunks):
    dec = StreamDecoder()
    for c in chunks:
        dec.feed(c)
        assert dec.buffered_bytes <= MAX_FRAME
    s = dec.stats
    assert s.bytes_in == sum(map(len, chunks))
    assert s.bytes_skipped + dec.buffered_bytes <= s.bytes_in


def test_back_in_sync_at_the_next_frame_after_a_huge_length():
    """A header whose HCRC happens to pass with LEN = MAX_PAYLOAD must not swallow good frames."""
    bogus = codec.frame(0x82, bytes(codec.MAX_PAYLOAD))[:-4]  # good header, truncated frame
    good = [encode(m.Start(i)) for i in range(3)]
    dec = StreamDecoder()
    out = dec.feed(bogus[:40] + b"".join(good))  # the claimed frame ends far beyond the stream
    out += dec.feed(bytes(codec.MAX_FRAME))  # enough bytes to prove the claim wrong
    assert out == [m.Start(0), m.Start(1), m.Start(2)]
    assert dec.stats.crc_errors == 1


def test_counters_name_each_failure():
    good = encode(m.Ack(1, 2))
    dec = StreamDecoder()
    hdr = bytearray(good)
    hdr[3] ^= 0x01  # LEN
    crc = bytearray(good)
    crc[7] ^= 0x10  # payload
    unknown = codec.frame(0x7E, b"\x01\x00")
    short = codec.frame(m.MsgType.NACK, b"\x01\x00")
    badrole = codec.frame(m.MsgType.INFO, encode(m.Info(1, 1, 0, 3, m.Role.RECEIVER, 1, 2, 3))[6:-4])
    badrole = codec.frame(m.MsgType.INFO, badrole[6:11] + b"\x07" + badrole[12:-4])
    out = dec.feed(bytes(hdr) + good + bytes(crc) + good + unknown + short + badrole + good)
    assert out == [m.Ack(1, 2)] * 3
    s = dec.stats
    assert (s.header_errors, s.crc_errors, s.unknown_type, s.length_errors, s.payload_errors) == (1, 1, 1, 1, 1)


def test_longer_payload_from_a_newer_minor_version_is_accepted():
    payload = encode(m.Ack(9, 3))[6:-4] + b"new fields"
    assert StreamDecoder().feed(codec.frame(m.MsgType.ACK, payload)) == [m.Ack(9, 3)]


def test_unknown_nack_code_and_state_are_kept_as_numbers():
    raw = codec.frame(m.MsgType.NACK, b"\x05\x00\x02\x63\x00\x00")
    (n,) = StreamDecoder().feed(raw)
    assert n.code == 99 and n.seq == 5


def test_encode_refuses_fields_that_do_not_fit():
    with pytest.raises(ValueError, match="Ack"):
        encode(m.Ack(70000, 1))
    with pytest.raises(ValueError, match="40 bits"):
        encode(m.CirReport(0, 0, 0, 1 << 40, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, np.zeros((1, 2))))


def test_check_values_of_the_named_crcs():
    assert codec.crc8_smbus(b"123456789") == 0xF4
    assert codec.crc32(b"123456789") == 0xCBF43926


def _spec_examples() -> dict[str, bytes]:
    text = SPEC.read_text()
    block = text.split("### 2.2")[1].split("```")[1]
    out: dict[str, bytes] = {}
    name = None
    for line in block.strip().splitlines():
        mm = re.match(r"^(\S.*?)\s{2,}((?:[0-9a-f]{2} ?)+)$", line)
        if mm:
            name = mm.group(1)
            out[name] = bytes.fromhex(mm.group(2))
        else:
            out[name] += bytes.fromhex(line.strip())
    return out


def test_frame_examples_in_the_spec_are_what_the_codec_writes():
    ex = _spec_examples()
    cir = m.CirReport(42, 0, 4, 0x0123456789, 47847, 7884, 7782, 5816, 1586, 118, 118, 44, 1116, 737, 0,
                      np.array([[1, -1], [256, -256]]))
    expected = {
        "HELLO seq=1, protocol 1.1": m.Hello(1),
        "ACK seq=7 of CONFIG (0x02)": m.Ack(7, 2),
        "START seq=3": m.Start(3),
        "SYNC superframe 1, t=1.7e15 us": m.Sync(1, 1_700_000_000_000_000),
        "CIR_REPORT, 2 taps (see 5.8)": cir,
    }
    assert set(ex) == set(expected)
    for name, msg in expected.items():
        assert ex[name] == encode(msg), name
        assert StreamDecoder().feed(ex[name]) == [msg]


def test_payload_sizes_in_the_spec_match_the_layouts():
    text = SPEC.read_text()
    for mtype, size in codec.PAYLOAD_BYTES.items():
        name = mtype.name
        pat = rf"### 5\.\d .*?{name} \(0x{mtype.value:02X}\)[^\n]*?, (\d+)"
        mm = re.search(pat, text)
        assert mm, f"{name} not in the spec headings"
        assert int(mm.group(1)) == size, name


def test_bandwidth_table_in_the_spec_is_computed():
    text = SPEC.read_text()
    table = text.split("<!-- bandwidth-table:start -->")[1].split("<!-- bandwidth-table:end -->")[0]
    assert table.strip() == markdown_table().strip()


def test_cir_report_takes_int16_pairs_or_complex_windows():
    kw = dict(superframe_seq=1, tx_id=0, rx_id=4, rx_timestamp=5, fp_index=47847, fp_ampl1=1, fp_ampl2=2,
              fp_ampl3=3, cir_pwr=4, rxpacc=118, rxpacc_nosat=118, std_noise=44, lde_threshold=1116,
              window_start_tap=742)
    c = np.array([1.4 - 2.6j, 40000 + 0j, -1e6j], dtype=np.complex64)
    a = m.CirReport(flags=0, taps=c, **kw)
    assert a.taps.tolist() == [[1, -3], [32767, 0], [0, -32768]]
    b = m.CirReport.from_complex(c, **kw)
    assert b.taps.tolist() == a.taps.tolist() and b.flags & m.CirFlags.SATURATED
    np.testing.assert_array_equal(StreamDecoder().feed(encode(b))[0].cir, a.taps[:, 0] + 1j * a.taps[:, 1])
    with pytest.raises(ValueError, match="int16"):
        m.CirReport(flags=0, taps=np.array([[40000, 0]]), **kw)
