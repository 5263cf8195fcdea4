"""Zone events from a path, by the gateway's own rule, and how two lists of events match: for the
MQTT end-to-end test and bench/compare_served_mean.py, which score served zone events against the
truth's."""

from __future__ import annotations

from pcc.gateway.service.zones.geometry import Zone, ZoneTracker

MARGIN_M, DWELL_S = 0.3, 1.0
# the four quadrants of the office's walking zone (x 3.4-8.4 m, y 1.8-5.8 m): about 20 events a minute
QUADRANTS = [{"name": f"q{i}{j}", "polygon": [[x0, y0], [x0 + 2.5, y0], [x0 + 2.5, y0 + 2.0], [x0, y0 + 2.0]],
              "margin_m": MARGIN_M, "dwell_s": DWELL_S}
             for i, x0 in enumerate((3.4, 5.9)) for j, y0 in enumerate((1.8, 3.8))]


def rule_events(path, zones: list[dict], t_start: float, t_from: float, t_to: float) -> list[tuple[int, str, float]]:
    """The hysteresis applied to a path of (t, (x, y) or None) from `t_start` (when the gateway's
    tracker got the zones, all unoccupied) on; the events between `t_from` and `t_to`. Each zone
    dict carries its `id`."""
    tracker = ZoneTracker([Zone.build(z["id"], z["name"], z["polygon"], margin_m=z["margin_m"], dwell_s=z["dwell_s"])
                           for z in zones])
    events = []
    for t, xy in path:
        if t >= t_start:
            events += [(e.zone, e.event, e.t) for e in tracker.update(float(t), xy)[1] if t_from <= e.t <= t_to]
    return events


def matched(a, b, tolerance_s: float) -> int:
    """How many events of `a` have one of the same zone and kind in `b` within `tolerance_s`."""
    return sum(any(x[:2] == y[:2] and abs(x[2] - y[2]) <= tolerance_s for y in b) for x in a)
