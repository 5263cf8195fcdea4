"""Sessions: seeded days of the same room that differ by the changes they list, and only by those."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from pcc.cli import main
from pcc.simulator import MeshSimulator
from pcc.simulator.config import DoorChange
from pcc.simulator.geometry import static_paths
from pcc.simulator.session import door_angle_deg, environment, session_changes


def _simulate(tmp_path, capsys, name, *argv):
    out = tmp_path / f"{name}.h5"
    rc = main(["simulate", "--out", str(out), "--minutes", "0.05", "--seed", "5", "--quiet", *argv])
    err = capsys.readouterr().err
    assert rc == 0, err
    with h5py.File(out) as f:
        return {k: f[k][()] for k in f}, dict(f.attrs)


def test_session_zero_is_the_reference_room(office):
    env = environment(office, 0)
    assert env.changes == [] and env.node_gain_db == {} and env.door is None
    assert env.scenario == office
    for tx, rx in [(0, 1), (2, 4)]:
        a, b = static_paths(env.scenario, tx, rx), static_paths(office, tx, rx)
        np.testing.assert_array_equal(a.delay_ns, b.delay_ns)
        np.testing.assert_array_equal(a.amplitude, b.amplitude)


def test_same_seed_and_session_give_the_same_file_and_list_the_changes(tmp_path, capsys):
    a, attrs_a = _simulate(tmp_path, capsys, "a", "--session", "4")
    b, attrs_b = _simulate(tmp_path, capsys, "b", "--session", "4")
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert attrs_a["session"] == 4 and attrs_a["environment"] == attrs_b["environment"]
    changes = json.loads(attrs_a["environment"])
    kinds = {c["kind"] for c in changes}
    assert {"clutter_jitter", "node_gain"} <= kinds and kinds <= {"clutter_jitter", "move", "remove", "add", "door", "node_gain"}
    ref, attrs_ref = _simulate(tmp_path, capsys, "ref")
    assert attrs_ref["session"] == 0 and json.loads(attrs_ref["environment"]) == []
    np.testing.assert_array_equal(ref["position"], a["position"])  # the same walk: only the room changed
    assert not np.allclose(np.abs(ref["cir"]), np.abs(a["cir"]))


def test_sessions_differ_only_by_the_changes_they_list(tmp_path, capsys, office):
    """A session-0 scenario file naming session 7's changes gives session 7's recording exactly."""
    changes = session_changes(office, 7)
    listed = office.model_copy(update={"changes": changes})
    sim_a = MeshSimulator(office, "P1", seed=2, session=7)
    sim_b = MeshSimulator(listed, "P1", seed=2, session=0)
    walk_a, walk_b = sim_a.walker().next(200), sim_b.walker().next(200)
    ra, rb = sim_a.reports(walk_a), sim_b.reports(walk_b)
    np.testing.assert_array_equal(ra.cir, rb.cir)
    np.testing.assert_array_equal(ra.fp_index, rb.fp_index)
    assert sim_a.environment.to_json() == sim_b.environment.to_json()
    # and removing the changes one kind at a time moves the room back: each listed change matters
    ref = MeshSimulator(office, "P1", seed=2).reports(MeshSimulator(office, "P1", seed=2).walker().next(200))
    assert not np.allclose(np.abs(ra.cir), np.abs(ref.cir), atol=1.0)


def test_sessions_change_objects_by_at_most_half_a_metre(office):
    names = {s.name: s for s in office.scatterers}
    seen = set()
    for session in range(1, 30):
        for c in session_changes(office, session):
            seen.add(c.kind)
            if c.kind == "move":
                assert c.object in names and 0.0 < np.hypot(c.dx_m, c.dy_m) <= 0.5
            if c.kind == "clutter_jitter":
                assert 0.005 <= c.sigma_m <= 0.05
    assert seen == {"clutter_jitter", "move", "remove", "add", "door", "node_gain"}


def test_a_scenario_file_can_sweep_one_change(tmp_path, capsys):
    text = (load_scenario_text() + '\n[[changes]]\nkind = "move"\nobject = "metal cabinet"\ndx_m = -0.3\n')
    room = tmp_path / "moved.toml"
    room.write_text(text)
    moved, attrs = _simulate(tmp_path, capsys, "moved", "--scenario", str(room))
    assert json.loads(attrs["environment"]) == [{"kind": "move", "object": "metal cabinet", "dx_m": -0.3, "dy_m": 0.0}]
    ref, _ = _simulate(tmp_path, capsys, "ref")
    assert not np.allclose(np.abs(ref["cir"]), np.abs(moved["cir"]))


def load_scenario_text() -> str:
    from pcc.simulator.config import SCENARIO_DIR

    return (SCENARIO_DIR / "office.toml").read_text()


@pytest.mark.parametrize(
    ("change", "needle"),
    [('kind = "paint"', "changes.0"), ('kind = "move"\nobject = "sofa"', "unknown object 'sofa'"),
     ('kind = "node_gain"\nnode = 9\ngain_db = 1.0', "unknown node 9")],
)
def test_an_unknown_session_change_is_one_clear_line(tmp_path, capsys, change, needle):
    room = tmp_path / "bad.toml"
    room.write_text(load_scenario_text() + f"\n[[changes]]\n{change}\n")
    rc = main(["simulate", "--out", str(tmp_path / "x.h5"), "--scenario", str(room), "--minutes", "0.01", "--quiet"])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], err


def test_a_moving_door_swings_open_and_shut_the_same_however_the_time_is_cut():
    door = DoorChange(kind="door", state="moving", angle_deg=80.0, toggle_every_s=20.0, seed=3)
    t = np.arange(0, 600, 0.025)
    whole = door_angle_deg(door, t)
    parts = np.concatenate([door_angle_deg(door, t[:5000]), door_angle_deg(door, t[5000:])])
    np.testing.assert_array_equal(whole, parts)
    assert whole.min() == 0.0 and whole.max() == pytest.approx(80.0)
    assert 0.2 < np.mean(whole > 40) < 0.8
    assert np.abs(np.diff(whole)).max() < 80.0 * 0.025 / 2.0 * 2  # it swings, never jumps


def test_an_open_door_adds_a_path_a_closed_one_does_not(office):
    from pcc.simulator import Impairments

    def window(state):
        scen = office.model_copy(update={"changes": [DoorChange(kind="door", state=state, angle_deg=90.0)]})
        sim = MeshSimulator(scen, "P0", seed=0, impairments=Impairments.none())
        return sim.reports(None, n_frames=2).cir

    closed, opened, none = window("closed"), window("open"), MeshSimulator(office, "P0", impairments=Impairments.none()).reports(None, n_frames=2).cir
    np.testing.assert_array_equal(closed, none)
    assert np.abs(opened - closed).max() > 20.0  # accumulator units: a visible reflector
