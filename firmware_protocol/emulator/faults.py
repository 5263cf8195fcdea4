"""Fault injection for emulated nodes, as settings (OctoPrint's virtual printer is the model).

Every fault is a named number; `pcc emulate --fault name=value` (repeatable) sets it for all nodes
and `--fault node3.name=value` for one; `EmulatedMesh.set_fault` changes it while running.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pcc.errors import UserError


@dataclass
class Faults:
    """What goes wrong between a node's radio and the gateway. All zero: a perfect node."""

    drop_rate: float = 0.0  # probability that a CIR report is lost (frame missed on air)
    corrupt_rate: float = 0.0  # probability per byte sent to the gateway of one flipped bit
    garbage_rate: float = 0.0  # probability per frame of 1-16 random bytes before it
    delay_ms: float = 0.0  # extra latency of every frame the node sends
    jitter_ms: float = 0.0  # plus a uniform random 0..jitter_ms (order kept)
    duplicate_rate: float = 0.0  # probability that a CIR report is sent twice
    reorder_rate: float = 0.0  # probability that a CIR report swaps places with the next
    disconnect_after_s: float = 0.0  # drop the connection after this long connected (0 = never)
    disconnect_down_s: float = 1.0  # ... stay away this long, then come back reset (IDLE)
    stall_after_s: float = 0.0  # stop answering after this long connected (0 = never)
    stall_s: float = 0.0  # ... for this long (0 = for good)
    command_drop_rate: float = 0.0  # probability that a command from the gateway is lost (no answer)
    swallow_commands: float = 0.0  # the first N commands of each connection get no answer
    protocol_major: float = 0.0  # the protocol major the node speaks (0: this codec's)
    node_id_shift: float = 0.0  # INFO announces (node id + shift) mod 256: a cable on the wrong port

    _RATES = ("drop_rate", "corrupt_rate", "garbage_rate", "duplicate_rate", "reorder_rate", "command_drop_rate")
    _INTEGERS = ("swallow_commands", "protocol_major", "node_id_shift")

    def set(self, name: str, value: float | str) -> None:
        names = {f.name for f in dataclasses.fields(self)}
        if name not in names:
            raise UserError(f"unknown fault {name!r}; known: {', '.join(sorted(names))}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise UserError(f"fault {name}={value!r}: not a number") from None
        if v != v or v < 0:
            raise UserError(f"fault {name}={value!r}: must be a number >= 0")
        if name in self._RATES and v > 1:
            raise UserError(f"fault {name}={value!r}: a probability, 0 ... 1")
        if name in self._INTEGERS and (v != int(v) or v > 255):
            raise UserError(f"fault {name}={value!r}: a whole number, 0 ... 255")
        setattr(self, name, v)

    def copy(self) -> Faults:
        return dataclasses.replace(self)


def parse_fault_specs(specs: list[str] | tuple[str, ...], n_nodes: int) -> list[Faults]:
    """`["drop_rate=0.1", "node4.stall_after_s=5"]` -> one Faults per node."""
    common = Faults()
    per_node: list[tuple[int, str, str]] = []
    for spec in specs:
        if "=" not in spec:
            raise UserError(f"--fault {spec!r}: expected name=value, e.g. drop_rate=0.05")
        key, value = spec.split("=", 1)
        key = key.strip()
        if key.startswith("node") and "." in key:
            node_s, name = key[4:].split(".", 1)
            if not node_s.isdigit() or int(node_s) >= n_nodes:
                raise UserError(f"--fault {spec!r}: no node {node_s!r} (nodes 0 ... {n_nodes - 1})")
            Faults().set(name, value)  # validate now
            per_node.append((int(node_s), name, value))
        else:
            common.set(key, value)
    out = [common.copy() for _ in range(n_nodes)]
    for node, name, value in per_node:
        out[node].set(name, value)
    return out
