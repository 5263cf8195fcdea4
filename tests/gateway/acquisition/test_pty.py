"""The same serial path over pseudo-terminals: emulated nodes on ptys, opened by their device path."""

from __future__ import annotations

import asyncio

import pytest

from pcc.firmware_protocol.emulator.mesh import EmulatedMesh
from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config
from pcc.gateway.event_loop import loop_factory

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone


@pytest.mark.timeout(60)
@pytest.mark.parametrize("event_loop", ["asyncio", "uvloop"])  # pcc serve's acquisition runs on uvloop's
def test_acquisition_over_ptys(event_loop):
    with EmulatedMesh("office", "P0", seed=3) as mesh:
        paths = mesh.start_pty()
        assert all(p.startswith("/dev/") for p in paths)
        epochs = []

        async def run():
            acq = Acquisition(load_mesh_config(node_urls=",".join(paths)), on_epoch=epochs.append,
                              loop_factory=loop_factory(event_loop))
            await acq.start()
            # the 2 s of 40 Hz start once every node runs: on a loaded CI machine the six handshakes
            # alone can take a few hundred milliseconds
            for _ in range(100):
                if all(n.state == "running" for n in acq.health().nodes):
                    break
                await asyncio.sleep(0.05)
            await asyncio.sleep(2.0)
            h = acq.health()
            await acq.stop()
            return h

        h = asyncio.run(run())
    assert all(n.state == "running" for n in h.nodes)
    # 2 s at 40 Hz; superframes the loop skipped after a host stall are counted (a fresh CI machine
    # delivered 72 once)
    assert len(epochs) + h.superframe.skipped_superframes >= 75, (len(epochs), h.superframe)
    # seed 3's radio loses one link for longer than the hold in superframes 43-44 (a burst, the same
    # every run); a loaded 2-core CI machine can stall the process long enough to add one or two
    # more (a whole superframe past its deadline), which the allowance of 4 covers
    degraded = [e.seq for e in epochs if e.degraded]
    assert len(degraded) <= 4, degraded
    assert h.link("3-5").reports >= 70


@pytest.mark.timeout(60)
def test_node_reset_on_a_pty_is_reconfigured():
    # On a pty the disconnect fault resets the node (INFO seq 0xFFFF, back to IDLE) without the
    # port going away: the session must notice and configure it again.
    with EmulatedMesh("office", "P0", seed=4, faults=["node5.disconnect_after_s=2.5", "node5.disconnect_down_s=0.3"]) as mesh:
        paths = mesh.start_pty()
        epochs = []

        async def run():
            acq = Acquisition(load_mesh_config(node_urls=",".join(paths)), on_epoch=epochs.append)
            await acq.start()
            # the node resets at 2.5 s and would again at ~5.3 s; in between it must come back.
            # Wait for that (five superframes with its link), up to 5.0 s: on a loaded CI machine
            # the reconfiguration can take most of the second, and a host stall more
            t0 = asyncio.get_running_loop().time()
            await asyncio.sleep(3.0)
            link = load_mesh_config().links.index("3-5")
            while asyncio.get_running_loop().time() - t0 < 5.0:
                if len(epochs) >= 5 and all(e.link_mask[link] for e in epochs[-5:]):
                    break
                await asyncio.sleep(0.025)
            h = acq.health()
            await acq.stop()
            return h

        h = asyncio.run(run())
    n5 = h.node(5)
    assert n5.lost_events >= 1 and n5.state == "running", n5.last_error
    link35 = load_mesh_config().links.index("3-5")
    assert epochs[-1].link_mask[link35] and epochs[-5].link_mask[link35]  # node 5 reports again
