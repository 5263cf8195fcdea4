"""The C unit tests (firmware/tests/*.c, built with ASan and UBSan): the protocol layer against
PROTOCOL.md's vectors and examples, the node's state machine and the DW1000 driver against the
register-level model."""

from __future__ import annotations

import re
from pathlib import Path

from tests.support import firmware

SPEC = Path(__file__).resolve().parents[2] / "firmware_protocol" / "PROTOCOL.md"
_LINE = re.compile(r"^(\S.*?)\s{2,}((?:[0-9a-f]{2} ?)+)$")


def frame_examples() -> dict[str, str]:
    """PROTOCOL.md 2.2: label -> the frame's hex, continuation lines joined."""
    text = SPEC.read_text()
    block = text.split("### 2.2", 1)[1].split("```", 2)[1]
    out: dict[str, str] = {}
    label = None
    for line in block.splitlines():
        m = _LINE.match(line.rstrip())
        if m:
            label = m.group(1).strip()
            out[label] = m.group(2).strip()
        elif line.strip() and label is not None:
            out[label] += " " + line.strip()
    return out


def _run(build: Path, name: str, stdin: str = "") -> str:
    done = firmware.run(build / name, input_text=stdin)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    assert re.search(rf"{name}: \d+ checks, 0 failed", out), out
    return out


def test_crc_vectors_frame_examples_and_resynchronisation(host_build):
    examples = frame_examples()
    assert len(examples) == 5 and all(len(h.split()) >= 12 for h in examples.values()), examples
    out = _run(host_build, "test_proto", "".join(f"{k}\t{v}\n" for k, v in examples.items()))
    print(out)


def test_node_state_machine_refusals_and_final(host_build):
    out = _run(host_build, "test_node")  # asserts exit 0 and "N checks, 0 failed"
    assert "0 failed" in out
    print(out)


def test_driver_against_the_register_model(host_build):
    out = _run(host_build, "test_driver")  # asserts exit 0 and "N checks, 0 failed"
    assert "0 failed" in out
    print(out)
