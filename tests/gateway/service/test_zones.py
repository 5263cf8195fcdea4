"""Zone geometry checks and the enter/exit hysteresis rule (gateway/service/zones/geometry.py docstring)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcc.gateway.service.zones.geometry import Zone, ZoneError, ZoneTracker, check_zone, room_polygon

ROOM = room_polygon(11.0, 8.0)
SQUARE = [[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]]


@pytest.mark.parametrize(("points", "needle"), [
    ([[2, 2], [4, 4], [4, 2], [2, 4]], "self-intersecting polygon"),
    ([[1, 1], [2, 1], [2, 2], [1, 2], [1, 1], [1.5, 1.5]], "self-intersecting polygon"),
    ([[1, 1], [2, 2], [3, 3]], "degenerate polygon, its vertices lie on one line"),
    ([[1, 1], [2, 2], [1, 1]], "degenerate polygon, it has 2 distinct vertices"),
    ([[1, 1], [2, 1]], "degenerate polygon"),
    ([[1, 1], [math.nan, 1], [2, 2]], "vertex 1 is not finite"),
    ([[1, 1], [2, math.inf], [2, 2]], "vertex 1 is not finite"),
    ([[1, 1], [2, 1, 0], [2, 2]], "vertex 1 has 3 coordinates"),
    ([[10, 6], [12, 6], [12, 7], [10, 7]], "of the zone lie outside the room (x 0..11 m, y 0..8 m)"),
    ([[-1, -1], [1, -1], [1, 1], [-1, 1]], "3 m^2 of the zone lie outside the room"),
])
def test_bad_polygons_are_refused_with_the_reason(points, needle):
    with pytest.raises(ZoneError) as exc:
        check_zone("desk", points, room=ROOM)
    assert needle in str(exc.value)


def test_names_margins_and_dwell_are_checked():
    with pytest.raises(ZoneError, match="exists already"):
        check_zone(" Desk ", SQUARE, room=ROOM, other_names=["sofa", "desk"])
    with pytest.raises(ZoneError, match="non-empty name"):
        check_zone("  ", SQUARE, room=ROOM)
    with pytest.raises(ZoneError, match="margin_m: must be a finite number"):
        check_zone("desk", SQUARE, room=ROOM, margin_m=math.nan)
    with pytest.raises(ZoneError, match="dwell_s: must be a finite number"):
        check_zone("desk", SQUARE, room=ROOM, dwell_s=-1)
    with pytest.raises(ZoneError, match="narrower than twice its margin"):
        check_zone("strip", [[1, 1], [1.3, 1], [1.3, 5], [1, 5]], room=ROOM, margin_m=0.2)


def test_good_polygons_pass_including_a_zone_on_the_room_edge_and_a_closed_ring():
    assert check_zone("desk", SQUARE, room=ROOM).area == pytest.approx(4.0)
    assert check_zone("corner", [[0, 0], [2, 0], [2, 2], [0, 2], [0, 0]], room=ROOM).area == pytest.approx(4.0)
    assert check_zone("L", [[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]], room=ROOM).area == pytest.approx(5.0)
    assert check_zone("anywhere", [[-5, -5], [50, -5], [50, 50]], room=None).area > 0
    assert check_zone("desk", SQUARE, room=ROOM, other_names=["sofa"]).is_valid


def _run(tracker: ZoneTracker, path: list[tuple[float, tuple[float, float] | None]]):
    events = []
    for t, xy in path:
        events += tracker.update(t, xy)[1]
    return events


def _steps(t0: float, xy, seconds: float, rate_hz: float = 40.0):
    n = int(round(seconds * rate_hz))
    return [(t0 + i / rate_hz, xy) for i in range(n)]


def test_enter_needs_margin_inside_for_the_dwell_time():
    zone = Zone.build(7, "desk", SQUARE, margin_m=0.3, dwell_s=1.0)
    tracker = ZoneTracker([zone])
    # 0.1 m inside the edge (in the band) for 5 s: never counted
    assert _run(tracker, _steps(0.0, (2.1, 3.0), 5.0)) == []
    # 0.5 m inside for 0.9 s, broken by one band position, then 0.9 s again: still nothing
    path = _steps(5.0, (2.5, 3.0), 0.9) + [(5.9, (2.1, 3.0))] + _steps(5.925, (2.5, 3.0), 0.9)
    assert _run(tracker, path) == []
    # back in the band, then a run of 1 s: enter, at the superframe that completes the run
    events = _run(tracker, [(9.975, (2.1, 3.0))] + _steps(10.0, (2.5, 3.0), 1.2))
    assert [(e.zone, e.name, e.event) for e in events] == [(7, "desk", "enter")]
    assert events[0].t == pytest.approx(11.0)
    assert events[0].to_message() == {"type": "zone", "zone": 7, "name": "desk", "event": "enter", "t": events[0].t}
    assert tracker.occupancy() == {7: True}


def test_exit_needs_margin_outside_for_the_dwell_time_and_no_position_counts_as_outside():
    zone = Zone.build(1, "desk", SQUARE, margin_m=0.3, dwell_s=0.5)
    tracker = ZoneTracker([zone])
    _run(tracker, _steps(0.0, (3.0, 3.0), 1.0))
    assert tracker.occupancy() == {1: True}
    # 0.2 m outside (within the margin) for 3 s: still occupied, and the position says so
    assert _run(tracker, _steps(1.0, (1.8, 3.0), 3.0)) == []
    assert tracker.update(4.0, (1.8, 3.0))[0] == [1]
    # 0.4 m outside: exit after 0.5 s
    events = _run(tracker, _steps(4.025, (1.6, 3.0), 1.0))
    assert [(e.event, round(e.t, 3)) for e in events] == [("exit", 4.525)]
    # back in, then the person is gone (no coordinates): exit after the dwell as well
    _run(tracker, _steps(6.0, (3.0, 3.0), 1.0))
    events = _run(tracker, _steps(7.0, None, 1.0))
    assert [(e.event, round(e.t, 3)) for e in events] == [("exit", 7.5)]
    assert tracker.update(8.0, None) == ([], [])


def test_two_or_more_people_hold_every_zone_then_the_rule_resumes():
    desk = Zone.build(1, "desk", SQUARE, margin_m=0.3, dwell_s=0.5)
    sofa = Zone.build(2, "sofa", [[6, 2], [8, 2], [8, 4], [6, 4]], margin_m=0.3, dwell_s=0.5)
    tracker = ZoneTracker([desk, sofa])
    _run(tracker, _steps(0.0, (3.0, 3.0), 1.0))
    assert tracker.occupancy() == {1: True, 2: False}
    # a run towards the sofa has begun when the second person comes in ...
    _run(tracker, _steps(1.0, (7.0, 3.0), 0.3))
    # ... then two people for 5 s: no event, no state changes, every zone unknown
    held = [tracker.update(t, None, held=True) for t, _ in _steps(1.3, None, 5.0)]
    assert all(h == (None, []) for h in held) and tracker.occupancy() == {1: None, 2: None}
    # one person again, at the sofa: the run starts afresh there (the desk exits after its dwell)
    events = _run(tracker, _steps(6.3, (7.0, 3.0), 0.45))
    assert events == [] and tracker.occupancy() == {1: True, 2: False}
    events = _run(tracker, _steps(6.75, (7.0, 3.0), 0.2))
    assert sorted((e.zone, e.event) for e in events) == [(1, "exit"), (2, "enter")]


def test_zero_margin_and_dwell_is_the_plain_polygon_test():
    tracker = ZoneTracker([Zone.build(1, "desk", SQUARE, margin_m=0.0, dwell_s=0.0)])
    path = [(0.0, (1.99, 3.0)), (0.025, (2.01, 3.0)), (0.05, (1.99, 3.0)), (0.075, (2.01, 3.0))]
    assert [(e.event, e.t) for e in _run(tracker, path)] == [("enter", 0.025), ("exit", 0.05), ("enter", 0.075)]


def test_zones_change_between_updates_state_follows_the_id():
    desk = Zone.build(1, "desk", SQUARE, margin_m=0.0, dwell_s=0.0)
    sofa = Zone.build(2, "sofa", [[6, 2], [8, 2], [8, 4], [6, 4]], margin_m=0.0, dwell_s=0.0)
    tracker = ZoneTracker([desk, sofa])
    assert tracker.update(0.0, (3.0, 3.0))[0] == [1]
    # the desk grows (same id): still occupied, no new event; the sofa goes away
    tracker.set_zones([Zone.build(1, "desk", [[1, 1], [5, 1], [5, 5], [1, 5]], margin_m=0.0, dwell_s=0.0)])
    assert tracker.update(0.025, (4.5, 3.0)) == ([1], [])
    assert tracker.occupancy() == {1: True}


def _hysteresis_events(path_t, path_xy, zone):
    tracker = ZoneTracker([zone])
    return [e for t, xy in zip(path_t, path_xy, strict=True) for e in tracker.update(float(t), (float(xy[0]), float(xy[1])))[1]]


def test_on_a_noisy_estimate_of_the_true_path_the_events_follow_the_truth():
    """The simulator's walk (person P1) as truth; the estimate is the truth plus a slowly varying
    error of 0.2 m sd, like the calibrated chart's. The raw polygon test flickers on it; with the
    hysteresis the events match the truth's own events one to one, within a second."""
    from pcc.simulator import load_person, load_scenario
    from pcc.simulator.motion import Walker

    scenario = load_scenario("office")
    walk = Walker(scenario.zone, load_person("P1"), rate_hz=40.0, seed=5).next(40 * 240)
    rng = np.random.default_rng(1)
    alpha = math.exp(-1 / (40 * 0.5))  # AR(1) error with a 0.5 s correlation time
    err = np.zeros((len(walk.t_s), 2))
    drive = rng.normal(0, 0.2 * math.sqrt(1 - alpha**2), err.shape)
    for i in range(1, len(err)):
        err[i] = alpha * err[i - 1] + drive[i]
    estimate = walk.position + err
    left_half = [[3.4, 1.8], [5.9, 1.8], [5.9, 5.8], [3.4, 5.8]]  # the walking zone's left half
    zone = Zone.build(3, "left", left_half, margin_m=0.3, dwell_s=1.0)
    truth_events = _hysteresis_events(walk.t_s, walk.position, zone)
    estimate_events = _hysteresis_events(walk.t_s, estimate, zone)
    raw_events = _hysteresis_events(walk.t_s, estimate, Zone.build(3, "left", left_half, margin_m=0, dwell_s=0))
    print(f"events on the true path {len(truth_events)}, on the estimate {len(estimate_events)} with the hysteresis, "
          f"{len(raw_events)} without")
    assert len(truth_events) >= 6, "the walk should cross the zone's edge a few times in 4 minutes"
    assert len(raw_events) > 2 * len(truth_events), "without hysteresis the noisy estimate flickers"

    def matched(a, b):
        return sum(any(x.event == y.event and abs(x.t - y.t) <= 1.0 for y in b) for x in a)

    assert matched(truth_events, estimate_events) >= 0.9 * len(truth_events)
    assert matched(estimate_events, truth_events) >= 0.9 * len(estimate_events)
    assert abs(len(estimate_events) - len(truth_events)) <= max(1, len(truth_events) // 10)
