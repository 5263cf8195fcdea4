"""End to end over loopback: `pcc emulate` (TCP) -> `pcc serve` (real uvicorn) -> /position,
SSE and /ws, each at >= 38 positions per second."""

from __future__ import annotations

import json
import threading
import time

import httpx
import pytest
from websockets.sync.client import connect

from pcc.gateway.service.gateway import find_default_model
from tests.support.accuracy import calibrate_and_score, offline_evaluate
from tests.support.gateway import make_model_dir
from tests.support.procs import start_emulator, start_gateway, wait_for_position
from tests.support.require import require

pytestmark = pytest.mark.realtime  # wall-clock rates and deadlines: `make test` runs it alone

WINDOW_S = 3.0


def _poll_rate(url: str, out: dict) -> None:
    seqs = set()
    with httpx.Client(timeout=5) as client:
        deadline = time.monotonic() + WINDOW_S
        while time.monotonic() < deadline:
            r = client.get(url + "/position")
            if r.status_code == 200:
                seqs.add(r.json()["seq"])
            time.sleep(0.005)
    out["position"] = (max(seqs) - min(seqs) + 1) / WINDOW_S if seqs else 0.0  # superframes seen per s
    out["position_distinct_per_s"] = len(seqs) / WINDOW_S


def _sse_rate(url: str, out: dict) -> None:
    n, t_first = 0, None
    with httpx.Client(timeout=5) as client, client.stream("GET", url + "/position",
                                                          headers={"Accept": "text/event-stream"}) as r:
        for line in r.iter_lines():
            if not line.startswith("data: "):
                continue
            now = time.monotonic()
            t_first = t_first or now
            n += 1
            if now - t_first >= WINDOW_S:
                break
    out["sse"] = (n - 1) / (time.monotonic() - t_first)


def _ws_rate(ws_url: str, out: dict) -> None:
    n, t_first, health = 0, None, 0
    with connect(ws_url, open_timeout=10) as ws:
        while True:
            m = json.loads(ws.recv(timeout=5))
            if m["type"] == "health":
                health += 1
                continue
            now = time.monotonic()
            t_first = t_first or now
            n += 1
            if now - t_first >= WINDOW_S:
                break
    out["ws"] = (n - 1) / (time.monotonic() - t_first)
    out["ws_health"] = health


@pytest.fixture(scope="module")
def e2e(tmp_path_factory):
    """One emulator (person P1, truth CSV) and one gateway for the module: the shipped model when
    there is one, else the fixture model (then the accuracy test skips)."""
    work = tmp_path_factory.mktemp("e2e")
    model = find_default_model() or make_model_dir(work / "fixture_model")
    emu, urls = start_emulator(person="P1", seed=3, truth_out=work / "truth.csv")
    gw = None
    try:
        gw, base = start_gateway(urls, model, work)
        # someone there, so charts flow (with no empty room known, presence says so once the room moves)
        wait_for_position(base, 60, poll_s=0.1, present=True)
        work.joinpath("t_ready").write_text(repr(time.time()))
        yield base, work, model if model != work / "fixture_model" else None
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()


def test_emulate_serve_position_sse_ws_rates(e2e):
    base, _, _ = e2e
    # wait for positions to flow
    wait_for_position(base, 30)
    rates: dict = {}
    threads = [threading.Thread(target=f, args=(a, rates)) for f, a in
               ((_poll_rate, base), (_sse_rate, base), (_ws_rate, base.replace("http", "ws") + "/ws"))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    print("rates", rates)
    assert rates["sse"] >= 38 and rates["ws"] >= 38, rates
    assert rates["position"] >= 38, rates
    assert rates["ws_health"] >= WINDOW_S - 1
    h = httpx.get(base + "/health").json()
    assert all(n["connected"] for n in h["nodes"]) and h["superframe"]["rate_hz"] >= 38


def test_fan_out_light(e2e):
    """The default suite's version of the fan-out benchmark: 20 WS + 3 SSE + 1 stalled client."""
    import asyncio

    from tests.support.fanout import fan_out

    base, _, _ = e2e
    wait_for_position(base, 30)
    figures = asyncio.run(fan_out(base, n_ws=20, n_sse=3, seconds=3.0, warmup_s=1.0))
    print("fan-out", figures)
    assert figures["ws_rate_hz_min"] >= 38 and figures["sse_rate_hz_min"] >= 38, figures
    assert figures["gateway_rate_hz"] >= 38, figures
    assert figures["missed_by_worst_client"] <= 3, figures


def test_streamed_mae_after_live_calibration_matches_offline_evaluation(e2e):
    """POST /calibrate with intervals from the emulator's truth, then the streamed positions' MAE
    is no worse than `pcc evaluate`'s + 0.1 m for the same model and person (P1, never trained
    on). bench/test_api_accuracy.py runs the longer, two-sided version, with and without smoothing."""
    base, work, model = e2e
    require("shipped-model", model is not None,
            "models/pretrained/ (`make model`): the fixture model has no meaningful accuracy")
    # reference points over the first 25 s of the walk (the other tests in this module ran then)
    t_ready = float(work.joinpath("t_ready").read_text())
    live = calibrate_and_score(base, work / "truth.csv", calibrate_s=25.0, stream_s=10.0, t_from=t_ready + 0.5)
    offline = offline_evaluate(model, work, "P1", minutes=0.5, seed=12)
    print("\naccuracy", {"live": live, "offline": {k: offline[k] for k in ("mae_m", "ce90_m", "n")}})
    assert live["live"]["n"] >= 0.9 * 10 * 40 and live["rate_hz"] >= 38, live
    # 10 s of walk is a small sample, and a calibration on the test person itself can beat the
    # training transform `pcc evaluate` uses: here the live pipeline must lose nothing (not be
    # worse by more than 0.1 m); bench/test_api_accuracy.py checks |live - offline| <= 0.1 m on
    # 30 s + 30 s and a 1-minute recording.
    assert live["live"]["mae_m"] <= offline["mae_m"] + 0.1, (live, offline)
    # and the figure docs/results.md states for P1, within the tolerance written beside it (one-sided:
    # calibrating on the test person itself may beat the shipped transform)
    from tests.stated_figures import shipped_claims

    claim = shipped_claims()["P1"]
    assert live["live"]["mae_m"] <= claim.mae_m + claim.mae_tolerance_m, (live, claim)
