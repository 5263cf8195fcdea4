"""The occupancy detector (runtime/presence.py) and the environment-change score on simulated rooms.

Short recordings of sessions the detector never saw; the figures on longer ones are in
bench/test_presence.py and docs/presence.md.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from pcc.constants import LINKS
from pcc.runtime.environment import ENVIRONMENT_WARNING_SCORE, InputStats
from pcc.runtime.presence import (
    PULSE_HALF_WIDTH_TAPS,
    Background,
    PresenceDetector,
    PresenceSettings,
    area_taps,
    detect,
    presence_metrics,
)
from pcc.simulator import load_scenario, simulate_recording

SETTINGS = PresenceSettings()


def _fit(rec, frames: int = 400) -> Background:
    """The residual background of a recording's first `frames` superframes (10 s), as measured."""
    return Background.fit(rec.cir[:frames], SETTINGS.window_frames, fp_index=rec.extras["fp_index"][:frames])


RESIDUAL = PresenceSettings.for_residual()


def _detect(rec, background, start: int = 0, **kwargs):
    return detect(rec.cir[start:], background, RESIDUAL, fp_index=rec.extras["fp_index"][start:], **kwargs)


@pytest.fixture(scope="module")
def room5():
    """Session 5 (moved cabinet, a door that swings every 90 s): an empty minute, then a walker
    who leaves and comes back."""
    empty = simulate_recording("office", None, minutes=1.0, seed=21, pdr=False, session=5)
    walk = simulate_recording("office", "P2", minutes=2.0, seed=12, pdr=False, session=5, absent_fraction=0.4)
    return empty, walk


def test_entries_and_exits_within_a_second_with_a_measured_empty_room(room5):
    empty, walk = room5
    present, _ = _detect(walk, _fit(empty))  # 10 s of empty room
    m = presence_metrics(walk.present, present)
    assert m["true_changes"] >= 2  # the walk does leave and come back
    assert m["missed_changes"] == 0 and m["max_delay_s"] <= 1.0, m
    assert m["detected_changes"] == m["true_changes"], m  # hysteresis: no flapping
    assert m["seconds_right"] >= 0.97, m


def test_an_empty_room_with_a_swinging_door_stays_empty(room5):
    empty, _ = room5
    present, score = _detect(empty, _fit(empty), 400)
    assert not present.any() and np.percentile(score, 99) < 1.0


def test_without_a_background_the_first_static_spell_is_learnt(room5):
    still = simulate_recording("office", None, minutes=0.5, seed=21, pdr=False, session=5, liveliness=0.0)
    present, _ = detect(still.cir, None, SETTINGS)
    learnt_after_s = np.flatnonzero(~present)[0] / 40.0
    assert learnt_after_s <= SETTINGS.rebaseline_after_s + SETTINGS.motion_lag_s + 2.0
    assert not present[int(learnt_after_s * 40):].any()
    # a lively room (the office's default) never looks static to the receiver-noise spread: it
    # stays occupied, the safe answer, until its empty room is measured
    empty, _ = room5
    assert detect(empty.cir[:1200], None, SETTINGS)[0].all()


def test_level_control_and_gains_do_not_count_as_presence(room5):
    empty, _ = room5
    gains = np.random.default_rng(0).uniform(0.5, 2.0, (len(empty.cir) - 400, 14, 1)).astype(np.float32)
    present, _ = detect(empty.cir[400:] * gains, _fit(empty), RESIDUAL,  # every report rescaled
                        fp_index=empty.extras["fp_index"][400:])
    assert not present.any()


def test_a_detector_without_background_needs_a_shape():
    with pytest.raises(ValueError, match="shape"):
        PresenceDetector(None)


def test_environment_change_separates_the_training_room_from_another_day():
    train = simulate_recording("office", "P0", minutes=1.0, seed=30, pdr=False, session=0)
    stats = InputStats.fit(train.cir)
    from pcc.runtime.presence import normalised_magnitudes

    for session, changed in ((0, False), (3, True)):
        live = simulate_recording("office", "P1", minutes=1.0, seed=31, pdr=False, session=session)
        score = stats.score(normalised_magnitudes(live.cir).mean(axis=0))
        assert (score > ENVIRONMENT_WARNING_SCORE) == changed, (session, score)


def _office_link_ends():
    scenario = load_scenario("office")
    node = lambda i: (scenario.node(i).x, scenario.node(i).y, scenario.node(i).z)  # noqa: E731
    return [(node(int(a)), node(int(b))) for a, b in (link.split("-") for link in LINKS)]


