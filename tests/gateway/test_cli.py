"""`pcc serve`, `pcc demo`, `pcc replay` as a user runs them; settings layering; Docker files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pcc.errors import UserError
from pcc.gateway.service.settings import load_serve_settings
from tests.support.gateway import make_model_dir
from tests.support.procs import run_pcc

REPO = Path(__file__).resolve().parents[2]


pcc = run_pcc


def test_settings_file_then_environment_then_options(tmp_path, monkeypatch):
    cfg = tmp_path / "gw.toml"
    cfg.write_text('[mesh]\nsuperframe_rate_hz = 40.0\n[serve]\nport = 9001\nsmoothing = true\nws_queue_size = 7\n')
    s = load_serve_settings(cfg)
    assert (s.port, s.smoothing, s.ws_queue_size) == (9001, True, 7)
    monkeypatch.setenv("PCC_PORT", "9002")
    monkeypatch.setenv("PCC_API_TOKEN", "abc")
    s = load_serve_settings(cfg)
    assert s.port == 9002 and s.api_token == "abc" and "abc" not in repr(s)
    assert load_serve_settings(cfg, port=9003, smoothing=None).port == 9003
    cfg.write_text("[serve]\nws_queue_size = 0\n")
    with pytest.raises(UserError, match="ws_queue_size"):
        load_serve_settings(cfg)
    with pytest.raises(UserError, match="does not exist"):
        load_serve_settings(tmp_path / "missing.toml")
    cfg.write_text("[serve]\nws_queu_size = 8\n")  # a typo is refused with the key's name, as in [mesh]
    with pytest.raises(UserError, match="ws_queu_size: Extra inputs"):
        load_serve_settings(cfg)


def test_serve_refuses_a_corrupt_model_with_one_line(tmp_path):
    model = make_model_dir(tmp_path / "m")
    (model / "model.onnx").write_bytes(b"not onnx at all")
    urls = ",".join(f"socket://127.0.0.1:{p}" for p in range(1, 7))  # the model is checked before any node
    r = pcc("serve", "--node-urls", urls, "--model", str(model), "--port", "0", "--data-dir", str(tmp_path))
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "not a usable ONNX model" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    r = pcc("serve", "--model", str(tmp_path / "nope"), "--port", "0", "--data-dir", str(tmp_path), "--db", "nonsense")
    assert r.returncode == 2 and "not a SQLAlchemy URL" in r.stderr and "Traceback" not in r.stderr


def test_demo_says_what_is_missing_or_serves_calibrated_with_a_token(tmp_path):
    from pcc.gateway.cli import missing_for_demo
    from tests.support.procs import Proc, _read_until, wait_for_position

    if missing_for_demo():
        r = pcc("demo")
        assert r.returncode == 2 and "missing" in r.stderr and "Traceback" not in r.stderr
        return
    import httpx

    demo = Proc(["demo", "--port", "0"], PCC_API_TOKEN=None, PCC_DATA_DIR=str(tmp_path))
    try:
        base = _read_until(demo.proc, demo.stderr_lines, r"listening on (http://\S+)", 120)[0].group(1)
        token = _read_until(demo.proc, demo.stderr_lines, r"API token [^:]*: (\S+)", 10)[0].group(1)
        r_json = wait_for_position(base, 30)
        assert r_json["calibrated"] is True  # the shipped transform
        assert httpx.get(base + "/calibration").json()["active"]["source"] == "model"
        body = {"points": [{"x": 0, "y": 0, "chart": [0, 0]}, {"x": 1, "y": 0, "chart": [1, 0]}, {"x": 0, "y": 1, "chart": [0, 1]}]}
        assert httpx.post(base + "/calibrate", json=body).status_code == 401
        assert httpx.post(base + "/calibrate", json=body, headers={"Authorization": f"Bearer {token}"}).status_code == 201
    finally:
        demo.stop()


def test_replay_prints_json_last_line(tmp_path):
    from pcc.dataset import write_recording
    from pcc.simulator import load_person, load_scenario, simulate_recording

    rec = simulate_recording(load_scenario("office"), load_person("P1"), minutes=0.1, seed=2, pdr=False)
    write_recording(tmp_path / "r.h5", rec)
    M = [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]
    model = make_model_dir(tmp_path / "m", first_path_tap=rec.meta.first_path_tap, transform=M)
    r = pcc("replay", str(tmp_path / "r.h5"), "--model", str(model), "--speed", "max", "--quiet")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["frames"] == len(rec.t) and out["skipped"] == 0 and out["fps"] > 40
    assert 0 < out["latency_ms_p50"] <= out["latency_ms_p99"]
    # no empty room known: `present` null (no coordinates) until the room is seen moving, a few
    # seconds in (docs/presence.md "Three answers"); a position for every superframe after that
    assert "mae_m" in out and 1 <= out["presence_unknown_s"] <= 5, out
    # (moving takes a second in a row to count: PresenceSettings.for_residual's moving_hold_s)
    assert len(rec.t) - 40 * (out["presence_unknown_s"] + 2) <= out["n"] < len(rec.t), out
    r = pcc("replay", str(tmp_path / "r.h5"), "--model", str(model), "--speed", "fast")
    assert r.returncode == 2 and "--speed" in r.stderr


def test_docker_files():
    text = (REPO / "docker" / "Dockerfile").read_text()
    assert "USER pcc" in text and "HEALTHCHECK" in text and "slim" in text
    assert "torch" not in text.replace("no torch", "").replace("find_spec('torch')", "")
    assert '".[postgres]"' in text and "[train]" not in text.split("pip install")[1].split("\n")[0]
    compose = yaml.safe_load((REPO / "docker" / "compose.yml").read_text())
    gw, db = compose["services"]["gateway"], compose["services"]["db"]
    assert "postgres:15" in db["image"] and gw["depends_on"]["db"]["condition"] == "service_healthy"
    assert gw["environment"]["PCC_DB_URL"].startswith("postgresql+psycopg://")
    assert all(d.startswith("/dev/tty") for d in gw["devices"]) and "dialout" in gw["group_add"]


def test_the_gateway_never_imports_torch():
    code = ("import sys, pcc.gateway.api.app, pcc.gateway.cli, pcc.gateway.replay_cli, pcc.gateway.service.gateway, pcc.gateway.service.pipeline.inference; "
            "from pcc.gateway.service.gateway import find_default_model; "
            "assert 'torch' not in sys.modules, sorted(m for m in sys.modules if m.startswith('torch'))")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
