"""The layers stay apart (docs/ARCHITECTURE.md): one import name, `pcc`; the gateway's two halves
meet only in `pcc.gateway.contract`; nothing in the gateway needs torch."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
GATEWAY = REPO / "gateway"


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at any depth (function-level imports included)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def test_service_and_api_import_nothing_of_the_acquisition_but_the_contract():
    offenders = {}
    files = sorted((GATEWAY / "service").rglob("*.py")) + sorted((GATEWAY / "api").rglob("*.py"))
    assert len(files) > 10  # the scan found the halves
    for path in files:
        bad = sorted(m for m in imported_modules(path) if m == "pcc.gateway.acquisition" or m.startswith("pcc.gateway.acquisition."))
        if bad:
            offenders[str(path.relative_to(REPO))] = bad
    assert offenders == {}


def test_the_acquisition_imports_nothing_of_the_service():
    offenders = {}
    for path in sorted((GATEWAY / "acquisition").rglob("*.py")):
        bad = sorted(m for m in imported_modules(path) if m.startswith(("pcc.gateway.service", "pcc.gateway.api")))
        if bad:
            offenders[str(path.relative_to(REPO))] = bad
    assert offenders == {}


def _offenders(folders: list[Path], forbidden: tuple[str, ...]) -> dict[str, list[str]]:
    offenders = {}
    for folder in folders:
        for path in sorted(folder.rglob("*.py")):
            bad = sorted(m for m in imported_modules(path) if m in forbidden or m.startswith(tuple(f + "." for f in forbidden)))
            if bad:
                offenders[str(path.relative_to(REPO))] = bad
    return offenders


def test_the_service_learns_the_room_from_its_settings_not_the_simulator():
    """`pcc serve --simulate` resolves the scenario's room into the settings (gateway/cli.py)."""
    assert _offenders([GATEWAY / "service", GATEWAY / "api"], ("pcc.simulator", "pcc.firmware_protocol.emulator")) == {}


def test_training_imports_nothing_of_the_gateway():
    """What both need (preprocessing, the Kalman filter, ...) lives in pcc.runtime."""
    assert _offenders([REPO / "models"], ("pcc.gateway",)) == {}


def test_the_runtime_imports_neither_training_nor_the_gateway_nor_torch():
    assert _offenders([REPO / "runtime"], ("pcc.models", "pcc.gateway", "pcc.simulator", "torch")) == {}


def test_the_scan_sees_a_forbidden_import(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from pcc.gateway.acquisition.ring_buffer import RingBuffer\n")
    assert "pcc.gateway.acquisition.ring_buffer" in imported_modules(probe)


def test_serving_loads_neither_torch_nor_the_acquisition():
    """At run time too: the app, the service and replay's model path load without either."""
    code = ("import sys, pcc.gateway.api.app, pcc.gateway.service.gateway, pcc.gateway.service.pipeline.inference; "
            "from pcc.gateway.service.gateway import find_default_model; "
            "bad = sorted(m for m in sys.modules if m.startswith(('torch', 'pcc.gateway.acquisition'))); "
            "assert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


#: the design card's folders and the import name each installs as (setup.py)
FOLDERS = {"pcc": "pcc", "simulator": "pcc.simulator", "firmware_protocol": "pcc.firmware_protocol",
           "gateway": "pcc.gateway", "runtime": "pcc.runtime", "models": "pcc.models"}
SCANNED = [*FOLDERS, "tests", "bench", "docker", "migrations"]


def python_files() -> list[Path]:
    return [p for folder in SCANNED for p in sorted((REPO / folder).rglob("*.py"))]


def test_one_import_name():
    """Nothing imports the folders by their own names: they install as parts of `pcc` only."""
    old = tuple(name for name in FOLDERS if name != "pcc")
    offenders = {}
    for path in python_files():
        bad = sorted(m for m in imported_modules(path) if m.split(".")[0] in old)
        if bad:
            offenders[str(path.relative_to(REPO))] = bad
    assert len(python_files()) > 200
    assert offenders == {}


def test_the_build_installs_one_name():
    import setup  # noqa: F401 - setup.py at the repository root, read for its package map

    assert set(setup.PARTS) == set(FOLDERS.values())
    assert all(p == "pcc" or p.startswith("pcc.") for p in setup.packages)
    assert {p.split(".")[0] for p in setup.packages} == {"pcc"}
