"""Access rules (gateway/api/access.py, docs/api.md "Access") on a real uvicorn server.

"Non-loopback" servers really listen on 0.0.0.0 and the tests reach them through 127.0.0.1; a
second client address (127.0.0.2, as the connection's source) shows the failed-attempt limit is
per address.
"""

from __future__ import annotations

import json
import logging
import shutil
import subprocess

import httpx
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from pcc.errors import UserError
from pcc.gateway.api.access import AccessPolicy, FailedAttempts, Scope, is_loopback_host, scope_of
from tests.support.require import require

READ, API = "read-token-r3ad", "api-token-ap1"
CAL = {"points": [{"x": 0, "y": 0, "chart": [0, 0]}], "kind": "affine"}  # too few points: 422 once let in


def _get(server, path, token=None, **kw):
    headers = kw.pop("headers", {})
    if token is not None:
        headers["Authorization"] = f"Bearer {token}"
    return httpx.get(server.url + path, headers=headers, timeout=10, **kw)


def _post_cal(server, token=None):
    headers = {} if token is None else {"Authorization": f"Bearer {token}"}
    return httpx.post(server.url + "/calibrate", json=CAL, headers=headers, timeout=10)


@pytest.fixture
def exposed(make_server, model_dir):
    """A gateway listening on 0.0.0.0 with both tokens."""
    return make_server(model_dir, host="0.0.0.0", api_token=API, read_token=READ)


def test_rules_as_a_pure_core():
    assert is_loopback_host("127.0.0.1") and is_loopback_host("127.0.0.2") and is_loopback_host("::1")
    assert is_loopback_host("localhost") and not is_loopback_host("0.0.0.0") and not is_loopback_host("gw.lan")
    assert scope_of("GET", "/position") is Scope.READ and scope_of("GET", "/zones/3/events") is Scope.READ
    assert scope_of("DELETE", "/zones/3") is Scope.WRITE and scope_of("GET", "/metrics") is Scope.OPEN
    assert scope_of("GET", "/static/app.js") is Scope.OPEN
    with pytest.raises(UserError, match="PCC_READ_TOKEN.*--public-read"):
        AccessPolicy.for_listen("0.0.0.0", api_token=None, read_token=None, public_read=False)
    limiter = FailedAttempts(max_failures=2, window_s=10.0)
    limiter.record("a", now=0.0)
    limiter.record("a", now=1.0)
    assert limiter.retry_after_s("a", now=2.0) == pytest.approx(8.0) and limiter.retry_after_s("b", now=2.0) == 0
    assert limiter.retry_after_s("a", now=10.5) == 0  # the first failure left the window
    bounded = FailedAttempts(max_clients=3)
    for i in range(10):
        bounded.record(f"10.0.0.{i}", now=0.0)
    assert len(bounded._by_client) == 3 and bounded.total == 10


def test_loopback_reads_are_open_and_changes_need_the_api_token(make_server, model_dir):
    server = make_server(model_dir, api_token=API, read_token=READ)
    assert _get(server, "/health").status_code == 200
    assert _get(server, "/position").status_code == 503  # open, nothing yet
    assert _post_cal(server).status_code == 401
    assert _post_cal(server, READ).status_code == 403  # the read token cannot change things (not a guess)
    assert _post_cal(server, API).status_code == 422  # let in; too few points


def test_beyond_loopback_every_read_needs_a_token_except_metrics(exposed):
    for path in ("/health", "/position", "/calibration", "/mesh"):
        r = _get(exposed, path)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", path
        assert _get(exposed, path, READ).status_code in (200, 503), path
        assert _get(exposed, path, API).status_code in (200, 503), path
        assert _get(exposed, path, "wrong").status_code == 401, path
    sse = _get(exposed, "/position", headers={"Accept": "text/event-stream"})
    assert sse.status_code == 401
    with httpx.stream("GET", exposed.url + "/position", timeout=10,
                      headers={"Accept": "text/event-stream", "Authorization": f"Bearer {READ}"}) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
    metrics = _get(exposed, "/metrics")
    assert metrics.status_code == 200 and "pcc_auth_failures_total 4.0" in metrics.text
    assert _get(exposed, "/").status_code == 200  # the page holds no data; it asks for a token
    assert _post_cal(exposed, READ).status_code == 403 and _post_cal(exposed, API).status_code == 422


def test_a_token_in_the_url_is_refused_never_used(exposed):
    r = _get(exposed, f"/health?token={READ}")
    assert r.status_code == 400 and "never in a URL" in r.json()["detail"]
    with pytest.raises(InvalidStatus):
        connect(f"{exposed.ws_url}?access_token={READ}", open_timeout=5)


