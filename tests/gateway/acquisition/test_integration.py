"""The acquisition against `pcc emulate` in a subprocess over TCP: rate, completeness, replay, faults.

Two runs of about ten seconds: a clean one (rate, completeness, recording + replay through the
ring buffer and the shared preprocessing) and a faulty one (corrupt bytes on every link, node 4
unplugged for 5 s, node 2 that stops answering), each fault measured on its own node.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from pcc.gateway.acquisition.node_session import NodeState
from pcc.gateway.acquisition.recorder import EpochRecorder, replay_epochs
from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config
from pcc.gateway.contract import MeshEvent
from pcc.gateway.event_loop import loop_factory
from pcc.runtime.preprocessing import CirPreprocessor
from pcc.simulator import load_scenario
from tests.support.emulate_proc import emulate

pytestmark = [pytest.mark.timeout(120), pytest.mark.realtime]  # realtime: `make test` runs it alone


class StateLog:
    """(monotonic time, node id, state) of every node state change, from the acquisition's events."""

    def __init__(self) -> None:
        self.events: list[tuple[float, int, NodeState]] = []
        self.link_events: list[MeshEvent] = []

    def __call__(self, event: MeshEvent) -> None:
        if event.kind == "node":
            self.events.append((time.monotonic(), int(event.subject), NodeState(event.event)))
        else:
            self.link_events.append(event)

    def first(self, node_id: int, state: NodeState, after: float = 0.0) -> float | None:
        for t, n, st in self.events:
            if n == node_id and st is state and t > after:
                return t
        return None


async def acquire(urls: list[str], seconds: float, *, recorder_path=None, on_epoch=None, event_loop="asyncio", **kwargs):
    cfg = load_mesh_config(node_urls=",".join(urls), **kwargs)
    epochs = []
    states = StateLog()
    acq = Acquisition(cfg, on_epoch=epochs.append, on_event=states, loop_factory=loop_factory(event_loop))
    if on_epoch is not None:
        acq.add_listener(on_epoch)
    recorder = EpochRecorder(recorder_path, cfg) if recorder_path is not None else None
    if recorder is not None:
        acq.add_listener(recorder.write)
    states.t_start = time.monotonic()  # before any port is opened
    await acq.start()
    t0, cpu0 = time.monotonic(), time.process_time()
    await asyncio.sleep(seconds)
    wall, cpu = time.monotonic() - t0, time.process_time() - cpu0
    health = acq.health()
    await acq.stop()
    if recorder is not None:
        recorder.close()
    return cfg, acq, epochs, health, states, wall, cpu


