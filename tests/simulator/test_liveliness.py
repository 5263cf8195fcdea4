"""The diffuse tail, the fixed spurs, the level control across the mesh and the lively room, held
against the ranges of real DW1000 captures (simulator/README.md, "Calibration" and "Liveliness")."""

from __future__ import annotations

import numpy as np
import pytest

from pcc.cli import main
from pcc.errors import UserError
from pcc.simulator import Impairments, MeshSimulator, Walk, load_scenario
from pcc.simulator.calibration import (
    REAL_DIR,
    level_by_distance,
    load_real,
    simulated_links,
    simulated_noise,
    spur_stats,
    tail_stats,
)
from pcc.simulator.config import with_liveliness
from pcc.simulator.diffuse import reverberation_time_ns
from tests.support.require import require_mark

needs_captures = require_mark("real-dw1000", (REAL_DIR / "4.55m_los_c3.csv").exists(),
                              f"the real DW1000 captures, expected at {REAL_DIR}")


def _links(level: float | None, frames: int = 400):
    stats = [tail_stats(w) for w in simulated_links(frames=frames, seed=1, liveliness=level)]
    return {k: np.array([getattr(s, k) for s in stats], dtype=float) for k in vars(stats[0])}


@pytest.fixture(scope="module")
def office_links():
    return _links(None)


def test_the_tail_reaches_decays_and_spreads_like_a_real_rooms(office_links):
    s = office_links
    # issue 33's targets: above the noise to 55-60 ns, decay -0.3 .. -0.5 dB/ns, delay spread
    # 4.5-12 ns over links (before: 42 ns, -0.58 dB/ns, 3.7-5.1 ns). Medians over the 14 links;
    # a few links with a strong early specular cluster decay faster and spread less. The reach
    # (66 ns here) is longer than the issue's 55-60 and within the project's captures' 57-84 ns:
    # a weaker tail that stops at 60 ns decays faster than -0.5 dB/ns (simulator/README.md).
    assert 55 <= np.median(s["reach_ns"]) <= 72
    assert -0.5 <= np.median(s["decay_db_per_ns"]) <= -0.3
    assert 4.5 <= np.median(s["delay_spread_ns"]) <= 12 and np.all(s["delay_spread_ns"] >= 3.8)
    assert np.all(s["delay_spread_ns"] <= 12)
    assert 6 <= np.median(s["over_noise_db"]) <= 15


def test_the_diffuse_tail_follows_the_room(office):
    # Sabine: T = 4 V / (c A eta); the office (264 m^3, 290 m^2) at eta 0.8: about 15 ns
    assert reverberation_time_ns(office) == pytest.approx(4 * 264 / (0.299792458 * 290 * 0.8), rel=1e-6)
    bare = office.model_copy(update={"diffuse": office.diffuse.model_copy(update={"absorption": 0.0})})
    with_tail = MeshSimulator(office, None, seed=0)
    without = MeshSimulator(bare, None, seed=0)
    assert all(len(a) > len(b) + 100 for a, b in zip(with_tail.paths, without.paths, strict=True))
    # reciprocal: a link and its reverse draw the same tail
    sim = MeshSimulator(office, None, seed=0, links=["0-4", "4-0"])
    tails = [p.amplitude[[k.startswith("diffuse:") for k in p.kind]] for p in sim.paths]
    np.testing.assert_allclose(tails[0], tails[1])
    # a day's clutter jitter redraws the furniture's share of it, not the walls'
    day = MeshSimulator(office, None, seed=0, session=3)
    def tail(p):
        return p.amplitude[[k.startswith("diffuse:") for k in p.kind]]

    same = np.isclose(tail(with_tail.paths[0]), tail(day.paths[0]))
    assert 0.3 < same.mean() < 0.7


@needs_captures
def test_the_real_captures_hold_what_the_simulator_is_set_to():
    los = [tail_stats(load_real(files=(f,))) for f in ("2m_loscalibration_c3.csv", "4.55m_los_c3.csv", "8.41m_los_c3.csv")]
    assert all(s.reach_ns >= 55 for s in los)
    assert all(-0.55 <= s.decay_db_per_ns <= -0.4 for s in los)
    assert all(0.15 <= s.strong_tap_cv <= 0.3 and s.peak_cv <= 0.025 for s in los)
    blocked = tail_stats(load_real(files=("12.79m_nlos_c3.csv",)))
    assert blocked.strong_tap_cv > max(s.strong_tap_cv for s in los) and blocked.peak_cv > 0.05
    # the spurs: every 63rd accumulator tap, in every capture
    for f in ("2m_loscalibration_c3.csv", "4.55m_los_c3.csv", "8.41m_los_c3.csv", "12.79m_nlos_c3.csv"):
        assert spur_stats(load_real(files=(f,)).noise).comb_over_noise_db > 3.0


