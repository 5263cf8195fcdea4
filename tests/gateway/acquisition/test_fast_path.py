"""The acquisition's fast path for CIR reports: the epochs of the reference path, without its cost.

The bytes of whole superframes, as six nodes send them, go through a node's `SerialLink` decode
into the `Acquisition` twice: through the fast path (each CIR_REPORT payload copied as it is into
the ring buffer, decoded a superframe at a time) and through the reference path (a `CirReport`
per report, `Acquisition._on_report`). Same epochs, same counters. Then what one superframe costs
the fast path, counted in calls (not timed), so that a change that brings back per-report Python
work (a message object, per-report numpy conversions) fails here whatever the machine's speed.
"""

from __future__ import annotations

import asyncio
import sys
import time
from collections import Counter

import numpy as np
import pytest

from pcc.firmware_protocol.wire.codec import encode
from pcc.firmware_protocol.wire.messages import CirFlags, CirReport
from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.serial_link import SerialLink
from pcc.gateway.acquisition.settings import load_mesh_config
from tests.support.mesh_bytes import running_info, superframe_chunks

# what one superframe of 14 reports may cost the fast path: 172 Python calls and 195 C calls
# (numpy's included) when this was written; a `CirReport` per report (the reference path) adds at
# least 7 Python and 4 C calls a report, 98 and 56 a superframe
MAX_PY_CALLS_PER_SUPERFRAME = 200
MAX_C_CALLS_PER_SUPERFRAME = 250


class Mesh:
    """An Acquisition that is never started, and one link per node whose decode is fed by hand."""

    def __init__(self, *, fast: bool) -> None:
        self.config = load_mesh_config()
        self.epochs = []
        self.acq = Acquisition(self.config, on_epoch=self.epochs.append, own_thread=False)
        self._loop = asyncio.new_event_loop()
        self.links = {}
        for s in self.acq.sessions:
            s.info = running_info(s.node)
            self.acq.ring.set_receiver_down(s.node.id, False)
            self.links[s.node.id] = SerialLink(s.node.url, baudrate=1, loop=self._loop, on_messages=s._on_messages,
                                               on_error=print, on_cir_payload=s._on_cir_payload if fast else None,
                                               frame_log=s.frame_log)
            s.link = self.links[s.node.id]  # what the session counts its decoder's figures from

    def superframe(self, seq: int, chunks: dict[int, bytes]) -> None:
        self.acq._deliver(self.acq.ring.open(seq, seq * 0.025, 1e12))
        for rx, data in chunks.items():
            self.links[rx]._on_chunk(data, 100.0 + seq * 0.025 + rx * 1e-3)

    def close(self) -> None:
        self._loop.close()


