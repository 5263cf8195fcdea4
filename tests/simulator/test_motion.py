"""The walk (smooth, inside the zone, about 1 m/s, turns and pauses) and the foot-PDR velocity."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.simulator import MeshSimulator, load_person
from pcc.simulator.config import Zone
from pcc.simulator.motion import PdrModel, Walker, swing_profile


@pytest.fixture(scope="module")
def walks(office):
    out = {}
    for name in ("P0", "P1", "P2"):
        sim = MeshSimulator(office, name, seed=5)
        out[name] = (sim, sim.walker().next(40 * 180))
    return out


def test_walk_stays_in_zone_and_never_jumps(office, walks):
    (x0, x1), (y0, y1) = office.zone.x_m, office.zone.y_m
    for name, (_, w) in walks.items():
        assert np.all((w.position[:, 0] >= x0) & (w.position[:, 0] <= x1))
        assert np.all((w.position[:, 1] >= y0) & (w.position[:, 1] <= y1))
        step = np.linalg.norm(np.diff(w.position, axis=0), axis=1)
        assert step.max() <= 1.6 / 40, name  # never faster than 1.6 m/s between frames
        # the velocity changes smoothly: bounded acceleration including turns
        acc = np.linalg.norm(np.diff(w.velocity, axis=0), axis=1) * 40
        assert acc.max() < 4.0, name
        np.testing.assert_allclose(np.diff(w.t_s), 1 / 40)


def test_walk_has_speed_turns_and_pauses(walks):
    for name, (_, w) in walks.items():
        moving = w.speed_mps > 0.3
        assert 0.6 < np.mean(w.speed_mps[moving]) < 1.4, name
        assert np.std(w.speed_mps[moving]) > 0.05, name  # speed changes
        assert np.any(w.paused), name  # at least one pause in three minutes
        turn = np.abs(np.diff(np.unwrap(w.heading_rad)))
        assert np.degrees(np.sum(turn)) > 360, name  # it turns


def test_walk_is_continued_by_next_and_seeded(office):
    person = load_person("P0")
    a = Walker(office.zone, person, seed=2)
    first, second = a.next(100), a.next(100)
    assert np.linalg.norm(second.position[0] - first.position[-1]) < 0.05
    assert second.t_s[0] == pytest.approx(first.t_s[-1] + 1 / 40)
    b = Walker(office.zone, person, seed=2).next(200)
    np.testing.assert_array_equal(b.position[100:], second.position)
    c = Walker(office.zone, person, seed=3).next(200)
    assert np.abs(c.position - b.position).max() > 0.5


def test_people_walk_differently(walks):
    speed = {n: np.mean(w.speed_mps[w.speed_mps > 0.3]) for n, (_, w) in walks.items()}
    assert speed["P1"] < speed["P0"] < speed["P2"]
    stride = {n: np.median(w.stride_length_m[w.speed_mps > 0.3]) for n, (_, w) in walks.items()}
    assert stride["P1"] < stride["P0"] < stride["P2"]


def test_swing_profile_integrates_to_one_stride():
    phase = np.linspace(0, 1, 4001)[:-1]
    g = swing_profile(phase, 0.6)
    assert np.all(g[phase < 0.6] == 0)
    assert np.mean(g) == pytest.approx(1.0, abs=1e-3)


def _window_errors(w, v_pdr, reference=None, window_s=10.0):
    """|integrated PDR - reference displacement| over 10 s windows (reference: the body's)."""
    n = int(window_s * 40)
    err = []
    for s in range(0, len(w) - n, n // 2):
        if reference is None:
            true = w.position[s + n] - w.position[s]
        else:
            true = reference[s : s + n].sum(axis=0) / 40
        est = v_pdr[s : s + n].sum(axis=0) / 40
        err.append(np.linalg.norm(est - true))
    return np.array(err)


def test_pdr_velocity_is_foot_like_and_right_over_strides(walks):
    for name, (sim, w) in walks.items():
        v = sim.pdr_velocity(w)
        foot = sim._pdr.foot_velocity_
        assert v.dtype == np.float32 and v.shape == (len(w), 2)
        speed = np.linalg.norm(v, axis=1)
        walking = w.speed_mps > 0.5
        assert np.median(speed[w.stance & walking]) < 0.05, name  # zero-velocity in stance
        assert np.percentile(speed[~w.stance & walking] / w.speed_mps[~w.stance & walking], 90) > 2.0, name
        sensor = _window_errors(w, v, reference=foot)
        body = _window_errors(w, v)
        print(f"{name}: 10 s windows, |PDR - true foot displacement| median {np.median(sensor):.3f} m "
              f"(p90 {np.percentile(sensor, 90):.3f}); |PDR - body displacement| median {np.median(body):.3f} m "
              f"(p90 {np.percentile(body, 90):.3f})")
        assert 0.02 <= np.median(sensor) <= 0.3, name
        assert np.median(body) <= 0.55, name  # the foot is up to ~0.4 m ahead of or behind the body


@pytest.mark.parametrize("name", ["P0", "P1", "P2"])
def test_foot_moves_as_the_body_over_whole_strides_of_a_straight_walk(name):
    # a long corridor: the waypoints are far apart, the legs between them straight
    corridor = Zone(x_m=(0.0, 300.0), y_m=(0.0, 1.0))
    person = load_person(name)
    w = Walker(corridor, person, seed=1).next(40 * 60)
    pdr = PdrModel(person, seed=1)
    pdr.velocity(w)
    foot = pdr.foot_velocity_
    hs = np.flatnonzero(w.heel_strike)
    gaps = [np.linalg.norm(foot[a:b].sum(axis=0) / 40 - (w.position[b] - w.position[a]))
            for a, b in zip(hs[1:-1], hs[2:], strict=True) if w.speed_mps[a - 20 : b].min() > 0.5]
    assert len(gaps) > 10
    assert np.median(gaps) < 0.03, np.median(gaps)
    # while inside a stride the foot is up to about half a stride away from the body
    offset = np.cumsum(foot, axis=0) / 40 - (w.position - w.position[0])
    spread = np.ptp(np.linalg.norm(offset[400:] - offset[400:].mean(axis=0), axis=1))
    assert 0.3 * person.stride_length_m < spread < 1.2 * person.stride_length_m


def test_pdr_errors_have_the_configured_size(office):
    person = load_person("P0")
    lo, hi = person.pdr.scale_error_range
    for seed in range(6):
        pdr = PdrModel(person, seed=seed)
        assert lo <= abs(pdr.scale - 1.0) <= hi
        assert abs(np.degrees(pdr.drift_rad_per_s) * 60) < 5 * person.pdr.heading_drift_dpm_sigma
