"""CIR_REPORT payloads read as numpy records (`wire.cir_records`) say what the codec's `CirReport` says."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.firmware_protocol.wire.cir_records import ROUTE, field, payload_bytes, record_dtype
from pcc.firmware_protocol.wire.codec import HEADER_BYTES, TRAILER_BYTES, StreamDecoder, encode
from pcc.firmware_protocol.wire.messages import _CIR_SCALARS, CirReport


def _report(rng: np.random.Generator, n_taps: int, **fields) -> CirReport:
    values = dict(superframe_seq=int(rng.integers(0, 2**32)), tx_id=int(rng.integers(0, 256)),
                  rx_id=int(rng.integers(0, 256)), rx_timestamp=int(rng.integers(0, 2**40)),
                  flags=int(rng.integers(0, 256)))
    for name in ("fp_index", "fp_ampl1", "fp_ampl2", "fp_ampl3", "cir_pwr", "rxpacc", "rxpacc_nosat", "std_noise",
                 "lde_threshold", "window_start_tap"):
        values[name] = int(rng.integers(0, 2**16))
    values |= fields
    return CirReport(taps=rng.integers(-32768, 32768, (n_taps, 2)).astype(np.int16), **values)


@pytest.mark.parametrize("n_taps", [90, 1, 1016])
def test_every_field_of_a_record_is_the_reports(n_taps):
    rng = np.random.default_rng(n_taps)
    reports = [_report(rng, n_taps) for _ in range(20)]
    reports.append(_report(rng, n_taps, rx_timestamp=2**40 - 1, superframe_seq=2**32 - 1, fp_index=2**16 - 1))
    payloads = [encode(r)[HEADER_BYTES:-TRAILER_BYTES] for r in reports]
    assert {len(p) for p in payloads} == {payload_bytes(n_taps)}
    records = np.frombuffer(b"".join(payloads), dtype=record_dtype(n_taps))
    for name in _CIR_SCALARS:
        assert field(records, name).tolist() == [getattr(r, name) for r in reports], name
    assert (records["n_taps"] == n_taps).all()
    assert all(np.array_equal(records["taps"][k], r.taps) for k, r in enumerate(reports))
    for p, r in zip(payloads, reports, strict=True):
        assert ROUTE.unpack_from(p) == (r.superframe_seq, r.tx_id, r.rx_id, r.flags, n_taps)


def test_a_raw_handler_sees_the_payload_in_place_and_the_counters_are_the_codecs():
    """The decoder's `raw` hook changes nothing but who reads a good frame: damaged bytes around
    it are counted exactly as without a hook, and a frame the handler declines is decoded."""
    rng = np.random.default_rng(1)
    reports = [_report(rng, 90) for _ in range(6)]
    frames = [encode(r) for r in reports]
    damaged = bytearray(frames[2])
    damaged[50] ^= 0xFF  # a CRC error: not a frame
    stream = frames[0] + b"\x00\xa5\x5a\x82" + frames[1] + bytes(damaged) + frames[3] + b"\xa5" + frames[4] + frames[5]
    taken: list[bytes] = []

    def handler(view, offset, length):
        if len(taken) == 3:
            taken.append(b"declined")
            return False  # the fourth: decoded as usual
        taken.append(bytes(view[offset : offset + length]))
        return True

    plain, hooked = StreamDecoder(), StreamDecoder(raw={0x82: handler})
    out_plain, out_hooked = [], []
    for i in range(0, len(stream), 97):  # frames split across chunks
        out_plain += plain.feed(stream[i : i + 97])
        out_hooked += hooked.feed(stream[i : i + 97])
    assert plain.stats == hooked.stats and plain.stats.crc_errors == 1 and plain.stats.frames_ok == 5
    assert out_plain == [reports[k] for k in (0, 1, 3, 4, 5)]
    assert taken[:3] == [frames[k][HEADER_BYTES:-TRAILER_BYTES] for k in (0, 1, 3)] and taken[3] == b"declined"
    assert out_hooked == [reports[4]] and len(taken) == 5
