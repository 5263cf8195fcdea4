"""The people count through the live gateway: `pcc emulate` with people coming and going -> `pcc serve`
(the shipped chart and count model) -> the SSE position stream, scored against the emulator's truth.

    pytest -m slow -s bench/test_people_live.py     (PCC_BENCH_PEOPLE_S seconds of stream, default 240;
                                                     twice: with the count, and without it for the MAE beside it)

The emulator runs session 5 (a day neither model saw) with P2 walking and one other (P1) who
comes and goes (`--absent-fraction 0.35 --others 1 --others-absent-fraction 0.5`, seed 445: the
room is empty for its first 31 s, then holds 0, 1 and 2 people, 25 / 45 / 30 % of the time, 17
changes in five minutes). Once the gateway streams, the empty room is measured while it is still
empty (`POST /occupancy/background` with its default length, 10 s); then the stream is read. Each position is matched to
the truth row of its superframe (`t` within 12 ms), and a superframe without one keeps the count
the client last saw (and has no position); the figures are those of bench/test_people.py:
seconds with the right count per true count, time to report each change, the two-people seconds
with a confident position, and the MAE where the walker was alone (the model's own transform).
"""

from __future__ import annotations

import json
import os
import time

import httpx
import numpy as np
import pytest

from pcc.gateway.service.gateway import SHIPPED_MODEL_DIR, find_default_model
from pcc.runtime.people import count_metrics, crowd_metrics
from tests.support.people import read_truth_people
from tests.support.procs import start_emulator, start_gateway, wait_for_position
from tests.support.require import require

STREAM_S = float(os.environ.get("PCC_BENCH_PEOPLE_S", "240"))
TOKEN = "people-bench-token"
EMULATE = ["--session", "5", "--absent-fraction", "0.35", "--others", "1", "--others-absent-fraction", "0.5"]


def sse_positions(base: str, seconds: float) -> list[dict]:
    out = []
    t_end = time.monotonic() + seconds
    with httpx.stream("GET", base + "/position", headers={"Accept": "text/event-stream"}, timeout=10) as r:
        for line in r.iter_lines():
            if line.startswith("data:"):
                m = json.loads(line[5:])
                if m.get("type", "position") == "position":
                    out.append(m)
            if time.monotonic() >= t_end:
                break
    return out


def match(positions: list[dict], truth: np.ndarray, max_dt_s: float = 0.012) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([p["t"] for p in positions])
    idx = np.clip(np.searchsorted(truth[:, 0], t), 1, len(truth) - 1)
    idx = np.where(np.abs(truth[idx - 1, 0] - t) < np.abs(truth[idx, 0] - t), idx - 1, idx)
    ok = np.abs(truth[idx, 0] - t) <= max_dt_s
    return idx, ok


