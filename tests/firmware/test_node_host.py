"""node-host (the C firmware on the host) against the Python emulator, frame for frame.

Both play the same recording export; the same commands go to node-host over TCP and to an
EmulatedNode in memory, and their answers must be the same messages (INFO but for the firmware
version; every ACK and NACK of the refusal list) and their CIR_REPORTs the same registers and taps
(but for RX_STAMP, which counts from each chip's own clock, and flag bit 0, which only emulators
set). node-host runs on the wall clock, so a slot its process reached too late on a busy machine
is missing: the reports that came are compared, and most of them must have come."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from pcc.firmware_protocol.emulator.node import EmulatedNode, default_schedule
from pcc.firmware_protocol.emulator.recording import RecordingExport, RecordingWorld
from pcc.firmware_protocol.wire import codec
from pcc.firmware_protocol.wire import messages as m
from tests.support import firmware

NODE_ID = 4
SUPERFRAMES = 80
PERIOD_S = 0.025
_ANSWERS = (m.Ack, m.Nack, m.Info)


class Wire:
    """node-host over pyserial's socket:// (the gateway's transport)."""

    def __init__(self, url: str) -> None:
        self.port = serial.serial_for_url(url, timeout=0.005)
        self.dec = codec.StreamDecoder()
        self.got: list[m.Message] = []

    def send(self, frame: bytes) -> None:
        self.port.write(frame)

    def read(self, seconds: float) -> list[m.Message]:
        end = time.monotonic() + seconds
        out = []
        while True:
            out += self.dec.feed(self.port.read(65536))
            if time.monotonic() >= end:
                break
        self.got += out
        return out

    def answer(self, seq: int, timeout_s: float = 2.0) -> m.Message:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for msg in self.read(0.01):
                if isinstance(msg, _ANSWERS) and msg.seq == seq:
                    return msg
        raise AssertionError(f"node-host did not answer seq {seq}")


class Emulated:
    """The Python emulator's node on a virtual clock."""

    def __init__(self, export: RecordingExport) -> None:
        self.node = EmulatedNode(NODE_ID, m.Role.RECEIVER, RecordingWorld(export))
        self.t = 100.0
        self.dec = codec.StreamDecoder()
        self.got: list[m.Message] = []
        self.node.connect(self.t)
        self.poll(0.01)

    def poll(self, seconds: float) -> list[m.Message]:
        self.t += seconds
        out = self.dec.feed(self.node.poll(self.t))
        self.got += out
        return out

    def send(self, frame: bytes, after_s: float = 0.01) -> list[m.Message]:
        self.node.feed(frame, self.t)
        return self.poll(after_s)


def commands(links: list[str]) -> list[m.Message | bytes]:
    """The handshake, the refusal list (PROTOCOL.md 5.3, 5.4, 5.7), then the node set up to run."""
    slot = m.Slot
    return [
        m.Hello(1),
        m.Config(2, channel=6), m.Config(3, prf_mhz=16), m.Config(4, cir_taps=1017), m.Config(5, taps_before_fp=90),
        m.Config(6, preamble_length=100), m.Config(7, data_rate_kbps=1000), m.Config(8, sfd_mode=2),
        m.Start(9),
        m.Schedule(10, 25_000, 9_000, ()),
        m.Schedule(11, 0, 9_000, (slot(0, 1000, True),)),
        m.Schedule(12, 25_000, 9_000, (slot(0, 3000, True), slot(1, 1000, True))),
        m.Schedule(13, 25_000, 25_000, (slot(0, 1000, True),)),
        m.Schedule(14, 25_000, 9_000, (slot(0, 25_000, True),)),
        m.Schedule(15, 25_000, 9_000, (slot(NODE_ID, 1000, True),)),
        codec.frame(0x07, b"\x10\x00"),  # an unknown TYPE: UNKNOWN_COMMAND, seq 16
        codec.frame(m.MsgType.CONFIG, b"\x11\x00\x03"),  # a short CONFIG: BAD_LENGTH, seq 17
        m.Stop(18),
        m.Config(19, taps_before_fp=5),
        default_schedule(NODE_ID, links, 20),
        m.Config(19, taps_before_fp=5),  # a retransmission: the same answer again
        m.Start(21),
        m.Config(22, taps_before_fp=5),  # running: BUSY
    ]


def _comparable(r: m.CirReport) -> tuple:
    fields = r._key()
    keep = [v for name, v in zip(m._CIR_SCALARS, fields, strict=True) if name not in ("rx_timestamp", "flags")]
    return (*keep, int(r.flags) & ~int(m.CirFlags.SATURATED) & ~int(m.CirFlags.FINAL), r.taps.tobytes())


