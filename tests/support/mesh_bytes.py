"""A superframe's serial bytes as the six nodes would send them, to drive the gateway's decode path
in-process (no port, no clock): the same frames `pcc emulate` writes, made from simulated CIRs."""

from __future__ import annotations

import numpy as np

from pcc.firmware_protocol.wire.codec import encode
from pcc.firmware_protocol.wire.messages import PROTOCOL_MINOR, CirFlags, CirReport, Info, Role


def superframe_chunks(config, seq: int, *, rng: np.random.Generator, taps_before_fp: int | None = None) -> dict[int, bytes]:
    """{receiver id: the bytes of its CIR_REPORTs of superframe `seq`}, the last one FINAL, each
    window placed as CONFIG asks (first path at `first_path_tap`)."""
    n_taps = config.radio.cir_taps
    before = config.first_path_tap if taps_before_fp is None else taps_before_fp
    by_rx: dict[int, list[tuple[int, int]]] = {}
    for tx, rx in config.link_pairs:
        by_rx.setdefault(rx, []).append((tx, rx))
    out = {}
    for rx, pairs in by_rx.items():
        frames = []
        for k, (tx, _) in enumerate(pairs):
            fp_tap = 700 + tx
            cir = (rng.normal(0, 300, n_taps) + 1j * rng.normal(0, 300, n_taps)).astype(np.complex64)
            rep = CirReport.from_complex(
                cir, superframe_seq=seq, tx_id=tx, rx_id=rx, rx_timestamp=(seq * 1000 + tx) & (2**40 - 1),
                fp_index=fp_tap * 64 + 17, fp_ampl1=1000 + tx, fp_ampl2=900, fp_ampl3=800, cir_pwr=5000,
                rxpacc=118, rxpacc_nosat=118, std_noise=40 + rx, lde_threshold=1100, window_start_tap=fp_tap - before,
                flags=int(CirFlags.FINAL) if k == len(pairs) - 1 else 0)
            frames.append(encode(rep))
        out[rx] = b"".join(frames)
    return out


def running_info(node) -> Info:
    """The INFO a node of protocol 1.1 answers with (what the session checks before it runs)."""
    role = Role.TRANSCEIVER if node.role == "transceiver" else Role.RECEIVER
    return Info(seq=1, protocol_major=1, protocol_minor=PROTOCOL_MINOR, node_id=node.id, role=role,
                fw_major=1, fw_minor=1, fw_patch=0)
