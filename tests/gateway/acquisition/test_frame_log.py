"""The serial frame dump (Klipper's dump_debug): bounded per direction, readable, logged on loss."""

from __future__ import annotations

import asyncio
import logging
import time

import numpy as np

from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.codec import encode
from pcc.gateway.acquisition.node_session import NodeState
from pcc.gateway.acquisition.serial_link import FrameLog

from .test_sessions import one_node_config, peers, run_session  # noqa: F401 - peers is a fixture


def test_the_log_keeps_the_last_frames_each_way_in_time_order():
    log = FrameLog(frames_each_way=5)
    for k in range(20):
        log.sent(float(k), encode(m.Sync(k, 0)))
        log.received(k + 0.5, [m.Status(k, m.NodeState.RUNNING, 0, 0, 0, 0, 0, 0, 2350, 3300)])
    log.event(19.9, "declared lost: silent")
    recs = log.records()
    assert [r.direction for r in recs].count("tx") == 5 and [r.direction for r in recs].count("rx") == 5
    assert [r.t_monotonic for r in recs] == sorted(r.t_monotonic for r in recs)
    assert recs[0].t_monotonic == 15.0 and recs[-1].item == "declared lost: silent"
    text = log.format(now_monotonic=20.0, title="node 3")
    lines = text.splitlines()
    assert lines[0] == "node 3: last 5 frames received, 5 sent (of at most 5 each way)"
    assert len(lines) == 12
    assert "-5.000 s  tx  SYNC superframe_seq=15 gateway_time_us=0  [a5 5a 04 0c 00" in lines[1]
    assert "rx  STATUS uptime_ms=15 state=RUNNING" in lines[2]


def test_a_cir_report_is_summarised_without_its_taps():
    log = FrameLog()
    rep = m.CirReport(7, 0, 4, 1, 47847, 1, 2, 3, 4, 118, 118, 44, 1116, 737, 8, np.zeros((90, 2), np.int16))
    log.received(1.0, [rep])
    log.sent(1.0, encode(rep))
    rx, tx = log.format(now_monotonic=1.0).splitlines()[1:]
    assert rx.endswith("rx  CIR_REPORT superframe_seq=7 tx_id=0 rx_id=4 rx_timestamp=1 fp_index=47847 fp_ampl1=1 "
                       "fp_ampl2=2 fp_ampl3=3 cir_pwr=4 rxpacc=118 rxpacc_nosat=118 std_noise=44 "
                       "lde_threshold=1116 window_start_tap=737 flags=8 taps=[90]")
    assert tx.endswith(" ... (404 B)]")


def test_a_lost_node_logs_its_dump_with_the_handshake(peers, caplog):  # noqa: F811 - the fixture
    peer = peers(0)
    marks = {}

    def until(s):
        if s.state is NodeState.RUNNING and "mute" not in marks:
            peer.mute = True
            marks["mute"] = time.monotonic()
        return s.state is NodeState.LOST

    with caplog.at_level(logging.INFO, logger="pcc.gateway.acquisition.node_session"):
        s = asyncio.run(run_session(one_node_config(peer.url), until, timeout_s=4.0))
    assert s.state is NodeState.LOST
    dumps = [r.getMessage() for r in caplog.records if "frames received" in r.getMessage()]
    assert len(dumps) == 1, [r.getMessage() for r in caplog.records]
    dump = dumps[0]
    assert dump.startswith(f"node 0 ({peer.url}): last ")
    for sent in ("tx  HELLO seq=", "tx  CONFIG seq=", "tx  SCHEDULE seq=", "tx  START seq="):
        assert sent in dump, sent
    for received in ("rx  INFO seq=", "rx  ACK seq="):
        assert received in dump, received
    assert "opened" in dump and dump.splitlines()[-1].endswith("declared lost: " + s.last_error)
    later = s.serial_dump().splitlines()[1:]  # on demand after the loss: the same records, older by now

    def what(lines):
        return [line.split(" s  ", 1)[1] for line in lines]

    assert what(later)[: len(dump.splitlines()) - 1] == what(dump.splitlines()[1:])