def test_ten_seconds_over_tcp_and_replay(tmp_path):
    pre = CirPreprocessor(links=load_mesh_config().links, scale=8000.0,
                          fill_profile=np.full((14, 90), 0.05, np.float32))  # fmt: skip
    live_tensors = []

    def infer(epoch):  # what the service does with each epoch, before the network
        live_tensors.append((epoch.seq, pre.transform(epoch.cir, epoch.usable_mask)))

    path = tmp_path / "live.h5"
    with emulate() as urls:
        cfg, acq, epochs, h, states, wall, cpu = asyncio.run(acquire(urls, 10.0, recorder_path=path, on_epoch=infer))

    n = len(epochs)
    t_emit = np.array([e.t_emit_monotonic for e in epochs])
    # superframes started: those delivered and those the loop skipped after a host stall (counted;
    # a fresh CI machine stalled once and skipped 7), as tests/gateway/acquisition/test_sessions.py
    skipped = h.superframe.skipped_superframes
    rate_hz = (n - 1 + skipped) / (t_emit[-1] - t_emit[0])
    seqs = np.array([e.seq for e in epochs])
    not_degraded = np.mean([not e.degraded for e in epochs])
    complete = np.mean([e.complete for e in epochs])
    missing = int(acq.ring.link_missing.sum())
    radio_lost = sum(nd.node_rx_errors or 0 for nd in h.nodes)  # the simulator's lost frames, per STATUS
    lag_ms = np.array([e.t_emit_monotonic - e.t_last_report_monotonic for e in epochs if e.complete]) * 1e3
    # with a report lost on air: released with the receiver's FINAL report, not one period later
    lag_lost_ms = np.array([e.t_emit_monotonic - e.t_last_report_monotonic for e in epochs if not e.complete]) * 1e3
    print(f"\n10 s over TCP: {n} epochs, {rate_hz:.3f} Hz, {100 * not_degraded:.2f} % with every link usable, "
          f"{100 * complete:.2f} % with every link fresh; missing reports {missing}, lost on air per the "
          f"nodes {radio_lost}; release lag p99 {np.percentile(lag_ms, 99):.2f} ms (with a lost report: "
          f"{len(lag_lost_ms)} epochs, median {np.median(lag_lost_ms) if len(lag_lost_ms) else float('nan'):.2f} ms); "
          f"gateway CPU {100 * cpu / wall:.1f} % of one core")  # fmt: skip
    assert rate_hz == pytest.approx(40.0, abs=0.5)
    assert n + skipped >= 0.99 * 10.0 * 40.0
    # in order, none twice; a gap only where a host stall skipped a superframe (counted)
    assert np.all(np.diff(seqs) >= 1)
    assert int(np.sum(np.diff(seqs) - 1)) == skipped <= 12
    # The simulated radio loses reports in bursts (simulator/README.md, "Lost reports"): a burst longer
    # than the hold degrades epochs. Expected share: 14 links x p x (1 - 1/b)^hold for loss p and mean
    # burst b (a geometric length), twice that allowed for blocked links and a 10 s sample.
    radio = load_scenario("office").radio
    hold = cfg.timing.hold_frames
    expected_degraded = 14 * radio.lost_report_prob * (1 - 1 / radio.loss_burst_frames) ** hold
    # A report arrives late only where the host stalled: the gateway's SYNC went out late or the
    # emulator answered late, so it came after its superframe's deadline. The epoch went out
    # without it and the report is counted, not delivered twice; each late report can take at most
    # one epoch's completeness (or usability) with it. A host with CPU steal (fresh CI machines,
    # 11-18 % steal) delayed SYNC rounds by up to 23 ms and counted 425 late reports in one run;
    # a clean run counts none. Neither process says when the other was descheduled, so the count
    # is not bounded here; what is checked is that nothing is lost in the gateway.
    late = h.superframe.late_reports
    print(f"late reports {late}, SYNC lateness p99 {h.superframe.sync_lateness_ms_p99} ms, skipped {skipped}")
    late_share = late / n
    assert not_degraded >= 1 - 2 * expected_degraded - 0.01 - late_share, (not_degraded, late_share)
    # Every missing report is one the simulated radio lost (about 0.5 % of frames) or a late one:
    # none lost in the gateway.
    assert missing <= radio_lost + late + 14 * 2 + 10, (missing, radio_lost, h.superframe)
    assert complete >= 0.99 * (1 - 0.005) ** 14 - 0.03 - late_share, (complete, late_share)
    assert h.superframe.duplicate_reports == 0
    # ~6 % of 400 superframes lose a report; without FINAL each would wait ~25 ms for the next one
    assert len(lag_lost_ms) >= 5 and np.median(lag_lost_ms) < 10.0, lag_lost_ms
    assert all(nd.crc_errors == 0 and nd.state == "running" for nd in h.nodes)

    # The recording replayed through the ring buffer and the shared preprocessing: the same tensors.
    replayed = {e.seq: pre.transform(e.cir, e.usable_mask) for e in replay_epochs(path)}
    live_seqs = [seq for seq, _ in live_tensors]
    assert len(replayed) == len(live_tensors), (
        f"replayed {len(replayed)} epochs, live {len(live_tensors)}; only live: "
        f"{sorted(set(live_seqs) - set(replayed))}, only replayed: {sorted(set(replayed) - set(live_seqs))}; "
        f"recorded seqs {_recorded_seqs(path)}")
    for seq, tensor in live_tensors:
        np.testing.assert_array_equal(replayed[seq], tensor)


