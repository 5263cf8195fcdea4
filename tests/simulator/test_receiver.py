"""The DW1000 receiver's per-packet behaviour: level control, leading-edge detection, noise, losses."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.simulator import Impairments, MeshSimulator, Walk
from pcc.simulator.calibration import REAL_DIR, blocked_scenario, load_real, noise_stats, simulated_noise
from pcc.simulator.config import Node
from tests.support.require import require_mark

STEADY = Impairments(gain_offsets=False, gain_drift=False, lost_reports=False)


def _hall(office, distances_m=(2.0, 4.55, 8.41, 12.79)):
    """One transmitter and receivers at the real captures' distances, in the office's materials."""
    base = blocked_scenario(office, max(distances_m))
    nodes = [Node(id=0, role="transceiver", x=1.6, y=4.0, z=1.5)]
    nodes += [Node(id=i + 1, role="receiver", x=1.6 + d, y=4.0 + 0.3 * (i % 2), z=1.5) for i, d in enumerate(distances_m)]
    return base.model_copy(update={"nodes": nodes, "links": [f"0-{i + 1}" for i in range(len(distances_m))]})


def test_level_control_holds_the_line_of_sight_peak_over_distance(office):
    sim = MeshSimulator(_hall(office, (2.0, 4.55, 8.41, 20.0)), "P0", seed=0, impairments=STEADY)
    rep = sim.reports(None, n_frames=150)
    peak_db = 20 * np.log10(np.abs(rep.cir).max(axis=2).mean(axis=0))
    # 2, 4.55, 8.41 m: 12.5 dB of path loss, held within 0.3 dB (the real captures: 0.08 dB)
    assert np.ptp(peak_db[:3]) < 0.3
    assert abs(peak_db[0] - 20 * np.log10(office.radio.agc_peak_acc)) < 0.3
    # beyond the level control's range (a free-space path of agc_range_m = 11.5 m) the gain runs
    # out: 20 m comes out lower, by less than free space says (the floor, ceiling and diffuse tail
    # add to a long link's first cluster)
    free_space = 20 * np.log10(office.radio.agc_range_m / 20.0)
    assert free_space < peak_db[3] - peak_db[0] < -1.0
    # and STD_NOISE falls with the gain there, as in the real blocked capture
    assert rep.std_noise[:, 3].mean() < 0.95 * rep.std_noise[:, :3].mean()


def _standing_on(office, link, frac, person="P2"):
    tx, rx = (office.node(int(i)) for i in link.split("-"))
    return Walk.standing((tx.x + frac * (rx.x - tx.x), tx.y + frac * (rx.y - tx.y)), n=200)


def test_level_control_hides_the_shadow_on_short_links_and_lets_long_ones_show_it(office):
    """A body across a link: with one fixed gain the peak drops by the shadow; the level control
    restores it where it has gain left (short links) and runs out on long ones, where STD_NOISE
    falls with the gain instead (the real blocked capture: about half the line-of-sight value)."""

    def shadow(link, frac, level_control):
        li = office.links.index(link)
        imp = Impairments(gain_offsets=False, gain_drift=False, lost_reports=False, level_control=level_control)
        sim = MeshSimulator(office, "P2", seed=1, impairments=imp)
        rep, empty = sim.reports(_standing_on(office, link, frac)), sim.reports(None, n_frames=200)
        peak_db = 20 * np.log10(np.abs(rep.cir[:, li]).max(axis=1).mean() / np.abs(empty.cir[:, li]).max(axis=1).mean())
        return peak_db, rep.std_noise[:, li].mean() / empty.std_noise[:, li].mean()

    fixed_short, held_short = shadow("0-4", 0.5, False), shadow("0-4", 0.5, True)  # 3.1 m
    assert fixed_short[0] < -4.0 and abs(held_short[0]) < 0.5 and held_short[1] == pytest.approx(1.0, abs=0.08)
    fixed_long, held_long = shadow("2-3", 0.8, False), shadow("2-3", 0.8, True)  # 6.2 m, body near node 3
    assert fixed_long[0] < -7.0 and fixed_long[0] + 2.0 < held_long[0] < -2.0
    assert held_long[1] < 0.85


def test_detected_first_path_moves_when_the_body_blocks_the_link(office):
    li = office.links.index("0-2")
    walk = _standing_on(office, "0-2", 0.85)

    def lag(rep):  # FP_INDEX relative to the true line of sight, taps
        return rep.fp_index[:, li] / 64 - (rep.window_start_tap[:, li] + rep.los_tap[:, li])

    def peak_after(rep):
        return np.abs(rep.cir[:, li]).argmax(axis=1) - (rep.fp_index[:, li] / 64 - rep.window_start_tap[:, li])

    sim = MeshSimulator(office, "P2", seed=2, impairments=STEADY)
    blocked, clear = sim.reports(walk), sim.reports(None, n_frames=200)
    assert blocked.los_block_db[:, li].mean() > 6.0
    assert lag(blocked).mean() > lag(clear).mean() + 0.2
    assert peak_after(blocked).mean() > peak_after(clear).mean() + 0.5  # as in 12.79m_nlos: 3.5 against 1.8
    # the window follows the detection, and floor(FP_INDEX/64) stays at first_path_tap
    np.testing.assert_array_equal(blocked.fp_index // 64 - blocked.window_start_tap, sim.first_path_tap)
    # without the detector FP_INDEX ignores the body
    off = MeshSimulator(office, "P2", seed=2, impairments=Impairments(gain_offsets=False, gain_drift=False,
                                                                      lost_reports=False, first_path_detector=False))
    assert abs(lag(off.reports(walk)).mean() - lag(off.reports(None, n_frames=200)).mean()) < 0.05


@require_mark("real-dw1000", (REAL_DIR / "4.55m_los_c3.csv").exists(), f"the real DW1000 captures, expected at {REAL_DIR}")
def test_noise_is_correlated_between_taps_and_heavy_tailed_like_the_captures():
    real = noise_stats(load_real().noise)
    sim = noise_stats(simulated_noise(frames=300))
    white = noise_stats(np.abs(np.random.default_rng(0).standard_normal((300, 600)) + 1j * np.random.default_rng(1).standard_normal((300, 600))))
    assert abs(white.neighbour_corr) < 0.02 and white.beyond_3rms < 0.0005
    assert abs(sim.neighbour_corr - real.neighbour_corr) < 0.06 and sim.neighbour_corr > 0.08
    assert sim.beyond_3rms > 10 * white.beyond_3rms and abs(sim.beyond_3rms - real.beyond_3rms) < 0.003
    assert sim.mean_over_rms < white.mean_over_rms - 0.02


def _bursts(lost: np.ndarray) -> float:
    """Mean length of runs of lost reports, over all links."""
    runs = []
    for col in lost.T:
        edges = np.flatnonzero(np.diff(np.r_[0, col.astype(int), 0]))
        runs += list(edges[1::2] - edges[::2])
    return float(np.mean(runs))


def test_reports_are_lost_in_bursts_and_more_while_the_body_blocks_the_link(office):
    radio = office.radio.model_copy(update={"lost_report_prob": 0.03, "lost_report_prob_blocked": 0.3})
    scen = office.model_copy(update={"radio": radio})
    li = office.links.index("0-2")
    sim = MeshSimulator(scen, "P2", seed=3, impairments=Impairments(noise=False))
    clear = sim.reports(None, n_frames=3000).lost
    assert clear.mean() == pytest.approx(0.03, rel=0.25)
    assert _bursts(clear) == pytest.approx(radio.loss_burst_frames, rel=0.25)  # independent losses: 1.0
    blocked = sim.reports(Walk.standing(_standing_on(office, "0-2", 0.85).position[0], n=3000)).lost
    depth = sim.reports(Walk.standing(_standing_on(office, "0-2", 0.85).position[0], n=1)).los_block_db[0, li]
    assert depth > 6.0
    assert blocked[:, li].mean() > 3 * clear[:, li].mean()
