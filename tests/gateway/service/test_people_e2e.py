"""The people count through the real gateway pipeline (docs/people.md): the shipped chart and count
model, a simulated minute in a room neither saw (session 3): 10 s empty (measured as the empty
room), then P1 walking alone, P2 (whom the count never saw either) coming in at about 20 s and
leaving at about 41 s (seed 18), replayed through ring buffer, presence, count, chart, positions
and zones by `pcc replay`'s code, every bus message kept."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from pcc.dataset import read_recording
from pcc.gateway.replay_cli import replay_recording
from pcc.gateway.service.events import OccupancyEvent, PositionEvent, ZoneEvent
from pcc.gateway.service.gateway import SHIPPED_MODEL_DIR, find_default_model
from tests.support.people import crowd_recording
from tests.support.require import require

EMPTY_S = 10.0
#: the whole walking zone (office: x 3.4-8.4, y 1.8-5.8): anyone walking is in it
ZONE = {"name": "floor", "polygon": [[3.3, 1.7], [8.5, 1.7], [8.5, 5.9], [3.3, 5.9]], "margin_m": 0.2, "dwell_s": 0.5}


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    model = find_default_model()
    require("shipped-model", model is not None and (SHIPPED_MODEL_DIR / "people.npz").is_file(),
            "models/pretrained/ with model.onnx and people.npz")
    path = crowd_recording(tmp_path_factory.mktemp("people") / "p1-p2.h5", "P1", "P2", session=3, seed=18,
                           minutes=0.75, empty_s=EMPTY_S, absent_fraction=0.0, others_absent_fraction=0.5)
    events: list = []
    summary = asyncio.run(replay_recording(Path(path), model, None, empty_room_s=EMPTY_S, zones=[ZONE], events=events))
    return read_recording(path), summary, events


def test_the_count_follows_who_is_in(replayed):
    rec, summary, events = replayed
    assert set(np.unique(rec.people)) == {0, 1, 2}
    positions = {e.position.seq: e for e in events if isinstance(e, PositionEvent)}
    said = np.array([-1 if positions[i].position.people is None else positions[i].position.people
                     for i in range(len(rec))])
    truth = rec.people
    settle = 1.5 * 40  # a change is reported within 1.5 s
    changes = np.flatnonzero(np.diff(truth.astype(int))) + 1
    near = np.zeros(len(truth), bool)
    for c in changes:
        near[c: c + int(settle)] = True
    away = ~near & (np.arange(len(truth)) > EMPTY_S * 40)
    assert np.mean(said[away] == truth[away]) >= 0.97, summary["people"]
    for c in changes[1:]:  # the walker's entry is presence's; then the other's entry and exit
        assert (said[c: c + int(settle)] == truth[c]).any(), (c, truth[c], said[c: c + int(settle)])
    p = summary["people"]
    assert p["seconds_right"]["2"] >= 0.9 and p["seconds_right"]["1"] >= 0.9 and p["missed"] == 0, p


def test_two_or_more_publish_no_position_and_hold_the_zones(replayed):
    rec, summary, events = replayed
    crowded = [e for e in events if isinstance(e, PositionEvent) and e.position.people == 2]
    assert len(crowded) > 10 * 40
    for e in crowded:
        m = e.to_message()
        assert m["x"] is None and m["y"] is None and m["chart"] is None and m["quality"] == 0.0
        assert m["present"] is True and m["people"] == 2 and m["people_score"] is not None and m["zones"] is None
    assert np.median([e.position.people_score for e in crowded]) > 1.3  # P(two or more) > 0.9: well above the entry threshold
    alone = [e.to_message() for e in events if isinstance(e, PositionEvent) and e.position.people == 1]
    assert sum(m["x"] is not None for m in alone) > 0.95 * len(alone)  # one person: tracked
    assert all(isinstance(m["zones"], list) for m in alone)
    # occupancy: pushed when the count changes, carrying it
    occ = [e for e in events if isinstance(e, OccupancyEvent)]
    counts = [o.people for o in occ]
    assert 2 in counts and counts[counts.index(2) + 1:].count(1) >= 1, counts
    assert all(o.to_message()["type"] == "occupancy" and "people" in o.to_message() for o in occ)
    # no zone event while two or more were in: enter/exit of individual positions are held
    t_two = [o.t for o in occ if o.people == 2]
    t_back = [o.t for o in occ if o.people == 1 and o.t > t_two[0]]
    zone_events = [e for e in events if isinstance(e, ZoneEvent)]
    assert zone_events and zone_events[0].event == "enter"
    assert not [z for z in zone_events if t_two[0] <= z.t < t_back[0]], zone_events
    # tracking resumes within a second or two of the other's leaving
    first_xy = next(e.position.t for e in events if isinstance(e, PositionEvent) and e.position.t > t_back[0]
                    and e.position.x is not None)
    assert first_xy - t_back[0] < 0.5
    assert summary["people"]["confident_any"] <= 0.1 and summary["people"]["one_coverage"] >= 0.9
