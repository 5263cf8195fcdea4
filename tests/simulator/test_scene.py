"""Who is in the room: other walkers, nobody, and a walker who leaves and comes back."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from pcc.cli import main
from pcc.dataset import read_recording
from pcc.firmware_protocol.emulator.world import World
from pcc.simulator import Impairments, MeshSimulator, simulate_recording
from pcc.simulator.config import with_liveliness
from pcc.simulator.motion import Presence


def test_other_walkers_change_the_windows_but_never_the_position(office):
    alone = MeshSimulator(office, "P0", seed=4, impairments=Impairments.none())
    crowd = MeshSimulator(office, "P0", seed=4, others=2, impairments=Impairments.none())
    wa, wc = alone.walker().next(400), crowd.walker().next(400)
    np.testing.assert_array_equal(wa.position, wc.position)  # the labelled walk is the same
    ra, rc = alone.reports(wa), crowd.reports(wc)
    assert ra.others_position.shape == (400, 0, 2) and rc.others_position.shape == (400, 2, 2)
    (x0, x1), (y0, y1) = office.zone.x_m, office.zone.y_m
    xy = rc.others_position
    assert ((xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)).all()
    # their own seeded paths: apart from each other and from the labelled walker, and they move
    assert np.linalg.norm(xy[:, 0] - wc.position, axis=1).mean() > 0.5
    assert np.linalg.norm(xy[:, 0] - xy[:, 1], axis=1).mean() > 0.5
    assert np.linalg.norm(xy[-1, 0] - xy[0, 0]) > 0.5
    # what the others add: energy that moves with them
    extra = np.abs(rc.cir - ra.cir)
    assert extra.mean() > 0.05 * np.abs(ra.cir - alone.reports(None, n_frames=400).cir).mean()
    # an extra walker deepens the shadows: some link is blocked by someone else
    assert (rc.los_block_db > ra.los_block_db + 3).any()


def test_the_empty_room_is_static_apart_from_the_receiver(office, tmp_path, capsys):
    out = tmp_path / "empty.h5"
    assert main(["simulate", "--out", str(out), "--person", "none", "--minutes", "0.05", "--quiet"]) == 0
    rec = read_recording(out)
    assert rec.meta.extra["person"] == "none"
    assert rec.present is not None and not rec.present.any() and np.isnan(rec.position).all()
    assert rec.velocity is None  # nobody wears a foot IMU
    # the bare windows of a still room never change: nobody moves (a lively one: test_liveliness.py)
    sim = MeshSimulator(with_liveliness(office, 0.0), None, seed=0, impairments=Impairments.none())
    rep = sim.reports(sim.walker().next(100), with_clean=True)
    assert not rep.present.any()
    np.testing.assert_array_equal(rep.clean, np.broadcast_to(rep.clean[:1], rep.clean.shape))
    with pytest.raises(Exception, match="no foot PDR"):
        sim.pdr_velocity(sim.walker().next(10))


def test_a_walker_leaves_and_comes_back(office):
    p = Presence(0.3, seed=2)
    t = np.arange(0, 7200, 0.025)
    present = p.present(t)
    assert present.mean() == pytest.approx(0.7, abs=0.08)
    changes = np.flatnonzero(np.diff(present.astype(int)))
    assert len(changes) > 20  # leaves and re-enters, many times in two hours
    # the same however the time is cut
    q = Presence(0.3, seed=2)
    np.testing.assert_array_equal(present, np.concatenate([q.present(t[:1000]), q.present(t[1000:])]))
    assert Presence(0.0).present(t).all()
    # while away, the person adds nothing to the windows
    sim = MeshSimulator(office, "P1", seed=3, absent_fraction=0.6, impairments=Impairments.none())
    walk = sim.walker().next(2400)
    rep = sim.reports(walk, with_clean=True)
    away = ~rep.present
    assert away.any() and rep.present.any()
    np.testing.assert_allclose(rep.clean[away], rep.empty[away])
    assert np.abs(rep.clean[~away] - rep.empty[~away]).max() > 10.0


def test_recording_marks_absence_in_present_and_position():
    rec = simulate_recording("office", "P1", minutes=2.0, seed=3, absent_fraction=0.6)
    assert rec.present.dtype == bool and rec.present.shape == (len(rec),)
    assert 0 < rec.present.mean() < 1
    assert np.isnan(rec.position[~rec.present]).all() and np.isfinite(rec.position[rec.present]).all()
    assert rec.meta.extra["absent_fraction"] == 0.6


def test_emulator_truth_has_an_empty_xy_while_nobody_is_there(tmp_path):
    path = tmp_path / "truth.csv"
    sim = MeshSimulator("office", None, seed=0)
    world = World(sim, truth_out=path)
    try:
        for seq in range(5):
            world.superframe(seq)
    finally:
        world.close()
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["t", "x", "y", "people"] and len(rows) == 6
    assert all(r[1] == "" and r[2] == "" and r[3] == "0" and float(r[0]) > 1e9 for r in rows[1:])


def test_emulate_takes_the_same_four_options(tmp_path, capsys):
    truth = tmp_path / "t.csv"
    rc = main(["emulate", "--port-base", "0", "--seconds", "0.3", "--truth-out", str(truth), "--person", "none",
               "--session", "2", "--others", "1", "--absent-fraction", "0.2", "--others-absent-fraction", "0.3"])
    err = capsys.readouterr().err
    assert rc == 0, err
    rows = list(csv.reader(truth.open()))
    assert rows[0] == ["t", "x", "y", "people"] and {r[3] for r in rows[1:]} <= {"0", "1"}
    rc = main(["emulate", "--port-base", "0", "--seconds", "0.1", "--others", "-3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--others must be >= 0" in err[0]

    rc = main(["emulate", "--port-base", "0", "--seconds", "0.1", "--others", "1", "--others-absent-fraction", "1.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--others-absent-fraction must be in [0, 1)" in err[0]


def test_the_other_walkers_come_and_go_each_on_their_own_schedule(office):
    t = np.arange(0, 7200, 0.025)
    inside = np.stack([Presence(0.5, seed=14, stream=k).present(t) for k in (1, 2)], axis=1)
    assert 0.4 < inside[:, 0].mean() < 0.6 and 0.4 < inside[:, 1].mean() < 0.6
    assert (inside[:, 0] != inside[:, 1]).mean() > 0.3  # not together: each has a schedule of its own
    assert (inside[:, 0] != Presence(0.5, seed=14).present(t)).mean() > 0.3  # nor with the labelled walker
    # the simulator follows those schedules, however the recording is cut
    sim = MeshSimulator(office, "P1", seed=14, others=2, absent_fraction=0.3, others_absent_fraction=0.5,
                        impairments=Impairments.none())
    walker = sim.walker()
    parts = [sim.reports(walker.next(n), with_clean=True) for n in (900, 1500)]
    n = sum(len(p) for p in parts)
    np.testing.assert_array_equal(np.concatenate([p.others_present for p in parts]), inside[:n])
    for rep in parts:
        people = rep.people
        assert people.dtype == np.uint8
        np.testing.assert_array_equal(people, rep.present.astype(int) + rep.others_present.sum(axis=1))
        # nobody in: the windows are the empty room's; someone in: they are not
        nobody = people == 0
        np.testing.assert_allclose(rep.clean[nobody], rep.empty[nobody])
        assert (np.abs(rep.clean[~nobody] - rep.empty[~nobody]).max(axis=(1, 2)) > 1.0).all()
    assert set(np.unique(np.concatenate([p.people for p in parts]))) >= {0, 1, 2}


def test_a_recording_counts_the_people_in_it(tmp_path):
    out = tmp_path / "crowd.h5"
    assert main(["simulate", "--out", str(out), "--person", "P1", "--minutes", "1.5", "--seed", "16", "--others", "1",
                 "--absent-fraction", "0.4", "--others-absent-fraction", "0.4", "--no-pdr", "--quiet"]) == 0
    rec = read_recording(out)
    assert rec.people is not None and rec.people.dtype == np.uint8 and rec.people.shape == (len(rec),)
    assert set(np.unique(rec.people)) == {0, 1, 2}
    np.testing.assert_array_equal(rec.present, rec.people > 0)  # `present`: someone is in the room
    labelled = np.isfinite(rec.position).all(axis=1)  # the labelled walker's position while they are in
    assert (rec.people[labelled] >= 1).all() and (rec.present & ~labelled).any()
    others = rec.extras["others_position"]
    assert others.shape == (len(rec), 1, 2)
    np.testing.assert_array_equal(np.isfinite(others[:, 0, 0]), rec.people - labelled == 1)
    assert rec.meta.extra["others_absent_fraction"] == 0.4
    # in memory the same
    mem = simulate_recording("office", "P1", minutes=1.5, seed=16, pdr=False, others=1, absent_fraction=0.4,
                             others_absent_fraction=0.4)
    np.testing.assert_array_equal(mem.people, rec.people)
