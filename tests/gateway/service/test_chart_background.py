"""The gateway's own empty room for complex_residual charts: learnt only from frames that were
surely empty, captured on the operator's word, kept across restarts."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pcc.gateway.service.pipeline.chart_background import (
    BLOCK_S,
    LEARN_EVERY_FRAMES,
    MIN_LEARNT_S,
    ChartBackground,
)
from pcc.runtime.background import align_reports

RATE_HZ = 40.0
L, T, FIRST = 14, 90, 5
rng = np.random.default_rng(3)
ROOM = (rng.normal(size=(L, T)) + 1j * rng.normal(size=(L, T))) * np.exp(-np.arange(T) / 30.0)
PERSON = np.zeros((L, T), complex)
PERSON[:, 30:40] = 2.0  # an echo the empty room does not have


def frame(person: bool = False, noise: float = 0.01, walking_at: int | None = None) -> SimpleNamespace:
    """One superframe as the ring buffer releases it: a random carrier phase and gain per report,
    FP_INDEX on a whole tap (so the alignment only turns the phase). `walking_at`: a person whose
    echo is at that tap (moving from frame to frame)."""
    h = ROOM + (PERSON if person else 0) + noise * (rng.normal(size=(L, T)) + 1j * rng.normal(size=(L, T)))
    if walking_at is not None:
        h = h + 2.0 * np.exp(-0.5 * (np.arange(T) - walking_at) ** 2)
    h = h * (rng.uniform(0.5, 2.0, (L, 1)) * np.exp(2j * np.pi * rng.uniform(size=(L, 1))))
    return SimpleNamespace(cir=h.astype(np.complex64), diag={"fp_index": np.full(L, 64 * 700, np.uint16)},
                           link_mask=np.ones(L, bool))


EXPECTED = align_reports(ROOM, np.full(L, 64 * 700), FIRST)
PERSON_SHIFT = np.abs(align_reports(ROOM + PERSON, np.full(L, 64 * 700), FIRST) - EXPECTED).max()


def feed(bg: ChartBackground, seconds: float, *, person: bool = False, empty: bool = True) -> None:
    for _ in range(round(seconds * RATE_HZ)):
        bg.update(frame(person), empty=empty)


def tracker(path=None) -> ChartBackground:
    return ChartBackground(n_links=L, n_taps=T, first_path_tap=FIRST, rate_hz=RATE_HZ, path=path)


def test_learnt_once_enough_empty_seconds_have_been_confirmed():
    bg = tracker()
    feed(bg, MIN_LEARNT_S)  # its last block still waits for the next one
    assert bg.source is None and bg.background is None
    feed(bg, 2 * BLOCK_S)
    assert bg.source == "learnt" and bg.version >= 1
    np.testing.assert_allclose(bg.background, EXPECTED, atol=0.01)


def test_learning_aligns_one_empty_frame_in_four_and_a_capture_every_one(monkeypatch):
    """Aligning a frame costs as much as its chart: an empty room, most of the day, learns from a
    quarter of its frames; the operator's short capture takes them all."""
    bg = tracker()
    aligned = []
    real = bg.aligned
    monkeypatch.setattr(bg, "aligned", lambda epoch, shared=None: aligned.append(epoch) or real(epoch, shared))
    feed(bg, MIN_LEARNT_S + 2 * BLOCK_S)
    n_frames = round((MIN_LEARNT_S + 2 * BLOCK_S) * RATE_HZ)
    assert LEARN_EVERY_FRAMES == 4 and len(aligned) == n_frames // LEARN_EVERY_FRAMES
    assert bg.source == "learnt"
    np.testing.assert_allclose(bg.background, EXPECTED, atol=0.01)
    aligned.clear()
    bg.start_capture()
    feed(bg, 1.0, empty=False)
    bg.finish_capture()
    assert len(aligned) == round(RATE_HZ) and bg.source == "captured"


def test_after_presence_learnt_its_empty_room_no_block_is_dropped():
    """"Not known yet" (presence still learning) is not an exit: the next block may join."""
    learning, left = tracker(), tracker()
    feed(learning, 3.0, empty=None)
    feed(left, 3.0, person=True, empty=False)
    for bg in (learning, left):
        feed(bg, MIN_LEARNT_S + BLOCK_S)
    assert learning.source == "learnt" and left.source is None


