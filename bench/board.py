"""Issue 28's board bench: the whole gateway process at 40 Hz, as a small board would run it.

    make bench-board                      (one JSON line at the end; about 16 minutes)
    PYTHONPATH=. .venv/bin/python bench/board.py [--profile SECONDS] [--quick]

One run, one machine. `pcc emulate` (six nodes, its own process), mosquitto on loopback (started
here), `pcc serve` with the shipped model, the position log (the default) and MQTT, and
BOARD_WS_CLIENTS (20) WebSocket clients in a process of their own. Measured on the gateway's
process alone (its CPU from /proc/PID/stat, all threads):

* `unconstrained`: process CPU s / wall s over BOARD_FREE_S (60 s), the acquisition's own CPU per
  superframe (its thread's clock, `/health` superframe.acquisition_cpu_ms_per_superframe), p99 last
  report -> position (`/health`), beside the network's call paced at 40 Hz measured here in the
  same run (`bench/test_network_at_frame_rate.py`);
* `quota`: the gateway's pid moved into a cgroup v1 with cpu.cfs_quota_us = 20000 (0.2 of one core)
  for BOARD_QUOTA_S (120 s): positions the clients received in every 10 s, superframes lost
  (released epochs short of 40 a second, and skipped SYNCs), p99 SYNC -> a client's receipt;
* `rss_mb`: the gateway's resident memory once it has run BOARD_RSS_AFTER_S (600 s);
* `replay`: `pcc replay --speed max` against the bare call on the same model;
* `paper_fp32`, `paper_int8`: the `paper` network (random weights, int8 by `pcc quantize`) under
  the same quota, for the record (BOARD_PAPER_S each, 60 s).

The load average is printed beside each phase: on a shared machine a busy spell shows there.
`--quick` shortens every phase (a smoke run, figures not for the docs). `--profile S` runs py-spy
on the gateway for S seconds (its raw samples in build/board-profile/; BOARD_PROFILE_GIL=1: only the
thread holding the GIL, so Python's own CPU without the waits for it).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.support.broker import Mosquitto  # noqa: E402
from tests.support.procs import start_emulator, start_gateway, wait_for_position  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")
QUOTA_US = 20000  # of cpu.cfs_period_us (100000): 0.2 of one core
CGROUP = Path("/sys/fs/cgroup/cpu/pcc-board")


def env_s(name: str, default: float) -> float:
    return float(os.environ.get(name, default))


# ---- the gateway process ----------------------------------------------------------------------
def cpu_s(pid: int) -> float:
    """utime + stime of every thread of `pid`, in seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def thread_cpu_s(pid: int) -> dict[str, tuple[float, float]]:
    """(user, system) CPU seconds of each of the process's threads by kernel name (the same names
    summed). The system share is the kernel's work for the thread: its reads, writes, waits and
    wake-ups, which no change to the gateway's Python can remove."""
    out: dict[str, tuple[float, float]] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):
            task = Path(f"/proc/{pid}/task/{tid}")
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            name = (task / "comm").read_text().strip()
            user, system = out.get(name, (0.0, 0.0))
            out[name] = (user + int(fields[11]) / CLK_TCK, system + int(fields[12]) / CLK_TCK)
    return out


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def loadavg() -> list[float]:
    return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]


