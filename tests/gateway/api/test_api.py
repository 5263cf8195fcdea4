"""The HTTP API over real uvicorn on loopback, a real SQLite file and a real ONNX model."""

from __future__ import annotations

import json
import time

import httpx
import numpy as np
import pytest

from pcc.gateway.contract import MeshEvent
from tests.support.gateway import epoch_at, make_model_dir, wait_until

# a transform with rotation, scale and offset: x = 0.5u - 0.2v + 1, y = 0.1u + 0.4v - 2
M = np.array([[0.5, -0.2, 1.0], [0.1, 0.4, -2.0]])


def _xy(u, v):
    return M @ np.array([u, v, 1.0])


def _feed_and_wait(server, epochs):
    before = server.gateway.publisher.published
    for e in epochs:
        server.feed(e)
        wait_until(lambda n=e.seq: server.gateway.latest and server.gateway.latest.position.seq == n, 2.0)
    assert server.gateway.publisher.published >= before + 1


def test_position_before_and_after_first_superframe(make_server, model_dir):
    server = make_server(model_dir)
    r = httpx.get(server.url + "/position")
    assert r.status_code == 503 and "no position yet" in r.json()["detail"]
    _feed_and_wait(server, [epoch_at(1, 3.0, 4.0)])
    p = httpx.get(server.url + "/position").json()
    assert p["seq"] == 1 and p["calibrated"] is False and p["x"] is None and p["y"] is None
    assert p["chart"] == pytest.approx([3.0, 4.0], abs=1e-3)
    assert p["n_links"] == 14 and 0.99 <= p["quality"] <= 1.0
    assert set(p) >= {"seq", "t", "x", "y", "chart", "calibrated", "n_links", "quality"}


def test_calibrate_with_chart_points_then_positions_in_metres(make_server, model_dir):
    server = make_server(model_dir)
    pts = [(1.0, 1.0), (8.0, 2.0), (4.0, 9.0), (6.0, 6.0)]
    body = {"kind": "affine", "points": [{"x": _xy(u, v)[0], "y": _xy(u, v)[1], "chart": [u, v]} for u, v in pts]}
    r = httpx.post(server.url + "/calibrate", json=body)
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["n_points"] == 4 and out["rmse_m"] < 1e-9
    np.testing.assert_allclose(out["matrix"], M, atol=1e-9)
    _feed_and_wait(server, [epoch_at(2, 5.0, 5.0)])
    p = httpx.get(server.url + "/position").json()
    assert p["calibrated"] is True
    assert [p["x"], p["y"]] == pytest.approx(list(_xy(5.0, 5.0)), abs=2e-3)
    cal = httpx.get(server.url + "/calibration").json()
    assert cal["active"]["id"] == out["id"] and cal["active"]["source"] == "calibration"
    assert cal["history"][0]["id"] == out["id"] and cal["history"][0]["active"] is True


def test_failed_calibrations_leave_the_active_transform(make_server, model_dir):
    server = make_server(model_dir)
    good = {"points": [{"x": 0, "y": 0, "chart": [0, 0]}, {"x": 1, "y": 0, "chart": [1, 0]},
                       {"x": 0, "y": 1, "chart": [0, 1]}]}
    assert httpx.post(server.url + "/calibrate", json=good).status_code == 201
    active = httpx.get(server.url + "/calibration").json()["active"]

    def refused(body, fragment, raw=False):
        kw = {"content": body, "headers": {"content-type": "application/json"}} if raw else {"json": body}
        r = httpx.post(server.url + "/calibrate", **kw)
        assert r.status_code == 422, r.text
        assert fragment in json.dumps(r.json()["detail"])
        assert httpx.get(server.url + "/calibration").json()["active"] == active

    two = {"points": good["points"][:2]}
    refused(two, "at least 3 reference points")
    refused({"points": [{"x": i, "y": i, "chart": [i, 2 * i]} for i in range(5)]}, "collinear")
    refused('{"points": [{"x": NaN, "y": 0, "chart": [0, 0]}, {"x": 1, "y": 0, "chart": [1, 0]},'
            ' {"x": 0, "y": 1, "chart": [0, 1]}]}', "finite", raw=True)
    refused({"points": [{"x": 0, "y": 0, "t_start": 1.0, "t_end": 2.0}] * 3}, "no chart positions between")
    refused({"points": [{"x": 0, "y": 0, "t_start": 5.0, "t_end": 2.0}] * 3}, "before t_start")
    refused({"points": good["points"], "kind": "projective"}, "affine")
    refused({"points": [{"x": 0, "y": 0, "chart": [1, 1]}] * 2, "kind": "similarity"}, "same room position")
    refused({"points": []}, "at least 1")
    # similarity needs only two distinct points
    r = httpx.post(server.url + "/calibrate", json={"points": good["points"][:2], "kind": "similarity"})
    assert r.status_code == 201 and r.json()["n_points"] == 2