def test_area_taps_are_the_delays_of_paths_via_the_area():
    # tx and rx 3 m apart; a point 2 m off the middle of the line: path 2 x 2.5 m, 2 m (6.67 ns) longer
    ends = [((0.0, 0.0, 1.0), (3.0, 0.0, 1.0))]
    mask = area_taps([box(1.49, 1.99, 1.51, 2.01)], ends, n_taps=90, first_path_tap=5)
    taps = np.flatnonzero(mask[0])
    assert taps[0] == 5 + 6 - PULSE_HALF_WIDTH_TAPS and taps[-1] == 5 + 7 + PULSE_HALF_WIDTH_TAPS
    # an area across the direct path reaches the first path itself (clipped at the window's start)
    across = area_taps([box(1.0, -0.5, 2.0, 0.5)], ends, n_taps=90, first_path_tap=1)
    assert across[0, 0] and not across[0, 40]
    assert not area_taps([], ends, n_taps=90, first_path_tap=5).any()


@pytest.fixture(scope="module")
def swinging_door_room():
    """Session 7, nobody there: its door opens at 120 s and closes at 123 s by itself."""
    return simulate_recording("office", None, minutes=2.25, seed=23, pdr=False, session=7)


def test_a_declared_door_swinging_by_itself_is_not_a_person(swinging_door_room):
    empty = swinging_door_room
    background = _fit(empty)
    nobody = np.zeros(len(empty.cir) - 400, bool)
    present, _ = _detect(empty, background, 400)
    assert present.sum() / 40 >= 1.5  # the premise: undeclared, the swing reads as a person
    assert presence_metrics(nobody, present)["seconds_right"] < 1.0
    door = Polygon(load_scenario("office").door.swept_area())
    ignore = area_taps([door], _office_link_ends(), n_taps=90, first_path_tap=5)
    assert 0 < ignore.sum(axis=1).max() <= 0.2 * 90  # a few taps of every link, not the whole window
    present, _ = _detect(empty, background, 400, ignore=ignore)
    # declared, at most a blip (the door's energy still shifts every tap's level a little): no second wrong
    assert present.sum() / 40 <= 0.5
    assert presence_metrics(nobody, present)["seconds_right"] == 1.0


def test_what_changed_at_a_relearning_is_left_out_afterwards():
    background = Background(np.zeros((3, 90), np.float32), np.full((3, 90), 1e-4, np.float32))
    delta = np.zeros((3, 90), np.float32)
    delta[1, 40] = 0.1  # z2 1e2: that tap moved by itself
    background.learn_nuisance(delta, SETTINGS)
    spread = SETTINGS.nuisance_spread_taps
    assert np.flatnonzero(background.nuisance[1]).tolist() == list(range(40 - spread, 41 + spread))
    assert not background.nuisance[[0, 2]].any()
    assert background.score(delta[None] * 0) == 0.0
    # the moved taps no longer count: the same change scores as the empty room
    assert background.link_z2(delta)[1] == 0.0
    background.learn_nuisance(np.full((3, 90), 0.1, np.float32), SETTINGS)  # everything moved: capped
    cap = int(SETTINGS.nuisance_max_fraction * 90)
    assert background.nuisance.sum(axis=1).tolist() == [cap] * 3
    assert background.nuisance[1, 40]  # what was known before is kept


def test_a_background_keeps_its_ignored_taps_on_disk(tmp_path):
    nuisance = np.zeros((2, 90), bool)
    nuisance[0, 10:15] = True
    Background(np.ones((2, 90), np.float32), np.ones((2, 90), np.float32), nuisance).save(tmp_path / "bg.npz")
    loaded = Background.load(tmp_path / "bg.npz")
    assert np.array_equal(loaded.nuisance, nuisance)
    Background(np.ones((2, 90), np.float32), np.ones((2, 90), np.float32)).save(tmp_path / "old.npz")
    assert Background.load(tmp_path / "old.npz").nuisance is None
    # a measured room keeps the taps declared or learnt before it
    det = PresenceDetector(None, SETTINGS, shape=(2, 90), ignore=nuisance)
    det.set_background(Background(np.ones((2, 90), np.float32), np.ones((2, 90), np.float32)))
    assert np.array_equal(det.background.nuisance, nuisance)


def test_a_superframe_with_most_links_lost_says_nothing(room5):
    """Lost links stand in the background's values; when they are most of the links they would
    outvote those that see the walker, so such a superframe leaves the state as it was."""
    empty, walk = room5
    background = _fit(empty)
    present, _ = _detect(walk, background)
    start = int(np.flatnonzero(present)[0]) + 80  # two seconds into the first presence
    assert present[start: start + 120].all()
    usable = np.ones((len(walk.cir), 14), bool)
    usable[start: start + 120, :9] = False  # nine of fourteen links lost for three seconds
    still, _ = _detect(walk, background, usable_mask=usable)
    assert still[start: start + 120].all()
    usable[start: start + 120, :9], usable[start: start + 120, 9:11] = True, False  # two lost: still scored
    two_lost, _ = _detect(walk, background, usable_mask=usable)
    assert two_lost[start: start + 120].mean() > 0.9


