"""Training benchmarks (make bench): peak memory on 96,000 samples, and pairs/s for lite and paper.

Each prints its figures; models/README.md quotes them.
"""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pcc.models.networks import build_network, count_parameters
from pcc.models.train import pcc_loss
from tests.support.synth import make_recording

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_training_on_96000_samples_stays_under_2_gb(tmp_path):
    data = make_recording(tmp_path / "long.h5", seconds=2400.0, seed=0)  # 96,000 superframes, 14 links
    out = subprocess.run(
        [sys.executable, "-m", "pcc.cli", "train", "--data", str(data), "--out", str(tmp_path / "m"), "--epochs", "1",
         "--max-minutes", "1", "--quiet"],
        capture_output=True, text=True, cwd=REPO, timeout=900,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"\n96,000 samples x 14 links: peak RSS {summary['peak_rss_mb']:.0f} MB, n_samples {summary['n_samples']}")
    assert summary["n_samples"] == 96_000
    assert summary["peak_rss_mb"] < 2048


@pytest.mark.slow
@pytest.mark.parametrize(("arch", "threads", "seconds"), [("lite", 1, 20.0), ("lite", 2, 20.0), ("paper", 2, 60.0)])
def test_training_throughput_pairs_per_second(arch, threads, seconds):
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    net = build_network(arch, 14)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)
    batch = 128
    x = torch.rand(2 * batch, 14, 90)
    d = torch.rand(batch)
    beta = torch.ones(batch)
    steps, t0 = 0, time.perf_counter()
    while True:
        f = net(x)
        loss = pcc_loss(f[:batch], f[batch:], d, beta)
        opt.zero_grad()
        loss.backward()
        opt.step()
        steps += 1
        elapsed = time.perf_counter() - t0
        if elapsed > seconds and steps >= 2:
            break
    rate = steps * batch / elapsed
    print(f"\n{arch}: {count_parameters(net):,} parameters, {rate:.0f} pairs/s on {torch.get_num_threads()} CPU threads "
          f"({steps} steps of {batch} pairs in {elapsed:.1f} s)")
    assert np.isfinite(float(loss)) and rate > 0