def _first_messages(ws, n=2):
    return [json.loads(ws.recv(timeout=5)) for _ in range(n)]


def test_websocket_takes_the_header_or_the_first_message(exposed):
    with connect(exposed.ws_url, open_timeout=5, additional_headers={"Authorization": f"Bearer {READ}"}) as ws:
        assert any(m["type"] == "health" for m in _first_messages(ws))
    with connect(exposed.ws_url, open_timeout=5) as ws:  # a browser: the token as the first message
        ws.send(json.dumps({"type": "auth", "token": READ}))
        first, second = _first_messages(ws)
        assert first == {"type": "auth", "ok": True} and second["type"] == "health"
    with connect(exposed.ws_url, open_timeout=5) as ws:
        ws.send(json.dumps({"type": "auth", "token": "wrong"}))
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=5)
        assert closed.value.rcvd.code == 1008
    with pytest.raises(InvalidStatus):  # a wrong header token is refused at the handshake
        connect(exposed.ws_url, open_timeout=5, additional_headers={"Authorization": "Bearer wrong"})


def test_public_read_opens_reads_but_not_changes(make_server, model_dir):
    server = make_server(model_dir, host="0.0.0.0", public_read=True)
    assert _get(server, "/health").status_code == 200
    with connect(server.ws_url, open_timeout=5) as ws:
        assert any(m["type"] == "health" for m in _first_messages(ws, 1))
    r = _post_cal(server)
    assert r.status_code == 403 and "PCC_API_TOKEN" in r.json()["detail"]


def test_wrong_tokens_are_rate_limited_per_client_address(make_server, model_dir):
    server = make_server(model_dir, host="0.0.0.0", read_token=READ, auth_max_failures=3, auth_window_s=60.0)
    for _ in range(3):
        assert _get(server, "/health", "guess").status_code == 401
    r = _get(server, "/health", READ)  # even the right token, from this address, for a while
    assert r.status_code == 429 and 1 <= int(r.headers["retry-after"]) <= 61
    other = httpx.Client(transport=httpx.HTTPTransport(local_address="127.0.0.2"), timeout=10)
    with other:
        assert other.get(server.url + "/health", headers={"Authorization": f"Bearer {READ}"}).status_code == 200
    text = _get(server, "/metrics").text
    assert "pcc_auth_failures_total 3.0" in text and "pcc_auth_rate_limited_total 1.0" in text


def test_tokens_never_reach_the_log(make_server, model_dir, caplog):
    caplog.set_level(logging.DEBUG)
    server = make_server(model_dir, host="0.0.0.0", api_token=API, read_token=READ)
    _get(server, "/health", READ)
    _get(server, "/health", "not-the-token-x")
    _post_cal(server, API)
    assert READ not in caplog.text and API not in caplog.text and "not-the-token-x" not in caplog.text
    assert READ not in repr(server.app.state.settings) and API not in repr(server.app.state.access)


def test_cors_is_closed_unless_configured(make_server, model_dir):
    origin = {"Origin": "https://home.example"}
    closed = make_server(model_dir)
    assert "access-control-allow-origin" not in _get(closed, "/health", headers=dict(origin)).headers
    opened = make_server(model_dir, cors_origins=["https://home.example"])
    assert _get(opened, "/health", headers=dict(origin)).headers["access-control-allow-origin"] == "https://home.example"
    other = _get(opened, "/health", headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in other.headers


def test_tls_with_a_throw_away_certificate(make_server, model_dir, tmp_path):
    openssl = shutil.which("openssl")
    require("openssl", openssl is not None, "the openssl command (Debian package openssl)")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run([openssl, "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(cert),
                    "-days", "1", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
                   check=True, capture_output=True, timeout=60)
    server = make_server(model_dir, host="0.0.0.0", read_token=READ, ssl_certfile=cert, ssl_keyfile=key)
    assert server.url.startswith("https://")
    r = httpx.get(server.url + "/health", headers={"Authorization": f"Bearer {READ}"}, verify=str(cert), timeout=10)
    assert r.status_code == 200
    with pytest.raises(httpx.ConnectError):  # a certificate nobody vouches for
        httpx.get(server.url + "/health", timeout=10)
    with pytest.raises(httpx.RemoteProtocolError):  # plain HTTP is not served
        httpx.get(server.url.replace("https://", "http://") + "/health", timeout=10)
    with pytest.raises(UserError, match="go together"):
        make_server(model_dir, ssl_certfile=cert)
