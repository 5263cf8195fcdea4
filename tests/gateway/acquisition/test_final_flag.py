"""The acquisition passes a report's FINAL flag (protocol 1.1) to the ring buffer, and ignores the
bit from nodes that announced protocol 1.0 (they fall back to the next-superframe rule)."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.firmware_protocol.wire import messages as m
from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config


def _report(seq: int, tx: int, rx: int, flags: int) -> m.CirReport:
    taps = np.zeros((90, 2), dtype=np.int16)
    taps[10] = (900, -300)
    return m.CirReport(seq, tx, rx, 0, 10 * 64, 1, 1, 1, 1, 100, 100, 10, 100, 0, flags, taps)


@pytest.mark.parametrize(("minor", "released_by_final"), [(m.PROTOCOL_MINOR, True), (0, False)])
def test_final_report_releases_the_epoch_only_from_a_node_that_speaks_1_1(minor, released_by_final):
    cfg = load_mesh_config(node_urls=",".join(f"socket://127.0.0.1:{9 + i}" for i in range(6)))
    epochs: list = []
    acq = Acquisition(cfg, on_epoch=epochs.append)  # no port opened: reports are fed by hand
    node4 = next(s for s in acq.sessions if s.node.id == 4)
    for s in acq.sessions:
        s.info = m.Info(0, m.PROTOCOL_MAJOR, minor, s.node.id, m.Role.TRANSCEIVER, 1, 0, 0)
        acq.ring.set_receiver_down(s.node.id, False)
    acq.ring.open(0, 0.0, deadline_monotonic=1e12)
    for s in acq.sessions:
        for tx, rx in cfg.link_pairs:
            if rx == s.node.id and (tx, rx) != (2, 4) and rx != 4:
                acq._on_report(s, _report(0, tx, rx, 0), 0.0)
    mine = [tx for tx, rx in cfg.link_pairs if rx == 4 and tx != 2]  # 2-4 lost on air
    for tx in mine:
        final = m.CirFlags.FINAL if tx == mine[-1] else 0
        acq._on_report(node4, _report(0, tx, 4, int(final)), 0.0)
    assert acq.ring.stats.reports == len(cfg.link_pairs) - 1
    assert [e.seq for e in epochs] == ([0] if released_by_final else [])
    if not released_by_final:  # the 1.0 rule: node 4's report of superframe 1 releases 0
        acq.ring.open(1, 0.025, deadline_monotonic=1e12)
        acq._on_report(node4, _report(1, mine[0], 4, 0), 0.0)
        assert [e.seq for e in epochs] == [0]
    assert not epochs[0].link_mask[cfg.link_pairs.index((2, 4))] and epochs[0].link_mask.sum() == 13
