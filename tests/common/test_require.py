"""The no-silent-skips switch (tests/require.py): skips locally, fails under `.ci/run`'s PCC_REQUIRE=all."""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.require import ENV, PREFIX, is_required, require

ROOT = Path(__file__).resolve().parents[2]


def _pytest(args: list[str], *, env: dict[str, str], cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=240)


def _env(require_value: str | None, *, path: str | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != ENV}
    if require_value is not None:
        env[ENV] = require_value
    if path is not None:
        env["PATH"] = path
    env["PYTHONPATH"] = str(ROOT)
    return env


def _path_without(program: str) -> str:
    """PATH minus every folder that holds `program`: the machine as if it were not installed."""
    dirs = [d for d in os.environ.get("PATH", "").split(os.pathsep) if d and not (Path(d) / program).exists()]
    return os.pathsep.join(dirs)


def test_require_skips_with_the_reason_and_fails_when_the_switch_names_it(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    require("thing", True, "never asked")  # present: nothing happens
    with pytest.raises(pytest.skip.Exception, match=r"^missing: thing \(apt-get install thing\)$"):
        require("thing", False, "apt-get install thing")
    for value in ("all", "other,thing"):
        monkeypatch.setenv(ENV, value)
        assert is_required("thing")
        with pytest.raises(pytest.fail.Exception, match=r"missing: thing .*requires it"):
            require("thing", False, "apt-get install thing")
    monkeypatch.setenv(ENV, "other")
    with pytest.raises(pytest.skip.Exception):
        require("thing", False, "apt-get install thing")


def test_ci_mode_fails_the_dashboard_test_where_chromium_is_missing():
    """.ci/run's mode on a machine without chromium: the real dashboard test fails; locally it skips."""
    path = _path_without("chromium")
    assert shutil.which("chromium", path=path) is None
    target = "tests/gateway/api/test_dashboard.py"
    ci = _pytest(["-q", target], env=_env("all", path=path))
    out = ci.stdout + ci.stderr
    assert ci.returncode == 1, out
    assert "missing: chromium" in out and re.search(r"\b\d+ (failed|errors?)\b", out), out  # setup failures
    local = _pytest(["-q", target], env=_env(None, path=path))
    out = local.stdout + local.stderr
    assert local.returncode == 0, out
    assert "SKIPPED" in out and "missing: chromium" in out, out  # -rs shows why


def test_ci_mode_fails_the_firmware_cross_build_where_the_toolchain_is_missing():
    """.ci/run on a machine without gcc-arm-none-eabi: the cross build test fails; locally it skips."""
    path = _path_without("arm-none-eabi-gcc")
    target = "tests/firmware/test_build.py"
    ci = _pytest(["-q", target], env=_env("all", path=path))
    out = ci.stdout + ci.stderr
    assert ci.returncode == 1 and "missing: gcc-arm-none-eabi" in out and "1 failed" in out, out
    local = _pytest(["-q", "-rs", target], env=_env(None, path=path))
    out = local.stdout + local.stderr
    assert local.returncode == 0 and "SKIPPED" in out and "missing: gcc-arm-none-eabi" in out, out


def test_even_a_plain_skip_saying_missing_fails_under_the_switch(tmp_path):
    """The hook, not only `require`: a hand-written `pytest.skip("missing: ...")` cannot pass CI."""
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "test_plain.py").write_text(
        "import pytest\n\n"
        "def test_needs_the_broker():\n    pytest.skip('missing: mosquitto (apt-get install mosquitto)')\n\n"
        "@pytest.mark.skipif(True, reason='missing: real-dw1000 (../shared/real-dw1000)')\n"
        "def test_needs_captures():\n    pass\n\n"
        "def test_other_reason():\n    pytest.skip('not on this platform')\n")
    args = ["-c", str(tmp_path / "pytest.ini"), "-p", "tests.support.require", "-rs", str(tmp_path)]

    def run(value):  # only our hook: no third-party plugins in this tiny session
        return _pytest(args, env={**_env(value), "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}, cwd=tmp_path)

    strict = run("all")
    assert strict.returncode == 1 and "1 failed, 1 skipped, 1 error" in strict.stdout, strict.stdout  # skipif: at setup
    subset = run("mosquitto")
    assert subset.returncode == 1 and "1 failed, 2 skipped" in subset.stdout, subset.stdout
    local = run(None)
    assert local.returncode == 0 and "3 skipped" in local.stdout, local.stdout


def _skip_reasons(tree: ast.AST):
    """(line, reason literal or None) for each pytest.skip / importorskip / mark.skip(if) call."""
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
            continue
        name = node.func.attr
        if name not in ("skip", "importorskip", "skipif"):
            continue
        kw = {k.arg: k.value for k in node.keywords}
        if name == "skip":
            arg = node.args[0] if node.args else kw.get("reason")
        else:
            arg = kw.get("reason")
        text = None
        if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            text = arg.value
        elif isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
            text = str(arg.values[0].value)
        yield node.lineno, text


def test_every_skip_in_the_suite_goes_through_require():
    """The convention, checked: skips say `missing: <what>` (require/require_mark), so the switch sees them."""
    offenders = []
    for folder in ("tests", "bench"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "require.py" or path == Path(__file__).resolve():
                continue
            for line, text in _skip_reasons(ast.parse(path.read_text(), str(path))):
                if text is None or not text.startswith(PREFIX):
                    offenders.append(f"{path.relative_to(ROOT)}:{line}")
    assert not offenders, f"skips without a `{PREFIX}<what>` reason (use tests.support.require.require): {offenders}"
