"""Occupancy on recordings the detector never saw: people P1 and P2 who leave and come back, in
sessions (days) other than the training room's; sessions 6 and 7 have a door that swings by itself.

    pytest -m slow -s bench/test_presence.py        (about 4 minutes on one core per room)

Twice: in the office at its default liveliness (the real line-of-sight captures' level) and in
`office-lively` (the lively end: a curtain, a fan, a plant and a neighbour moving, the tail's
moving share and the receiver's gain steps at full size; simulator/README.md, "Liveliness").

The empty-room background is measured as an installer would (POST /occupancy/background): 10 s of
a separate empty recording of the same session, with its FP_INDEX: a residual background, whose
detector scores what the empty room does not produce (runtime/presence.py; issue 33). The row
`magnitudes` is the detector before issue 33, on level-normalised magnitudes. The installer also marks where the door swings
(`presence_ignore_areas_m`, here the scenario's door sweep); the other rows show the detector
without that area, and left to learn the room by itself. The detector is runtime/presence.py, the
very code the gateway runs per superframe.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from shapely.geometry import Polygon

from pcc.constants import LINKS
from pcc.runtime.presence import Background, PresenceSettings, area_taps, detect, presence_metrics
from pcc.simulator import load_scenario, simulate_recording

pytestmark = pytest.mark.slow

CASES = [("P1", 4, 41), ("P1", 6, 43), ("P2", 4, 42), ("P2", 7, 44)]
MINUTES = 5.0
#: (empty room, door area declared): "measured" residual background, "magnitudes" the same capture
#: without FP_INDEX (the detector before issue 33), "learnt" no background (learns on residuals, as the gateway does)
MODES = [("measured", True), ("measured", False), ("magnitudes", True), ("learnt", True)]
#: (scenario, the least share of seconds right with the door declared)
ROOMS = [("office", 0.985), ("office-lively", 0.97)]


def door_taps(scenario_name: str = "office", **kwargs) -> np.ndarray:
    scenario = load_scenario(scenario_name)
    node = lambda i: (scenario.node(i).x, scenario.node(i).y, scenario.node(i).z)  # noqa: E731
    ends = [(node(int(a)), node(int(b))) for a, b in (link.split("-") for link in LINKS)]
    return area_taps([Polygon(scenario.door.swept_area())], ends, n_taps=90, first_path_tap=5, **kwargs)


@pytest.mark.parametrize(("room", "least_right"), ROOMS)
def test_presence_on_unseen_sessions(room, least_right):
    settings, residual = PresenceSettings(), PresenceSettings.for_residual()
    ignore = door_taps(room)
    rows, totals = [], {}
    recordings = {}
    for person, session, seed in CASES:
        walk = simulate_recording(room, person, minutes=MINUTES, seed=seed, pdr=False, session=session,
                                  absent_fraction=0.35)
        empty = simulate_recording(room, None, minutes=10 / 60, seed=seed + 100, pdr=False, session=session)
        recordings[person, session] = walk, {
            "measured": Background.fit(empty.cir, settings.window_frames, fp_index=empty.extras["fp_index"]),
            "magnitudes": Background.fit(empty.cir, settings.window_frames), "learnt": None}
    for how, declared in MODES:
        total = totals[how, declared] = {"seconds": 0, "right": 0.0, "changes": 0, "detected": 0, "missed": 0,
                                         "delays": [], "decided_right": 0.0, "unknown_s": 0}
        for person, session, _ in CASES:
            walk, backgrounds = recordings[person, session]
            t0 = time.perf_counter()
            # "learnt": the gateway's detector, its constants its own (residual ones once it sees FP_INDEX)
            chosen = {"measured": residual, "magnitudes": settings, "learnt": None}[how]
            known = np.zeros(len(walk.cir), bool)
            present, _ = detect(walk.cir, backgrounds[how], chosen, ignore=ignore if declared else None,
                                fp_index=walk.extras["fp_index"], known_out=known)
            us = (time.perf_counter() - t0) / len(walk.cir) * 1e6
            m = presence_metrics(walk.present, present)
            # as the gateway reports it: the seconds it did not know (null) left out, and counted
            decided = presence_metrics(walk.present, present, known=known)
            total["decided_right"] += decided["seconds_right"] * (decided["seconds"] - decided["unknown_s"])
            total["unknown_s"] += decided["unknown_s"]
            rows.append((person, session, how, declared, m, us))
            total["seconds"] += m["seconds"]
            total["right"] += m["seconds_right"] * m["seconds"]
            total["changes"] += m["true_changes"]
            total["detected"] += m["detected_changes"]
            total["missed"] += m["missed_changes"]
            total["delays"] += [d for d in m["delays_s"] if d is not None]
    print("\n| person | session | empty room | door area | seconds right | entries+exits (true / detected / missed) | "
          "delay median / max (s) | us per superframe |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for person, session, how, declared, m, us in rows:
        d = [x for x in m["delays_s"] if x is not None]
        print(f"| {person} | {session} | {how} | {'declared' if declared else 'none'} | {100 * m['seconds_right']:.1f} % | "
              f"{m['true_changes']} / {m['detected_changes']} / {m['missed_changes']} | "
              f"{np.median(d) if d else float('nan'):.2f} / {max(d) if d else float('nan'):.2f} | {us:.0f} |")
    for (how, declared), t in totals.items():
        print(f"{room}: {how} empty room, door area {'declared' if declared else 'none'}: {100 * t['right'] / t['seconds']:.2f} % "
              f"of {t['seconds']} s right; {t['changes']} changes, {t['detected']} detected, {t['missed']} missed; "
              f"delay median {np.median(t['delays']):.2f} s, max {max(t['delays']):.2f} s; "
              f"{100 * t['decided_right'] / max(t['seconds'] - t['unknown_s'], 1):.2f} % of the "
              f"{t['seconds'] - t['unknown_s']} s it decided ({t['unknown_s']} s not known)")
    for spread in (1, 3):  # how much the widening by the pulse (2 taps) matters
        ignore_spread = door_taps(room, spread_taps=spread)
        right = seconds = 0
        for walk, backgrounds in recordings.values():
            m = presence_metrics(walk.present, detect(walk.cir, backgrounds["measured"], residual, ignore=ignore_spread,
                                                      fp_index=walk.extras["fp_index"])[0])
            right, seconds = right + m["seconds_right"] * m["seconds"], seconds + m["seconds"]
        print(f"{room}: measured empty room, door area declared, widened {spread} taps instead of 2: "
              f"{100 * right / seconds:.2f} % right")
    # Measured 99.33 % with the door declared before issue 33 (96.2 % before areas and learnt taps
    # existed); the target was 99 %, held to half a point; at the lively end issue 33 asks 97 %.
    headline = totals["measured", True]
    assert headline["right"] / headline["seconds"] >= least_right
    assert np.median(headline["delays"]) <= 0.5 and headline["missed"] <= 2
    assert max(headline["delays"]) <= 1.0
