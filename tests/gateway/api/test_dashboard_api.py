"""The endpoints the dashboard added: GET /mesh's room and walking zone, GET /positions (the
position log, downsampled) and POST /calibration/{id}/activate (restore an earlier calibration)."""

from __future__ import annotations

import time

import httpx
import numpy as np
import pytest

from tests.support.gateway import epoch_at, make_model_dir, wait_until

WALK = [[1.0, 1.0], [5.0, 1.0], [5.0, 4.0], [1.0, 4.0]]


def _calibrate(server, matrix, headers=None) -> dict:
    pts = [(1.0, 1.0), (8.0, 2.0), (4.0, 9.0)]
    m = np.asarray(matrix)
    body = {"points": [{"x": float((m @ [u, v, 1])[0]), "y": float((m @ [u, v, 1])[1]), "chart": [u, v]} for u, v in pts]}
    r = httpx.post(server.url + "/calibrate", json=body, headers=headers)
    assert r.status_code == 201, r.text
    return r.json()


def _position_after(server, seq, u, v) -> dict:
    server.feed(epoch_at(seq, u, v))
    assert wait_until(lambda: server.gateway.latest and server.gateway.latest.position.seq == seq, 2.0)
    return httpx.get(server.url + "/position").json()


def test_mesh_has_the_room_and_the_walking_zone(make_server, tmp_path):
    room = [[-1.0, -1.0], [8.0, -1.0], [8.0, 7.0], [-1.0, 7.0]]
    server = make_server(make_model_dir(tmp_path / "m"), room_polygon_m=room, walk_zone_m=WALK)
    mesh = httpx.get(server.url + "/mesh").json()
    assert mesh["room"] == room and mesh["walk_zone"] == WALK
    assert len(mesh["nodes"]) == 6 and len(mesh["links"]) == 14


def test_restore_an_earlier_calibration(make_server, tmp_path):
    server = make_server(make_model_dir(tmp_path / "m"), api_token="tok")
    auth = {"Authorization": "Bearer tok"}
    first = _calibrate(server, [[0.5, 0.0, 1.0], [0.0, 0.5, 1.0]], auth)
    second = _calibrate(server, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], auth)
    p = _position_after(server, 1, 4.0, 6.0)
    assert (p["x"], p["y"]) == pytest.approx((4.0, 6.0), abs=2e-3)

    url = server.url + f"/calibration/{first['id']}/activate"
    assert httpx.post(url).status_code == 401  # the token is needed
    for missing in ("999", "-1", str(2**70)):  # unknown, and beyond any database integer: 404, not 500
        assert httpx.post(server.url + f"/calibration/{missing}/activate", headers=auth).status_code == 404
    r = httpx.post(url, headers=auth)
    assert r.status_code == 200, r.text
    assert r.json()["id"] == first["id"] and r.json()["active"] is True
    cal = httpx.get(server.url + "/calibration").json()
    assert cal["active"]["id"] == first["id"] and cal["active"]["source"] == "calibration"
    assert {h["id"]: h["active"] for h in cal["history"]} == {first["id"]: True, second["id"]: False}
    p = _position_after(server, 2, 4.0, 6.0)
    assert (p["x"], p["y"]) == pytest.approx((3.0, 4.0), abs=2e-3)  # the first transform again


def test_restore_refuses_a_calibration_of_another_model(make_server, tmp_path):
    server = make_server(make_model_dir(tmp_path / "a"))
    other = _calibrate(server, [[0.5, 0.0, 1.0], [0.0, 0.5, 1.0]])
    r = httpx.post(server.url + "/model", json={"path": str(make_model_dir(tmp_path / "b", bias=(0.5, 0.0)))})
    assert r.status_code == 200, r.text
    active = httpx.get(server.url + "/calibration").json()["active"]
    r = httpx.post(server.url + f"/calibration/{other['id']}/activate")
    assert r.status_code == 422 and "another model" in r.json()["detail"]
    assert httpx.get(server.url + "/calibration").json()["active"] == active


def test_positions_over_a_span_downsampled(make_server, tmp_path):
    server = make_server(make_model_dir(tmp_path / "m", transform=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    t0 = time.time() - 100.0
    for i in range(400):  # 10 s at 40 Hz, 100 s ago, walking along u (one at a time: the newest epoch wins)
        server.feed(epoch_at(i + 1, 1.0 + i / 100, 2.0, t=t0 + i / 40))
        assert wait_until(lambda n=i + 1: server.gateway.latest and server.gateway.latest.position.seq == n, 2.0, 0.001)
    r = httpx.get(server.url + "/positions", params={"start": t0, "end": t0 + 10, "max_points": 100})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["total"] == 400 and len(out["positions"]) == 100  # written by the request's own flush
    ts = np.array([p["t"] for p in out["positions"]])
    assert np.all(np.diff(ts) > 0) and np.allclose(np.diff(ts), 0.1, atol=1e-6)  # every 4th: even in time
    assert out["positions"][0]["x"] == pytest.approx(1.0, abs=1e-3) and out["positions"][0]["calibrated"] is True
    # a span inside, all of it; the default span (the last hour) holds them too
    inner = httpx.get(server.url + "/positions", params={"start": t0 + 2, "end": t0 + 3}).json()
    assert inner["total"] == len(inner["positions"]) == 41
    assert httpx.get(server.url + "/positions").json()["total"] == 400
    bad = httpx.get(server.url + "/positions", params={"start": t0 + 5, "end": t0})
    assert bad.status_code == 422 and "before start" in bad.json()["detail"]
    assert httpx.get(server.url + "/positions", params={"max_points": 0}).status_code == 422