def test_node_host_answers_and_reports_as_the_emulator_does(host_build, recording):
    export = RecordingExport(recording)
    emu = Emulated(export)
    host = firmware.NodeHost(NODE_ID, recording).start()
    try:
        wire = Wire(host.url)
        wire.read(0.2)  # the INFO 0xFFFF of the new connection, a STATUS
        for cmd in commands(export.links):
            frame = cmd if isinstance(cmd, bytes) else codec.encode(cmd)
            seq = int.from_bytes(frame[6:8], "little")
            wire.send(frame)
            got = wire.answer(seq)
            want = [x for x in emu.send(frame) if isinstance(x, _ANSWERS)]
            assert len(want) == 1, want
            if isinstance(got, m.Info):
                assert (got.fw_major, got.fw_minor, got.fw_patch) == (0, 1, 0)
                got = m.Info(**{**got.__dict__, "fw_major": want[0].fw_major, "fw_minor": want[0].fw_minor,
                                "fw_patch": want[0].fw_patch})
            assert got == want[0], f"seq {seq}: node-host {got}, emulator {want[0]}"
        # superframes: SYNC k every 25 ms, as the gateway sends them
        t0 = time.monotonic()
        for k in range(SUPERFRAMES):
            sync = codec.encode(m.Sync(k, int(time.time() * 1e6)))
            wire.send(sync)
            emu.send(sync, after_s=PERIOD_S)
            wire.read(max(t0 + (k + 1) * PERIOD_S - time.monotonic(), 0.0))
        wire.read(0.3)
        emu.poll(0.1)
    finally:
        code = host.stop()
    assert code == 0, "".join(host.stderr)  # 3: the register model refused a transaction
    ours = {(r.superframe_seq, r.tx_id): r for r in wire.got if isinstance(r, m.CirReport)}
    theirs = {(r.superframe_seq, r.tx_id): r for r in emu.got if isinstance(r, m.CirReport)}
    assert ours.keys() <= theirs.keys(), sorted(ours.keys() - theirs.keys())[:10]
    for key, r in ours.items():
        assert _comparable(r) == _comparable(theirs[key]), f"superframe {key[0]}, link {key[1]}-{NODE_ID}"
        assert r.rx_id == NODE_ID and r.n_taps == 90
    share = len(ours) / len(theirs)
    status = [x for x in wire.got if isinstance(x, m.Status)]
    late = status[-1] if status else None
    print(f"\nnode-host: {len(ours)} of the emulator's {len(theirs)} reports (the rest: slots its process reached "
          f"too late), all equal; last STATUS {late}")
    assert len(theirs) >= 0.95 * 4 * SUPERFRAMES and share >= 0.5, (len(ours), len(theirs))
    # FINAL: exactly one per superframe that reported, on its last report
    for seq in {k[0] for k in ours}:
        reps = sorted((r for k, r in ours.items() if k[0] == seq), key=lambda r: r.tx_id)
        finals = [bool(r.flags & m.CirFlags.FINAL) for r in reps]
        assert finals[-1] and sum(finals) == 1, (seq, finals)
    assert late is not None and late.state == m.NodeState.RUNNING and late.sync_count == SUPERFRAMES
    assert np.isclose(late.temperature_cdeg / 100, 23.5, atol=1.0) and late.supply_mv == 3300


def test_node_host_on_a_pty_and_one_gateway_at_a_time(host_build, recording):
    """The other serial side (`--pty`, opened with pyserial as a gateway opens /dev/ttyACM0), and over
    TCP a second connection closed at once while the first is served (PROTOCOL.md 7)."""
    host = firmware.NodeHost(2, recording, pty=True).start()
    try:
        assert host.url.startswith("/dev/pts/"), host.url
        wire = Wire(host.url)
        wire.send(codec.encode(m.Hello(7)))
        info = wire.answer(7)
        assert isinstance(info, m.Info) and info.node_id == 2 and info.device_id == m.DW1000_DEVICE_ID
        wire.port.close()
    finally:
        assert host.stop() == 0, "".join(host.stderr)
    host = firmware.NodeHost(3, recording).start()
    try:
        first = Wire(host.url)
        first.send(codec.encode(m.Hello(8)))
        assert isinstance(first.answer(8), m.Info)
        second = serial.serial_for_url(host.url, timeout=0.5)
        with pytest.raises(serial.SerialException, match="disconnected"):  # closed at once, nothing sent
            second.read(64)
        first.send(codec.encode(m.Hello(9)))
        assert first.answer(9).node_id == 3  # the first is still served
        first.port.close()
        third = Wire(host.url)  # and after it left, the next gateway is
        third.send(codec.encode(m.Hello(10)))
        assert third.answer(10).seq == 10
    finally:
        assert host.stop() == 0, "".join(host.stderr)