def test_frames_just_before_an_entry_and_just_after_an_exit_never_join():
    bg = tracker()
    feed(bg, MIN_LEARNT_S + 4 * BLOCK_S)
    assert bg.source == "learnt"
    # presence says "empty" a little late: a whole block with the person in it, then "present"
    feed(bg, BLOCK_S, person=True, empty=True)
    feed(bg, 3.0, person=True, empty=False)
    # the person leaves; the first block after is the one presence may have called empty too early
    feed(bg, BLOCK_S, person=True, empty=True)
    feed(bg, 3 * BLOCK_S)
    assert np.abs(bg.background - EXPECTED).max() < 0.05 * PERSON_SHIFT


def test_a_capture_replaces_the_background_and_is_kept_across_a_restart(tmp_path):
    path = tmp_path / "empty_room_complex.npz"
    bg = tracker(path)
    bg.start_capture()
    feed(bg, 2.0, empty=False)  # a capture takes every frame: the operator said the room is empty
    bg.finish_capture()
    assert bg.source == "captured" and path.is_file()
    np.testing.assert_allclose(bg.background, EXPECTED, atol=0.01)
    again = tracker(path)
    assert again.source == "captured"
    np.testing.assert_array_equal(again.background, bg.background)
    # a kept background moves slowly: one learnt block changes it by at most 1/60 of the difference
    feed(again, 3 * BLOCK_S, person=True)  # a wrong "empty" for long: still only a small step
    assert np.abs(again.background - bg.background).max() <= 2 * PERSON_SHIFT / 60 + 1e-9


@pytest.mark.parametrize("damage", ["garbage", "other_mesh"])
def test_an_unusable_kept_background_is_ignored(tmp_path, damage):
    path = tmp_path / "empty_room_complex.npz"
    if damage == "garbage":
        path.write_bytes(b"not a numpy file")
    else:
        np.savez(path, background=np.zeros((6, T), complex), source="captured", t=0.0, first_path_tap=FIRST)
    bg = tracker(path)
    assert bg.source is None and bg.background is None


