"""Model checks at load and the bounded inference worker, with real onnxruntime sessions."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest

from pcc.gateway.service.inference import InferenceWorker, ModelError, load_model
from pcc.runtime.model_dir import load_model_dir, save_model_info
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


def test_worker_keeps_the_newest_and_counts_the_skipped(tmp_path):
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    done, gate = [], threading.Event()

    def slow(epoch, chart, model, t_done):
        gate.wait(5)  # inference "falls behind" until the gate opens
        done.append(epoch.seq)

    worker = InferenceWorker(model, slow, max_pending=2)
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
    assert worker.stats.submitted == 11 and worker.stats.processed == 3


def test_worker_survives_a_failing_epoch(tmp_path):
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    got = []
    worker = InferenceWorker(model, lambda e, c, m, t: got.append(e.seq))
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


def test_an_epoch_nobody_is_in_is_handed_on_without_a_chart(tmp_path):
    """`wants_chart` (the gateway's presence detector) runs first, in the same thread; an epoch it
    declines costs no network run and reaches `on_result` with chart None."""
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    got, asked = [], []
    runs = []
    run_tensor = model.run_tensor
    model.run_tensor = lambda x: runs.append(1) or run_tensor(x)

    def someone_there(epoch):
        asked.append((epoch.seq, threading.current_thread().name))
        return epoch.seq % 2 == 0

    worker = InferenceWorker(model, lambda e, c, m, t: got.append((e.seq, None if c is None else c.round(2).tolist())),
                             wants_chart=someone_there)
    worker.start()
    try:
        for seq in range(1, 5):
            worker.submit(epoch_at(seq, 2.5, 7.0), block=True)
        assert worker.drain(5)
    finally:
        worker.stop()
    assert [seq for seq, _ in asked] == [1, 2, 3, 4] and {name for _, name in asked} == {"pcc-inference"}
    assert got == [(1, None), (2, [2.5, 7.0]), (3, None), (4, [2.5, 7.0])]
    assert len(runs) == 2 and worker.stats.uncharted == 2 and worker.stats.processed == 2
    assert len(worker.stats.compute_ms) == 2  # the timings are the charts' only


def test_a_fast_model_runs_inline_a_slow_one_on_the_thread(tmp_path):
    model = load_model(make_model_dir(tmp_path / "m"), MESH)
    assert 0 < model.run_ms < 1.0  # the fixture network is tiny
    threads = []
    worker = InferenceWorker(model, lambda e, c, m, t: threads.append(threading.current_thread().name),
                             inline_below_ms=1.0)
    worker.start()
    try:
        assert worker.inline
        worker.submit(epoch_at(1, 1, 1))  # returns after on_result ran, here
        assert threads == [threading.current_thread().name]
        slow = dataclasses.replace(model, run_ms=5.0)  # as the paper network measures at load
        worker.swap(slow)
        assert not worker.inline
        worker.submit(epoch_at(2, 1, 1), block=True)
        assert worker.drain(5)
        assert threads[1] == "pcc-inference"
        worker.swap(model)
        worker.submit(epoch_at(3, 1, 1))
        assert threads[2] == threading.current_thread().name and worker.stats.processed == 3
    finally:
        worker.stop()
