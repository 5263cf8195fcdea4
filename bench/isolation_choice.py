"""What a process of its own would cost the acquisition, against the thread it has (issue 27's choice).

    PYTHONPATH=. .venv/bin/python bench/isolation_choice.py

A process would take the interpreter's lock out of the picture, at two prices measured here: each
superframe's epoch crosses a pipe (pickled, written, read, unpickled: CPU per superframe of both
sides together), and a second interpreter with numpy, pyserial and the acquisition's modules
stays resident (its RSS). The thread's own hand-off is one function call on the acquisition's
thread plus one `call_soon_threadsafe` to the serving loop per superframe (the publisher's batch).
One JSON line.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _epoch(seq: int):
    from pcc.gateway.contract import DIAG_DTYPE, DiagRecords, Epoch

    rng = np.random.default_rng(seq)
    cir = (rng.normal(size=(14, 90)) + 1j * rng.normal(size=(14, 90))).astype(np.complex64)
    return Epoch(seq=seq, t=time.time(), cir=cir, link_mask=np.ones(14, bool), age_frames=np.zeros(14, np.uint16),
                 usable_mask=np.ones(14, bool), degraded=False, diag=DiagRecords(np.zeros(14, DIAG_DTYPE)),
                 t_last_report_monotonic=time.monotonic(), t_emit_monotonic=time.monotonic())


def _reader(conn, n: int, out) -> None:
    t0 = time.process_time()
    for _ in range(n):
        pickle.loads(conn.recv_bytes())
    out.put(time.process_time() - t0)


def _rss_child(out) -> None:
    import pcc.gateway.acquisition.runner  # noqa: F401 - what the acquisition process would import

    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            out.put(int(line.split()[1]) / 1024)


def main() -> dict:
    ctx = multiprocessing.get_context("spawn")
    n = 2000
    epochs = [_epoch(k) for k in range(50)]
    a, b = ctx.Pipe()
    q = ctx.Queue()
    p = ctx.Process(target=_reader, args=(b, n, q))
    p.start()
    t0 = time.process_time()
    for k in range(n):
        a.send_bytes(pickle.dumps(epochs[k % 50], protocol=pickle.HIGHEST_PROTOCOL))
        time.sleep(0.0005)  # paced a little, as superframes are, so the reader wakes per epoch
    sender_s = time.process_time() - t0
    reader_s = q.get(timeout=60)
    p.join()
    p = ctx.Process(target=_rss_child, args=(q,))
    p.start()
    rss = q.get(timeout=60)
    p.join()
    out = {"epoch_bytes_pickled": len(pickle.dumps(epochs[0], protocol=pickle.HIGHEST_PROTOCOL)),
           "pipe_hand_off_cpu_us_per_superframe": round((sender_s + reader_s) / n * 1e6, 1),
           "acquisition_process_rss_mb": round(rss, 1), "loadavg": os.getloadavg()[0]}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