# ----- issue 32: an empty room is held to the receiver noise -----------------------------------
@pytest.fixture(scope="module")
def room2():
    """Session 2: half a minute of empty room, and a walker who stays the whole minute."""
    empty = simulate_recording("office", None, minutes=0.5, seed=21, pdr=False, session=2)
    walk = simulate_recording("office", "P1", minutes=1.0, seed=12, pdr=False, session=2)
    return empty, walk


def _fp(rec, a: int = 0, b: int | None = None):
    return rec.extras["fp_index"][a:b]


def test_a_capture_is_an_empty_room_only_if_it_varies_by_the_receiver_noise_alone(room2):
    """Judged on the residuals the detector scores (runtime/presence.py: a lively room moves its
    magnitudes beyond the receiver noise by itself, its residuals much less)."""
    from pcc.runtime.presence import check_empty_room, fit_empty_room, normalised_magnitudes

    empty, walk = room2
    _, still = fit_empty_room(empty.cir[:200], _fp(empty, 0, 200), RESIDUAL)
    assert still.ok and 0.8 < still.variation < 2.4 and 0.8 < still.motion < 2.4, still
    _, walker = fit_empty_room(walk.cir[:200], _fp(walk, 0, 200), RESIDUAL)
    assert not walker.ok and walker.variation > RESIDUAL.empty_variation_max, walker
    assert "echoes moved" in walker.reason and "receiver noise" in walker.reason
    # magnitudes alone: the office's own liveliness (issue 33) already reads as someone moving
    assert not check_empty_room(normalised_magnitudes(empty.cir[:200]), SETTINGS).ok
    # a held report (the same window again) is no evidence of quiet: it does not lower the noise
    cir, fp = empty.cir[:200].copy(), _fp(empty, 0, 200).copy()
    fresh = np.ones(cir.shape[:2], bool)
    cir[1::2, 3], fp[1::2, 3] = cir[0:-1:2, 3], fp[0:-1:2, 3]
    fresh[1::2, 3] = False
    assert fit_empty_room(cir, fp, RESIDUAL, fresh=fresh)[1].ok


def test_a_background_captured_with_a_walker_is_given_up_and_the_walker_seen(room2):
    empty, walk = room2
    bad = _fit(walk, 200)  # "empty room" with someone walking
    unchecked = dataclasses.replace(RESIDUAL, empty_variation_max=np.inf, moving_empty_s=np.inf)
    present, _ = detect(walk.cir[200:], bad, unchecked, fp_index=_fp(walk, 200))  # the premise: as before this check
    det = PresenceDetector(bad, None, shape=(14, 90))
    states = [det.update(c, None, f).present for c, f in zip(walk.cir[200:], _fp(walk, 200), strict=True)]
    assert det.relearns >= 1 and "captured with someone moving" in det.problem
    given_up_at = next(i for i, s in enumerate(states) if s is None and i > RESIDUAL.window_frames)
    assert given_up_at <= (RESIDUAL.check_after_s + 1.1) * 40  # judged (once a second) once the noise is measured
    seen = np.array([s is True for s in states])
    assert seen[given_up_at + 3 * 40:].mean() > 0.9  # occupied once the room is seen moving
    # before: the bad background read the walker as nobody for much of the time
    assert (~present).mean() > 0.3
    # a background of the truly empty room is kept
    good = PresenceDetector(_fit(empty, 200), None, shape=(14, 90))
    for c, f in zip(walk.cir, _fp(walk), strict=True):
        good.update(c, None, f)
    assert good.relearns == 0 and good.variation < RESIDUAL.empty_variation_max


def test_three_answers_and_an_empty_start_is_never_occupied(room2):
    empty, walk = room2
    det = PresenceDetector(None, None, shape=(14, 90))
    states = [det.update(c, None, f).present for c, f in zip(empty.cir, _fp(empty), strict=True)]
    assert True not in states  # not known, then learnt as empty: never a person
    assert states[0] is None and states[-1] is False and det.rebaselines == 1
    assert det.background.reference is not None  # learnt with FP_INDEX: a residual background
    known = PresenceDetector(det.background, None, shape=(14, 90))  # a restart with it kept
    states = [known.update(c, None, f).present for c, f in zip(empty.cir[:40], _fp(empty, 0, 40), strict=True)]
    assert states[RESIDUAL.window_frames - 2] is None and set(states[RESIDUAL.window_frames:]) == {False}
    # learning in an occupied room: occupied once the room is seen moving
    walker = PresenceDetector(None, None, shape=(14, 90))
    states = [walker.update(c, None, f).present for c, f in zip(walk.cir[:400], _fp(walk, 0, 400), strict=True)]
    assert states[-1] is True and states.index(True) <= 5 * 40


