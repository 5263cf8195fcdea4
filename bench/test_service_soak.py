"""Soak: a day of simulated operation through the whole service at many times real time (make bench).

A simulated recording (`pcc simulate`, 1 minute, P1) is looped through the gateway that `pcc
serve` runs: the ring buffer's epochs go to the inference worker (the shipped model), positions to
the bus, two WebSocket clients, one SSE client and a poller (`GET /position` and `/health` every
second, their own process), and the position log in a SQLite file with the default retention rule
(gateway/service/store/retention.py). Each epoch's time is rewritten onto a simulated clock that starts
now and advances `PCC_SOAK_FRAME_STEP_S` per superframe, so `PCC_SOAK_HOURS` of that clock pass as
fast as the service goes (nothing is skipped: the feeder waits for the worker).

Checked: resident memory of the gateway process grows < 10 MB after the warm-up (the first
`PCC_SOAK_WARMUP_HOURS`), the position log never holds more rows than the retention rule allows
(`RetentionRule.max_rows`), no warning or error is logged, no client errors, every poll answered.

Defaults: 25 simulated hours (a day and the hour in which retention starts deleting), one
superframe per 0.25 s of simulated time (one tenth of 40 Hz: 360,000 superframes; with
`PCC_SOAK_FRAME_STEP_S=0.025` it is the full 3.6 million, about ten times longer).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing
import os
import time
from pathlib import Path

import pytest

from pcc.constants import WINDOW_TAPS
from pcc.dataset import read_meta

HOURS = float(os.environ.get("PCC_SOAK_HOURS", "25"))
FRAME_STEP_S = float(os.environ.get("PCC_SOAK_FRAME_STEP_S", "0.25"))
WARMUP_HOURS = float(os.environ.get("PCC_SOAK_WARMUP_HOURS", "2"))
RSS_GROWTH_LIMIT_MB = 10.0


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _db_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.parent.glob(path.name + "*"))


class _Problems(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(f"{record.levelname} {record.name}: {record.getMessage()}")


@pytest.mark.slow
@pytest.mark.timeout(4 * 3600)
def test_a_simulated_day_through_the_whole_service(tmp_path):
    from pcc.cli import main
    from pcc.gateway.acquisition.recorder import replay_epochs
    from pcc.gateway.api.app import create_app
    from pcc.gateway.contract import MeshSpec
    from pcc.gateway.service.pipeline.model_manager import find_default_model
    from pcc.gateway.service.settings import ServeSettings
    from pcc.gateway.service.store.retention import RetentionRule
    from tests.support.gateway import LiveServer
    from tests.support.require import require
    from tests.support.soak_clients import run_clients

    model = find_default_model()
    require("shipped-model", model is not None, "models/pretrained/ (`make model`)")
    rec = tmp_path / "loop.h5"
    assert main(["simulate", "--out", str(rec), "--person", "P1", "--minutes", "1", "--seed", "31", "--quiet"]) == 0
    meta = read_meta(rec)
    epochs = list(replay_epochs(rec))
    mesh = MeshSpec(links=tuple(meta.links), window_taps=WINDOW_TAPS, first_path_tap=meta.first_path_tap,
                    rate_hz=meta.rate_hz, nodes=tuple(n.to_dict() for n in meta.nodes))
    db = tmp_path / "soak.db"
    settings = ServeSettings(data_dir=tmp_path, db_url=f"sqlite:///{db}", model_dir=model, health_interval_s=0.5)
    rule = RetentionRule(full_rate_s=settings.position_log_full_rate_s, downsample_s=settings.position_log_downsample_s,
                         retention_s=settings.position_log_retention_s, prune_every_s=settings.position_log_prune_every_s)
    bound = rule.max_rows(1.0 / FRAME_STEP_S)

    problems = _Problems()
    watched = [logging.getLogger(name) for name in ("", "gateway", "uvicorn", "uvicorn.error", "uvicorn.access")]
    for lg in watched:
        lg.addHandler(problems)
    server = LiveServer(create_app(settings, mesh)).start()
    ctx = multiprocessing.get_context("spawn")
    stop, results = ctx.Event(), ctx.Queue()
    clients = ctx.Process(target=run_clients, args=(server.url, stop, results), daemon=True)
    clients.start()
    gw = server.gateway
    n_frames = int(HOURS * 3600 / FRAME_STEP_S)
    per_hour = int(3600 / FRAME_STEP_S)
    t0 = time.time()
    rows, started = [], time.monotonic()
    try:
        time.sleep(3.0)  # clients connected
        for k in range(n_frames):
            now = time.monotonic()
            e = dataclasses.replace(epochs[k % len(epochs)], seq=k + 1, t=t0 + k * FRAME_STEP_S,
                                    t_last_report_monotonic=now, t_emit_monotonic=now)
            gw.worker.submit(e, block=True, timeout_s=30)
            if (k + 1) % per_hour == 0:
                time.sleep(2 * settings.position_log_flush_s)  # the log catches up before we count
                rows.append({"hour": (k + 1) // per_hour, "rss_mb": round(_rss_mb(), 1),
                             "db_rows": gw.store.count_positions(), "db_mb": round(_db_bytes(db) / 2**20, 1),
                             "wall_s": round(time.monotonic() - started, 1)})
                print(f"soak hour {rows[-1]['hour']:>3}: {json.dumps(rows[-1])}", flush=True)
                assert rows[-1]["db_rows"] <= bound, (rows[-1], bound)
        gw.worker.drain(30)
        time.sleep(2 * settings.position_log_flush_s)
        health = gw.health().model_dump()
    finally:
        stop.set()
        got = results.get(timeout=60)
        clients.join(30)
        server.stop()
        for lg in watched:
            lg.removeHandler(problems)

    wall = time.monotonic() - started
    warm = next(r for r in rows if r["hour"] >= WARMUP_HOURS)
    growth = rows[-1]["rss_mb"] - warm["rss_mb"]
    inf = health["inference"]
    summary = {
        "simulated_hours": HOURS, "superframes": n_frames, "frame_step_s": FRAME_STEP_S, "wall_s": round(wall, 1),
        "speed_x_real_time": round(HOURS * 3600 / wall, 1), "superframes_per_s": round(n_frames / wall, 1),
        "rss_mb_after_warmup": warm["rss_mb"], "rss_mb_end": rows[-1]["rss_mb"], "rss_growth_mb": round(growth, 1),
        "db_rows_end": rows[-1]["db_rows"], "db_rows_max": max(r["db_rows"] for r in rows), "db_rows_bound": bound,
        "db_mb_end": rows[-1]["db_mb"], "db_mb_max": max(r["db_mb"] for r in rows),
        "log_rows_written": gw.position_log.rows_written, "log_rows_pruned": gw.position_log.rows_pruned,
        "positions_published": gw.publisher.published, "inference": inf,
        "clients": got["clients"], "problems_logged": problems.records[:10],
    }
    print("\nsoak: " + json.dumps(summary))
    assert not problems.records, problems.records[:10]
    assert growth < RSS_GROWTH_LIMIT_MB, summary
    assert gw.publisher.published >= n_frames - 1 and inf["errors"] == 0 and inf["skipped"] == 0
    assert health["position_log"]["errors"] == 0 and health["position_log"]["dropped"] == 0
    for c in got["clients"]:
        assert c["errors"] == 0 and c["poll_failures"] == 0 and c["out_of_order"] == 0, c
        assert c["kind"] == "poll" or c["positions"] > 0, c