@pytest.mark.slow
@pytest.mark.parametrize("counting", [True, False], ids=["count", "no-count"])
def test_people_count_live_against_the_emulators_truth(tmp_path, counting):
    """`no-count`: the same run with `PCC_PEOPLE_COUNTING=false`, today's gateway, for the MAE beside it."""
    model = find_default_model()
    require("shipped-model", model is not None and (SHIPPED_MODEL_DIR / "people.npz").is_file(),
            "models/pretrained/ with model.onnx and people.npz")
    truth_path = tmp_path / "truth.csv"
    emu, urls = start_emulator(person="P2", seed=445, truth_out=truth_path, extra=EMULATE)
    gw = None
    try:
        gw, base = start_gateway(urls, model, tmp_path / "data", token=TOKEN,
                                 env={"PCC_PEOPLE_COUNTING": "true" if counting else "false"})
        wait_for_position(base, 90)
        r = httpx.post(base + "/occupancy/background", json={},  # the default length (10 s), as an installer's
                       headers={"Authorization": f"Bearer {TOKEN}"}, timeout=10)
        assert r.status_code == 202, r.text
        deadline = time.monotonic() + 30
        while httpx.get(base + "/health", timeout=10).json()["model"]["background"] != "captured":
            assert time.monotonic() < deadline, "the empty room was not captured"
            time.sleep(0.5)
        t_from = time.time()
        positions = sse_positions(base, STREAM_S)
        occupancy = httpx.get(base + "/occupancy", timeout=10).json()
        time.sleep(1.5)  # the truth CSV is flushed at least once a second
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()
    truth = read_truth_people(truth_path)
    captured_empty = truth[(truth[:, 0] < t_from) & (truth[:, 0] > t_from - 10), 3]
    idx, ok = match(positions, truth)
    pos = [p for p, good in zip(positions, ok, strict=True) if good]
    idx = idx[ok]
    # on the truth's own superframes, as a client sees them: a superframe whose position did not
    # come (or matched no truth row) keeps the count of the one before, and has no position
    span = np.arange(idx.min(), idx.max() + 1)
    people_true = truth[span, 3].astype(int)
    said = np.full(len(span), -1)
    said[idx - span[0]] = [-1 if p["people"] is None else p["people"] for p in pos]
    got = np.zeros(len(span), bool)
    got[idx - span[0]] = True
    said = said[np.maximum.accumulate(np.where(got, np.arange(len(span)), 0))]
    has_xy = np.zeros(len(span), bool)
    has_xy[idx - span[0]] = [p["x"] is not None for p in pos]
    quality = np.zeros(len(span))
    quality[idx - span[0]] = [p["quality"] for p in pos]
    xy = np.full((len(span), 2), np.nan)
    xy[idx - span[0]] = [[p["x"], p["y"]] if p["x"] is not None else [np.nan, np.nan] for p in pos]
    m = count_metrics(people_true, said)
    c = crowd_metrics(people_true, has_xy, quality)
    one = (people_true == 1) & np.isfinite(truth[span, 1]) & has_xy
    err = np.linalg.norm(xy[one] - truth[span[one], 1:3], axis=1)
    delays = [d for d in m["delays_s"] if d is not None]
    count_delays = [d for d, k in zip(m["delays_s"], m["change_kinds"], strict=True) if d is not None and k == "count"]
    result = {
        "stream_s": STREAM_S, "positions": len(positions), "matched": int(ok.sum()),
        "rate_hz": round(len(positions) / STREAM_S, 2),
        "seconds_right": {k: None if v["right"] is None else round(v["right"], 4) for k, v in m["per_count"].items()},
        "seconds": {k: v["seconds"] for k, v in m["per_count"].items()},
        "unknown_s": {k: v["unknown_s"] for k, v in m["per_count"].items()},
        "changes": m["changes"], "missed": m["missed_changes"],
        "delay_median_s": round(float(np.median(delays)), 3) if delays else None,
        "delay_max_s": round(float(max(delays)), 3) if delays else None,
        "count_changes": len(count_delays), "count_delay_max_s": round(float(max(count_delays)), 3) if count_delays else None,
        **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in c.items()},
        "mae_one_m": round(float(err.mean()), 4) if len(err) else None, "n_one": int(len(err)),
        "one_coverage": round(float(one.sum() / max(1, ((people_true == 1) & np.isfinite(truth[span, 1])).sum())), 4),
        "occupancy_at_end": occupancy, "empty_while_captured": bool((captured_empty == 0).all()),
    }
    print(f"\nlive people count ({'count' if counting else 'no count'}): " + json.dumps(result))
    assert result["empty_while_captured"], "the empty room was captured while someone was in"
    assert result["matched"] >= 0.9 * len(positions) and result["rate_hz"] >= 30, result
    if not counting:
        assert result["seconds_right"][1] is None and result["confident_any"] > 0.9, result  # nothing counted
        return
    right = result["seconds_right"]
    assert right[0] >= 0.95 and right[1] >= 0.95 and right[2] >= 0.95, result
    assert result["confident_any"] <= 0.05, result