def host_ticks() -> tuple[int, int]:
    """(steal, all) jiffies of the machine's CPUs since boot (/proc/stat): on a VM, steal is the time
    the host ran someone else on our vCPUs. The same code measures 2-3x more CPU a superframe in a
    busy spell of the host than in a quiet one (docs/performance.md), which loadavg does not show."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return fields[7], sum(fields[:8])


def reference_ms() -> float:
    """CPU ms of a fixed piece of work (Python loops and small numpy calls, like a superframe's),
    the least of three, run here: how fast the host is right now. On this VM it moves with the
    gateway's own figures (2-3x between spells) where steal and loadavg stay flat."""
    x = np.ones((14, 180), np.complex128)
    best = float("inf")
    for _ in range(3):
        t0 = time.thread_time()
        total = 0
        for i in range(20000):
            total += i % 7
        for _ in range(200):
            np.fft.fft(x, axis=-1).real.sum()
        best = min(best, time.thread_time() - t0)
    return round(best * 1e3, 2)


def health(base: str) -> dict:
    return httpx.get(base + "/health", timeout=120).json()  # slow under a flood of clients: that is the service degrading


@contextlib.contextmanager
def cpu_quota(pid: int, quota_us: int = QUOTA_US):
    """The gateway's every thread in a cgroup v1 of its own, capped at `quota_us` per period."""
    CGROUP.mkdir(exist_ok=True)
    (CGROUP / "cpu.cfs_quota_us").write_text(str(quota_us))
    for task in os.listdir(f"/proc/{pid}/task"):
        (CGROUP / "tasks").write_text(task)
    (CGROUP / "cgroup.procs").write_text(str(pid))
    try:
        yield CGROUP
    finally:
        root = CGROUP.parent
        for task in (CGROUP / "tasks").read_text().split():
            with contextlib.suppress(OSError):
                (root / "tasks").write_text(task)
        with contextlib.suppress(OSError):
            CGROUP.rmdir()


def throttled(cgroup: Path) -> dict:
    stat = dict(line.split() for line in (cgroup / "cpu.stat").read_text().splitlines())
    return {"nr_throttled": int(stat["nr_throttled"]), "throttled_s": round(int(stat["throttled_time"]) / 1e9, 3)}


# ---- the WebSocket clients, in a process of their own ----------------------------------------------
async def _clients(url: str, n: int, seconds: float) -> list[dict]:
    from websockets.asyncio.client import connect

    t_end = time.monotonic() + seconds

    async def one() -> dict:
        seq, t_rx, sync_ms, report_ms = [], [], [], []
        error = None
        try:
            async with connect(url, open_timeout=30, max_queue=256, compression=None) as ws:
                while (left := t_end - time.monotonic()) > 0:
                    try:
                        text = await asyncio.wait_for(ws.recv(), timeout=left)
                    except TimeoutError:
                        break
                    now_mono, now_unix = time.monotonic(), time.time()
                    p = json.loads(text)
                    if p.get("type") != "position":
                        continue
                    seq.append(p["seq"])
                    t_rx.append(now_mono)
                    sync_ms.append((now_unix - p["t"]) * 1e3)  # t: the superframe's SYNC, Unix seconds
                    report_ms.append((now_mono - p["t_report_mono"]) * 1e3)
        except Exception as exc:  # noqa: BLE001 - a flood's clients time out: what they got still counts
            error = f"{type(exc).__name__}: {exc}"[:200]
        return {"seq": seq, "t_rx": t_rx, "sync_ms": sync_ms, "report_ms": report_ms, "error": error}

    return await asyncio.gather(*(one() for _ in range(n)))


def _client_process(url: str, n: int, seconds: float, out: Path) -> None:
    out.write_text(json.dumps(asyncio.run(_clients(url, n, seconds))))


class Clients:
    """`n` WebSocket clients reading /ws for `seconds`, in another process (their CPU is not the gateway's)."""

    def __init__(self, base: str, n: int, seconds: float, out: Path) -> None:
        self.out = out
        ctx = multiprocessing.get_context("spawn")
        self.proc = ctx.Process(target=_client_process, args=(base.replace("http://", "ws://") + "/ws", n, seconds, out))
        self.proc.start()

    def results(self, timeout_s: float) -> list[dict]:
        self.proc.join(timeout_s)
        assert self.proc.exitcode == 0, f"the client process failed ({self.proc.exitcode})"
        return json.loads(self.out.read_text())


def per_window_rates(clients: list[dict], t0: float, t1: float, window_s: float = 10.0) -> list[float]:
    """Positions a second that the worst client received in each whole `window_s` of [t0, t1]."""
    edges = np.arange(t0, t1 - window_s + 1e-9, window_s)
    worst = []
    for lo in edges:
        counts = [int(np.count_nonzero((np.asarray(c["t_rx"]) >= lo) & (np.asarray(c["t_rx"]) < lo + window_s)))
                  for c in clients]
        worst.append(round(min(counts) / window_s, 2))
    return worst


def p99(values) -> float | None:
    values = np.asarray(values, dtype=float)
    return round(float(np.percentile(values, 99)), 3) if values.size else None


# ---- phases ------------------------------------------------------------------------------------------
def measure(pid: int, base: str, seconds: float) -> dict:
    """Process CPU over wall, superframes and acquisition CPU from /health, over `seconds`."""
    ref0 = reference_ms()
    h0, c0, t0, la0, th0, st0 = health(base), cpu_s(pid), time.monotonic(), loadavg(), thread_cpu_s(pid), host_ticks()
    rows0 = h0["position_log"].get("written", 0)
    time.sleep(seconds)
    h1, c1, t1, th1, st1 = health(base), cpu_s(pid), time.monotonic(), thread_cpu_s(pid), host_ticks()
    sf0, sf1 = h0["superframe"], h1["superframe"]
    wall = t1 - t0
    epochs = sf1["epochs"] - sf0["epochs"]
    n_sf = max(epochs, 1)
    # each thread's (user, system) CPU over the window, the threads that ran in it
    threads = {name: (u1 - u0, s1 - s0) for name, (u1, s1) in th1.items()
               for u0, s0 in [th0.get(name, (0.0, 0.0))] if u1 + s1 > u0 + s0}
    acq_cpu = sf1.get("acquisition_cpu_s", 0.0) - sf0.get("acquisition_cpu_s", 0.0)
    lost = sum(n["lost_events"] for n in h1["nodes"]) - sum(n["lost_events"] for n in h0["nodes"])
    return {
        "wall_s": round(wall, 1),
        "cpu_fraction": round((c1 - c0) / wall, 4),
        "cpu_ms_per_superframe": round((c1 - c0) * 1e3 / n_sf, 3),
        "acquisition_cpu_ms_per_superframe": round(acq_cpu * 1e3 / n_sf, 3),
        "superframes_per_s": round(epochs / wall, 2),
        "superframes_lost_fraction": round(max(0.0, 1 - epochs / (wall * sf1["target_rate_hz"])), 5),
        "skipped_syncs": sf1["skipped_superframes"] - sf0["skipped_superframes"],
        "nodes_lost": lost,
        "position_log_rows_per_s": round((h1["position_log"].get("written", 0) - rows0) / wall, 2),
        "position_ms_p50": h1["inference"]["position_ms_p50"],
        "position_ms_p99": h1["inference"]["position_ms_p99"],
        "position_complete_ms_p50": h1["inference"].get("position_complete_ms_p50"),
        "position_complete_ms_p99": h1["inference"].get("position_complete_ms_p99"),
        "positions_per_s": h1["positions"]["rate_hz"],
        "sync_lateness_ms_p50": sf1["sync_lateness_ms_p50"],  # the last 2,048 SYNC rounds, from /health
        "sync_lateness_ms_p99": sf1["sync_lateness_ms_p99"],
        "threads_cpu_ms_per_superframe": {name: round((u + s) * 1e3 / n_sf, 3) for name, (u, s) in threads.items()},
        "threads_system_ms_per_superframe": {name: round(s * 1e3 / n_sf, 3) for name, (_, s) in threads.items()},
        "consumers_cpu_ms_per_superframe": round((sf1.get("consumers_cpu_s", 0.0) - sf0.get("consumers_cpu_s", 0.0))
                                                 * 1e3 / n_sf, 3),
        "loadavg": [la0, loadavg()],
        "host_steal_fraction": round((st1[0] - st0[0]) / max(1, st1[1] - st0[1]), 4),
        "host_reference_ms": [ref0, reference_ms()],  # before and after the window: the host's speed
    }


def run_gateway_phase(model: Path, work: Path, *, urls: list[str], mqtt_url: str, free_s: float, quota_s: float,
                      rss_after_s: float, n_clients: int, profile_s: float = 0.0, label: str = "shipped",
                      flood_clients: int = 0, flood_s: float = 30.0) -> dict:
    data = work / f"data-{label}"
    extra = ["--mqtt-url", mqtt_url]
    nice = os.environ.get("BOARD_THREAD_NICE")
    if nice:  # the acquisition thread's own priority (timing.thread_nice), from a config file
        conf = work / "board.toml"
        conf.write_text(f"[mesh.timing]\nthread_nice = {int(nice)}\n")
        extra += ["--config", str(conf)]
    gw, base = start_gateway(urls, model, data, extra=extra)
    pid = gw.proc.pid
    t_started = time.monotonic()
    out: dict = {}
    try:
        wait_for_position(base, 90)
        time.sleep(3.0)  # settle: the model warmed, the clients connect
        total = free_s + quota_s + 10.0 + (profile_s or 0)
        clients = Clients(base, n_clients, total, work / f"clients-{label}.json")
        time.sleep(5.0)
        if profile_s:
            out["profile"] = profile(pid, profile_s, work)
        if free_s:
            out["unconstrained"] = measure(pid, base, free_s)
        if quota_s:
            with cpu_quota(pid) as cg:
                t_q0 = time.monotonic()
                out["quota"] = measure(pid, base, quota_s)
                t_q1 = time.monotonic()
                out["quota"] |= throttled(cg)
        results = clients.results(60)
        if flood_clients:
            out["flood"] = flood(base, pid, flood_clients, flood_s, work)
        if quota_s:
            out["quota"]["positions_per_s_min_10s"] = min(per_window_rates(results, t_q0, t_q1) or [0.0])
            out["quota"]["positions_per_s_each_10s"] = per_window_rates(results, t_q0, t_q1)
            in_q = [np.asarray(c["sync_ms"])[(np.asarray(c["t_rx"]) >= t_q0) & (np.asarray(c["t_rx"]) < t_q1)]
                    for c in results]
            out["quota"]["sync_to_client_ms_p99"] = p99(np.concatenate(in_q))
            out["quota"]["sync_to_client_ms_p50"] = round(float(np.percentile(np.concatenate(in_q), 50)), 3)
        out["clients"] = n_clients
        if rss_after_s:
            time.sleep(max(0.0, rss_after_s - (time.monotonic() - t_started)))
            out["rss_mb"] = round(rss_mb(pid), 1)
            out["rss_after_s"] = round(time.monotonic() - t_started)
        else:
            out["rss_mb_at_end"] = round(rss_mb(pid), 1)
        h = health(base)
        out["nodes_lost_total"] = sum(n["lost_events"] for n in h["nodes"])
    finally:
        _, err = gw.stop()
    if "Traceback" in err:
        out["gateway_stderr_tail"] = err[-2000:]
    return out


def flood(base: str, pid: int, n_clients: int, seconds: float, work: Path, processes: int = 2) -> dict:
    """`n_clients` WebSocket clients (in `processes` processes) against the gateway for `seconds`:
    what the mesh and the position log do meanwhile (issue 27: 500 readers once starved the mesh)."""
    share = [n_clients // processes + (i < n_clients % processes) for i in range(processes)]
    clients = [Clients(base, k, seconds + 20.0, work / f"flood-{i}.json") for i, k in enumerate(share)]
    time.sleep(15.0)  # they connect
    m = measure(pid, base, seconds)
    results = [c for part in clients for c in part.results(120)]
    rates = [len(c["seq"]) / (seconds + 5.0) for c in results]
    errors = sorted({c["error"].split(";")[0] for c in results if c.get("error")})
    return {"clients": n_clients, "superframes_per_s": m["superframes_per_s"], "skipped_syncs": m["skipped_syncs"],
            "nodes_lost": m["nodes_lost"], "cpu_fraction": m["cpu_fraction"],
            "acquisition_cpu_ms_per_superframe": m["acquisition_cpu_ms_per_superframe"],
            "positions_published_per_s": m["positions_per_s"], "position_log_rows_per_s": m["position_log_rows_per_s"],
            "client_positions_per_s_mean": round(float(np.mean(rates)), 2) if rates else 0.0,
            "clients_closed_early": sum(1 for c in results if c.get("error")), "client_errors": errors[:3],
            "loadavg": m["loadavg"]}


def profile(pid: int, seconds: float, work: Path) -> dict:
    """py-spy over the live gateway: a flame graph (SVG) and the raw samples, all threads, idle excluded."""
    folder = REPO / "build" / "board-profile"
    folder.mkdir(parents=True, exist_ok=True)
    raw = folder / "gateway.txt"
    py_spy = Path(sys.executable).with_name("py-spy")
    subprocess.run([str(py_spy), "record", "--pid", str(pid), "--duration", str(int(seconds)), "--rate", "250",
                    "--format", "raw", "--output", str(raw), "--threads", "--nonblocking",
                    *(["--gil"] if os.environ.get("BOARD_PROFILE_GIL") else [])],
                   check=True, capture_output=True)
    return {"raw": str(raw)}


# ---- the network's own call, paced, and replay -------------------------------------------------------
def network_figures(model: Path, work: Path) -> dict:
    from bench.test_network_at_frame_rate import network_at_frame_rate
    from bench.test_quantized import bare_fps, replay_figures
    from tests.support.quantized import simulated_recording

    rec = work / "walk.h5"
    if not rec.exists():
        simulated_recording(rec, person="P1", minutes=1.0, seed=1)
    paced = network_at_frame_rate(rec, model)
    bare = bare_fps(model, rec)
    replay = replay_figures(model, rec)
    return {"paced_ms_p50": paced["every_25_ms_idle_between"]["p50_ms"],
            "paced_ms_p99": paced["every_25_ms_idle_between"]["p99_ms"],
            "bare_fps": bare["bare_fps"], "replay_fps": replay["replay_fps"],
            "replay_over_bare": round(replay["replay_fps"] / bare["bare_fps"], 3),
            "replay_over_bare_cpu": round(bare["bare_cpu_ms"] / replay["replay_cpu_ms"], 3)}


def paper_models(shipped: Path, work: Path) -> dict[str, Path]:
    from pcc.models.quantize import quantize_model_dir as quantize
    from tests.support.bench_models import network_model_dir
    from tests.support.quantized import simulated_recording

    fp32 = network_model_dir(work / "paper", "paper", like=shipped)
    calib = simulated_recording(work / "P0.h5", person="P0", minutes=0.5, seed=0)
    return {"paper_fp32": fp32, "paper_int8": quantize(fp32, calib, work / "paper-int8", frames=200).out}


def _plain(value):
    """numpy scalars (and anything else json does not know) as Python values."""
    return value.item() if hasattr(value, "item") else str(value)


def save(figures: dict, path: Path) -> None:
    """Every phase's figures as they come (a later phase failing loses nothing)."""
    path.write_text(json.dumps(figures, default=_plain) + "\n")


def commit() -> str:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()


def main(argv: list[str] | None = None) -> dict:
    from pcc.gateway.service.gateway import find_default_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short phases: a smoke run")
    ap.add_argument("--profile", type=float, default=0.0, help="py-spy the gateway for this many seconds")
    ap.add_argument("--no-paper", action="store_true", help="skip the paper network's phases")
    ap.add_argument("--live-only", action="store_true", help="the shipped model's live phases alone (development)")
    ap.add_argument("--flood", type=int, default=int(env_s("BOARD_FLOOD_CLIENTS", 500)),
                    help="then this many WebSocket clients at once (0: none)")
    ap.add_argument("--work", type=Path, default=REPO / "build" / "board")
    ap.add_argument("--phases", default="shipped,network,paper,flood",
                    help="comma-separated subset of shipped, network, paper, flood (the others are kept from an "
                         "earlier run of the same commit in WORK/figures.json)")
    args = ap.parse_args(argv)
    q = 0.1 if args.quick else 1.0
    free_s, quota_s = env_s("BOARD_FREE_S", 60) * q, env_s("BOARD_QUOTA_S", 120) * q
    rss_after_s = env_s("BOARD_RSS_AFTER_S", 600) * q
    n_clients = int(env_s("BOARD_WS_CLIENTS", 20))
    args.work.mkdir(parents=True, exist_ok=True)
    model = find_default_model()
    assert model is not None, "no shipped model in models/pretrained (make model)"
    figures: dict = {"commit": commit(), "cpu_count": os.cpu_count(), "ws_clients": n_clients,
                     "acquisition_thread_nice": int(os.environ["BOARD_THREAD_NICE"]) if os.environ.get("BOARD_THREAD_NICE") else None}
    phases = set(args.phases.split(","))
    kept = args.work / ("figures.json" if not os.environ.get("BOARD_THREAD_NICE") else "figures-nice.json")
    if phases != {"shipped", "network", "paper", "flood"} and kept.exists():
        earlier = json.loads(kept.read_text())
        if earlier.get("commit") == figures["commit"]:
            figures |= {k: v for k, v in earlier.items() if k not in ("targets",)}
    broker = Mosquitto(args.work).start()
    emu, urls = start_emulator()
    try:
        if args.profile:
            figures["profile"] = run_gateway_phase(model, args.work, urls=urls, mqtt_url=broker.url, free_s=0,
                                                   quota_s=0, rss_after_s=0, n_clients=n_clients,
                                                   profile_s=args.profile, label="profile")
            print(json.dumps(figures, default=_plain))
            return figures
        if "shipped" in phases:
            figures["shipped"] = run_gateway_phase(model, args.work, urls=urls, mqtt_url=broker.url, free_s=free_s,
                                                   quota_s=quota_s, rss_after_s=rss_after_s, n_clients=n_clients)
            save(figures, kept)
        if args.live_only:
            print(json.dumps(figures, default=_plain))
            return figures
        if "network" in phases:
            figures["network"] = network_figures(model, args.work)
            save(figures, kept)
        if "paper" in phases and not args.no_paper:
            for name, path in paper_models(model, args.work).items():
                figures[name] = run_gateway_phase(path, args.work, urls=urls, mqtt_url=broker.url, free_s=0,
                                                  quota_s=env_s("BOARD_PAPER_S", 60) * q, rss_after_s=0,
                                                  n_clients=n_clients, label=name)
                save(figures, kept)
        if "flood" in phases and args.flood:  # a gateway of its own: the flood's buffers stay out of the RSS figure
            figures["flood"] = run_gateway_phase(model, args.work, urls=urls, mqtt_url=broker.url, free_s=0, quota_s=0,
                                                 rss_after_s=0, n_clients=n_clients, label="flood",
                                                 flood_clients=args.flood, flood_s=env_s("BOARD_FLOOD_S", 30) * q)["flood"]
            save(figures, kept)
    finally:
        emu.stop()
        broker.stop()
    shipped, network = figures.get("shipped", {}), figures.get("network", {})
    free, quota = shipped.get("unconstrained", {}), shipped.get("quota", {})
    figures["targets"] = {
        "cpu_fraction_le_0.10": free.get("cpu_fraction", 1) <= 0.10,
        "acquisition_ms_le_1": free.get("acquisition_cpu_ms_per_superframe", 9) <= 1.0,
        "quota_positions_ge_39.5_every_10s": quota.get("positions_per_s_min_10s", 0) >= 39.5,
        "quota_lost_le_0.5pct": quota.get("superframes_lost_fraction", 1) <= 0.005,
        "position_p99_le_paced_p99_plus_1ms": (free.get("position_ms_p99") or 99)
        <= network.get("paced_ms_p99", -9) + 1.0,
        "complete_position_p99_le_paced_p99_plus_1ms": (free.get("position_complete_ms_p99") or 99)
        <= network.get("paced_ms_p99", -9) + 1.0,
        "replay_ge_0.5_bare": network.get("replay_over_bare", 0) >= 0.5,
        "rss_le_160_mb": shipped.get("rss_mb", 999) <= 160,
        "no_node_lost": shipped.get("nodes_lost_total", 1) == 0,
        "flood_no_node_lost": figures.get("flood", {}).get("nodes_lost", 0) == 0,
    }
    save(figures, args.work / "figures.json")
    print(json.dumps(figures, default=_plain))
    return figures


if __name__ == "__main__":
    main()
