"""The firmware's host build (node-host, the C tests, the codec tool), made once for the session."""

from __future__ import annotations

import pytest

from tests.support import firmware


@pytest.fixture(scope="session")
def host_build():
    firmware.make("host", "tests")
    return firmware.BUILD


@pytest.fixture(scope="session")
def recording(tmp_path_factory):
    """15 s of person P1 in the office, as `pcc simulate` writes it, exported for node-host."""
    from pcc.firmware_protocol.emulator.recording import export
    from pcc.simulator import MeshSimulator, load_scenario
    from pcc.simulator.config import load_person
    from pcc.simulator.recording import write_simulation

    folder = tmp_path_factory.mktemp("recording")
    write_simulation(folder / "walk.h5", MeshSimulator(load_scenario("office"), load_person("P1"), seed=29), 0.25, pdr=False)
    export(folder / "walk.h5", folder / "walk.pccrec")
    return folder / "walk.pccrec"
