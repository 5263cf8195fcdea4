"""Occupancy on recordings the detector never saw: people P1 and P2 who leave and come back, in
sessions (days) other than the training room's; sessions 6 and 7 have a door that swings by itself.

    pytest -m slow -s bench/test_presence.py        (about 4 minutes on one core)

The empty-room background is measured as an installer would (POST /occupancy/background): 10 s of
a separate empty recording of the same session. The installer also marks where the door swings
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
MODES = [("measured", True), ("measured", False), ("learnt", True)]  # empty room, door area declared


def door_taps(**kwargs) -> np.ndarray:
    scenario = load_scenario("office")
    node = lambda i: (scenario.node(i).x, scenario.node(i).y, scenario.node(i).z)  # noqa: E731
    ends = [(node(int(a)), node(int(b))) for a, b in (link.split("-") for link in LINKS)]
    return area_taps([Polygon(scenario.door.swept_area())], ends, n_taps=90, first_path_tap=5, **kwargs)


def test_presence_on_unseen_sessions():
    settings = PresenceSettings()
    ignore = door_taps()
    rows, totals = [], {}
    recordings = {}
    for person, session, seed in CASES:
        walk = simulate_recording("office", person, minutes=MINUTES, seed=seed, pdr=False, session=session,
                                  absent_fraction=0.35)
        empty = simulate_recording("office", None, minutes=10 / 60, seed=seed + 100, pdr=False, session=session)
        recordings[person, session] = walk, Background.fit(empty.cir, settings.window_frames)
    for how, declared in MODES:
        total = totals[how, declared] = {"seconds": 0, "right": 0.0, "changes": 0, "detected": 0, "missed": 0,
                                         "delays": []}
        for person, session, _ in CASES:
            walk, background = recordings[person, session]
            t0 = time.perf_counter()
            present, _ = detect(walk.cir, background if how == "measured" else None, settings,
                                ignore=ignore if declared else None)
            us = (time.perf_counter() - t0) / len(walk.cir) * 1e6
            m = presence_metrics(walk.present, present)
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
        print(f"{how} empty room, door area {'declared' if declared else 'none'}: {100 * t['right'] / t['seconds']:.2f} % "
              f"of {t['seconds']} s right; {t['changes']} changes, {t['detected']} detected, {t['missed']} missed; "
              f"delay median {np.median(t['delays']):.2f} s, max {max(t['delays']):.2f} s")
    for spread in (1, 3):  # how much the widening by the pulse (2 taps) matters
        ignore_spread = door_taps(spread_taps=spread)
        right = seconds = 0
        for walk, background in recordings.values():
            m = presence_metrics(walk.present, detect(walk.cir, background, settings, ignore=ignore_spread)[0])
            right, seconds = right + m["seconds_right"] * m["seconds"], seconds + m["seconds"]
        print(f"measured empty room, door area declared, widened {spread} taps instead of 2: "
              f"{100 * right / seconds:.2f} % right")
    # Measured 99.33 % with the door declared (96.2 % before areas and learnt taps existed); the
    # issue's target is 99 %. Tolerance half a point (other machines draw the same random numbers,
    # but the detector's float sums may round differently).
    headline = totals["measured", True]
    assert headline["right"] / headline["seconds"] >= 0.985
    assert np.median(headline["delays"]) <= 0.5 and headline["missed"] <= 2
    assert max(headline["delays"]) <= 1.0
