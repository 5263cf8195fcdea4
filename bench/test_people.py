"""The people count on recordings it never saw: people P1 and P2 (never simulated in its training),
coming and going (0, 1 and 2 in the room over time), in sessions (days) none of its training's.

    pytest -m slow -s bench/test_people.py        (about 15 minutes on one free core)

Each recording starts with 10 s of its session's empty room, measured as an installer would
(`--empty-room-s 10`: POST /occupancy/background), then 5 minutes of one labelled walker (absent 35 %
of the time) and another (absent 50 %), each with a mean absence of 30 s. Sessions 6 and 7 have
a door that swings by itself; the installer has declared where it swings (`presence_ignore_areas_m`,
which presence and the count leave out).

1. The count alone (`pcc.runtime.people.count_people` on the residual against the measured empty
   room, the truth's presence), with the entry threshold swept: what the classifier can do.
2. The whole gateway (`pcc replay`'s code: ring buffer, presence, the count, the chart, positions):
   seconds with the right count per true count, time to report a change, the two-people seconds
   with a confident position, the MAE where the labelled walker was alone; then the same
   recordings with the count switched off (today's gateway), and recordings of one person alone
   (no others) with the count on and off: "with one person, MAE within 0.02 m of today's".
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest

from pcc.dataset import read_recording
from pcc.gateway.replay_cli import replay_recording
from pcc.gateway.service.gateway import SHIPPED_MODEL_DIR, find_default_model
from pcc.models.people import door_taps, residuals
from pcc.runtime.background import align_reports, empty_room_background
from pcc.runtime.people import CountModel, PeopleSettings, count_metrics, count_people, pooled_seconds_right
from pcc.simulator import load_scenario
from tests.support.people import crowd_recording
from tests.support.require import require

pytestmark = pytest.mark.slow

#: (labelled walker, the other, session, seed); the seeds are none that chose the method (docs/people.md)
CASES = [("P1", "P2", 4, 61), ("P2", "P1", 5, 62), ("P1", "P2", 6, 63), ("P2", "P1", 7, 64), ("P1", "P2", 2, 65),
         ("P2", "P1", 3, 66)]
ALONE = [("P1", 4, 71), ("P2", 5, 72)]  # one person, no others
MINUTES = 5.0
EMPTY_S = 10.0
#: the installer declares where the door swings (`presence_ignore_areas_m`), as in bench/test_presence.py
DOOR_AREA = [load_scenario("office").door.swept_area()]


@pytest.fixture(scope="module")
def model_dir() -> Path:
    model = find_default_model()
    require("shipped-model", model is not None and (SHIPPED_MODEL_DIR / "people.npz").is_file(),
            "models/pretrained/ with model.onnx and people.npz")
    return model


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict:
    work = tmp_path_factory.mktemp("people")
    out = {}
    for person, other, session, seed in CASES:
        out[person, other, session] = crowd_recording(work / f"{person}{other}-s{session}.h5", person, other,
                                                      session=session, seed=seed, minutes=MINUTES, empty_s=EMPTY_S)
    for person, session, seed in ALONE:
        out[person, None, session] = crowd_recording(work / f"{person}-s{session}.h5", person, person, session=session,
                                                     seed=seed, minutes=MINUTES, empty_s=EMPTY_S, others=0)
    return out


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def test_count_alone_on_unseen_sessions_and_people(recordings, model_dir):
    model = CountModel.load(SHIPPED_MODEL_DIR / "people.npz")
    n0 = int(EMPTY_S * 40)
    cases = {k: v for k, v in recordings.items() if k[1] is not None}
    data = {}
    for key, path in cases.items():
        rec = read_recording(path)
        tap = rec.meta.first_path_tap
        bg = empty_room_background(align_reports(rec.cir[:n0], rec.extras["fp_index"][:n0], tap))
        data[key] = (residuals(rec.cir[n0:], rec.extras["fp_index"][n0:], bg, tap), rec.people[n0:])
    print("\n| enter probability | seconds right, 1 person | 2 people | 1 <-> 2 changes reported, median / max (s) |")
    print("| --- | --- | --- | --- |")
    rows = {}
    for p_enter in (0.3, 0.5, 0.7, 0.9):
        settings = PeopleSettings(enter_probability=p_enter, exit_probability=min(0.3, p_enter * 0.6))  # holds: the defaults
        delays, metrics = [], []
        for residual, people in data.values():
            said, _ = count_people(residual, people > 0, model, settings, ignored=door_taps())
            m = count_metrics(people, said)
            metrics.append(m)
            delays += [d for d, kind in zip(m["delays_s"], m["change_kinds"], strict=True) if d is not None and kind == "count"]
        rows[p_enter] = pooled_seconds_right(metrics)
        print(f"| {p_enter} | {_pct(rows[p_enter][1])} | {_pct(rows[p_enter][2])} | "
              f"{np.median(delays):.2f} / {max(delays):.2f} |")
    default = rows[PeopleSettings().enter_probability]
    assert default[1] >= 0.95 and default[2] >= 0.95, rows


def _replay(path: Path, model: Path, **kw) -> dict:
    return asyncio.run(replay_recording(path, model, None, empty_room_s=EMPTY_S, ignore_areas_m=DOOR_AREA, **kw))


def test_count_through_the_gateway(recordings, model_dir):
    print("\n| labelled / other | session | 0 people | 1 | 2 | changes (missed) | delay median / max (s) | "
          "1 <-> 2: changes, delay median / max (s) | 2-people seconds with a confident position | "
          "MAE alone (m), count on / off | one-person frames with a position |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    totals = {"right": {k: [0.0, 0] for k in "012"}, "missed": 0, "changes": 0, "two": [0.0, 0], "count_changes": 0,
              "count_delay_max": 0.0}
    maes = []
    for (person, other, session), path in recordings.items():
        on = _replay(path, model_dir)
        off = _replay(path, model_dir, people_counting=False)
        p, q = on["people"], off["people"]
        right = p["seconds_right"]
        print(f"| {person} / {other or '-'} | {session} | {_pct(right['0'])} | {_pct(right['1'])} | "
              f"{_pct(right['2'])} | {p['changes']} ({p['missed']}) | {p['delay_median_s']} / {p['delay_max_s']} | "
              f"{p['count_changes']}, {p['count_delay_median_s']} / {p['count_delay_max_s']} | "
              f"{_pct(p['confident_any'])} (off: {_pct(q['confident_any'])}) | {p.get('mae_one_m')} / "
              f"{q.get('mae_one_m')} | {_pct(p.get('one_coverage'))} |")
        totals["count_changes"] += p["count_changes"]
        totals["count_delay_max"] = max(totals["count_delay_max"], p["count_delay_max_s"] or 0.0)
        for k in "012":
            if right[k] is not None:
                known = p["seconds"][k] - p["unknown_s"][k]  # the seconds right are of the known ones
                totals["right"][k][0] += right[k] * known
                totals["right"][k][1] += known
        totals["changes"] += p["changes"]
        totals["missed"] += p["missed"]
        if p["confident_any"] is not None:
            totals["two"][0] += p["confident_any"] * p["seconds_two"]
            totals["two"][1] += p["seconds_two"]
        maes.append((other is None, p.get("mae_one_m"), q.get("mae_one_m"), p.get("n_one"), q.get("n_one")))
        print("  replay: " + json.dumps({"on": on, "off": off["people"]}))
    right = {k: v[0] / v[1] for k, v in totals["right"].items() if v[1]}
    two = totals["two"][0] / totals["two"][1]
    alone = [(a, b) for is_alone, a, b, _, _ in maes if is_alone]
    mixed = [(a, b, n) for is_alone, a, b, n, _ in maes if not is_alone]
    mae_alone_on = float(np.mean([a for a, _ in alone]))
    mae_alone_off = float(np.mean([b for _, b in alone]))
    mae_mixed_on = float(np.average([a for a, _, _ in mixed], weights=[n for _, _, n in mixed]))
    print(f"all: seconds right 0: {_pct(right['0'])}, 1: {_pct(right['1'])}, 2: {_pct(right['2'])}; "
          f"{totals['changes']} changes, {totals['missed']} missed ({totals['count_changes']} between one and two, "
          f"reported within {totals['count_delay_max']:.2f} s); two-people seconds with a confident position "
          f"{_pct(two)} of {totals['two'][1]} s; one person alone: MAE {mae_alone_on:.4f} m with the count, "
          f"{mae_alone_off:.4f} m without; where the labelled walker was alone in the mixed recordings: "
          f"{mae_mixed_on:.4f} m")
    assert right["0"] >= 0.95 and right["1"] >= 0.95 and right["2"] >= 0.95, right
    assert two <= 0.05, two
    assert abs(mae_alone_on - mae_alone_off) <= 0.02, (mae_alone_on, mae_alone_off)