def test_calibrate_from_intervals_of_the_gateways_own_chart_history(make_server, model_dir):
    server = make_server(model_dir)
    t0 = time.time() - 100
    stands = [(2.0, 2.0), (8.0, 3.0), (3.0, 8.0)]
    seq, points = 0, []
    rng = np.random.default_rng(5)
    for k, (u, v) in enumerate(stands):
        t_start = t0 + 10 * k
        for i in range(20):  # 0.5 s standing still, chart noise around (u, v)
            seq += 1
            e = epoch_at(seq, u + rng.normal(0, 0.05), v + rng.normal(0, 0.05), t=t_start + i / 40)
            server.feed(e)
            wait_until(lambda s=seq: server.gateway.latest and server.gateway.latest.position.seq == s, 2.0)
        x, y = _xy(u, v)
        points.append({"x": x, "y": y, "t_start": t_start, "t_end": t_start + 19 / 40})
    r = httpx.post(server.url + "/calibrate", json={"points": points})
    assert r.status_code == 201, r.text
    np.testing.assert_allclose(r.json()["matrix"], M, atol=0.03)
    stored = httpx.get(server.url + "/calibration").json()["history"][0]["points"]
    assert [p["n_frames"] for p in stored] == [20, 20, 20]


def test_bearer_token_on_mutating_endpoints(make_server, model_dir):
    server = make_server(model_dir, api_token="s3cret")
    body = {"points": [{"x": 0, "y": 0, "chart": [0, 0]}, {"x": 1, "y": 0, "chart": [1, 0]}, {"x": 0, "y": 1, "chart": [0, 1]}]}
    assert httpx.post(server.url + "/calibrate", json=body).status_code == 401
    assert httpx.post(server.url + "/calibrate", json=body, headers={"Authorization": "Bearer nope"}).status_code == 401
    assert httpx.post(server.url + "/model", json={"path": "/x"}).status_code == 401
    assert httpx.post(server.url + "/calibrate", json=body, headers={"Authorization": "Bearer s3cret"}).status_code == 201
    assert httpx.get(server.url + "/calibration").status_code == 200  # reading needs no token
    assert httpx.get(server.url + "/health").status_code == 200