def test_liveliness_spans_the_real_range(office_links):
    still, lively = _links(0.0), _links(1.0)
    # a still room: only the detector's sub-tap alignment and the noise move the taps
    assert np.median(still["strong_tap_cv"]) < 0.12 and np.median(still["peak_cv"]) < 0.025
    # the office's default: the project's line-of-sight captures (0.19-0.26, peak 1.0-2.3 %)
    assert 0.15 <= np.median(office_links["strong_tap_cv"]) <= 0.27
    assert 0.012 <= np.median(office_links["peak_cv"]) <= 0.025
    # the lively end: the furnished room of issue 33 (0.19-0.35, peak 6-11 %), the blocked capture
    assert 0.28 <= np.median(lively["strong_tap_cv"]) <= 0.4
    assert 0.06 <= np.median(lively["peak_cv"]) <= 0.11
    # issue 33's span, 1.5-11 % and 0.05-0.35, is covered from level 0 to 1
    assert np.median(still["strong_tap_cv"]) <= 0.1 and np.median(lively["strong_tap_cv"]) >= 0.33


def test_the_level_control_holds_every_link_of_the_mesh():
    """The links' hardware offsets (1 dB sigma) act before the receiver's level control, which
    holds the peak as the chip does (real: within 0.8 dB over 2-10.2 m; 3.1 dB before issue 33)."""
    peaks = np.array([p for _, p in level_by_distance(frames=200).values()])
    assert np.ptp(20 * np.log10(peaks)) < 0.5


def test_spurs_sit_on_fixed_accumulator_taps(office):
    noise = simulated_noise(frames=300)
    s = spur_stats(noise)
    assert s.comb_over_noise_db > 3.0 and s.repeat_share > 0.4
    # the same taps in another recording: they belong to the receiver, not to a report
    other = spur_stats(simulated_noise(frames=300, seed=5))
    assert other.comb_over_noise_db > 3.0
    # the window's spur moves with the window: on accumulator tap 63 k whatever the alignment
    sim = MeshSimulator(office, None, seed=2, impairments=Impairments(lost_reports=False))
    rep = sim.reports(None, n_frames=400)
    k = np.arange(90)[None, None, :] + rep.window_start_tap[..., None].astype(int)
    tail = np.abs(rep.cir) ** 2
    late = np.arange(90)[None, None, :] >= 70  # where the tail has faded into the noise
    on = (k % 63 == 0) & late
    assert tail[on].mean() > 1.5 * tail[~on & late].mean()


def test_a_still_room_is_still_and_a_lively_one_moves_by_itself(office):
    still = MeshSimulator(with_liveliness(office, 0.0), None, seed=0, impairments=Impairments.none())
    lively = MeshSimulator(with_liveliness(office, 1.0), None, seed=0, impairments=Impairments.none())
    a, b = (s.reports(None, n_frames=200, with_clean=True).clean for s in (still, lively))
    assert np.all(a == a[:1])
    change = np.abs(b - b[:1]).max(axis=(0, 2)) / np.abs(b).max(axis=(0, 2))
    assert np.all(change > 0.05)  # every link moves
    # reciprocal: 0-1 and 1-0 see the same motions
    pair = MeshSimulator(with_liveliness(office, 1.0), None, seed=0, links=["0-1", "1-0"], impairments=Impairments.none())
    rep = pair.reports(None, n_frames=50, with_clean=True)
    np.testing.assert_allclose(np.abs(rep.clean[:, 0]), np.abs(rep.clean[:, 1]), rtol=1e-4, atol=1e-3)


def test_liveliness_belongs_to_the_empty_room_and_leaves_the_rest_alone(office):
    """The person's own paths (clean - empty) and every other random stream are the same at any
    level: an experiment can compare levels on the same walk."""
    walk = Walk.standing((5.0, 3.5), n=100, heading_rad=0.3)
    out = []
    for level in (0.0, 1.0):
        sim = MeshSimulator(with_liveliness(office, level), "P0", seed=3, impairments=Impairments.none())
        rep = sim.reports(walk, with_clean=True)
        out.append((rep.clean - rep.empty) / sim.agc_gain[None, :, None])  # the level sets the fixed gain
    np.testing.assert_allclose(out[0], out[1], atol=1e-3 * np.abs(out[0]).max())
    w0 = MeshSimulator(with_liveliness(office, 0.0), "P1", seed=3).walker().next(200)
    w1 = MeshSimulator(with_liveliness(office, 1.0), "P1", seed=3).walker().next(200)
    np.testing.assert_array_equal(w0.position, w1.position)


def test_the_lively_office_is_a_file_of_its_own_and_a_flag(tmp_path, capsys):
    lively = load_scenario("office-lively")
    assert lively.liveliness.level == 1.0 and lively.room == load_scenario("office").room
    assert load_scenario("office", liveliness=0.5).liveliness.level == 0.5
    with pytest.raises(UserError, match="liveliness"):
        load_scenario("office", liveliness=1.5)
    out = tmp_path / "r.h5"
    assert main(["simulate", "--out", str(out), "--person", "none", "--minutes", "0.02", "--quiet",
                 "--liveliness", "0.7"]) == 0
    import h5py

    with h5py.File(out) as f:
        assert f.attrs["liveliness"] == 0.7
    assert main(["simulate", "--out", str(out), "--minutes", "0.02", "--liveliness", "nan"]) == 2
    assert "error: --liveliness must be in [0, 1]" in capsys.readouterr().err
    bad = tmp_path / "loop.toml"
    bad.write_text('base = "loop"\n')
    with pytest.raises(UserError, match="base"):
        load_scenario(str(bad))
