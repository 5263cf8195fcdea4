"""Emulated nodes over real TCP sockets and real ptys, driven through pyserial like the gateway."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from pcc.firmware_protocol.emulator.mesh import EmulatedMesh
from pcc.firmware_protocol.emulator.node import default_schedule
from pcc.firmware_protocol.wire import messages as m
from pcc.simulator import MeshSimulator, load_person, load_scenario

from .gateway_client import LINKS, TestGateway

pytestmark = [pytest.mark.timeout(60), pytest.mark.realtime]  # realtime: `make test` runs it alone

RECEIVERS = {r: sorted(int(link.split("-")[0]) for link in LINKS if int(link.split("-")[1]) == r) for r in range(6)}


@pytest.fixture(scope="module")
def shared_source():
    """One simulator for the tests that need any plausible walk, not a particular one (building
    the simulator is the slow part); its walk simply continues from test to test."""
    return MeshSimulator(load_scenario("office"), load_person("P1"), seed=11)


@pytest.fixture
def mesh(request, shared_source):
    faults = getattr(request, "param", None)
    with EmulatedMesh(faults=faults, source=shared_source) as mesh_:
        yield mesh_


@pytest.fixture
def fresh_mesh():
    with EmulatedMesh("office", "P1", seed=3) as mesh_:
        yield mesh_


def _gateway(mesh, nodes=None, *, tcp=True) -> TestGateway:
    urls = mesh.start_tcp("127.0.0.1", 0) if tcp else mesh.start_pty()
    gw = TestGateway(urls if nodes is None else [urls[i] for i in nodes])
    time.sleep(0.05)
    return gw


def test_handshake_identifies_every_node(mesh):
    gw = _gateway(mesh)
    try:
        infos = [gw.command(i, m.Hello(7 + i)) for i in range(6)]
    finally:
        gw.close()
    for i, info in enumerate(infos):
        assert isinstance(info, m.Info) and info.seq == 7 + i
        assert info.node_id == i and info.device_id == 0xDECA0130
        assert (info.protocol_major, info.protocol_minor) == (m.PROTOCOL_MAJOR, m.PROTOCOL_MINOR)
        assert info.role == (m.Role.RECEIVER if i >= 4 else m.Role.TRANSCEIVER)
        assert info.max_taps == 1016


def test_commands_are_validated_and_answered_like_firmware(mesh):
    gw = _gateway(mesh, [2])
    try:
        ask = gw.command
        r = ask(0, m.Start(1))
        assert isinstance(r, m.Nack) and r.code == m.NackCode.NOT_CONFIGURED and r.cmd_type == m.MsgType.START
        r = ask(0, m.Config(2, channel=6))
        assert isinstance(r, m.Nack) and r.code == m.NackCode.BAD_PARAMETER and r.detail == 1
        r = ask(0, m.Config(3, prf_mhz=64, preamble_code=3))
        assert r.code == m.NackCode.BAD_PARAMETER and r.detail == 5
        r = ask(0, m.Config(4, cir_taps=90, taps_before_fp=90))
        assert r.code == m.NackCode.BAD_PARAMETER and r.detail == 8
        assert isinstance(ask(0, m.Config(5)), m.Ack)
        # the same seq again is a retransmission: answered again, not applied (no NACK for channel 6)
        assert ask(0, m.Config(5, channel=6)) == m.Ack(5, m.MsgType.CONFIG)
        bad = m.Schedule(6, 25000, 9000, (m.Slot(0, 3000, True), m.Slot(1, 1000, True)))
        assert ask(0, bad).code == m.NackCode.SCHEDULE_CONFLICT
        own = m.Schedule(7, 25000, 9000, (m.Slot(2, 1000, True),))
        assert ask(0, own).code == m.NackCode.SCHEDULE_CONFLICT
        assert isinstance(ask(0, default_schedule(2, LINKS, 8)), m.Ack)
        assert isinstance(ask(0, m.Start(9)), m.Ack)
        r = ask(0, m.Config(10))
        assert r.code == m.NackCode.BUSY
        assert isinstance(ask(0, m.Stop(11)), m.Ack)
        assert isinstance(ask(0, m.Config(12)), m.Ack)
        # an unknown command type is NACKed with its seq
        from pcc.firmware_protocol.wire.codec import frame
        gw.ports[0].ser.write(frame(0x33, (4242).to_bytes(2, "little") + b"xyz"))
        gw.pump(0.2)
        nacks = [x for x in gw.messages(0, m.Nack) if x.seq == 4242]
        assert nacks and nacks[0].code == m.NackCode.UNKNOWN_COMMAND and nacks[0].cmd_type == 0x33
        # a gateway announcing another protocol major is refused
        ask(0, m.Hello(13, protocol_major=2))
        assert ask(0, m.Start(14)).code == m.NackCode.VERSION_MISMATCH
    finally:
        gw.close()


def test_superframes_over_tcp_carry_the_simulated_cirs(fresh_mesh):
    mesh = fresh_mesh
    gw = _gateway(mesh)
    n_sf = 24
    try:
        gw.setup_all()
        gw.run_superframes(n_sf)
        gw.pump(0.6)
    finally:
        gw.close()
    # an independent simulator with the same seed and chunking gives the same physics
    sim = MeshSimulator(load_scenario("office"), load_person("P1"), seed=3)
    walker = sim.walker(rate_hz=40.0)
    walk_parts = [walker.next(20) for _ in range(2)]
    ref = [sim.reports(w) for w in walk_parts]
    ref_cir = np.concatenate([r.cir for r in ref])
    ref_fp = np.concatenate([r.fp_index for r in ref])
    ref_lost = np.concatenate([r.lost for r in ref])
    total = 0
    for r_node in range(6):
        reps = gw.messages(r_node, m.CirReport)
        if r_node == 0:
            assert reps == []
            continue
        seen = {(x.superframe_seq, x.tx_id) for x in reps}
        expected = {(k, t) for k in range(n_sf) for t in RECEIVERS[r_node]
                    if not ref_lost[k, LINKS.index(f"{t}-{r_node}")]}
        assert seen == expected
        for x in reps:
            li = LINKS.index(f"{x.tx_id}-{x.rx_id}")
            k = x.superframe_seq
            assert x.rx_id == r_node and x.fp_index == ref_fp[k, li]
            assert x.n_taps == 90 and x.window_start_tap == (x.fp_index >> 6) - 5
            want = np.clip(np.rint(np.stack([ref_cir[k, li].real, ref_cir[k, li].imag], -1)), -32768, 32767)
            np.testing.assert_array_equal(x.taps, want.astype(np.int16))
            mag = np.abs(x.cir)
            assert (x.fp_ampl1, x.fp_ampl2, x.fp_ampl3) == tuple(int(round(float(v))) for v in mag[[8, 7, 6]])
            assert x.rxpacc == x.rxpacc_nosat > 0 and x.std_noise > 0 and x.lde_threshold > x.std_noise
            assert x.cir_pwr > 0
        total += len(reps)
    assert total >= 14 * n_sf * 0.95
    truth = mesh.world.truth
    assert [row[0] for row in truth] == list(range(n_sf))
    positions = np.concatenate([w.position for w in walk_parts])[:n_sf]
    np.testing.assert_allclose([row[2:4] for row in truth], positions, atol=1e-9)
    assert {row[4] for row in truth} == {1}  # the walker alone
    dt = np.array([abs(t - gw.sync_times[seq]) for seq, t, _, _, _ in truth])
    assert np.median(dt) < 0.005 and dt.max() < 0.1  # a few ms; the tail is a loaded CI machine


def test_heartbeats_at_least_once_a_second(mesh):
    gw = _gateway(mesh, [4])
    try:
        gw.command(0, m.Hello(1))
        gw.pump(2.2)
    finally:
        gw.close()
    times = [t for t, _ in gw.timed(0, m.Status)]
    assert len(times) >= 3
    assert max(np.diff(times)) < 1.0
    assert gw.messages(0, m.Status)[-1].state == m.NodeState.IDLE


def test_pty_handshake_and_reports(mesh):
    gw = _gateway(mesh, [1, 4], tcp=False)
    try:
        assert all(p.url.startswith("/dev/") for p in gw.ports)
        info = gw.setup(1)
        assert info.node_id == 4
        gw.setup(0)
        gw.run_superframes(8)
        gw.pump(0.3)
    finally:
        gw.close()
    node4 = gw.messages(1, m.CirReport)
    assert {x.superframe_seq for x in node4} == set(range(8)) and len(node4) >= 8 * 4 * 0.9
    assert {x.tx_id for x in node4} == {0, 1, 2, 3}
    assert len(gw.messages(0, m.CirReport)) >= 6  # node 1 hears node 0 only
    assert gw.ports[1].decoder.stats.bytes_skipped == 0


def _run(mesh, nodes, n_sf=16, settle_s=0.3):
    gw = _gateway(mesh, nodes)
    try:
        for i in range(len(nodes)):
            gw.setup(i) if nodes[i] else gw.command(i, m.Hello(1))
        gw.run_superframes(n_sf)
        gw.pump(settle_s)
    finally:
        gw.close()
    return gw


@pytest.mark.parametrize("mesh", [["node4.drop_rate=1", "node5.drop_rate=0.5"]], indirect=True)
def test_fault_drop(mesh):
    gw = _run(mesh, [3, 4, 5])
    assert len(gw.messages(0, m.CirReport)) >= 15 * 3 * 0.9
    assert gw.messages(1, m.CirReport) == []
    n5 = len(gw.messages(2, m.CirReport))
    assert 0.2 * 64 < n5 < 0.8 * 64
    assert mesh.nodes[4].counters.dropped_reports >= 60


@pytest.mark.parametrize("mesh", [["corrupt_rate=0.002", "garbage_rate=0.3"]], indirect=True)
def test_fault_corrupt_and_garbage_cost_only_damaged_frames(mesh):
    gw = _gateway(mesh, [4])
    try:
        for _ in range(20):  # commands may be corrupted too: retry like the gateway does
            try:
                gw.setup(0)
                break
            except (TimeoutError, AssertionError):
                continue
        gw.run_superframes(40)
        gw.pump(0.3)
    finally:
        gw.close()
    st = gw.ports[0].decoder.stats
    reps = gw.messages(0, m.CirReport)
    assert st.crc_errors + st.header_errors > 0 and st.bytes_skipped > 0
    assert 40 * 4 * 0.3 < len(reps) < 40 * 4
    # what did get through is intact: diagnostics agree with the taps
    for x in reps:
        assert x.fp_ampl3 == int(round(float(np.abs(x.cir)[6])))


@pytest.mark.parametrize("mesh", [["delay_ms=150"]], indirect=True)
def test_fault_delay(mesh):
    gw = _run(mesh, [4], n_sf=8, settle_s=0.5)
    lat = [t_rx - gw.sync_mono[x.superframe_seq] for t_rx, x in gw.timed(0, m.CirReport)]
    assert len(lat) >= 8 * 4 * 0.9 and min(lat) > 0.150 + 0.009  # delay + report_offset_us


@pytest.mark.parametrize("mesh", [["duplicate_rate=1", "reorder_rate=1"]], indirect=True)
def test_fault_duplicate_and_reorder(mesh):
    gw = _run(mesh, [4], n_sf=6)
    reps = gw.messages(0, m.CirReport)
    by_sf: dict[int, list[int]] = {}
    for x in reps:
        by_sf.setdefault(x.superframe_seq, []).append(x.tx_id)
    assert by_sf
    for tx in by_sf.values():
        assert all(tx.count(t) == 2 for t in set(tx))  # every report twice
        assert tx != sorted(tx)  # not in slot order


@pytest.mark.parametrize("mesh", [["node4.disconnect_after_s=0.4", "node4.disconnect_down_s=0.5"]], indirect=True)
def test_fault_disconnect_and_come_back(mesh):
    urls = mesh.start_tcp("127.0.0.1", 0)
    ser = serial.serial_for_url(urls[4], timeout=0.1)
    t0 = time.monotonic()
    data = b""
    with pytest.raises(serial.SerialException):
        while time.monotonic() - t0 < 3:
            chunk = ser.read(4096)
            data += chunk
            if not chunk and ser.in_waiting == 0:
                ser.write(b"\x00")  # a closed peer shows on write or read
    gone = time.monotonic() - t0
    ser.close()
    assert 0.3 < gone < 1.5
    with pytest.raises(serial.SerialException):  # unplugged: nobody listens
        serial.serial_for_url(urls[4], timeout=0.1)
    time.sleep(0.6)
    gw = TestGateway([urls[4]])
    try:
        r = gw.command(0, m.Start(5))  # back, but reset: it lost its configuration
        assert isinstance(r, m.Nack) and r.code == m.NackCode.NOT_CONFIGURED
    finally:
        gw.close()
    assert mesh.nodes[4].counters.disconnects >= 1


@pytest.mark.parametrize("mesh", [["node4.stall_after_s=1.0", "node4.stall_s=1.0"]], indirect=True)
def test_fault_stop_answering_then_recover(mesh):
    gw = _gateway(mesh, [4])
    try:
        gw.setup(0)  # well inside the first second
        since = mesh.nodes[4].connected_at
        time.sleep(max(0.0, 1.1 - (time.monotonic() - since)))
        with pytest.raises(TimeoutError):
            gw.command(0, m.Hello(50), timeout_s=0.3)
        mark = len(gw.ports[0].received)
        gw.pump(0.2)
        assert len(gw.ports[0].received) == mark  # silent: not even heartbeats
        time.sleep(max(0.0, 2.1 - (time.monotonic() - since)))
        assert isinstance(gw.command(0, m.Hello(51)), m.Info)
    finally:
        gw.close()


def test_faults_change_while_running(mesh):
    gw = _gateway(mesh, [4])
    try:
        gw.setup(0)
        gw.run_superframes(8)
        gw.pump(0.2)
        before = len(gw.messages(0, m.CirReport))
        mesh.set_fault("drop_rate", 1.0, node=4)
        gw.run_superframes(8, first_seq=100)
        gw.pump(0.2)
    finally:
        gw.close()
    assert before >= 28
    assert not [x for x in gw.messages(0, m.CirReport) if x.superframe_seq >= 100]
    with pytest.raises(Exception, match="unknown fault"):
        mesh.set_fault("nonsense", 1)


def test_port_in_use_is_a_clear_error(mesh):
    import socket

    from pcc.errors import UserError

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(UserError, match=f"node 0 on 127.0.0.1:{port}"):
            mesh.start_tcp("127.0.0.1", port)


def test_unknown_person_is_a_user_error():
    from pcc.errors import UserError

    with pytest.raises(UserError, match="unknown person"):
        EmulatedMesh("office", "P7")
