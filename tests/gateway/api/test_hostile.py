"""Issue 27: what a hostile client tries, on a live gateway (real uvicorn on loopback, a real SQLite
file), each refused while positions keep flowing and nothing stored changes.

`flowing` feeds epochs from a thread as the acquisition would during the attack and then checks
that the last of them became a published position; `stored` is what the database holds
(calibrations, models, zones) and the transform in use, before and after. Sizes are the smallest
that show the limit (a 1 MB header, not 32 MB); the bench (bench/test_attacks.py) runs the
issue's own sizes against `pcc emulate` + `pcc serve`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect as ws_connect

from pcc.gateway.api.access import FailedAttempts
from pcc.gateway.api.browser import HostRule, same_origin, split_host
from tests.support import attacks
from tests.support.gateway import epoch_at, make_model_dir, wait_until

READ, API = "read-token-r3ad", "api-token-ap1"
GOOD_POINTS = [{"x": 1, "y": 1, "chart": [1, 1]}, {"x": 4, "y": 1, "chart": [4, 1]}, {"x": 1, "y": 4, "chart": [1, 4]}]


@contextlib.contextmanager
def flowing(server, *, period_s: float = 0.025):
    """Feed epochs during the block; afterwards the last one fed must have become a position."""
    stop = threading.Event()
    fed = []
    start = (server.gateway.latest.position.seq if server.gateway.latest else 0) + 1

    def feed():
        seq = start
        while not stop.is_set():
            server.feed(epoch_at(seq, 2.0 + (seq % 20) / 10, 3.0))
            fed.append(seq)
            seq += 1
            stop.wait(period_s)

    thread = threading.Thread(target=feed, daemon=True)
    published = server.gateway.publisher.published
    thread.start()
    try:
        yield
    finally:
        wait_until(lambda: len(fed) >= 10, 5)  # at least a quarter second's worth, however quick the attack
        stop.set()
        thread.join(5)
    assert len(fed) >= 10, "the feeder did not run"
    assert wait_until(lambda: server.gateway.latest is not None and server.gateway.latest.position.seq == fed[-1], 10), \
        "positions stopped flowing during the attack"
    assert server.gateway.publisher.published - published >= 0.9 * len(fed)


def stored(server) -> dict:
    """What the database holds and the transform in use."""
    store = server.gateway.store
    t = server.gateway.estimator.transform
    return {"calibrations": [(c.id, c.active, c.matrix) for c in store.calibrations()],
            "models": [(m.sha256, m.active) for m in store.models()],
            "zones": store.zones(), "transform": None if t is None else t.matrix.tolist()}


def health(server, **kw) -> dict:
    return httpx.get(server.url + "/health", timeout=10, **kw).json()


def calibrated(server, token=None, offset_m: float = 0.0) -> int:
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    points = [{**p, "x": p["x"] + offset_m} for p in GOOD_POINTS]
    r = httpx.post(server.url + "/calibrate", json={"points": points}, headers=headers, timeout=10)
    assert r.status_code == 201, r.text
    return r.json()["id"]


# -- the server's own limits ----------------------------------------------------------------------

def test_headers_past_the_limit_get_431_before_the_rest_is_read(make_server, model_dir):
    server = make_server(model_dir, max_header_bytes=16 * 1024, max_headers=50)
    before = stored(server)
    with flowing(server):
        big = attacks.huge_header(server.port, 32 * 1024 * 1024)  # sent until the server answers
        unfinished = attacks.huge_header(server.port, 1024 * 1024, finish=False)
        fields = attacks.many_headers(server.port, 200)
    assert big.status == 431 and b"max_header_bytes" in big.body, big
    assert big.sent_bytes < 32 * 1024 * 1024, "the server read the whole header before answering"
    assert unfinished.status == 431
    assert fields.status == 431 and b"max_headers" in fields.body
    assert attacks.huge_header(server.port, 8 * 1024).status == 200  # a large header within the limit
    assert stored(server) == before
    refused = health(server)["refused"]["requests"]
    assert refused["header_too_large"] == 2 and refused["too_many_headers"] == 1


@pytest.mark.realtime  # deadlines
def test_slowloris_and_idle_connections_are_closed_at_the_request_deadline(make_server, model_dir):
    server = make_server(model_dir, request_timeout_s=1.0)
    before = stored(server)
    with flowing(server):
        slow = attacks.open_sockets(server.port, 20)
        idle = attacks.open_sockets(server.port, 20)
        t0 = time.monotonic()
        for i in range(40):  # one header byte each 0.1 s: 4 s of a request that never ends
            attacks.slowloris_step(slow, i)
            time.sleep(0.1)
            if attacks.still_open(slow) == 0 and attacks.still_open(idle) == 0:
                break
        seconds = time.monotonic() - t0
        assert attacks.still_open(slow) == 0 and attacks.still_open(idle) == 0
        attacks.close_all(slow + idle)
    assert seconds < 4.0, f"closed only after {seconds:.1f} s"
    assert stored(server) == before
    h = health(server)["refused"]
    assert h["requests"]["request_timeout"] == 20 and h["idle_closed"] == 20


def test_connection_cap_answers_503_at_once_and_logs_a_line_a_second(make_server, model_dir, caplog):
    caplog.set_level(logging.WARNING)
    server = make_server(model_dir, max_connections=16, request_timeout_s=30.0)
    before = stored(server)
    with flowing(server):
        held = attacks.open_sockets(server.port, 16)
        assert wait_until(lambda: len(server.server.server_state.connections) >= 16, 5)
        answers = []
        t0 = time.monotonic()
        for _ in range(50):
            s = attacks.connect(server.port)
            with contextlib.suppress(OSError):
                s.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            answers.append(attacks.read_answer(s, 5))
            s.close()
        burst_s = time.monotonic() - t0
        r = httpx.get(server.url + "/health", timeout=5)  # the operator too, while the cap is reached
        attacks.close_all(held)
    assert all(a.startswith(b"HTTP/1.1 503") and b"at most 16 connections" in a for a in answers), answers[:2]
    assert r.status_code == 503
    lines = [rec for rec in caplog.records if "max_connections" in rec.getMessage()]
    assert 1 <= len(lines) <= 2 + burst_s and not any(rec.exc_info for rec in caplog.records)  # a line a second
    assert wait_until(lambda: httpx.get(server.url + "/health", timeout=5).status_code == 200, 10)
    assert stored(server) == before
    assert health(server)["refused"]["connections"] == 51
    assert "pcc_connections_refused_total 51.0" in httpx.get(server.url + "/metrics").text


# -- subscribers ----------------------------------------------------------------------------------

def test_websocket_and_sse_subscribers_are_capped_with_a_reason_naming_mqtt(make_server, model_dir):
    server = make_server(model_dir, ws_max_clients=2, sse_max_clients=1)
    with flowing(server), contextlib.ExitStack() as stack:
        first = [stack.enter_context(ws_connect(server.ws_url, open_timeout=5)) for _ in range(2)]
        third = stack.enter_context(ws_connect(server.ws_url, open_timeout=5))
        with pytest.raises(ConnectionClosed) as closed:
            for _ in range(5):
                third.recv(timeout=5)
        assert closed.value.rcvd.code == 1013 and "MQTT" in closed.value.rcvd.reason
        with httpx.stream("GET", server.url + "/position", headers={"Accept": "text/event-stream"}, timeout=10) as sse:
            assert sse.status_code == 200
            second = httpx.get(server.url + "/position", headers={"Accept": "text/event-stream"}, timeout=10)
            assert second.status_code == 503 and "MQTT" in second.json()["detail"]
        assert any(json.loads(first[0].recv(timeout=5))["type"] == "position" for _ in range(5))
        first[0].close()
        assert wait_until(lambda: server.app.state.client_slots.used["ws"] == 1, 5)
        with ws_connect(server.ws_url, open_timeout=5) as again:  # the slot came back
            assert json.loads(again.recv(timeout=5))["type"] in ("health", "position")
        with httpx.stream("GET", server.url + "/position", headers={"Accept": "text/event-stream"}, timeout=10) as sse:
            assert sse.status_code == 200
        first[1].close()
    h = health(server)["refused"]["subscribers"]
    assert h == {"ws": 1, "sse": 1}
    text = httpx.get(server.url + "/metrics").text
    assert 'pcc_subscribers_refused_total{kind="ws"} 1.0' in text


def test_websocket_pre_auth_message_is_small_and_has_a_deadline(make_server, model_dir):
    server = make_server(model_dir, host="0.0.0.0", read_token=READ, ws_auth_timeout_s=0.5, ws_max_message_bytes=4096)
    with flowing(server):
        sock, status, rest = attacks.ws_handshake(server.port)
        assert status == 101
        sent = attacks.ws_send_frame(sock, 15 * 1024 * 1024)
        code = attacks.ws_close_code(sock, already=rest)
        sock.close()
        with ws_connect(server.ws_url, open_timeout=5) as silent:  # never sends its auth message
            with pytest.raises(ConnectionClosed) as closed:
                silent.recv(timeout=10)
        with ws_connect(server.ws_url, open_timeout=5) as ws:  # a client that does it right
            ws.send(json.dumps({"type": "auth", "token": READ}))
            assert json.loads(ws.recv(timeout=5)) == {"type": "auth", "ok": True}
    assert code == 1009 and sent < 15 * 1024 * 1024
    assert closed.value.rcvd.code == 1008
    r = health(server, headers={"Authorization": f"Bearer {READ}"})["refused"]["requests"]
    assert r["ws_message_too_large"] == 1 and r["ws_auth_timeout"] == 1


def test_a_large_websocket_message_without_tokens_closes_it_with_1009(make_server, model_dir):
    server = make_server(model_dir)  # loopback, no token: no auth message awaited, the reader sees it
    with flowing(server):
        sock, status, rest = attacks.ws_handshake(server.port)
        sent = attacks.ws_send_frame(sock, 15 * 1024 * 1024)
        code = attacks.ws_close_code(sock, already=rest)
        sock.close()
    assert status == 101 and code == 1009 and sent < 15 * 1024 * 1024
    assert wait_until(lambda: health(server)["refused"]["requests"]["ws_message_too_large"] == 1, 5)


# -- browsers -------------------------------------------------------------------------------------

def test_host_rule_and_origins_as_a_pure_core():
    rule = HostRule.of(["gw.lan", "*.home.example"])
    assert rule.allows("127.0.0.1:8000") and rule.allows("[::1]:8000") and rule.allows("192.168.1.9")
    assert rule.allows("localhost:8000") and rule.allows("app.localhost") and rule.allows("GW.lan:80")
    assert rule.allows("a.home.example") and rule.allows(None)
    assert not rule.allows("evil.example:8000") and not rule.allows("home.example.evil") and not rule.allows("x:y")
    assert HostRule.of(["*"]).allows("anything")
    assert split_host("[::1]:80") == ("::1", 80) and split_host("Example.COM.") == ("example.com", None)
    assert same_origin("http://127.0.0.1:8000", "127.0.0.1:8000", "ws")
    assert same_origin("https://gw.lan", "gw.lan:443", "https")
    assert not same_origin("http://127.0.0.1:8001", "127.0.0.1:8000", "http")
    assert not same_origin("null", "127.0.0.1:8000", "http") and not same_origin("https://127.0.0.1:8000", "127.0.0.1:8000", "http")


def test_dns_rebinding_gets_nothing(make_server, model_dir):
    server = make_server(model_dir, allowed_hosts=["gw.lan"])
    before = stored(server)
    with flowing(server):
        evil = httpx.get(server.url + "/positions", headers={"Host": f"evil.example:{server.port}"})
        sock, status, _ = attacks.ws_handshake(server.port, host="evil.example")
        sock.close()
        assert httpx.get(server.url + "/positions", headers={"Host": f"gw.lan:{server.port}"}).status_code == 200
        assert httpx.get(server.url + "/positions", headers={"Host": f"localhost:{server.port}"}).status_code == 200
        assert httpx.get(server.url + "/positions").status_code == 200  # 127.0.0.1
    assert evil.status_code == 400 and "DNS rebinding" in evil.json()["detail"] and "positions" not in evil.json()
    assert status == 403
    assert stored(server) == before
    assert health(server)["refused"]["requests"]["host"] == 2


def test_cross_site_websocket_hijacking_is_refused(make_server, model_dir):
    server = make_server(model_dir, cors_origins=["https://home.example"])
    with flowing(server):
        with pytest.raises(InvalidStatus) as refused:
            ws_connect(server.ws_url, open_timeout=5, origin="https://evil.example")
        for origin in (f"http://127.0.0.1:{server.port}", "https://home.example", None):  # itself, configured, no browser
            with ws_connect(server.ws_url, open_timeout=5, origin=origin) as ws:
                assert json.loads(ws.recv(timeout=5))["type"] in ("health", "position")
    assert refused.value.response.status_code == 403
    assert health(server)["refused"]["requests"]["origin"] == 1


@pytest.mark.parametrize("token", [None, API])
def test_cross_site_changes_are_refused_with_or_without_a_token(make_server, model_dir, token):
    server = make_server(model_dir, api_token=token)
    first = calibrated(server, token)
    second = calibrated(server, token, offset_m=0.5)
    before = stored(server)
    auth = {"Authorization": f"Bearer {token}"} if token else {}
    url = f"{server.url}/calibration/{first}/activate"
    with flowing(server):
        foreign = httpx.post(url, headers={"Origin": "https://evil.example", **auth})
        form = httpx.post(url, headers={"Content-Type": "application/x-www-form-urlencoded", **auth}, content=b"a=1")
        text = httpx.post(server.url + "/calibrate", headers={"Content-Type": "text/plain", **auth},
                          content=json.dumps({"points": GOOD_POINTS}).encode())
        zone = httpx.post(server.url + "/zones", headers={"Origin": "null", **auth},
                          json={"name": "z", "polygon": [[1, 1], [2, 1], [2, 2]]})
    assert foreign.status_code == 403 and "another site" in foreign.json()["detail"]
    assert form.status_code == 415 and text.status_code == 415 and zone.status_code == 403
    assert stored(server) == before and before["calibrations"][0][0] == second
    same_site = httpx.post(url, headers={"Origin": server.url, **auth})  # the dashboard: same origin, no body
    assert same_site.status_code == 200 and stored(server)["transform"] != before["transform"]
    assert health(server)["refused"]["requests"]["origin"] == 2


# -- calibration ----------------------------------------------------------------------------------

ABSURD = {
    "collinear room points": ([[1, 1], [4, 1], [1, 4]], [[0, 0], [1, 1], [2, 2]], "room points are collinear"),
    "duplicate room points": ([[1, 1], [4, 1], [1, 4], [4, 4]], [[1, 1], [4, 1], [1, 4], [1, 4]],
                              "points 2 and 3 are at the same room position"),
    "chart spread at float noise": ([[0, 0], [1e-12, 0], [0, 1e-12]], [[1, 1], [4, 1], [1, 4]], "collinear or coincide"),
    "chart of 1e308": ([[1e308, 0], [0, 1e308], [-1e308, 0]], [[1, 1], [4, 1], [1, 4]], "point 0: chart coordinates"),
    "near-singular": ([[1, 1], [4, 1], [1, 1.001]], [[1, 1], [4, 1], [1, 4]], "condition number"),
    "outside the room": ([[1, 1], [4, 1], [1, 4]], [[1, 1], [40, 1], [1, 4]], "point 1: (40, 1) m lies far outside"),
}


def test_absurd_calibrations_are_refused_saying_why(make_server, model_dir):
    server = make_server(model_dir)
    calibrated(server)
    before = stored(server)
    with flowing(server):
        for name, (chart, xy, fragment) in ABSURD.items():
            body = {"points": [{"x": p[0], "y": p[1], "chart": c} for c, p in zip(chart, xy, strict=True)]}
            r = httpx.post(server.url + "/calibrate", json=body)
            assert r.status_code == 422 and fragment in r.json()["detail"], (name, r.text)
    near = httpx.post(server.url + "/calibrate", json={"points": [{"x": p[0], "y": p[1], "chart": c} for c, p in
                                                                zip(*ABSURD["near-singular"][:2], strict=True)]})
    assert "condition number" in near.json()["detail"] and "(at most 100" in near.json()["detail"]
    assert stored(server) == before


def test_a_scale_implausible_for_the_room_is_refused(make_server, model_dir):
    server = make_server(model_dir)
    before = stored(server)
    with flowing(server):  # the gateway sees the chart span u in [2, 4], v = 3
        time.sleep(0.3)
    # reference charts 0.01 apart mapped to metres apart: 400 m per chart unit
    tiny = {"points": [{"x": 1, "y": 1, "chart": [3.0, 3.0]}, {"x": 5, "y": 1, "chart": [3.01, 3.0]},
                       {"x": 1, "y": 5, "chart": [3.0, 3.01]}]}
    r = httpx.post(server.url + "/calibrate", json=tiny)
    assert r.status_code == 422 and "implausible scale for the room" in r.json()["detail"], r.text
    assert stored(server) == before


# -- tokens ---------------------------------------------------------------------------------------

def test_a_read_token_on_a_write_route_is_403_and_not_a_failed_login(make_server, model_dir):
    server = make_server(model_dir, host="0.0.0.0", api_token=API, read_token=READ, auth_max_failures=3)
    before = stored(server)
    auth = {"Authorization": f"Bearer {READ}"}
    with flowing(server):
        for _ in range(10):
            r = httpx.post(server.url + "/calibrate", json={"points": GOOD_POINTS}, headers=auth)
            assert r.status_code == 403 and "API token" in r.json()["detail"]
        assert httpx.get(server.url + "/calibration", headers=auth).status_code == 200  # reads are not locked out
    text = httpx.get(server.url + "/metrics").text
    assert "pcc_auth_failures_total 0.0" in text and 'pcc_requests_rejected_total{reason="read_token_on_write"} 10.0' in text
    assert stored(server) == before


def test_the_global_failed_auth_budget_as_a_pure_core():
    limiter = FailedAttempts(max_failures=10, window_s=60.0, max_failures_global=50)
    limiter.succeeded("10.0.0.99", now=0.0)  # a known client
    for i in range(50):  # 25 addresses, 2 guesses each: none reaches its own limit
        assert limiter.retry_after_s(f"10.0.1.{i // 2}", now=1.0) == 0
        limiter.record(f"10.0.1.{i // 2}", now=1.0)
    assert limiter.retry_after_s("10.0.2.1", now=2.0) == pytest.approx(59.0)  # a new address waits
    assert limiter.retry_after_s("10.0.99.99", now=2.0) > 0
    assert limiter.retry_after_s("10.0.0.99", now=2.0) == 0  # one that showed a right token does not
    assert limiter.retry_after_s("10.0.2.1", now=61.5) == 0  # the window cleared


def test_many_addresses_guessing_hit_the_global_budget(make_server, model_dir):
    server = make_server(model_dir, host="0.0.0.0", read_token=READ, auth_max_failures=10, auth_max_failures_global=20)
    auth = {"Authorization": f"Bearer {READ}"}
    assert httpx.get(server.url + "/health", headers=auth).status_code == 200  # 127.0.0.1 is known
    before = stored(server)
    statuses = []
    with flowing(server):
        for i in range(2, 12):  # 10 addresses x 5 guesses: each below its own limit
            with httpx.Client(transport=httpx.HTTPTransport(local_address=f"127.0.0.{i}"), timeout=10) as c:
                statuses += [c.get(server.url + "/health", headers={"Authorization": "Bearer guess"}).status_code
                             for _ in range(5)]
        with httpx.Client(transport=httpx.HTTPTransport(local_address="127.0.0.50"), timeout=10) as c:
            newcomer = c.get(server.url + "/health", headers=auth)
        known = httpx.get(server.url + "/health", headers=auth)
    assert statuses.count(401) == 20 and statuses.count(429) == 30
    assert newcomer.status_code == 429 and known.status_code == 200
    text = httpx.get(server.url + "/metrics").text
    assert "pcc_auth_failures_total 20.0" in text and "pcc_auth_rate_limited_global_total 31.0" in text
    assert stored(server) == before


# -- model.json ------------------------------------------------------------------------------------

def test_a_hostile_model_json_is_refused_while_the_old_model_serves(make_server, model_dir, tmp_path):
    server = make_server(model_dir)
    before = stored(server)
    sha = httpx.get(server.url + "/model").json()["active"]["sha256"]
    hostile = {"deep": "[" * 100_000 + "]" * 100_000,
               "huge": '{"links": ["' + "a" * (17 * 1024 * 1024) + '"]}',
               "wrong types": json.dumps({**json.loads((model_dir / "model.json").read_text()), "links": 14}),
               "a 5000-digit number": '{"window_taps": ' + "9" * 5000 + "}"}
    expected = {"deep": "nested too deeply", "huge": "refused unread", "wrong types": "invalid at links",
                "a 5000-digit number": "cannot read"}
    with flowing(server):
        for name, text in hostile.items():
            d = make_model_dir(tmp_path / name.replace(" ", "_"))
            (d / "model.json").write_text(text)
            r = httpx.post(server.url + "/model", json={"path": str(d)}, timeout=30)
            assert r.status_code == 422 and expected[name] in r.json()["detail"], (name, r.text[:300])
            assert "the current one keeps serving" in r.json()["detail"]
    assert httpx.get(server.url + "/model").json()["active"]["sha256"] == sha
    assert stored(server) == before


# -- the API description ---------------------------------------------------------------------------

def test_api_docs_load_no_script_from_elsewhere(make_server, model_dir):
    server = make_server(model_dir)
    page = httpx.get(server.url + "/docs").text
    scripts = [part.split('"')[1] for part in page.split("<script src=")[1:]]
    styles = [part.split('"')[1] for part in page.split('rel="stylesheet" href=')[1:]]
    assert scripts and all(s.startswith("/") for s in scripts + styles), (scripts, styles)
    for path in scripts + styles:
        assert httpx.get(server.url + path).status_code == 200, path
    assert "cdn" not in page.lower()
    redoc = httpx.get(server.url + "/redoc").text
    assert "cdn" not in redoc.lower() and "fonts.googleapis" not in redoc


def test_a_limit_that_does_not_fit_the_descriptors_is_lowered_or_refused():
    from pcc.errors import UserError
    from pcc.gateway.api.server import fit_connections

    assert fit_connections(512, soft=1024, hard=1024, reserve=128) == (1024, 512)  # fits
    assert fit_connections(512, soft=256, hard=4096, reserve=128) == (640, 512)  # the soft limit is raised
    assert fit_connections(2000, soft=1024, hard=1024, reserve=128) == (1024, 896)  # the cap is lowered
    assert fit_connections(512, soft=-1, hard=-1, reserve=128) == (-1, 512)  # unlimited
    with pytest.raises(UserError, match="ulimit"):
        fit_connections(512, soft=100, hard=100, reserve=128)


def test_every_fed_position_still_reaches_a_websocket_client_after_the_checks(make_server, model_dir):
    """The limits cost a client that behaves nothing: a reader sees every position in order."""
    server = make_server(model_dir)
    with ws_connect(server.ws_url, open_timeout=5, origin=server.url) as ws:
        assert wait_until(lambda: len(server.gateway.bus.subscribers) == 1)
        for seq in range(1, 41):
            server.gateway.worker.submit(epoch_at(seq, 2.0, 3.0), block=True, timeout_s=5)
        seqs = []
        while len(seqs) < 40:
            m = json.loads(ws.recv(timeout=5))
            if m["type"] == "position":
                seqs.append(m["seq"])
    assert seqs == list(range(1, 41)) and np.all(np.diff(seqs) == 1)
