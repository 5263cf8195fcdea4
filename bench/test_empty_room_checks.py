"""Is it an empty room? The figures behind the empty-room checks (issue 32, docs/presence.md).

    pytest -m slow -s bench/test_empty_room_checks.py        (a few minutes on one core)

1. 10-s captures (what `POST /occupancy/background` takes by default) cut from simulated
   recordings of the office at its default liveliness and at the lively end (`office-lively`,
   issue 33): empty rooms of five sessions (6 and 7 with a door that swings by itself) and walkers
   P0, P1, P2, each scored as the gateway scores a capture (`fit_empty_room`: on the residuals of
   the aligned reports against their own mean, the spread of the windowed means and the change
   between windows 2 s apart, over the receiver noise's share; upper quartile over links).
2. A kept background captured while a walker walked (the API fuzzer's capture), used by a detector
   over a minute of another walk of the same person (in the room throughout): seconds reported
   present without the checks and with them, when the background was given up, and the seconds
   right after 30 s.
3. Static real DW1000 captures (../shared/real-dw1000/, one link each, about 100 captures): how
   much a real, still channel varies by the same measure (captured at unknown intervals, so drift
   between captures counts too).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pcc.runtime.presence import (
    Background,
    PresenceDetector,
    PresenceSettings,
    check_empty_room,
    fit_empty_room,
    normalised_magnitudes,
)
from pcc.simulator import simulate_recording
from tests.support.require import require

pytestmark = pytest.mark.slow

SETTINGS = PresenceSettings.for_residual()  # what a capture with FP_INDEX is judged and scored by
CAPTURE = 400  # superframes: 10 s
ROOMS = ("office", "office-lively")
EMPTY = [(0, 50), (2, 51), (4, 52), (6, 53), (7, 54)]  # session, seed
WALKERS = [("P0", 0, 60), ("P1", 2, 61), ("P2", 4, 62), ("P1", 6, 63), ("P2", 7, 64), ("P0", 5, 65)]


def _captures(rec) -> list:
    fp = rec.extras["fp_index"]
    out = []
    for a in range(0, len(rec.cir) - CAPTURE + 1, CAPTURE // 4):
        if rec.present is None or rec.present[a: a + CAPTURE].all() or not rec.present[a: a + CAPTURE].any():
            out.append(fit_empty_room(rec.cir[a: a + CAPTURE], fp[a: a + CAPTURE], SETTINGS)[1])
    return out


def _row(name: str, checks: list) -> str:
    var = [c.variation for c in checks]
    mot = [c.motion for c in checks]
    refused = sum(not c.ok for c in checks)
    return (f"| {name} | {len(checks)} | {min(var):.2f} - {max(var):.2f} | {min(mot):.2f} - {max(mot):.2f} | "
            f"{refused} of {len(checks)} |")


@pytest.mark.parametrize("room", ROOMS)
def test_captures_of_empty_rooms_pass_and_of_walkers_do_not(room):
    print(f"\n| captures (10 s), {room} | n | variation (min - max) | motion (min - max) | refused |")
    print("| --- | --- | --- | --- | --- |")
    empty, walking = [], []
    for session, seed in EMPTY:
        checks = _captures(simulate_recording(room, None, minutes=1.0, seed=seed, pdr=False, session=session))
        empty += checks
        print(_row(f"empty room, session {session}", checks))
    for person, session, seed in WALKERS:
        checks = _captures(simulate_recording(room, person, minutes=1.0, seed=seed, pdr=False, session=session))
        walking += checks
        print(_row(f"{person} walking, session {session}", checks))
    print(f"thresholds: variation {SETTINGS.empty_variation_max}, motion {SETTINGS.empty_motion_max}; "
          f"empty rooms refused {sum(not c.ok for c in empty)} of {len(empty)}, "
          f"walkers refused {sum(not c.ok for c in walking)} of {len(walking)}")
    # every empty room taken; a slight walker (P1) barely moving in a capture can pass: at most 3 %
    # (on the stiller simulator before issue 33, on magnitudes: every walker capture was refused)
    assert all(c.ok for c in empty) and sum(c.ok for c in walking) <= 0.03 * len(walking)


def _run(background: Background, walk, settings: PresenceSettings) -> tuple[np.ndarray, PresenceDetector, int | None]:
    det = PresenceDetector(background, settings, shape=walk.cir.shape[1:])
    states, given_up = [], None
    for i, (cir, fp) in enumerate(zip(walk.cir, walk.extras["fp_index"], strict=True)):
        states.append(det.update(cir, None, fp).present)
        if given_up is None and det.relearns:
            given_up = i
    return np.array([s is True for s in states]), det, given_up


@pytest.mark.parametrize("room", ROOMS)
def test_a_background_captured_with_a_walker_is_given_up(room):
    unchecked = dataclasses.replace(SETTINGS, empty_variation_max=np.inf, moving_empty_s=np.inf)
    print(f"\n| {room}: person | session | present, unchecked | present, checked | given up after | seconds right after 30 s |")
    print("| --- | --- | --- | --- | --- | --- |")
    worst = 1.0
    for person, session, seed in WALKERS:
        earlier = simulate_recording(room, person, minutes=0.25, seed=seed + 100, pdr=False, session=session)
        walk = simulate_recording(room, person, minutes=1.0, seed=seed, pdr=False, session=session)
        bad = Background.fit(earlier.cir[:CAPTURE], SETTINGS.window_frames, fp_index=earlier.extras["fp_index"][:CAPTURE])
        before, _, _ = _run(bad, walk, unchecked)
        after, det, given_up = _run(bad, walk, SETTINGS)
        per_s = after[: len(after) // 40 * 40].reshape(-1, 40).mean(axis=1) >= 0.5
        worst = min(worst, float(per_s[30:].mean()))
        print(f"| {person} | {session} | {100 * before.mean():.1f} % | {100 * after.mean():.1f} % | "
              f"{'-' if given_up is None else f'{given_up / 40:.2f} s'} | {100 * per_s[30:].mean():.1f} % |")
        assert given_up is not None and given_up <= 3.5 * 40, (person, session, given_up)
    print(f"worst seconds right after 30 s: {100 * worst:.1f} %")
    assert worst >= 0.99  # issue 32's target, in the office and at its lively end


def test_how_much_a_still_real_channel_varies():
    from tests.support.real_dw1000 import LOS, NLOS, load_capture

    print("\n| real capture | n | variation (1 link) |")
    print("| --- | --- | --- |")
    for name in LOS + [NLOS]:
        cir, num = load_capture(name)
        fp = num["FP_INDEX"] // 64
        window = np.stack([cir[i, fp[i] - 5: fp[i] + 85] for i in range(len(cir))])[:, None, :]
        if len(window) <= SETTINGS.window_frames + 1:
            continue
        check = check_empty_room(normalised_magnitudes(window.astype(np.complex64)), PresenceSettings())  # magnitudes: one link
        print(f"| {name} | {len(window)} | {check.variation:.2f} |")


def test_what_the_checks_cost(tmp_path):
    """The detector per superframe now and before the checks (runtime/presence.py at 90a0903, from
    git), side by side in one run over the same minute of P1 in session 4."""
    import importlib.util
    import subprocess
    import sys
    import time

    from tests.support.procs import REPO

    source = subprocess.run(["git", "show", "90a0903:runtime/presence.py"], cwd=REPO, capture_output=True, text=True)
    require("git-history", source.returncode == 0, f"a git checkout holding 90a0903 ({source.stderr.strip()})")
    (tmp_path / "presence_before.py").write_text(source.stdout)
    spec = importlib.util.spec_from_file_location("presence_before", tmp_path / "presence_before.py")
    before = importlib.util.module_from_spec(spec)
    sys.modules["presence_before"] = before
    spec.loader.exec_module(before)
    from pcc.runtime import presence as now

    walk = simulate_recording("office", "P1", minutes=1.0, seed=41, pdr=False, session=4, absent_fraction=0.35)
    empty = simulate_recording("office", None, minutes=10 / 60, seed=141, pdr=False, session=4)
    mags = now.normalised_magnitudes(walk.cir)
    fresh = np.ones(mags.shape[:2], bool)
    best = {}
    for _ in range(3):
        for name, module in (("before (90a0903)", before), ("now", now)):
            det = module.PresenceDetector(module.Background.fit(empty.cir, 12), module.PresenceSettings(), shape=(14, 90))
            t0 = time.perf_counter()
            for i in range(len(mags)):
                det.update_magnitudes(mags[i], None, fresh[i]) if module is now else det.update_magnitudes(mags[i], None)
            us = (time.perf_counter() - t0) / len(mags) * 1e6
            best[name] = min(best.get(name, np.inf), us)
    print("\n" + ", ".join(f"{name}: {us:.0f} us per superframe" for name, us in best.items())
          + f" (best of 3; ratio {best['now'] / best['before (90a0903)']:.2f})")
