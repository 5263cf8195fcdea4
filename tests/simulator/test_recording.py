"""Recordings and `pcc simulate`: contract attributes, determinism, people, bad input."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from pcc.cli import main
from pcc.dataset import read_recording
from pcc.simulator import MeshSimulator, Walk, load_person, load_scenario, simulate_recording
from tests.support.require import require

LINKS = ["0-1", "0-2", "0-3", "1-2", "1-3", "2-3", "0-4", "0-5", "1-4", "1-5", "2-4", "2-5", "3-4", "3-5"]


def _run(argv, capsys):
    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def test_simulate_writes_the_contract_format(tmp_path, capsys):
    out = tmp_path / "walk.h5"
    rc, stdout, _ = _run(["simulate", "--out", str(out), "--person", "P1", "--minutes", "0.1", "--seed", "4", "--quiet"], capsys)
    assert rc == 0 and "wrote" in stdout
    rec = read_recording(out)
    n = 240
    assert rec.cir.shape == (n, 14, 90) and rec.cir.dtype == np.complex64
    assert rec.t.dtype == np.float64 and np.allclose(np.diff(rec.t), 1 / 40)
    assert rec.t[0] > 1.6e9  # Unix seconds
    assert rec.position.shape == (n, 2) and rec.position.dtype == np.float32
    assert rec.velocity.shape == (n, 2) and rec.velocity.dtype == np.float32
    assert rec.meta.links == LINKS
    assert rec.meta.first_path_tap == 5
    assert rec.meta.rate_hz == 40.0 and rec.meta.scenario == "office" and rec.meta.seed == 4
    assert [n.role for n in rec.meta.nodes] == ["transceiver"] * 4 + ["receiver"] * 2
    assert rec.extras["link_lost"].shape == (n, 14)
    with h5py.File(out) as f:
        nodes = json.loads(f.attrs["nodes"])
        assert {"id", "role", "x", "y", "z"} <= set(nodes[0])
    # windows are aligned: the first path sits a couple of taps after first_path_tap everywhere
    mag = np.abs(rec.cir)
    peak = mag.argmax(axis=2)
    assert np.median(peak) - rec.meta.first_path_tap in (1, 2, 3)
    # magnitudes in accumulator units like the real chip's (thousands at the peak)
    assert 3000 < np.median(mag.max(axis=2)) < 20000


def test_no_pdr_leaves_out_velocity(tmp_path, capsys):
    out = tmp_path / "a.h5"
    rc, _, _ = _run(["simulate", "--out", str(out), "--minutes", "0.02", "--no-pdr", "--quiet"], capsys)
    assert rc == 0
    assert read_recording(out).velocity is None


def test_same_seed_same_file_other_seed_other_walk(tmp_path, capsys):
    paths = [tmp_path / f"{k}.h5" for k in range(3)]
    for path, seed in zip(paths, (7, 7, 8), strict=True):
        rc, _, _ = _run(["simulate", "--out", str(path), "--minutes", "0.05", "--seed", str(seed), "--quiet"], capsys)
        assert rc == 0

    def content(path):
        with h5py.File(path) as f:
            return {k: f[k][()] for k in f}, {k: str(v) for k, v in f.attrs.items()}

    (a, attrs_a), (b, attrs_b), (c, _) = (content(p) for p in paths)
    assert attrs_a == attrs_b
    assert set(a) == set(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert np.abs(a["position"] - c["position"]).max() > 0.3
    assert not np.allclose(a["cir"], c["cir"])


def test_in_memory_recording_equals_the_file(tmp_path, capsys):
    rec = simulate_recording("office", "P0", minutes=0.05, seed=3)
    out = tmp_path / "x.h5"
    _run(["simulate", "--out", str(out), "--minutes", "0.05", "--seed", "3", "--quiet"], capsys)
    disk = read_recording(out)
    np.testing.assert_array_equal(rec.cir, disk.cir)
    np.testing.assert_array_equal(rec.t, disk.t)
    np.testing.assert_array_equal(rec.position, disk.position)


def test_lost_reports_are_rare_flagged_and_hold_the_last_window():
    rec = simulate_recording("office", "P0", minutes=1.0, seed=1)
    lost = rec.extras["link_lost"]
    assert 0.002 < lost.mean() < 0.01
    f, li = np.argwhere(lost & (np.arange(len(lost)) > 0)[:, None])[0]
    if not lost[f - 1, li]:
        np.testing.assert_array_equal(rec.cir[f, li], rec.cir[f - 1, li])


def test_people_differ(office):
    pos = (5.0, 3.0)
    energy, depth = {}, {}
    for name in ("P0", "P1", "P2"):
        from tests.simulator.conftest import ideal_sim

        sim = ideal_sim(office, name)
        rep = sim.reports(Walk.standing(pos, n=1, heading_rad=0.0), with_clean=True)
        echo = rep.clean - rep.empty
        energy[name] = float(np.sum(np.abs(echo) ** 2))
        a, b = office.node(0), office.node(2)
        mid = ((a.x + b.x) / 2, (a.y + b.y) / 2)  # on the diagonal 0-2
        depth[name] = abs(sim.path_gain("0-2", "los", mid))
        person = load_person(name)
        assert person.body.radius_m > 0
    assert len(set(energy.values())) == 3
    # the biggest, most reflective person disturbs most and shadows deepest
    assert energy["P2"] > energy["P0"] > energy["P1"]
    assert depth["P2"] < depth["P0"] < depth["P1"]
    bodies = {n: load_person(n).body for n in ("P0", "P1", "P2")}
    gaits = {n: load_person(n).gait for n in ("P0", "P1", "P2")}
    assert len({b.radius_m for b in bodies.values()}) == 3 and len({b.height_m for b in bodies.values()}) == 3
    assert len({b.rcs_m2 for b in bodies.values()}) == 3 and len({g.stride_length_m for g in gaits.values()}) == 3


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--person", "P9"], "unknown person 'P9'"),
        (["--scenario", "warehouse"], "unknown scenario 'warehouse'"),
        (["--minutes", "-1"], "--minutes must be a positive number"),
        (["--minutes", "0"], "--minutes must be a positive number"),
        (["--minutes", "nan"], "--minutes must be a positive number"),
        (["--others", "-1"], "--others must be >= 0"),
        (["--absent-fraction", "1"], "--absent-fraction must be in [0, 1)"),
        (["--absent-fraction", "-0.2"], "--absent-fraction must be in [0, 1)"),
        (["--session", "-1"], "--session must be >= 0"),
        (["--person", "none", "--imu"], "cannot go with --person none"),
    ],
)
def test_bad_input_gives_one_clear_line(tmp_path, capsys, argv, needle):
    out = tmp_path / "x.h5"
    rc, _, err = _run(["simulate", "--out", str(out), *argv, "--quiet"], capsys)
    assert rc != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], err
    assert not out.exists()


def test_unwritable_output_gives_one_clear_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    for target in (blocker / "x.h5", tmp_path / "missing" / "x.h5", tmp_path):
        rc, _, err = _run(["simulate", "--out", str(target), "--minutes", "0.01", "--quiet"], capsys)
        assert rc != 0
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and str(target) in lines[0], err


def test_bad_scenario_file_is_a_user_error(tmp_path, capsys):
    bad = tmp_path / "room.toml"
    bad.write_text('name = "room"\n[room]\nsize_m = [1, 2]\n')
    rc, _, err = _run(["simulate", "--out", str(tmp_path / "x.h5"), "--scenario", str(bad), "--quiet"], capsys)
    assert rc != 0 and err.startswith("error: invalid scenario file") and len(err.strip().splitlines()) == 1


def test_plot_draws_a_png(tmp_path, capsys):
    png = tmp_path / "walk.png"
    rc, _, _ = _run(["simulate", "--out", str(tmp_path / "x.h5"), "--minutes", "0.05", "--plot", str(png), "--quiet"], capsys)
    assert rc == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_imu_flag_stores_the_foot_imu(tmp_path, capsys):
    out = tmp_path / "x.h5"
    rc, _, err = _run(["simulate", "--out", str(out), "--minutes", "0.1", "--imu", "--quiet"], capsys)
    assert rc == 0, err
    with h5py.File(out) as f:
        assert f.attrs["imu_rate_hz"] == 200.0
        t, acc, gyr = f["imu/t"][()], f["imu/acc"][()], f["imu/gyr"][()]
        t_cir = f["t"][()]
    assert acc.shape == gyr.shape == (len(t), 3)
    assert abs(t[0] - t_cir[0]) < 1.0  # the same clock as the superframes
    assert 5 < np.median(np.linalg.norm(acc, axis=1)) < 15  # gravity is there


def test_simulator_api_matches_architecture(office):
    scenario = load_scenario("office")
    person = load_person("P0")
    sim = MeshSimulator(scenario, person, seed=0)
    assert sim.links == LINKS and len(sim.nodes) == 6 and sim.first_path_tap == 5
    walker = sim.walker(rate_hz=40.0)
    walk = walker.next(80)
    assert walk.t_s.shape == (80,) and walk.position.shape == (80, 2) and walk.velocity.shape == (80, 2)
    reports = sim.reports(walk)
    assert reports.cir.shape == (80, 14, 90) and reports.cir.dtype == np.complex64
    assert reports.fp_index.dtype == np.uint16 and 740 * 64 < reports.fp_index.mean() < 756 * 64
    np.testing.assert_array_equal(reports.window_start_tap, reports.fp_index // 64 - sim.first_path_tap)
    for name in ("rxpacc", "std_noise", "lde_threshold"):
        assert getattr(reports, name).dtype == np.uint16 and getattr(reports, name).shape == (80, 14)
    assert np.all(np.abs(reports.rxpacc.astype(int) - 118) <= 2)
    assert reports.lost.dtype == bool
    pdr = sim.pdr_velocity(walk)
    assert pdr.shape == (80, 2) and pdr.dtype == np.float32


def test_unknown_link_is_a_user_error(office):
    from pcc.errors import UserError

    with pytest.raises(UserError, match="tx-rx"):
        MeshSimulator(office, "P0", links=["0-9"])
    with pytest.raises(UserError):
        MeshSimulator(office, "P0", links=["01"])


def test_console_script_prints_one_line_and_exits_non_zero(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).with_name("pcc")
    require("pcc-console-script", exe.exists(), f"`pip install -e .` puts `pcc` next to {sys.executable}")
    proc = subprocess.run([str(exe), "simulate", "--out", str(tmp_path / "x.h5"), "--person", "nobody"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: unknown person 'nobody': choose one of P0, P1, P2 or give a .toml file"]
    assert "Traceback" not in proc.stderr