def test_request_size_limit(make_server, model_dir):
    server = make_server(model_dir, max_body_bytes=2048)
    big = {"points": [{"x": 0.0, "y": 0.0, "chart": [0.0, 0.0]}] * 200}
    r = httpx.post(server.url + "/calibrate", json=big)
    assert r.status_code == 413 and "limit" in r.json()["detail"]

    def chunks():  # no Content-Length: counted while streaming
        yield b'{"points": ['
        for _ in range(300):
            yield b'{"x": 0, "y": 0, "chart": [0, 0]},'
        yield b"]}"

    r = httpx.post(server.url + "/calibrate", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_health_metrics_docs(make_server, model_dir):
    server = make_server(model_dir)
    _feed_and_wait(server, [epoch_at(i, 1.0, 1.0) for i in range(1, 4)])
    h = httpx.get(server.url + "/health").json()
    assert h["model"]["sha256"] and h["model"]["links"][0] == "0-1"
    assert h["inference"]["processed"] >= 3 and h["inference"]["latency_ms_p50"] is not None
    assert {"nodes", "links", "superframe", "positions", "calibration"} <= set(h)
    m = httpx.get(server.url + "/metrics")
    assert m.status_code == 200 and "pcc_positions_published_total" in m.text
    assert "pcc_inference_duration_seconds_bucket" in m.text and "pcc_pipeline_latency_seconds_count" in m.text
    schema = httpx.get(server.url + "/openapi.json").json()
    assert {"/position", "/calibrate", "/calibration", "/health", "/metrics"} <= set(schema["paths"])
    assert httpx.get(server.url + "/docs").status_code == 200
    assert httpx.get(server.url + "/mesh").json()["links"][0] == "0-1"
    page = httpx.get(server.url + "/")
    assert page.status_code == 200 and "<html" in page.text.lower()


def test_model_mismatch_corrupt_and_hot_swap(make_server, model_dir, tmp_path):
    server = make_server(model_dir)
    old_hash = server.gateway.model.sha256
    corrupt = make_model_dir(tmp_path / "corrupt")
    (corrupt / "model.onnx").write_bytes(b"\x08\x07garbage, not a protobuf" * 10)
    r = httpx.post(server.url + "/model", json={"path": str(corrupt)})
    assert r.status_code == 422 and "not a usable ONNX model" in r.json()["detail"]
    wrong_links = make_model_dir(tmp_path / "links", links=["0-1", "0-9"])
    r = httpx.post(server.url + "/model", json={"path": str(wrong_links)})
    assert r.status_code == 422 and "0-9" in r.json()["detail"] and "does not have" in r.json()["detail"]
    wrong_fp = make_model_dir(tmp_path / "fp", first_path_tap=12)
    r = httpx.post(server.url + "/model", json={"path": str(wrong_fp)})
    assert r.status_code == 422 and "first path" in r.json()["detail"]
    r = httpx.post(server.url + "/model", json={"path": str(tmp_path / "nowhere")})
    assert r.status_code == 422 and "does not exist" in r.json()["detail"]
    assert server.gateway.model.sha256 == old_hash
    _feed_and_wait(server, [epoch_at(1, 2.0, 3.0)])  # the old model keeps serving
    assert httpx.get(server.url + "/position").json()["chart"] == pytest.approx([2.0, 3.0], abs=1e-3)

    shifted = make_model_dir(tmp_path / "shifted", bias=(100.0, 0.0))
    r = httpx.post(server.url + "/model", json={"path": str(shifted)})
    assert r.status_code == 200, r.text
    assert r.json()["active"]["sha256"] != old_hash and len(r.json()["registry"]) == 2
    _feed_and_wait(server, [epoch_at(2, 2.0, 3.0)])
    assert httpx.get(server.url + "/position").json()["chart"] == pytest.approx([102.0, 3.0], abs=1e-3)


def test_restarted_gateway_has_the_same_calibration_and_model(make_server, model_dir, tmp_path):
    check_restart_keeps_state(make_server, model_dir, tmp_path, f"sqlite:///{tmp_path / 'restart.db'}")


@pytest.mark.postgres
def test_restarted_gateway_on_postgres(make_server, model_dir, tmp_path, postgres_url):
    from pcc.gateway.service.store import migrate

    migrate(postgres_url, "base", downgrade=True)  # a clean database
    try:
        check_restart_keeps_state(make_server, model_dir, tmp_path, postgres_url)
    finally:
        migrate(postgres_url, "base", downgrade=True)


def check_restart_keeps_state(make_server, model_dir, tmp_path, db):
    first = make_server(model_dir, db=db)
    other = make_model_dir(tmp_path / "other", bias=(1.0, 1.0))
    assert httpx.post(first.url + "/model", json={"path": str(other)}).status_code == 200
    body = {"points": [{"x": 1, "y": 1, "chart": [0, 0]}, {"x": 3, "y": 1, "chart": [1, 0]}, {"x": 1, "y": 4, "chart": [0, 1]}]}
    cal = httpx.post(first.url + "/calibrate", json=body).json()
    _feed_and_wait(first, [epoch_at(i, 1.0, 1.0) for i in range(1, 6)])
    before = httpx.get(first.url + "/position").json()
    model_hash = first.gateway.model.sha256
    first.stop()

    second = make_server(None, db=db)  # no --model: the registry's active one
    assert second.gateway.model.sha256 == model_hash
    active = httpx.get(second.url + "/calibration").json()["active"]
    assert active["id"] == cal["id"] and active["matrix"] == cal["matrix"]
    _feed_and_wait(second, [epoch_at(1, 1.0, 1.0)])
    after = httpx.get(second.url + "/position").json()
    assert [after["x"], after["y"]] == pytest.approx([before["x"], before["y"]], abs=1e-6)
    # the position log of the first run reached the database
    assert second.gateway.store.count_positions() >= 5


def test_model_transform_is_used_until_a_calibration(make_server, tmp_path):
    shipped = make_model_dir(tmp_path / "with_transform", transform=M.tolist())
    server = make_server(shipped)
    _feed_and_wait(server, [epoch_at(1, 2.0, 2.0)])
    p = httpx.get(server.url + "/position").json()
    assert p["calibrated"] is True and [p["x"], p["y"]] == pytest.approx(list(_xy(2, 2)), abs=2e-3)
    assert httpx.get(server.url + "/calibration").json()["active"]["source"] == "model"


def test_position_log_batches_and_retention(make_server, model_dir):
    server = make_server(model_dir, position_log_flush_s=0.5, position_log_retention_s=100.0)
    now = time.time()
    for i in range(1, 11):  # five positions from 1000 s ago, five from now
        server.feed(epoch_at(i, 1.0, 1.0, t=now - 1000 if i <= 5 else now + i * 0.025))
        wait_until(lambda s=i: server.gateway.latest and server.gateway.latest.position.seq == s, 2.0)
    store = server.gateway.store
    assert wait_until(lambda: server.gateway.position_log.rows_written == 10, 5)
    assert wait_until(lambda: store.count_positions() == 5, 5)  # pruned by retention
    assert [p.seq for p in store.positions(now - 10, now + 10)] == [6, 7, 8, 9, 10]


def test_mesh_events_from_the_acquisition_are_logged(make_server, model_dir):
    """The acquisition emits node and link changes where it sees them (tests/gateway/acquisition); the
    service writes each to the database as it came."""
    server = make_server(model_dir)
    gw = server.gateway

    async def run():
        for event in (MeshEvent("node", "2", "lost", 1.0, {"previous": "running"}),
                      MeshEvent("link", "0-4", "missing", 1.0, {"age_frames": 4}),
                      MeshEvent("node", "2", "running", 2.0, {"previous": "configured"}),
                      MeshEvent("link", "0-4", "present", 2.0, {"age_frames": 0})):
            gw.mesh_events.record(event)
        await gw.mesh_events.flush()

    server.call(run)
    nodes = [(e.node_id, e.event) for e in reversed(gw.store.node_events())]
    links = [(e.link, e.event) for e in reversed(gw.store.link_events())]
    assert nodes == [(2, "lost"), (2, "running")]
    assert links == [("0-4", "missing"), ("0-4", "present")]
    assert httpx.get(server.url + "/health").json()["mesh_events"]["recorded"] == 4


def test_database_gone_calibration_refused_with_503_and_nothing_changes(make_server, model_dir, tmp_path):
    from sqlalchemy import create_engine
    from sqlalchemy.orm import sessionmaker

    server = make_server(model_dir)
    good = {"points": [{"x": 0, "y": 0, "chart": [0, 0]}, {"x": 1, "y": 0, "chart": [1, 0]}, {"x": 0, "y": 1, "chart": [0, 1]}]}
    assert httpx.post(server.url + "/calibrate", json=good).status_code == 201
    active = server.gateway.estimator.transform
    store = server.gateway.store
    # the database file's folder vanishes under the running gateway
    store._session = sessionmaker(create_engine(f"sqlite:///{tmp_path}/gone/x.db"))
    body = {"points": [{"x": 5, "y": 5, "chart": [0, 0]}, {"x": 6, "y": 5, "chart": [1, 0]}, {"x": 5, "y": 6, "chart": [0, 1]}]}
    r = httpx.post(server.url + "/calibrate", json=body)
    assert r.status_code == 503 and "not stored and not applied" in r.json()["detail"]
    assert server.gateway.estimator.transform is active
    other = make_model_dir(tmp_path / "other", bias=(1.0, 0.0))
    r = httpx.post(server.url + "/model", json={"path": str(other)})
    assert r.status_code == 503 and server.gateway.model.path == model_dir
    _feed_and_wait(server, [epoch_at(1, 1.0, 1.0)])  # still serving, positions logged later
    assert httpx.get(server.url + "/position").json()["x"] == pytest.approx(1.0, abs=1e-3)
    assert httpx.get(server.url + "/health").status_code == 200
    assert httpx.get(server.url + "/calibration").status_code == 503
    assert httpx.get(server.url + "/model").status_code == 503
