"""Fuzzing the stream decoder (make bench): ten million structure-aware mutations, spread over
the cores, and a million coverage-guided atheris runs.

`PCC_FUZZ_RUNS` sets the mutation fuzzer's count (default 10,000,000), `PCC_FUZZ_ATHERIS_RUNS`
atheris' (default 1,000,000: its instrumented target runs about 1,600 inputs/s on one core here,
so ten million would take close to two hours; see docs/results.md).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pcc.firmware_protocol.wire.fuzz import run_mutation_fuzzer_parallel
from tests.support.require import require_mark

ROOT = Path(__file__).resolve().parents[1]
RUNS = int(os.environ.get("PCC_FUZZ_RUNS", "10000000"))  # the issue asks for ten million
ATHERIS_RUNS = int(os.environ.get("PCC_FUZZ_ATHERIS_RUNS", "1000000"))


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_mutation_fuzzer_ten_million_inputs():
    res = run_mutation_fuzzer_parallel(RUNS, seed=1)
    print(f"\nprotocol fuzz (structure-aware mutations): {json.dumps(res)}")
    assert res["runs"] == RUNS
    assert res["rss_mib_growth_max"] < 16  # no growth with the input count


@pytest.mark.slow
@pytest.mark.timeout(1800)
@require_mark("atheris", importlib.util.find_spec("atheris") is not None, "pip install atheris (x86-64 Linux, Python < 3.13)")
def test_atheris_a_million_inputs(tmp_path):
    cmd = [sys.executable, "-m", "pcc.firmware_protocol.wire.fuzz", f"-runs={ATHERIS_RUNS}", "-rss_limit_mb=512",
           "-max_len=8192", "-seed=1", "-print_final_stats=1"]
    r = subprocess.run(cmd, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                       text=True, timeout=1750)
    tail = "\n".join(line for line in r.stderr.splitlines() if not line.startswith('"'))[-1500:]
    assert r.returncode == 0, tail
    done = re.search(r"Done (\d+) runs in (\d+) second", r.stderr)
    assert done and int(done.group(1)) >= ATHERIS_RUNS, tail
    rss = re.findall(r"rss: (\d+)Mb", r.stderr)
    cov = re.findall(r"cov: (\d+)", r.stderr)
    print(f"\nprotocol fuzz (atheris): {done.group(1)} runs in {done.group(2)} s, "
          f"final rss {rss[-1] if rss else '?'} MB (limit 512), coverage edges {cov[-1] if cov else '?'}")
