"""The frame decoder fuzzed with libFuzzer under ASan and UBSan (firmware/tests/fuzz_decoder.c):
10^6 inputs in the default suite, 10^7 under `make bench`; and the node with its driver and the
register model behind the decoder (fuzz_node.c): 10^5 and 10^6. A crash, a sanitizer report, a hang
past -timeout, a lost resynchronisation, a message that does not survive its own encoder, a bad
frame out of the node or a transaction the model forbids is a non-zero exit."""

from __future__ import annotations

import re

import numpy as np
import pytest

from pcc.firmware_protocol.emulator.node import default_schedule
from pcc.firmware_protocol.wire import codec
from pcc.firmware_protocol.wire import messages as m
from tests.support import firmware

LINKS = ["0-1", "0-2", "0-3", "1-2", "1-3", "2-3", "0-4", "0-5", "1-4", "1-5", "2-4", "2-5", "3-4", "3-5"]


def seeds() -> dict[str, bytes]:
    """A node-4 session, whole and in parts; byte 0 of an input chooses its chunk size."""
    session = [m.Hello(1), m.Config(2, taps_before_fp=5), default_schedule(4, LINKS, 3), m.Start(4),
               m.Sync(10, 1_700_000_000_000_000), m.Sync(11, 1_700_000_000_025_000), m.Stop(5)]
    frames = [codec.encode(x) for x in session]
    out = {"session": b"\x07" + b"".join(frames), "bytewise": b"\x00" + b"".join(frames)}
    for i, f in enumerate(frames):
        out[f"frame{i}"] = b"\x3f" + f
    out["garbage"] = b"\x05" + bytes(range(256)) + frames[0]
    for name, msg in (("report", m.CirReport(42, 0, 4, 0x0123456789, 47847, 7884, 7782, 5816, 1586, 118, 118, 44,
                                              1116, 737, 0, np.array([[1, -1], [256, -256]], np.int16))),
                      ("info", m.Info(0xFFFF, 1, 1, 4, m.Role.RECEIVER, 0, 1, 0)), ("nack", m.Nack(3, 2, m.NackCode.BUSY)),
                      ("status", m.Status(1, m.NodeState.RUNNING, 1, 2, 3, 4, 5, 6, 2350, 3300))):
        out[name] = b"\x10" + codec.encode(msg)
    return out


def fuzz(tmp_path, target: str, runs: int) -> dict:
    firmware.require_libfuzzer()
    firmware.make("fuzz")
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    for name, data in seeds().items():
        (corpus / name).write_bytes(data)
    # -max_len: one maximal frame (4170 bytes) and some, so inputs overrun the decoder's buffer
    done = firmware.run(firmware.BUILD / target, f"-runs={runs}", "-seed=29", "-max_len=4400", "-timeout=10",
                        "-rss_limit_mb=2048", "-print_final_stats=1", str(corpus), timeout_s=7200)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-6000:]
    m_done = re.search(r"Done (\d+) runs in (\d+) second", out)
    assert m_done and int(m_done.group(1)) >= runs, out[-3000:]
    seconds = max(1, int(m_done.group(2)))
    cov = re.search(r"cov: (\d+)", out)
    figures = {"target": target, "runs": int(m_done.group(1)), "seconds": seconds,
               "execs_per_s": int(m_done.group(1)) // seconds, "coverage_edges": int(cov.group(1)) if cov else None}
    print("fuzz", figures)
    return figures


@pytest.mark.timeout(900)
def test_decoder_one_million_inputs(tmp_path):
    figures = fuzz(tmp_path, "fuzz_decoder", 1_000_000)
    assert figures["coverage_edges"] and figures["coverage_edges"] > 40, figures


@pytest.mark.timeout(900)
def test_node_behind_the_decoder_hundred_thousand_inputs(tmp_path):
    figures = fuzz(tmp_path, "fuzz_node", 100_000)
    assert figures["coverage_edges"] and figures["coverage_edges"] > 150, figures


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_decoder_ten_million_inputs(tmp_path):
    figures = fuzz(tmp_path, "fuzz_decoder", 10_000_000)  # asserts a clean exit after every run
    assert figures["runs"] >= 10_000_000, figures


@pytest.mark.slow
@pytest.mark.timeout(7200)
def test_node_one_million_inputs(tmp_path):
    figures = fuzz(tmp_path, "fuzz_node", 1_000_000)  # asserts a clean exit after every run
    assert figures["runs"] >= 1_000_000, figures
