"""Two settings of `pcc serve` against each other for the whole gateway, side by side in one run.

    PYTHONPATH=. nice .venv/bin/python bench/compare_serve_settings.py [--window-s 30] [--rounds 3]
        [--a PCC_EVENT_LOOP=asyncio] [--b PCC_EVENT_LOOP=uvloop]     (the defaults: the event loops)

This machine's host swings the same code's CPU a superframe by 2-3x within minutes
(docs/performance.md), so two gateways measured one after the other say more about the host than
about the settings. Here both run at once: two `pcc emulate` meshes, one mosquitto, two `pcc serve`
with the shipped model, the position log and MQTT (`--a` and `--b`: each gateway's `PCC_*`
environment, comma-separated), and BOARD_WS_CLIENTS (20) WebSocket clients each, in processes
of their own. Each window reads both gateways' CPU (all threads, /proc) and /health at the same
moments; the ratio of their CPU a superframe in each window (b over a) is the figure (both share
the host's spell, and each other's load). One JSON line at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.board import Clients, env_s, measure  # noqa: E402
from tests.support.broker import Mosquitto  # noqa: E402
from tests.support.procs import start_emulator, start_gateway, wait_for_position  # noqa: E402

KEPT = ("cpu_fraction", "cpu_ms_per_superframe", "acquisition_cpu_ms_per_superframe", "consumers_cpu_ms_per_superframe",
        "threads_cpu_ms_per_superframe", "threads_system_ms_per_superframe", "superframes_per_s", "skipped_syncs",
        "nodes_lost", "positions_per_s", "position_complete_ms_p50", "position_complete_ms_p99", "sync_lateness_ms_p50",
        "sync_lateness_ms_p99", "host_steal_fraction",
        "host_reference_ms")


def _measure_into(out: dict, loop: str, pid: int, base: str, window_s: float) -> None:
    out[loop] = measure(pid, base, window_s)


def main(argv: list[str] | None = None) -> dict:
    from pcc.gateway.service.gateway import find_default_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--window-s", type=float, default=30.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--a", default="PCC_EVENT_LOOP=asyncio", help="gateway a's environment: NAME=VALUE,...")
    ap.add_argument("--b", default="PCC_EVENT_LOOP=uvloop", help="gateway b's environment: NAME=VALUE,...")
    ap.add_argument("--work", type=Path, default=REPO / "build" / "serve-settings")
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    n_clients = int(env_s("BOARD_WS_CLIENTS", 20))
    model = find_default_model()
    broker = Mosquitto(args.work).start()
    variants = {"a": _environment(args.a), "b": _environment(args.b)}
    stacks: dict[str, tuple] = {}
    try:
        for name, env in variants.items():
            emu, urls = start_emulator()
            gw, base = start_gateway(urls, model, args.work / f"data-{name}", extra=["--mqtt-url", broker.url], env=env)
            stacks[name] = (emu, gw, base)
        for name, (_, gw, base) in stacks.items():
            wait_for_position(base, 90)
            loop = variants[name].get("PCC_EVENT_LOOP")
            assert loop is None or f"event loop {loop}" in "".join(gw.stderr), f"gateway {name}: {gw.stderr[-5:]}"
        total_s = args.rounds * (args.window_s + 1.0) + 15.0
        clients = [Clients(base, n_clients, total_s, args.work / f"clients-{name}.json")
                   for name, (_, _, base) in stacks.items()]
        time.sleep(8.0)  # the clients connect, the models warm
        windows = []
        for _ in range(args.rounds):
            out: dict[str, dict] = {}
            threads = [threading.Thread(target=_measure_into, args=(out, name, gw.proc.pid, base, args.window_s))
                       for name, (_, gw, base) in stacks.items()]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            window = {name: {k: out[name][k] for k in KEPT} for name in variants}
            window["b_over_a_cpu"] = round(out["b"]["cpu_ms_per_superframe"] / out["a"]["cpu_ms_per_superframe"], 3)
            window["loadavg"] = out["a"]["loadavg"]
            windows.append(window)
            print(json.dumps(window), flush=True)
        for c in clients:
            c.results(120)
    finally:
        for emu, gw, _ in stacks.values():
            gw.stop()
            emu.stop()
        broker.stop()
    ratios = [w["b_over_a_cpu"] for w in windows]
    figures = {"a": variants["a"], "b": variants["b"], "window_s": args.window_s, "ws_clients": n_clients,
               "windows": windows, "b_over_a_cpu": {"each": ratios, "median": sorted(ratios)[len(ratios) // 2]}}
    print(json.dumps(figures))
    return figures


def _environment(spec: str) -> dict[str, str]:
    """"PCC_A=1,PCC_B=x" -> {"PCC_A": "1", "PCC_B": "x"}."""
    pairs = [item.split("=", 1) for item in spec.split(",") if item.strip()]
    if any(len(p) != 2 or not p[0].startswith("PCC_") for p in pairs):
        raise SystemExit(f"--a / --b take PCC_NAME=VALUE,...: {spec!r}")
    return {k.strip(): v.strip() for k, v in pairs}


if __name__ == "__main__":
    main()
