"""Model checks at load and the bounded inference worker, with real onnxruntime sessions."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from pcc.gateway.service.pipeline.inference import ModelError, load_model
from pcc.gateway.service.pipeline.latency import LatencyHistograms
from pcc.gateway.service.pipeline.positions import PositionEstimator
from pcc.gateway.service.pipeline.superframe import SuperframePipeline
from pcc.gateway.service.pipeline.worker import SuperframeWorker
from pcc.gateway.service.zones.geometry import ZoneTracker
from pcc.runtime.model_dir import load_model_dir, save_model_info
from pcc.runtime.presence import PresenceState
from tests.support.gateway import MESH, epoch_at, make_model_dir


def test_load_checks_and_warm_up(tmp_path):
    model = load_model(make_model_dir(tmp_path / "ok"), MESH)
    assert model.warmup_ms > 0 and len(model.sha256) == 64
    np.testing.assert_allclose(model.chart(epoch_at(1, 2.5, 7.0).cir, None), [2.5, 7.0], atol=1e-3)

    with pytest.raises(ModelError, match="returns non-finite"):
        load_model(make_model_dir(tmp_path / "nan", bias=(float("nan"), 0.0)), MESH)
    fast = make_model_dir(tmp_path / "rate")
    info = load_model_dir(fast).info
    info.rate_hz = 100.0
    save_model_info(fast, info)
    with pytest.raises(ModelError, match="100.0 Hz"):
        load_model(fast, MESH)
    broken = make_model_dir(tmp_path / "json")
    (broken / "model.json").write_text("{not json")
    with pytest.raises(ModelError, match="cannot read"):
        load_model(broken, MESH)
    truncated = make_model_dir(tmp_path / "truncated")
    data = (truncated / "model.onnx").read_bytes()
    (truncated / "model.onnx").write_bytes(data[: len(data) // 3])
    with pytest.raises(ModelError, match="not a usable ONNX model"):
        load_model(truncated, MESH)


def test_a_subset_model_picks_its_links_from_the_full_mesh(tmp_path):
    # the model's link 0 is the mesh's "1-2": the probe tap must be read from there
    model = load_model(make_model_dir(tmp_path / "sub", links=["1-2", "0-1"]), MESH)
    e = epoch_at(1, 0.0, 0.0)
    cir = e.cir.copy()
    cir[3, 20] = 500.0  # mesh link 3 = "1-2"; 10 * 500 / 1000 = 5
    cir[0, 20] = 300.0  # mesh link 0 = "0-1" -> model link 1 -> v = 3
    np.testing.assert_allclose(model.chart(cir, None), [5.0, 3.0], atol=1e-3)


def _charting(model):
    """The worker's work for these tests: one epoch -> (seq, its chart)."""
    return lambda epoch: (epoch.seq, model.epoch_chart(epoch))


def test_worker_keeps_the_newest_and_counts_the_skipped(tmp_path):
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    done, gate = [], threading.Event()

    def slow(result):
        gate.wait(5)  # the pipeline "falls behind" until the gate opens
        done.append(result[0])

    worker = SuperframeWorker(_charting(model), slow, max_pending=2)
    worker.start()
    try:
        worker.submit(epoch_at(1, 1, 1))
        time.sleep(0.2)  # epoch 1 is now being processed (held at the gate)
        for seq in range(2, 12):
            worker.submit(epoch_at(seq, 1, 1))
        assert worker.stats.skipped == 8  # 2..9 pushed out, 10 and 11 wait
        gate.set()
        assert worker.drain(5)
    finally:
        worker.stop()
    assert done == [1, 10, 11]
    assert worker.stats.submitted == 11 and worker.stats.errors == 0


def test_worker_survives_a_failing_epoch(tmp_path):
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    got = []
    worker = SuperframeWorker(_charting(model), lambda r: got.append(r[0]))
    worker.start()
    try:
        bad = epoch_at(1, 1, 1)
        object.__setattr__(bad, "cir", np.zeros((3, 90), np.complex64))  # wrong number of links
        worker.submit(bad)
        worker.submit(epoch_at(2, 1, 1), block=True)
        assert worker.drain(5)
    finally:
        worker.stop()
    assert got == [2] and worker.stats.errors == 1 and "links" in worker.stats.last_error


class _Room:
    """Presence as a rule of the superframe's number (someone there on even ones): the pipeline's
    decision, not the detector's statistics, is what this test is about."""

    chart_background = None

    def __init__(self):
        self.detector = SimpleNamespace(learning=False)
        self.asked = []

    def update(self, epoch):
        self.asked.append((epoch.seq, threading.current_thread().name))
        present = epoch.seq % 2 == 0
        return PresenceState(present=present, score=1.0 if present else 0.0, changed=epoch.seq > 1)

    def set_model_room(self, stats):
        pass

    def aligned_reports(self, epoch):
        return None  # no alignment to share: the chart aligns its own

    def note_chart(self, t, chart):
        pass


def test_an_epoch_nobody_is_in_gets_no_chart(tmp_path):
    """Presence runs first, in the worker's thread; an epoch nobody is in costs no network run and
    comes out as an absent position, its occupancy change with it."""
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    runs = []
    run_tensor = model.run_tensor
    model.run_tensor = lambda x: runs.append(1) or run_tensor(x)
    room = _Room()
    pipeline = SuperframePipeline(room=room, estimator=PositionEstimator(), zones=ZoneTracker(),
                                  latency=LatencyHistograms())
    pipeline.swap(model, None)
    got = []
    worker = SuperframeWorker(pipeline.process, got.append)
    worker.start()
    try:
        for seq in range(1, 5):
            worker.submit(epoch_at(seq, 2.5, 7.0), block=True)
        assert worker.drain(5)
    finally:
        worker.stop()
    assert [seq for seq, _ in room.asked] == [1, 2, 3, 4] and {name for _, name in room.asked} == {"pcc-inference"}
    assert [(o.position.position.seq, o.position.position.present) for o in got] == [(1, False), (2, True), (3, False), (4, True)]
    assert [round(o.position.position.u, 2) for o in got if o.position.position.present] == [2.5, 2.5]
    assert [o.occupancy is not None for o in got] == [False, True, True, True]
    assert len(runs) == 2 and pipeline.stats.uncharted == 2 and pipeline.stats.processed == 2
    assert len(pipeline.stats.compute_ms) == 2  # the timings are the charts' only


def test_inline_work_runs_in_the_callers_thread_threaded_work_on_the_thread(tmp_path):
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    assert 0 < model.run_ms < 1.0  # the fixture network is tiny: a gateway runs it inline
    threads = []
    worker = SuperframeWorker(_charting(model), lambda r: threads.append(threading.current_thread().name))
    worker.start()
    try:
        worker.inline = True
        worker.submit(epoch_at(1, 1, 1))  # returns after deliver ran, here
        assert threads == [threading.current_thread().name]
        worker.inline = False  # as for a model slower than inference_inline_below_ms
        worker.submit(epoch_at(2, 1, 1), block=True)
        assert worker.drain(5)
        assert threads[1] == "pcc-inference"
        worker.inline = True
        worker.submit(epoch_at(3, 1, 1))
        assert threads[2] == threading.current_thread().name and worker.stats.submitted == 3
    finally:
        worker.stop()
