"""Six emulated nodes on ptys for 2 s, N times: which superframes come out degraded?

    .venv/bin/python -m pytest -q tests/gateway/api &        # the load beside it
    PYTHONPATH=. .venv/bin/python bench/pty_under_load.py 10

Seed 3's simulated radio loses one link beyond the hold in superframes 43-44 every run; anything
else is the acquisition missing deadlines because the process did not get to the ports in time.
Prints, per run, the number of epochs and the degraded ones as (seq, links unusable).
"""

from __future__ import annotations

import asyncio
import sys

from pcc.firmware_protocol.emulator.mesh import EmulatedMesh
from pcc.gateway.acquisition.runner import Acquisition
from pcc.gateway.acquisition.settings import load_mesh_config


def one_run(seconds: float = 2.0) -> list:
    with EmulatedMesh("office", "P0", seed=3) as mesh:
        paths = mesh.start_pty()
        epochs = []

        async def run() -> None:
            acq = Acquisition(load_mesh_config(node_urls=",".join(paths)), on_epoch=epochs.append)
            await acq.start()
            await asyncio.sleep(seconds)
            await acq.stop()

        asyncio.run(run())
    return epochs


def main(runs: int) -> None:
    clean = 0
    for _ in range(runs):
        epochs = one_run()
        degraded = [(e.seq, int((~e.usable_mask).sum())) for e in epochs if e.degraded]
        clean += all(seq in (43, 44) for seq, _ in degraded)
        print(len(epochs), degraded, flush=True)
    print(f"{clean} of {runs} runs with only the radio's own loss burst")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
