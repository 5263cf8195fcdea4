"""The emulated node's state machine in-process (no I/O): time is a number the test chooses."""

from __future__ import annotations

import struct

import pytest

from pcc.errors import UserError
from pcc.firmware_protocol.emulator.faults import Faults, parse_fault_specs
from pcc.firmware_protocol.emulator.node import (
    HEARTBEAT_S,
    OUTPUT_LIMIT_FRAMES,
    EmulatedNode,
    default_schedule,
)
from pcc.firmware_protocol.emulator.world import World
from pcc.firmware_protocol.wire import codec
from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.codec import StreamDecoder, encode
from pcc.simulator import MeshSimulator, load_person, load_scenario

from .gateway_client import LINKS


@pytest.fixture(scope="module")
def world():
    w = World(MeshSimulator(load_scenario("office"), load_person("P0"), seed=5))
    yield w
    w.close()


def _talk(node: EmulatedNode, dec: StreamDecoder, msgs, now: float) -> list[m.Message]:
    for msg in msgs:
        node.feed(encode(msg), now)
    return dec.feed(node.poll(now))


def test_boot_handshake_and_retransmission(world):
    node = EmulatedNode(5, m.Role.RECEIVER, world)
    dec = StreamDecoder()
    node.connect(0.0)
    out = _talk(node, dec, [m.Hello(1)], 0.0)
    assert [type(x) for x in out] == [m.Info, m.Info, m.Status]
    assert out[0].seq == 0xFFFF and out[1].seq == 1 and out[1].node_id == 5
    out = _talk(node, dec, [m.Config(2), m.Config(2, cir_taps=0), m.Config(3, cir_taps=0)], 0.1)
    assert out == [m.Ack(2, 2), m.Ack(2, 2), m.Nack(3, 2, m.NackCode.BAD_PARAMETER, 7)]
    assert node.config == m.Config(2)


def test_superframe_reports_and_counters(world):
    node = EmulatedNode(4, m.Role.RECEIVER, world)
    dec = StreamDecoder()
    node.connect(0.0)
    _talk(node, dec, [m.Config(1), default_schedule(4, LINKS, 2), m.Start(3)], 0.0)
    assert node.state == m.NodeState.RUNNING
    out = _talk(node, dec, [m.Sync(1000, 0)], 1.0)
    assert not [x for x in out if isinstance(x, m.CirReport)]  # not before report_offset_us
    reps = [x for x in dec.feed(node.poll(1.0 + 0.0091)) if isinstance(x, m.CirReport)]
    assert {x.tx_id for x in reps} <= {0, 1, 2, 3} and len(reps) >= 3
    assert all(x.superframe_seq == 1000 and x.rx_id == 4 for x in reps)
    c = node.counters
    assert c.sync_count == 1 and c.rx_count + c.rx_error_count == 4 and c.report_count == len(reps)


def test_heartbeat_period_and_stall(world):
    node = EmulatedNode(1, m.Role.TRANSCEIVER, world, Faults(stall_after_s=2.0, stall_s=1.0))
    dec = StreamDecoder()
    node.connect(0.0)
    seen = []
    t = 0.0
    while t < 4.0:
        seen += [(t, x) for x in dec.feed(node.poll(t)) if isinstance(x, m.Status)]
        t += 0.01
    times = [round(s, 2) for s, _ in seen]
    assert times[:4] == [0.0, HEARTBEAT_S, 2 * HEARTBEAT_S, 3 * HEARTBEAT_S]
    assert not [s for s in times if 2.0 <= s < 3.0]  # stalled: silent
    assert [s for s in times if s >= 3.0]  # and back


def test_output_overrun_is_counted(world):
    node = EmulatedNode(2, m.Role.TRANSCEIVER, world, Faults(delay_ms=10_000))
    node.connect(0.0)
    for k in range(OUTPUT_LIMIT_FRAMES + 10):
        node.feed(encode(m.Hello(k)), 0.0)
    assert node.counters.overrun_count >= 10


def test_fault_specs():
    faults = parse_fault_specs(["drop_rate=0.1", "node2.delay_ms=5"], 6)
    assert faults[0].drop_rate == 0.1 and faults[2].delay_ms == 5 and faults[1].delay_ms == 0
    for bad in (["drop_rate"], ["drop_rate=x"], ["node7.drop_rate=0.1"], ["nodeX.drop_rate=1"], ["node1.nope=1"]):
        with pytest.raises(UserError):
            parse_fault_specs(bad, 6)


