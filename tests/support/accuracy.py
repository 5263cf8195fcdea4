"""Live accuracy: `pcc emulate` (with its truth CSV) -> `pcc serve` -> POST /calibrate with intervals
taken from the truth -> positions streamed on /ws scored against the truth; and the same model
scored offline by `pcc evaluate` on a simulated recording of the same person."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
from websockets.sync.client import connect

from tests.support.procs import REPO, start_emulator, start_gateway, wait_for_position


def read_truth(path: Path) -> np.ndarray:
    with open(path, newline="") as f:
        rows = [(float(r["t"]), float(r["x"] or "nan"), float(r["y"] or "nan")) for r in csv.DictReader(f)]  # empty: nobody there
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


MIN_POINT_SPACING_M = 0.1


def calibration_points(truth: np.ndarray, t_from: float, t_to: float, k: int = 20, half_window_s: float = 0.1) -> list[dict]:
    """K reference points spread over [t_from, t_to]: the true mean position over a short window
    and that window's interval (the gateway averages its own chart over the same frames). A
    window within `MIN_POINT_SPACING_M` of a point already taken (the walker stood still) is left
    out, as a surveyor would: the gateway refuses two points at one place."""
    points: list[dict] = []
    for tc in np.linspace(t_from + half_window_s, t_to - half_window_s, k):
        sel = np.abs(truth[:, 0] - tc) <= half_window_s
        if sel.sum() < 3:
            continue
        x, y = float(truth[sel, 1].mean()), float(truth[sel, 2].mean())
        if any(np.hypot(x - p["x"], y - p["y"]) < MIN_POINT_SPACING_M for p in points):
            continue
        points.append({"x": x, "y": y, "t_start": float(truth[sel, 0].min()), "t_end": float(truth[sel, 0].max())})
    return points


def stream_positions(ws_url: str, seconds: float) -> list[dict]:
    out = []
    with connect(ws_url, open_timeout=10) as ws:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            m = json.loads(ws.recv(timeout=5))
            if m["type"] == "position":
                out.append(m)
    return out


def score(positions: list[dict], truth: np.ndarray, max_dt_s: float = 0.012) -> dict:
    t = np.array([p["t"] for p in positions])
    xy = np.array([[p["x"], p["y"]] for p in positions], dtype=np.float64)
    idx = np.clip(np.searchsorted(truth[:, 0], t), 1, len(truth) - 1)
    idx = np.where(np.abs(truth[idx - 1, 0] - t) < np.abs(truth[idx, 0] - t), idx - 1, idx)
    dt = np.abs(truth[idx, 0] - t)
    ok = dt <= max_dt_s
    err = np.linalg.norm(xy[ok] - truth[idx[ok], 1:], axis=1)
    return {"mae_m": round(float(err.mean()), 4), "ce90_m": round(float(np.percentile(err, 90)), 4),
            "n": int(ok.sum()), "unmatched": int((~ok).sum()), "clock_offset_ms_median": round(float(np.median(dt)) * 1e3, 2)}


def offline_evaluate(model: Path, work: Path, person: str, minutes: float, seed: int) -> dict:
    data = work / f"{person}_eval.h5"
    pcc = [sys.executable, "-m", "pcc.cli"]
    subprocess.run([*pcc, "simulate", "--out", str(data), "--person", person, "--minutes", str(minutes),
                    "--seed", str(seed), "--no-pdr"], cwd=REPO, check=True, capture_output=True, timeout=300)
    r = subprocess.run([*pcc, "evaluate", "--model", str(model), "--data", str(data)], cwd=REPO, check=True,
                       capture_output=True, text=True, timeout=600)
    return json.loads(r.stdout.strip().splitlines()[-1])


def replay_json(data: Path, model: Path, *options: str) -> dict:
    """`pcc replay DATA --model MODEL OPTIONS...`'s summary."""
    r = subprocess.run([sys.executable, "-m", "pcc.cli", "replay", str(data), "--model", str(model), "--quiet", *options],
                       cwd=REPO, check=True, capture_output=True, text=True, timeout=600)
    return json.loads(r.stdout.strip().splitlines()[-1])


def calibrate_and_score(base: str, truth_path: Path, *, calibrate_s: float, stream_s: float,
                        t_from: float | None = None) -> dict:
    """On a running gateway fed by an emulator writing `truth_path`: calibrate from truth
    intervals over [t_from, t_from + calibrate_s] (waiting as long as needed; default t_from: now),
    stream `stream_s` of positions, score them."""
    t_from = time.time() + 0.5 if t_from is None else t_from
    time.sleep(max(0.0, t_from + calibrate_s + 1.5 - time.time()))  # the truth CSV is flushed at least once a second
    points = calibration_points(read_truth(truth_path), t_from, t_from + calibrate_s)
    r = httpx.post(base + "/calibrate", json={"points": points, "kind": "affine"}, timeout=10)
    assert r.status_code == 201, r.text
    cal = r.json()
    positions = stream_positions(base.replace("http", "ws") + "/ws", stream_s)
    time.sleep(1.5)
    return {"live": score(positions, read_truth(truth_path)),
            "calibration": {"rmse_m": round(cal["rmse_m"], 4), "n_points": cal["n_points"]},
            "rate_hz": round(len(positions) / stream_s, 2)}


def live_accuracy(model: Path, work: Path, *, person: str = "P1", seed: int = 11, calibrate_s: float = 10.0,
                  stream_s: float = 15.0, smoothing: bool = False) -> dict:
    truth_path = work / "truth.csv"
    emu, urls = start_emulator(person=person, seed=seed, truth_out=truth_path)
    gw = None
    try:
        gw, base = start_gateway(urls, model, work, extra=["--smoothing"] if smoothing else None)
        wait_for_position(base, 60, present=True)  # charts flow once presence knows someone is there
        return calibrate_and_score(base, truth_path, calibrate_s=calibrate_s, stream_s=stream_s)
    finally:
        if gw is not None:
            gw.stop()
        emu.stop()
