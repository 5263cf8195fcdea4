"""The firmware's host build (node-host, the C tests, the codec tool), made once for the session."""

from __future__ import annotations

import pytest

from tests.support import firmware


@pytest.fixture(scope="session")
def host_build():
    firmware.make("host", "tests")
    return firmware.BUILD
