"""Presence through the real gateway pipeline: a simulated minute in a room the model never saw
(session 2), empty for its first 19.5 s, then the walker comes, leaves at 32.5 s and comes back at
58 s (seed 19), replayed through ring buffer, inference and positions by `pcc replay`.

The shipped chart subtracts the room's empty room (complex_residual): with the training day's
it is lost on another day (about 2 m); with this room's, captured or learnt by the gateway while
the room is empty, it holds there (docs/results.md: at most 0.35 m on unseen days)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.support.procs import run_pcc

REPO = Path(__file__).resolve().parents[3]


def pcc(*args: str):
    return run_pcc(*args, timeout=300)


@pytest.fixture(scope="module")
def walk_with_empty_interval(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("presence") / "p1-absences.h5"
    r = pcc("simulate", "--out", str(path), "--person", "P1", "--minutes", "1", "--seed", "19", "--session", "2",
            "--absent-fraction", "0.4", "--no-pdr", "--quiet")
    assert r.returncode == 0, r.stderr
    return path


def test_occupancy_through_the_gateway_with_a_measured_empty_room(walk_with_empty_interval):
    r = pcc("replay", str(walk_with_empty_interval), "--speed", "max", "--quiet", "--empty-room-s", "10")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    changes = summary["presence_changes"]
    # the capture's 10 s are not known (they are checked first), then an empty room (a residual
    # background needs that long: from 5 s its spread comes out too small and the room flaps)
    assert summary["presence_unknown_s"] <= 10 and summary["presence_relearns"] == 0, summary
    assert changes["true"] == 3 and changes["missed"] == 0, summary
    # no flapping once the room is known; learning while the capture runs may say occupied for a
    # moment in the (issue 33) livelier office, one change each way at most
    assert changes["detected"] <= changes["true"] + 2, summary
    assert changes["max_delay_s"] <= 1.0, summary
    assert summary["presence_seconds_right"] >= 0.97, summary
    # the room is empty for 45 of the 60 s (the 10 s capture included): those frames cost no chart
    assert 0.70 * summary["frames"] <= summary["uncharted"] <= 0.80 * summary["frames"], summary
    # captured with the presence background, then kept up to date while empty
    assert summary["chart_background"] in ("captured", "learnt") and summary["mae_m"] <= 0.35, summary


@pytest.fixture(scope="module")
def still_walk_with_empty_interval(tmp_path_factory) -> Path:
    """The same minute in a still room (liveliness 0): a lively one never looks static to a
    detector without an empty room, which then says occupied throughout (runtime/presence.py)."""
    path = tmp_path_factory.mktemp("presence") / "p1-absences-still.h5"
    r = pcc("simulate", "--out", str(path), "--person", "P1", "--minutes", "1", "--seed", "19", "--session", "2",
            "--absent-fraction", "0.4", "--no-pdr", "--quiet", "--liveliness", "0")
    assert r.returncode == 0, r.stderr
    return path


def test_without_an_empty_room_the_detector_learns_the_first_static_spell(still_walk_with_empty_interval):
    r = pcc("replay", str(still_walk_with_empty_interval), "--speed", "max", "--quiet")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    # the first seconds are not known (`present` null, never occupied) until the room is learnt
    assert 4 <= summary["presence_unknown_s"] <= 12 and summary["presence_relearns"] == 0, summary
    assert summary["presence_seconds_right"] >= 0.97, summary
    assert summary["presence_changes"]["max_delay_s"] <= 1.0, summary
    assert summary["presence_changes"]["detected"] == summary["presence_changes"]["true"], summary
    # the chart's empty room is learnt in the empty seconds after presence learnt its own
    assert summary["chart_background"] == "learnt" and summary["mae_m"] <= 0.35, summary


def test_a_recording_without_fp_index_is_refused_for_the_shipped_model(walk_with_empty_interval, tmp_path):
    import h5py

    bare = tmp_path / "no-fp-index.h5"
    bare.write_bytes(walk_with_empty_interval.read_bytes())
    with h5py.File(bare, "a") as f:
        del f["fp_index"]
    r = pcc("replay", str(bare), "--speed", "max", "--quiet")
    assert r.returncode == 2 and "FP_INDEX" in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("seed", [4, 11])
def test_a_fresh_empty_office_stays_empty_once_learnt(seed, tmp_path):
    """A gateway started in an empty office with no empty room kept (as the Home Assistant test
    starts one), through `pcc replay`'s pipeline: not known, then learnt, then never a person over
    2 minutes. In these two rooms the empty room learnt from 10 s of stillness read the room's slow
    motions as someone once each (0.35-0.45 s, 1.5 s after learning) until its reference followed
    the room as a plain mean of its first minute (docs/presence.md "Learning from 10 s")."""
    import asyncio

    from pcc.dataset import write_recording
    from pcc.gateway.replay_cli import replay_recording
    from pcc.simulator import simulate_recording

    path = tmp_path / "empty.h5"
    write_recording(path, simulate_recording("office", None, minutes=2.0, seed=seed, pdr=False))
    present: dict[int, bool | None] = {}
    asyncio.run(replay_recording(path, None, None, presence_out=present))
    said = [present[seq] for seq in sorted(present)]
    assert True not in said and said[-1] is False, [seq for seq in sorted(present) if present[seq]][:5]
    assert said.index(False) <= 14 * 40  # learnt after 10 s of stillness (and the noise measured first)