def test_an_empty_office_learnt_from_scratch_stays_empty():
    """What a fresh gateway sees in an empty office (`pcc emulate --person none --seed 3`, the Home
    Assistant test's room): learnt from its first static spell, then never a person. An empty room
    learnt from 5 s of stillness read the room's slower motions as someone, twice in this minute."""
    empty = simulate_recording("office", None, minutes=1.0, seed=3, pdr=False)
    det = PresenceDetector(None, None, shape=(14, 90))
    states = [det.update(c, None, f).present for c, f in zip(empty.cir, _fp(empty), strict=True)]
    assert True not in states and states[-1] is False and det.rebaselines == 1 and det.relearns == 0
    learnt_s = states.index(False) / 40.0
    assert learnt_s <= RESIDUAL.learn_after_s + RESIDUAL.motion_lag_s + 2.0


def test_short_absences_the_chart_walks_through_are_noticed():
    """Presence dropping a walker for a second, three times in 30 s, while the chart goes on where it
    was: suspect. Real exits (longer, or the chart elsewhere on return) are not."""
    from pcc.runtime.presence import FlipWatch

    rng = np.random.default_rng(0)
    watch = FlipWatch()
    t = 0.0

    def walk(seconds: float, start: np.ndarray) -> np.ndarray:
        nonlocal t
        uv = start
        for _ in range(int(seconds * 40)):
            t += 0.025
            uv = uv + rng.normal(0, 0.01, 2)
            watch.chart(t, uv)
        return uv

    uv = walk(5.0, np.zeros(2) + rng.normal(0, 1, 2))
    for _ in range(20):  # a spread for the chart: a walk around
        uv = walk(0.5, rng.normal(0, 1, 2))
    for gap_s, far in ((4.0, False), (1.0, True)):  # a long absence, a short one that comes back elsewhere
        watch.flip(t, False)
        t += gap_s
        watch.flip(t, True)
        uv = walk(1.0, uv + (5.0 if far else 0.0))
    assert not watch.suspect and watch.flips == []
    for _ in range(3):  # lost for 0.8 s, picked up where the chart was
        watch.flip(t, False)
        t += 0.8
        watch.flip(t, True)
        uv = walk(2.0, uv)
    assert watch.suspect and len(watch.flips) == 3
    watch.reset()
    assert not watch.suspect


def test_in_the_lively_office_the_residual_background_still_sees_who_comes_and_goes():
    """At the lively end (issue 33: curtain, fan, plant, a neighbour, the tail's moving share) the
    magnitudes of an empty room move as much as a walker moves them; the residual of the aligned
    reports against the empty room's does not (bench/test_presence.py: the whole figures)."""
    empty = simulate_recording("office-lively", None, minutes=0.25, seed=24, pdr=False, session=4)
    walk = simulate_recording("office-lively", "P2", minutes=1.5, seed=14, pdr=False, session=4, absent_fraction=0.4)
    m = presence_metrics(walk.present, _detect(walk, _fit(empty, 400))[0])
    # six true changes; the one the hysteresis rightly lets pass is an absence of 0.5 s at 38 s
    assert m["true_changes"] == 6 and m["missed_changes"] <= 1 and m["max_delay_s"] <= 1.0, m
    assert m["seconds_right"] >= 0.95, m
    magnitudes = Background.fit(empty.cir[:400], SETTINGS.window_frames)  # the detector before issue 33
    before = presence_metrics(walk.present, detect(walk.cir, magnitudes, SETTINGS)[0])
    assert before["seconds_right"] < m["seconds_right"]


def test_a_residual_background_needs_fp_index_and_keeps_its_reference(tmp_path, room5):
    empty, _ = room5
    background = _fit(empty)
    assert background.reference is not None and background.reference.shape == (14, 90)
    with pytest.raises(ValueError, match="FP_INDEX"):
        PresenceDetector(background, SETTINGS).update(empty.cir[0])
    background.save(tmp_path / "bg.npz")
    loaded = Background.load(tmp_path / "bg.npz")
    np.testing.assert_array_equal(loaded.reference, background.reference)
    assert loaded.first_path_tap == background.first_path_tap
    # without FP_INDEX the background is one of magnitudes, as before
    assert Background.fit(empty.cir[:400], SETTINGS.window_frames).reference is None
