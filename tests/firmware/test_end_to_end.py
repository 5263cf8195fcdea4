"""End to end: six node-host processes (the C firmware on the host, the DW1000 register model
serving one simulated recording) behind `pcc serve --node-urls socket://...`: 40 positions a second,
the positions equal to 1e-6 m to those of `pcc emulate --recording` (the Python emulator playing the
same export) behind the same gateway and model, and a node killed and restarted is re-admitted.

Superframe k plays frame k mod n of the recording at both ends and the gateway numbers its
superframes from 0, so the two runs' positions of superframe k come from the same CIRs. They are
compared where both epochs had all 14 links fresh: a slot a node-host process reached too late on a
busy machine leaves its link to the gateway's hold (the last CIR), which the emulator, computing
every report at SYNC, never needs."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import httpx
import pytest
from websockets.sync.client import connect

from tests.support import firmware
from tests.support.gateway import make_model_dir
from tests.support.procs import run_pcc, start_emulator, start_gateway, wait_for_position

pytestmark = [pytest.mark.realtime, pytest.mark.timeout(600)]  # wall-clock rates: `make test` runs it alone

UNTIL_SEQ = 440  # collect positions up to this superframe (11 s at 40 Hz)
TRANSFORM = [[1.0, 0.0, 3.0], [0.0, 1.0, 2.5]]


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """`pcc simulate` then the export, as a user runs them."""
    firmware.make("host")
    folder = tmp_path_factory.mktemp("e2e")
    done = run_pcc("simulate", "--out", str(folder / "walk.h5"), "--person", "P1", "--minutes", "0.25", "--seed", "29",
                   "--no-pdr", "--quiet")
    assert done.returncode == 0, done.stderr
    exported = folder / "walk.pccrec"
    done = run_pcc_module("pcc.firmware_protocol.emulator.recording", "export", str(folder / "walk.h5"), str(exported))
    assert done.returncode == 0, done.stderr
    model = make_model_dir(folder / "model", dense_seed=29, transform=TRANSFORM)
    return folder, exported, model


def run_pcc_module(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=300,
                          cwd=firmware.REPO)


def collect(base: str, until_seq: int, timeout_s: float = 60.0) -> tuple[dict[int, dict], float]:
    """Every position message of /ws until superframe `until_seq`; and the messages per second."""
    out: dict[int, dict] = {}
    t_first = n = None
    deadline = time.monotonic() + timeout_s
    with connect(base.replace("http", "ws") + "/ws", open_timeout=10) as ws:
        while time.monotonic() < deadline:
            msg = json.loads(ws.recv(timeout=5))
            if msg.get("type") != "position":
                continue
            now = time.monotonic()
            if t_first is None:
                t_first, n = now, 0
            n += 1
            out[msg["seq"]] = msg
            if msg["seq"] >= until_seq:
                break
    rate = (n - 1) / (time.monotonic() - t_first) if n and n > 1 else 0.0
    return out, rate


def node_health(base: str, node_id: int) -> dict:
    return next(nd for nd in httpx.get(base + "/health", timeout=5).json()["nodes"] if nd["id"] == node_id)


def wait_state(base: str, node_id: int, states: set[str], timeout_s: float) -> float:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if node_health(base, node_id)["state"] in states:
            return time.monotonic() - t0
        time.sleep(0.05)
    raise AssertionError(f"node {node_id} not {states} after {timeout_s} s: {node_health(base, node_id)}")


def test_six_node_hosts_behind_pcc_serve_match_the_emulator(walk):
    folder, exported, model = walk
    # -- the C firmware -----------------------------------------------------------------------
    with firmware.node_hosts(exported) as hosts:
        gw, base = start_gateway([h.url for h in hosts], model, folder / "data-firmware")
        try:
            wait_for_position(base, 60, poll_s=0.1)
            ours, rate = collect(base, UNTIL_SEQ)
            health = httpx.get(base + "/health", timeout=5).json()
            # a node unplugged and plugged back: lost, then re-admitted (HELLO, CONFIG, SCHEDULE, START)
            victim = hosts[2]
            victim.kill()
            lost_after_s = wait_state(base, 2, {"lost", "connecting"}, 5.0)
            restarted = firmware.NodeHost(2, exported, port=victim.port).start()
            hosts[2] = restarted
            back_after_s = wait_state(base, 2, {"running"}, 15.0)
            time.sleep(1.5)
            after = node_health(base, 2)
        finally:
            gw.stop()
        codes = {h.node_id: h.stop() for h in hosts}
    assert all(code == 0 for code in codes.values()), (codes, [h.stderr[-3:] for h in hosts])
    # -- the Python emulator on the same export ---------------------------------------------------
    emu, urls = start_emulator(recording=exported)
    try:
        gw, base_emu = start_gateway(urls, model, folder / "data-emulator")
        try:
            wait_for_position(base_emu, 60, poll_s=0.1)
            theirs, rate_emu = collect(base_emu, UNTIL_SEQ)
        finally:
            gw.stop()
    finally:
        emu.stop()

    print(f"\npositions/s over /ws: node-host {rate:.2f}, emulator {rate_emu:.2f}")
    assert rate >= 38, rate
    assert all(nd["state"] == "running" and nd["firmware_version"] == "0.1.0" and nd["crc_errors"] == 0
               for nd in health["nodes"]), health["nodes"]
    # the same superframe from the same CIRs: the same position
    def fresh(p: dict) -> bool:
        return p["x"] is not None and p["n_links"] == 14 and not p["degraded"]

    # the gateway serves the mean of the last three superframes' charts: compare those whose two
    # superframes before were fresh in both runs too
    common = sorted(k for k in ours.keys() & theirs.keys()
                    if all(j in ours and j in theirs and fresh(ours[j]) and fresh(theirs[j]) for j in (k, k - 1, k - 2)))
    worst = max((max(abs(ours[k]["x"] - theirs[k]["x"]), abs(ours[k]["y"] - theirs[k]["y"]),
                     *(abs(a - b) for a, b in zip(ours[k]["chart"], theirs[k]["chart"], strict=True))) for k in common),
                default=None)
    spread = max((abs(ours[k]["x"] - ours[common[0]]["x"]) for k in common), default=0.0)
    print(f"compared {len(common)} superframes with all 14 links fresh in both runs (node-host {len(ours)} positions, "
          f"emulator {len(theirs)}); largest difference {worst} m; the positions span {spread:.3f} m in x")
    assert len(common) >= 60, (len(common), len(ours), len(theirs))
    assert worst is not None and worst <= 1e-6, worst
    assert spread > 0.01  # the positions move: equal positions are not one constant
    print(f"node 2 killed: lost after {lost_after_s:.2f} s, running again {back_after_s:.2f} s after its restart; "
          f"then {after['reports_per_s']:.1f} reports/s")
    assert after["state"] == "running" and after["reports_per_s"] > 20, after
