"""The issue's physics checks: delays of direct and reflected paths, reciprocity, the body's effects."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.simulator import Impairments, MeshSimulator, Walk, load_person
from pcc.simulator.config import parse_link
from pcc.simulator.constants import SPEED_OF_LIGHT_MPS, TAP_PERIOD_NS
from pcc.simulator.geometry import PLANE_AXIS, plane_values, static_paths
from tests.simulator.conftest import ideal_sim, matched_position, variant

C_M_PER_NS = SPEED_OF_LIGHT_MPS * 1e-9


def _xyz(scen, node_id):
    n = scen.node(node_id)
    return np.array([n.x, n.y, n.z])


def test_direct_path_delay_is_distance_over_c_on_every_link(office):
    los_only = variant(order=0, scatterers=False, clutter=False)
    sim = ideal_sim(los_only)
    rep = sim.reports(None, n_frames=1)
    for li, link in enumerate(office.links):
        tx, rx = parse_link(link)
        d = np.linalg.norm(_xyz(office, tx) - _xyz(office, rx))
        paths = static_paths(office, tx, rx)
        assert paths.kind[0] == "los"
        assert abs(paths.delay_ns[0] - d / C_M_PER_NS) < 0.2, link
        # and the rendered window puts the pulse there: LOS alone, no noise
        x = matched_position(rep.cir[0, li], sim, 0.0, 20.0)
        assert abs(x - rep.los_tap[0, li]) * TAP_PERIOD_NS < 0.2, link
        assert rep.fp_index[0, li] // 64 - rep.window_start_tap[0, li] == sim.first_path_tap


@pytest.mark.parametrize("plane", range(6))
def test_first_order_reflection_sits_at_its_image_source_delay(office, plane):
    names = ("x_min", "x_max", "y_min", "y_max", "floor", "ceiling")
    with_wall = variant(walls={names[plane]: 0.5}, order=1, scatterers=False, clutter=False)
    los_only = variant(walls={}, order=0, scatterers=False, clutter=False)
    a, b = ideal_sim(with_wall), ideal_sim(los_only)
    ra, rb = a.reports(None, n_frames=1), b.reports(None, n_frames=1)
    checked = 0
    for li, link in enumerate(office.links):
        tx, rx = (_xyz(office, i) for i in parse_link(link))
        image = tx.copy()
        axis = PLANE_AXIS[plane]
        image[axis] = 2 * plane_values(office)[plane] - tx[axis]
        excess_ns = (np.linalg.norm(image - rx) - np.linalg.norm(tx - rx)) / C_M_PER_NS
        expected = ra.los_tap[0, li] + excess_ns / TAP_PERIOD_NS
        if expected > 80:
            continue  # beyond the window
        # the AGC scales each simulator differently: undo it before subtracting the direct path
        reflection = ra.cir[0, li] - rb.cir[0, li] * a.agc_gain[li] / b.agc_gain[li]
        x = matched_position(reflection, a, expected - 6, expected + 6)
        assert abs(x - expected) * TAP_PERIOD_NS < 0.2, (link, names[plane], x, expected)
        checked += 1
    assert checked >= 6


def test_reciprocity_swapping_tx_and_rx_gives_the_same_magnitude(office):
    links = ["0-1", "1-0", "2-4", "4-2", "3-5", "5-3"]
    # the channel is reciprocal; the receivers are not: each packet's level control and leading-edge
    # detection act on its own noisy window, so they stay off here
    imp = Impairments(noise=True, alignment=False, phase=True, gain_offsets=False, gain_drift=False,
                      lost_reports=False, rxpacc_spread=False, level_control=False, first_path_detector=False)
    sim = MeshSimulator(office, load_person("P0"), seed=1, links=links, impairments=imp)
    walk = Walk.standing((5.0, 3.5), n=50, heading_rad=0.7)
    rep = sim.reports(walk, with_clean=True)
    sigma = office.radio.noise_sigma_acc
    for i in range(0, len(links), 2):
        # without noise: identical channels
        np.testing.assert_allclose(np.abs(rep.clean[:, i]), np.abs(rep.clean[:, i + 1]), rtol=1e-3, atol=1e-2 * sigma)
        # with noise: the magnitudes differ by no more than the noise does
        diff = np.abs(rep.cir[:, i]) - np.abs(rep.cir[:, i + 1])
        assert np.sqrt(np.mean(diff**2)) < 1.6 * sigma
        assert np.sqrt(np.mean(diff**2)) > 0.5 * sigma  # the noise is really there


@pytest.mark.parametrize("person", ["P0", "P1", "P2"])
def test_person_on_line_of_sight_drops_direct_path_by_5_db(office, person):
    sim = ideal_sim(office, person)
    # in the window, with the direct path alone (reflections overlap it within a pulse width)
    los_sim = ideal_sim(variant(order=0, scatterers=False, clutter=False), person)
    empty = los_sim.reports(None, n_frames=1)
    for li, link in enumerate(office.links):
        tx, rx = (_xyz(office, i)[:2] for i in parse_link(link))
        mid = tuple(0.5 * (tx + rx))
        field = sim.path_gain(link, "los", mid)
        assert 20 * np.log10(abs(field)) <= -5.0, (link, person, 20 * np.log10(abs(field)))
        rep = los_sim.reports(Walk.standing(mid, n=1), with_clean=True)
        k = int(round(float(rep.los_tap[0, li])))
        drop_db = 20 * np.log10(np.abs(rep.clean[0, li, k]) / np.abs(empty.cir[0, li, k]))
        assert drop_db <= -5.0, (link, person, drop_db)
    # far from every path the body changes nothing measurable on the direct path
    assert abs(abs(sim.path_gain("0-1", "los", (5.5, 5.5))) - 1.0) < 0.02


def test_person_echo_appears_at_the_bistatic_delay(office):
    bare = variant(walls={}, order=0, scatterers=False, clutter=False)
    sim = ideal_sim(bare, "P2")
    person = load_person("P2")
    pos = np.array([5.5, 4.0])
    walk = Walk.standing(tuple(pos), n=1, heading_rad=0.3)
    rep = sim.reports(walk, with_clean=True)
    zc = 0.72 * person.body.height_m
    for li, link in enumerate(office.links):
        tx, rx = (_xyz(bare, i) for i in parse_link(link))
        c = np.array([*pos, zc])

        def leg(p, c=c):
            rho = np.hypot(*(p - c)[:2]) - person.body.radius_m
            return np.hypot(rho, (p - c)[2])

        d1, d2 = leg(tx), leg(rx)
        d = np.linalg.norm(tx - rx)
        if d1 + d2 - d < 0.9:
            continue  # the body sits near this link's line of sight: echo and shadow overlap
        expected = rep.los_tap[0, li] + (d1 + d2 - d) / C_M_PER_NS / TAP_PERIOD_NS
        echo = rep.clean[0, li] - rep.empty[0, li]
        x = matched_position(echo, sim, expected - 6, min(expected + 6, 89))
        assert abs(x - expected) * TAP_PERIOD_NS < 0.2, (link, x, expected)
        # its strength follows the bistatic radar equation, RCS 0.5-1.5 x the person's mean
        ratio = np.abs(echo).max() / np.abs(rep.empty[0, li]).max()
        rcs = person.body.rcs_m2
        lo = np.sqrt(0.4 * rcs) * d / (np.sqrt(4 * np.pi) * d1 * d2)
        hi = np.sqrt(1.6 * rcs) * d / (np.sqrt(4 * np.pi) * d1 * d2)
        assert 0.7 * lo < ratio < 1.4 * hi, (link, ratio, lo, hi)


def test_static_paths_include_walls_to_order_two_and_scatterers(office):
    paths = static_paths(office, 0, 4)
    kinds = set(paths.kind)
    assert {"wall:x_min", "wall:floor", "wall:ceiling"} <= kinds
    assert any(k.count("+") == 1 for k in kinds)  # second order
    assert any(k.startswith("scatterer:") for k in kinds)
    # amplitude of the direct path: free space lambda / (4 pi d)
    d = np.linalg.norm(_xyz(office, 0) - _xyz(office, 4))
    lam = SPEED_OF_LIGHT_MPS / office.radio.carrier_hz
    assert abs(abs(paths.amplitude[0]) - lam / (4 * np.pi * d)) < 1e-9
    # the carrier phase: 2 pi f tau
    assert np.isclose(np.angle(paths.amplitude[0]), np.angle(np.exp(-2j * np.pi * office.radio.carrier_hz * paths.delay_ns[0] * 1e-9)))