def _stream(config, n: int) -> list[dict[int, bytes]]:
    """`n` superframes, with what a live mesh also sends now and then: a window placed off the
    first-path tap, a report with LDEERR, a report lost on air, a duplicate, damaged bytes."""
    rng = np.random.default_rng(7)
    out = [superframe_chunks(config, k, rng=rng) for k in range(n)]
    out[3] = superframe_chunks(config, 3, rng=rng, taps_before_fp=config.first_path_tap + 2)  # shifted windows
    out[4][4] = out[4][4][: -len(out[4][4]) // 4]  # rx 4's last (FINAL) report lost on air
    out[5][5] = out[5][5] + out[5][5][:404]  # a duplicate, after the superframe was complete: late
    damaged = bytearray(out[6][3])
    damaged[100] ^= 0x5A
    out[6][3] = b"\x00\xff" + bytes(damaged)  # noise, then a CRC error
    lde = CirReport.from_complex(np.ones(config.radio.cir_taps, np.complex64), superframe_seq=7, tx_id=0, rx_id=1,
                                 rx_timestamp=1, fp_index=0, fp_ampl1=0, fp_ampl2=0, fp_ampl3=0, cir_pwr=0, rxpacc=1,
                                 rxpacc_nosat=1, std_noise=1, lde_threshold=1, window_start_tap=0,
                                 flags=int(CirFlags.LDE_ERROR | CirFlags.FINAL))
    out[7][1] = encode(lde)
    return out


def test_the_fast_path_gives_the_epochs_and_counters_of_the_reference_path():
    fast, ref = Mesh(fast=True), Mesh(fast=False)
    try:
        for seq, chunks in enumerate(_stream(fast.config, 12)):
            fast.superframe(seq, chunks)
            ref.superframe(seq, chunks)
        for mesh in (fast, ref):
            mesh.acq._deliver(mesh.acq.ring.flush(200.0))
        assert len(fast.epochs) == len(ref.epochs) == 12
        for a, b in zip(fast.epochs, ref.epochs, strict=True):
            assert a.seq == b.seq and a.t == b.t and a.degraded == b.degraded
            assert np.array_equal(a.cir, b.cir) and a.cir.dtype == b.cir.dtype == np.complex64
            for name in ("link_mask", "usable_mask", "age_frames"):
                assert np.array_equal(getattr(a, name), getattr(b, name)), name
            assert np.array_equal(a.diag.records, b.diag.records)
            assert a.t_last_report_monotonic == b.t_last_report_monotonic
        assert not fast.epochs[4].complete and fast.epochs[3].complete and fast.epochs[5].complete
        assert np.abs(fast.epochs[3].cir[:, -2:]).max() == 0  # shifted by 2: zeros came in at the end
        fa, ra = fast.acq, ref.acq
        assert fa.ring.stats == ra.ring.stats and fa.ring.stats.late == 1
        assert fa.reports_lde_error == ra.reports_lde_error == 1
        for sf, sr in zip(fa.sessions, ra.sessions, strict=True):
            assert sf.counters == sr.counters
            assert sf.decoder_stats() == sr.decoder_stats()
        assert fa.sessions[3].decoder_stats()["crc_errors"] == 1
        dump = fa.sessions[4].serial_dump()
        assert "rx  CIR_REPORT superframe_seq=11 tx_id=" in dump  # the frames the fast path took, in the dump
    finally:
        fast.close()
        ref.close()


def _calls_per_superframe(mesh: Mesh, stream: list[dict[int, bytes]], first: int) -> tuple[Counter, Counter]:
    py, c = Counter(), Counter()

    def count(frame, event, arg) -> None:
        if event == "call":
            py[frame.f_code.co_qualname] += 1
        elif event == "c_call":
            c[getattr(arg, "__qualname__", repr(arg))] += 1

    sys.setprofile(count)
    try:
        for seq in range(first, len(stream)):
            mesh.superframe(seq, stream[seq])
    finally:
        sys.setprofile(None)
    return py, c


def test_a_superframe_costs_the_fast_path_a_bounded_number_of_calls():
    mesh = Mesh(fast=True)
    try:
        rng = np.random.default_rng(3)
        stream = [superframe_chunks(mesh.config, k, rng=rng) for k in range(30)]
        for seq in range(10):  # warm: every cache and first-time path behind us
            mesh.superframe(seq, stream[seq])
        py, c = _calls_per_superframe(mesh, stream, 10)
        n = len(stream) - 10
        assert len(mesh.epochs) == 30 and all(e.complete for e in mesh.epochs)
        per_sf_py, per_sf_c = sum(py.values()) / n, sum(c.values()) / n
        print(f"\nper superframe (14 reports): {per_sf_py:.0f} Python calls, {per_sf_c:.0f} C calls; "
              f"most: {py.most_common(8)}")
        assert per_sf_py <= MAX_PY_CALLS_PER_SUPERFRAME, py.most_common(20)
        assert per_sf_c <= MAX_C_CALLS_PER_SUPERFRAME, c.most_common(20)
        # nothing per report builds a message or converts taps one report at a time
        for name in ("CirReport.__init__", "Layout.decode", "Int16Pairs.decode_items", "align_window", "Acquisition._on_report"):
            assert py[name] == 0, name
        assert c["frombuffer"] == 0 and c["ndarray.astype"] <= 8 * n  # the release converts a superframe at once
    finally:
        mesh.close()


@pytest.mark.parametrize("fast", [True, False])
def test_time_for_the_record(fast):
    """Not an assertion on time: what the two paths cost here, printed beside each other."""
    mesh = Mesh(fast=fast)
    try:
        rng = np.random.default_rng(5)
        stream = [superframe_chunks(mesh.config, k, rng=rng) for k in range(200)]
        t0 = time.thread_time()
        for seq, chunks in enumerate(stream):
            mesh.superframe(seq, chunks)
        print(f"\n{'fast' if fast else 'reference'} path: {(time.thread_time() - t0) / len(stream) * 1e6:.0f} us of CPU "
              f"a superframe (decode, ring buffer, release)")
        assert len(mesh.epochs) == len(stream)
    finally:
        mesh.close()
