"""Fuzz target for the stream decoder: `python -m pcc.firmware_protocol.wire.fuzz -runs=1000000`.

With atheris (coverage-guided, libFuzzer flags such as -runs, -rss_limit_mb, -max_len) when it is
installed, else a seeded mutation fuzzer over the same target (`--runs N`). The oracle is the
protocol's promise: whatever bytes come first, the decoder never raises, never holds more than
one maximal frame, and a good frame that follows them (plus enough bytes to settle any frame the
garbage claimed) is decoded.
"""

from __future__ import annotations

import json
import random
import sys
import time

import numpy as np

from pcc.firmware_protocol.wire import messages as m
from pcc.firmware_protocol.wire.codec import MAX_FRAME, StreamDecoder, encode

SENTINEL = m.Ack(0xBEEF, 0x42)
SENTINEL_FRAME = encode(SENTINEL)
SETTLE = bytes(MAX_FRAME)


def one_input(data: bytes) -> None:
    """Feed `data` in chunks whose sizes the data itself chooses, then the sentinel frame."""
    dec = StreamDecoder()
    step = (data[0] % 64 + 1) if data else 1
    out = []
    for i in range(1, len(data), step):
        out += dec.feed(data[i : i + step])
        if dec.buffered_bytes > MAX_FRAME:
            raise AssertionError(f"decoder holds {dec.buffered_bytes} bytes")
    out = dec.feed(SENTINEL_FRAME)
    if (not out or out[-1] != SENTINEL) and dec.buffered_bytes:
        out = dec.feed(SETTLE)  # settle a frame the garbage claimed to be longer
    if not out or out[-1] != SENTINEL:
        raise AssertionError(f"lost sync: the good frame after {len(data)} bytes was not decoded")
    if dec.buffered_bytes > MAX_FRAME:
        raise AssertionError(f"decoder holds {dec.buffered_bytes} bytes")


def corpus(seed: int = 0) -> list[bytes]:
    """Valid frames of every type: the raw material of mutations."""
    rng = np.random.default_rng(seed)
    msgs: list[m.Message] = [
        m.Hello(1), m.Info(1, 1, 0, 4, m.Role.RECEIVER, 1, 0, 0), m.Config(2), m.Start(3), m.Stop(4),
        m.Schedule(5, 25000, 9000, (m.Slot(0, 1000, True), m.Slot(1, 3000, False))), m.Sync(7, 123),
        m.Status(1, m.NodeState.RUNNING, 1, 2, 3, 4, 5, 6, 2350, 3300), m.Ack(1, 2), m.Nack(1, 2, m.NackCode.BUSY),
    ]
    for n in (0, 3, 90):
        taps = rng.integers(-2000, 2000, size=(n, 2))
        msgs.append(m.CirReport(1, 0, 4, 12345, 47847, 1, 2, 3, 4, 118, 118, 44, 1116, 737, 0, taps))
    return [encode(x) for x in msgs]


def mutate(rng: random.Random, frames: list[bytes]) -> bytes:
    parts = [bytearray(rng.choice(frames)) for _ in range(rng.randint(1, 4))]
    b = bytearray().join(parts)
    for _ in range(rng.randint(0, 6)):
        op = rng.randrange(6)
        if op == 0 and b:
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        elif op == 1:
            i = rng.randrange(len(b) + 1)
            b[i:i] = rng.randbytes(rng.randint(1, 32))
        elif op == 2 and b:
            i = rng.randrange(len(b))
            del b[i : i + rng.randint(1, 32)]
        elif op == 3:  # a header that claims a long frame
            b += b"\xa5\x5a" + rng.randbytes(4)
        elif op == 4 and len(b) > 8:
            i = rng.randrange(len(b) - 4)
            b[i : i + 2] = b"\xa5\x5a"
        else:
            b = bytearray(rng.randbytes(rng.randint(0, 300)))
    return bytes(b)


def _rss_mib() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096 / 2**20
    except OSError:
        return float("nan")


def run_mutation_fuzzer(runs: int, seed: int = 0) -> dict[str, float]:
    """The fallback fuzzer; reports resident memory after the first 10 % and at the end, so a
    leak shows as growth."""
    rng = random.Random(seed)
    frames = corpus(seed)
    t0 = time.perf_counter()
    total = 0
    rss_early = float("nan")
    for k in range(runs):
        data = mutate(rng, frames)
        total += len(data)
        one_input(data)
        if k == runs // 10:
            rss_early = _rss_mib()
    elapsed = time.perf_counter() - t0
    return {"runs": runs, "bytes": total, "seconds": round(elapsed, 1), "inputs_per_s": round(runs / elapsed),
            "rss_mib_at_10pct": round(rss_early, 1), "rss_mib_at_end": round(_rss_mib(), 1)}


def _worker(args: tuple[int, int]) -> dict[str, float]:
    return run_mutation_fuzzer(*args)


def run_mutation_fuzzer_parallel(runs: int, seed: int = 0, workers: int | None = None) -> dict[str, float]:
    """`runs` inputs split over `workers` processes (default: one per core), each with its own
    seed (seed * 1000 + worker), so ten million inputs take minutes rather than a quarter hour.
    Memory is each worker's own: the largest growth from 10 % to the end is reported."""
    import multiprocessing
    import os

    workers = max(1, min(workers or os.cpu_count() or 1, runs))
    shares = [runs // workers + (1 if i < runs % workers else 0) for i in range(workers)]
    t0 = time.perf_counter()
    if workers == 1:
        parts = [run_mutation_fuzzer(runs, seed)]
    else:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            parts = pool.map(_worker, [(n, seed * 1000 + i) for i, n in enumerate(shares)])
    elapsed = time.perf_counter() - t0
    return {"runs": sum(p["runs"] for p in parts), "bytes": sum(p["bytes"] for p in parts), "workers": workers,
            "seconds": round(elapsed, 1), "inputs_per_s": round(runs / elapsed),
            "rss_mib_growth_max": round(max(p["rss_mib_at_end"] - p["rss_mib_at_10pct"] for p in parts), 1),
            "rss_mib_at_end_max": max(p["rss_mib_at_end"] for p in parts)}


def main(argv: list[str]) -> None:
    if "--runs" in argv:  # the fallback fuzzer, one process per core
        runs = int(argv[argv.index("--runs") + 1])
        print(json.dumps(run_mutation_fuzzer_parallel(runs)))
        return
    import importlib
    import tempfile
    from pathlib import Path

    import atheris

    import pcc.firmware_protocol.wire.codec as codec_module
    with atheris.instrument_imports(include=["firmware_protocol"]):
        importlib.reload(codec_module)  # instrumented copy: its coverage guides the mutations
    global StreamDecoder
    StreamDecoder = codec_module.StreamDecoder
    args = list(argv)
    if not any(not a.startswith("-") for a in args[1:]):  # no corpus directory: seed one
        seed_dir = Path(tempfile.mkdtemp(prefix="pcc-fuzz-corpus-"))
        for i, f in enumerate(corpus()):
            (seed_dir / f"frame{i}").write_bytes(b"\x07" + f)
        args.append(str(seed_dir))
    atheris.Setup(args, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main(sys.argv)