def test_the_environment_warning_asks_for_the_empty_room_until_the_chart_has_it():
    """A complex_residual chart follows a changed room once it has that room's empty room, so the
    warning (a room unlike the training one) asks for the empty room, and stops once it is known."""
    from pcc.gateway.service.pipeline.room_monitor import ENVIRONMENT_TAU_S, RoomMonitor
    from pcc.runtime.environment import InputStats

    room = RoomMonitor(n_links=L, n_taps=T, rate_hz=RATE_HZ, background_path=None, chart_background=tracker())
    room.chart_background_wanted = True
    # a "training room" nothing like this one
    room.set_model_room(InputStats(mean=np.zeros((L, T), np.float32), var=np.full((L, T), 1e-4, np.float32)))

    def run(seconds: float, walking: bool) -> None:
        for i in range(round(seconds * RATE_HZ)):
            f = frame(walking_at=20 + (i // 4) % 40 if walking else None)
            f.usable_mask, f.t = f.link_mask, i / RATE_HZ
            room.update(f)

    run(ENVIRONMENT_TAU_S / 4 + 1, walking=True)  # someone walks from the start: nothing learnt
    env = room.environment_change()
    assert env["warning"] and "occupancy/background" in env["message"], env
    done = room.capture_background(2.0)
    run(3.0, walking=False)
    assert done.is_set() and room.chart_background.source == "captured"
    env = room.environment_change()
    assert env["score"] > env["threshold"] and not env["warning"] and env["message"] is None, env


def test_the_room_hands_on_what_presence_aligned_of_this_superframe_only(tmp_path):
    """The chart's preprocessing and its empty-room learning take the superframe's reports as the
    presence detector aligned them: the same numbers, for the epoch `update` saw and no other,
    and none when the detector scored magnitudes (no alignment to share)."""
    from pcc.gateway.service.pipeline.room_monitor import RoomMonitor
    from pcc.runtime.presence import Background

    room = RoomMonitor(n_links=L, n_taps=T, rate_hz=RATE_HZ, background_path=None, chart_background=tracker())
    room.chart_background_wanted = True
    empty = [frame() for _ in range(800)]  # enough for the spread of its windows
    room.detector.set_background(Background.fit(np.stack([f.cir for f in empty]), 12, first_path_tap=FIRST,
                                                fp_index=np.stack([f.diag["fp_index"] for f in empty])))
    alone = tracker()  # the same frames, aligning them itself
    for i in range(round((MIN_LEARNT_S + 2 * BLOCK_S) * RATE_HZ)):
        f = frame()
        f.usable_mask, f.t = f.link_mask, i / RATE_HZ
        room.update(f)
        shared = room.aligned_reports(f)
        assert shared is not None and shared.first_path_tap == FIRST
        assert np.array_equal(shared.reports, align_reports(f.cir, f.diag["fp_index"], FIRST))
        assert room.aligned_reports(frame()) is None  # another epoch: nothing stale
        alone.update(f, empty=True if room.detector.confident_empty else None)
    assert alone.source == room.chart_background.source == "learnt"
    assert np.array_equal(room.chart_background.background, alone.background)

    path = tmp_path / "empty_room.npz"  # a magnitude background: presence aligns nothing
    Background.fit(np.abs(np.stack([frame().cir for _ in range(40)])), 12).save(path)
    room = RoomMonitor(n_links=L, n_taps=T, rate_hz=RATE_HZ, background_path=path)
    f = frame()
    f.usable_mask, f.t = f.link_mask, 0.0
    room.update(f)
    assert room.detector.background.reference is None and room.aligned_reports(f) is None


def _captured_room():
    from pcc.gateway.service.pipeline.room_monitor import RoomMonitor

    room = RoomMonitor(n_links=L, n_taps=T, rate_hz=RATE_HZ, background_path=None, chart_background=tracker())
    room.chart_background_wanted = True
    done = room.capture_background(2.0)
    for i in range(round(3.0 * RATE_HZ)):
        f = frame()
        f.usable_mask, f.t = f.link_mask, i / RATE_HZ
        room.update(f)
    assert done.is_set() and room.chart_background.source == "captured"
    return room


def _relearn(room, *, capture_wrong: bool) -> None:
    room.detector.relearn("a test's reason", capture_wrong=capture_wrong)
    f = frame()
    f.usable_mask, f.t = f.link_mask, 10.0
    room.update(f)  # the room notices the detector's relearn on its next superframe


def test_a_captured_chart_background_outlives_a_relearn_for_how_presence_decided():
    """Presence gives its empty room up for what it held (captured with someone moving): the
    chart's capture goes too. For how it decided (a room that kept moving while "empty", a walker
    lost): the operator's capture stays, the chart does not fall back to the training day's."""
    room = _captured_room()
    _relearn(room, capture_wrong=False)
    assert room.detector.relearns == 1 and room.chart_background.source == "captured"
    _relearn(room, capture_wrong=True)
    assert room.detector.relearns == 2 and room.chart_background.source is None


def test_a_relearn_while_the_operator_captures_the_empty_room_leaves_the_capture_running():
    """Presence giving its empty room up during a capture (a lively room's flips did) no longer
    aborts the chart's capture: the capture decides the chart's empty room."""
    from pcc.gateway.service.pipeline.room_monitor import RoomMonitor

    room = RoomMonitor(n_links=L, n_taps=T, rate_hz=RATE_HZ, background_path=None, chart_background=tracker())
    room.chart_background_wanted = True
    done = room.capture_background(2.0)
    for i in range(round(3.0 * RATE_HZ)):
        if i == 20:
            room.detector.relearn("a test's reason")
        f = frame()
        f.usable_mask, f.t = f.link_mask, i / RATE_HZ
        room.update(f)
    assert room.detector.relearns >= 1
    assert done.is_set() and room.chart_background.source == "captured"


def test_presence_is_not_decided_while_the_operator_captures_the_empty_room():
    """During a capture presence says neither (the operator vouches for an empty room, which is
    being measured), even where its old empty room would call this one occupied (here: something
    new stands in it, as furniture moved); at its end the room is empty, reported as a change."""
    from pcc.gateway.service.pipeline.room_monitor import RoomMonitor
    from pcc.runtime.presence import Background

    room = RoomMonitor(n_links=L, n_taps=T, rate_hz=RATE_HZ, background_path=None, chart_background=tracker())
    empty = [frame() for _ in range(800)]
    room.detector.set_background(Background.fit(np.stack([f.cir for f in empty]), 12, first_path_tap=FIRST,
                                                fp_index=np.stack([f.diag["fp_index"] for f in empty])))
    done = room.capture_background(2.0)
    states = []
    for i in range(round(3.0 * RATE_HZ)):
        f = frame(person=True)  # a new, still echo: the old empty room's detector calls it present
        f.usable_mask, f.t = f.link_mask, i / RATE_HZ
        states.append(room.update(f))
        if done.is_set():
            break
    assert done.is_set() and room.capture.state == "done", room.capture
    assert room.detector.present is not None  # the detector itself went on deciding meanwhile
    assert all(s.present is None for s in states[:-1]), [s.present for s in states]
    assert states[0].changed is False and states[-1].present is False and states[-1].changed