def _recorded_seqs(path) -> str:
    """The recording's seq column, where it is not one superframe after the other (for a failure's message)."""
    import h5py

    with h5py.File(path, "r") as f:
        seq = np.asarray(f["seq"][:]) if "seq" in f else None
        sizes = {name: f[name].shape[0] for name in f if hasattr(f[name], "shape") and f[name].shape}
    if seq is None:
        return f"(none; datasets {sizes})"
    steps = np.flatnonzero(np.diff(seq) != 1)
    return f"{len(seq)} from {seq[0]} to {seq[-1]}, steps at {[(int(seq[i]), int(seq[i + 1])) for i in steps]}; sizes {sizes}"


@pytest.mark.parametrize("event_loop", ["asyncio", "uvloop"])  # pcc serve's acquisition runs on uvloop's
def test_faults_corrupt_bytes_node_gone_node_silent(event_loop):
    faults = ("corrupt_rate=1e-4", "node4.disconnect_after_s=2", "node4.disconnect_down_s=5",
              "node2.stall_after_s=3", "node2.stall_s=0")  # fmt: skip
    with emulate(*faults) as urls:
        cfg, acq, epochs, h, states, wall, cpu = asyncio.run(acquire(urls, 10.5, event_loop=event_loop))

    t_emit = np.array([e.t_emit_monotonic for e in epochs])
    rate_hz = (len(epochs) - 1) / (t_emit[-1] - t_emit[0])
    crc = sum(nd.crc_errors for nd in h.nodes)
    print(f"\nfaults: {len(epochs)} epochs at {rate_hz:.2f} Hz, CRC/header errors {crc}, "
          f"bytes skipped {sum(nd.bytes_skipped for nd in h.nodes)}")
    # corrupt bytes at 1e-4 per byte on every link: the rate holds and the damage is counted
    assert rate_hz >= 39.0
    assert crc > 0 and all(nd.crc_errors > 0 for nd in h.nodes if nd.id in (3, 5))

    # node 4 unplugged after 2 s for 5 s: epochs go on, degraded; back within 2 s of returning
    lost4 = states.first(4, NodeState.LOST)
    assert lost4 is not None
    back4 = states.first(4, NodeState.RUNNING, after=lost4)
    assert back4 is not None, h.node(4).last_error
    returned = lost4 + 5.0  # the emulator refuses connections for disconnect_down_s
    print(f"node 4: lost at +{lost4 - t_emit[0]:.2f} s, running again {back4 - returned:.2f} s after it returned")
    assert back4 - returned < 2.0
    during = [e for e in epochs if lost4 + 0.2 < e.t_emit_monotonic < returned - 0.2]
    assert len(during) >= 0.97 * 40 * (returned - lost4 - 0.4)
    link4 = [i for i, (_, rx) in enumerate(cfg.link_pairs) if rx == 4]
    assert all(e.degraded and not e.link_mask[link4].any() for e in during)
    # the acquisition said so where it saw it: each of node 4's links went missing, then came back
    for link in (cfg.links[i] for i in link4):
        changes = [e.event for e in states.link_events if e.subject == link]
        assert changes[:2] == ["missing", "present"], (link, changes)

    # node 2 stops answering 3 s after it connected: detected within 1 s
    session2 = acq.sessions[2]
    lost2 = states.first(2, NodeState.LOST)
    assert lost2 is not None
    # The emulator stalls 3 s after it accepted the connection, which is after t_start: this
    # estimate of the stall's start is early, so the detection time below is an upper bound.
    stall_began = states.t_start + 3.0
    print(f"node 2: silent node detected {lost2 - stall_began:.2f} s after it stopped answering")
    assert 0 < lost2 - stall_began < 1.0
    assert session2.counters.lost_events >= 1
