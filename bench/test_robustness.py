"""The shipped model in a changed room, one kind of change at a time (make bench).

For models/pretrained (the shipped recipe, models/README.md "Robustness") prints, for test people
P1 and P2 (seeds 1 and 2, never seen in training): MAE and CE90 in the training room (session 0)
and after each kind of change (`pcc.models.robustness.CHANGE_KINDS`: the metal cabinet moved 0.3 m,
the door opened to 60 degrees, node gains +-1 dB, another person walking, a whole drawn day) and
on the drawn days 1-4 (issue 12's unseen-day targets), with
the model's own transform and after an affine refit on k = 3, 5, 10, 20 reference points of the
test recording (the gateway's POST /calibrate with k new points). The shipped model
(complex_residual) subtracts each test room's own empty room, one simulated minute of it, as the
gateway does once it has captured or learnt it; the last column is the same model with the
training day's background instead (a gateway that has not yet seen the room empty). Recordings
of ROBUST_TEST_MINUTES (3) minutes, cached in ROBUST_WORK (build/robust/recordings). About 5
minutes on two shared cores. ROBUST_SCENARIO=office-lively runs the same rows in the lively office
(issue 33: its own recordings, under ROBUST_WORK/office-lively; the model is the same unless
ROBUST_MODEL names another model directory, e.g. one `make model SCENARIO=office-lively SHIP=0` trained).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
UNSEEN_DAYS = (1, 2, 3, 4)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_shipped_model_after_each_kind_of_change():
    from pcc.models.robustness import (
        CHANGE_KINDS,
        REFIT_POINTS,
        refit_scores,
        simulate_change,
        simulate_empty_room,
    )

    minutes = float(os.environ.get("ROBUST_TEST_MINUTES", "3"))
    base = os.environ.get("ROBUST_SCENARIO", "office")
    work = Path(os.environ.get("ROBUST_WORK", REPO / "build/robust/recordings"))
    if base != "office":
        work = work / base
    model = Path(os.environ.get("ROBUST_MODEL", REPO / "models" / "pretrained"))  # another model dir to test
    rows = {}
    # each kind of change alone, then the drawn days 1-4 (issue 12's targets: MAE at most 0.35 m
    # and 1.25 times the same room's on days the training never saw)
    for kind, session in [(None, 0), *((k, 0) for k in CHANGE_KINDS), *((None, s) for s in UNSEEN_DAYS)]:
        label = kind or ("same room" if session == 0 else f"day {session}")
        empty = simulate_empty_room(work / f"empty-{kind or f's{session}'}.h5", kind, session=session, base=base)
        for person, seed in (("P1", 1), ("P2", 2)):
            name = f"{person}-{kind or f's{session}'}"
            path = simulate_change(work / f"{name}-{minutes:g}min.h5", kind, person, minutes, seed, session=session, base=base)
            rows[(label, person)] = s = refit_scores(model, path, REFIT_POINTS, empty_room=empty)
            s["training day's background"] = refit_scores(model, path, (), empty_room=None)["model"]
    cols = ["model", *(f"k={k}" for k in REFIT_POINTS), "training day's background"]
    print(f"\nshipped model {model}, {base}, {minutes:g}-minute test recordings; MAE / CE90 (m)")
    print("| room | person | model's transform | " + " | ".join(f"refit on {k} points" for k in REFIT_POINTS)
          + " | model's transform, training day's empty room |")
    print("| --- " * (2 + len(cols)) + "|")
    for (kind, person), s in rows.items():
        print(f"| {kind} | {person} | " + " | ".join(f"{s[c]['mae_m']:.3f} / {s[c]['ce90_m']:.3f}" for c in cols) + " |")
    print(json.dumps({f"{k}/{p}": s for (k, p), s in rows.items()}))
    same = [rows[("same room", p)]["model"]["mae_m"] for p in ("P1", "P2")]
    assert all(0 < m < 1.0 for m in same)  # the shipped model works in its own room
    for person, same_mae in zip(("P1", "P2"), same, strict=True):
        days = np.mean([rows[(f"day {d}", person)]["model"]["mae_m"] for d in UNSEEN_DAYS])
        print(f"{person}: unseen days mean MAE {days:.3f} m, {days / same_mae:.2f} x the same room's {same_mae:.3f} m "
              "(targets: at most 0.35 m and 1.25 x)")
        assert days <= 0.35  # issue 12's target, and issue 33's at the lively end
    for s in rows.values():  # 20 new points never make it worse than 3
        assert s["k=20"]["mae_m"] <= s["k=3"]["mae_m"] + 0.05