def test_command_faults_version_and_wrong_port(world):
    dec = StreamDecoder()
    node = EmulatedNode(3, m.Role.TRANSCEIVER, world, Faults(swallow_commands=2, protocol_major=2, node_id_shift=1))
    node.connect(0.0)
    dec.feed(node.poll(0.0))  # boot INFO and the first heartbeat
    assert _talk(node, dec, [m.Hello(1), m.Hello(1)], 0.0) == []  # swallowed: the gateway must retry
    (info,) = _talk(node, dec, [m.Hello(1)], 0.0)
    assert (info.node_id, info.protocol_major) == (4, 2)  # the wrong node, speaking major 2
    assert _talk(node, dec, [m.Config(2)], 0.0) == [m.Nack(2, m.MsgType.CONFIG, m.NackCode.VERSION_MISMATCH)]
    assert node.counters.commands_lost == 2

    lossy = EmulatedNode(3, m.Role.TRANSCEIVER, world, Faults(command_drop_rate=0.5), seed=1)
    lossy.connect(0.0)
    dec = StreamDecoder()
    dec.feed(lossy.poll(0.0))
    answers = _talk(lossy, dec, [m.Stop(k) for k in range(200)], 0.0)
    assert 60 < len(answers) < 140 and lossy.counters.commands_lost == 200 - len(answers)


@pytest.mark.parametrize("faults", [Faults(drop_rate=0.5), Faults(drop_rate=0.5, duplicate_rate=0.3, reorder_rate=0.3)])
def test_final_flag_on_exactly_the_last_report_of_each_superframe(world, faults):
    """FINAL (PROTOCOL.md 3.4) marks the last report the node sends per superframe, also when the
    last slot's report was lost and when the node lost all of them (then there is none)."""
    node = EmulatedNode(4, m.Role.RECEIVER, world, faults, seed=3)
    dec = StreamDecoder()
    node.connect(0.0)
    _talk(node, dec, [m.Config(1), default_schedule(4, LINKS, 2), m.Start(3)], 0.0)
    last_slot = max(s.tx_node for s in default_schedule(4, LINKS).slots if s.report)
    by_sf: dict[int, list[m.CirReport]] = {}
    n_sf = 120
    for k in range(n_sf):
        now = 1.0 + 0.025 * k
        node.feed(encode(m.Sync(5000 + k, 0)), now)
        for x in dec.feed(node.poll(now + 0.02)):
            if isinstance(x, m.CirReport):
                by_sf.setdefault(x.superframe_seq, []).append(x)
    assert node.counters.dropped_reports > 0
    for reps in by_sf.values():
        finals = [bool(x.flags & m.CirFlags.FINAL) for x in reps]
        assert finals == [False] * (len(reps) - 1) + [True], [(x.tx_id, x.flags) for x in reps]
    # the cases that matter happened: the last slot's report lost, yet FINAL on an earlier one ...
    assert any(reps[-1].tx_id != last_slot for reps in by_sf.values())
    # ... and superframes where every report was lost (no FINAL can come: the fallback rule)
    assert len(by_sf) < n_sf


def test_a_short_command_is_nacked_bad_length_and_not_applied(world):
    node = EmulatedNode(4, m.Role.RECEIVER, world)
    dec = StreamDecoder()
    node.connect(0.0)
    dec.feed(node.poll(0.0))
    short_config = codec.frame(m.MsgType.CONFIG, encode(m.Config(7))[6:-4][:-1])  # one byte short
    node.feed(short_config + codec.frame(m.MsgType.START, b"\x08"), 0.5)
    out = [x for x in dec.feed(node.poll(0.5)) if isinstance(x, m.Nack)]
    assert out == [m.Nack(7, m.MsgType.CONFIG, m.NackCode.BAD_LENGTH), m.Nack(0xFFFF, m.MsgType.START, m.NackCode.BAD_LENGTH)]
    assert node.config is None


def test_more_than_32_slots_is_a_schedule_conflict(world):
    node = EmulatedNode(4, m.Role.RECEIVER, world)
    dec = StreamDecoder()
    node.connect(0.0)
    slots = b"".join(struct.pack("<BBI", 0, 0, 1000 + 100 * i) for i in range(33))
    node.feed(codec.frame(m.MsgType.SCHEDULE, struct.pack("<HIIB", 9, 25000, 9000, 33) + slots), 0.0)
    (nack,) = [x for x in dec.feed(node.poll(0.0)) if isinstance(x, m.Nack)]
    assert nack == m.Nack(9, m.MsgType.SCHEDULE, m.NackCode.SCHEDULE_CONFLICT) and node.schedule is None
