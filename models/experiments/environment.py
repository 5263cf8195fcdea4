"""`pcc experiment environment`: accuracy when the room at test time is not the room of training.

The models are trained in session 0 (the reference room, every other experiment's P0). P1 and P2
are then recorded in sessions 1 .. N: seeded days of the same room in which the simulator jitters
the clutter, moves, removes or adds objects, opens or closes the door and shifts the nodes' gains
(`simulate_recording(..., session=N)`; the changes are the recording's `environment` attribute, a
JSON list of records with a `kind`). Two tables:

* each session with all of its changes at once;
* each kind of change alone: a scenario that names only that session's changes of that kind
  (the scenario's `changes`, applied in session 0), so the walk, the noise and everything else
  stay those of the reference recording and the figure is that change's own cost.

Sessions come with the simulator issue (11); a simulator without them is refused with one line.
"""

from __future__ import annotations

import inspect
import json
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pcc.errors import UserError
from pcc.models.experiments import plots
from pcc.models.experiments.runner import SCENARIO, SEEDS, TEST_PEOPLE, Table, Workspace

SESSIONS: tuple[int, ...] = (1, 2, 3, 4)


def sessions_supported() -> bool:
    from pcc.simulator.recording import simulate_recording

    return "session" in inspect.signature(simulate_recording).parameters


def change_kind(change) -> str:
    """The kind of one entry of `environment` (its `kind` field; a bare string is its own kind)."""
    if isinstance(change, dict):
        return str(change.get("kind", "?"))
    return str(change)


def describe_change(change) -> str:
    if isinstance(change, dict):
        rest = {k: v for k, v in change.items() if k != "kind" and v is not None}
        return change_kind(change) + (" " + ", ".join(f"{k}={v}" for k, v in rest.items()) if rest else "")
    return str(change)


def describe_changes(changes: list) -> str:
    """One cell: each kind's changes, or their count where a kind has many (node gains, one per node)."""
    by_kind: dict[str, list] = defaultdict(list)
    for c in changes:
        by_kind[change_kind(c)].append(c)
    parts = [f"{kind} x{len(cs)}" if len(cs) > 2 else "; ".join(describe_change(c) for c in cs)
             for kind, cs in by_kind.items()]
    return "; ".join(parts)


def environment_of(path: Path) -> list:
    from pcc.dataset import read_meta

    raw = read_meta(path).extra.get("environment", "[]")
    try:
        changes = json.loads(raw) if isinstance(raw, str) else list(raw)
    except (TypeError, ValueError):
        changes = [str(raw)]
    return changes if isinstance(changes, list) else [changes]


def _recording(ws: Workspace, person: str, minutes: float, stem: str, scenario, session: int) -> Path:
    from pcc.dataset import write_recording
    from pcc.simulator.recording import simulate_recording

    seed = SEEDS[person]
    return ws.make_recording(f"{person}-{minutes:g}min-seed{seed}-{stem}", lambda p: write_recording(
        p, simulate_recording(scenario, person, minutes=minutes, seed=seed, session=session)))


def only_these_changes(changes: list) -> object:
    """The office scenario naming exactly `changes` itself (validated, so each is a typed change)."""
    from pcc.simulator.config import Scenario, load_scenario

    return Scenario.model_validate({**load_scenario(SCENARIO).model_dump(), "changes": changes})


def check() -> None:
    """Refuse, before anything is simulated, on a simulator without sessions."""
    if not sessions_supported():
        raise UserError("experiment environment needs simulator sessions (simulate_recording(..., session=N), "
                        "the simulator issue 11), which this simulator does not have yet")


def run(ws: Workspace, sessions: Sequence[int] = SESSIONS) -> dict:
    check()
    sessions = [s for s in sessions if s != 0]
    people = dict(zip(TEST_PEOPLE, ws.recipe.test_minutes, strict=True))
    ws.plan(3 + 2 + 2 * len(sessions), "experiment environment")  # kinds alone add steps as they are found
    tests0 = ws.test_recordings()
    ws.train_recording()
    models = {m: ws.standard_model(m, window_s=10.0) for m in ("pcc", "fp")}

    def scores(tests: dict[str, Path]) -> dict:
        return {m: ws.scores(model, tests) for m, model in models.items()}

    def cells(sc: dict) -> list:
        return [sc[m][p][k] for m in ("pcc", "fp") for p in TEST_PEOPLE for k in ("mae_m", "ce90_m")]

    base = scores(tests0)
    session_rows = [[0, "none (reference room)", *cells(base)]]
    alone: dict[str, list[dict]] = defaultdict(list)  # kind -> scores of that kind alone, one per session
    all_changes: list[dict] = []
    for s in sessions:
        tests = {p: _recording(ws, p, m, f"session{s}", SCENARIO, s) for p, m in people.items()}
        changes = environment_of(tests["P1"])
        sc = scores(tests)
        all_changes.append(sc)
        session_rows.append([s, describe_changes(changes), *cells(sc)])
        for kind in sorted({change_kind(c) for c in changes}):
            scenario = only_these_changes([c for c in changes if change_kind(c) == kind])
            ws.plan_more(len(people))
            alone[kind].append(scores({p: _recording(ws, p, m, f"session{s}-only-{kind}", scenario, 0)
                                       for p, m in people.items()}))
    columns = ["session", "changes", *(f"{m} {p} {k}" for m in ("PCC", "fp") for p in TEST_PEOPLE for k in ("MAE", "CE90"))]
    ws.write_table("environment-sessions", Table(
        "Accuracy in each session of the room, all of its changes at once (trained in session 0; metres)",
        columns, session_rows,
        notes=["Changes as the simulator lists them in the recording's `environment` attribute."]))

    def mean(runs: list[dict]) -> list:
        return [float(np.mean([r[m][p]["mae_m"] for r in runs])) for m in ("pcc", "fp") for p in TEST_PEOPLE]

    kind_rows = [["none (session 0)", 1, *mean([base])]]
    kind_rows += [[kind, len(runs), *mean(runs)] for kind, runs in sorted(alone.items())]
    if all_changes:
        kind_rows.append(["all of a session's changes", len(all_changes), *mean(all_changes)])
    ws.write_table("environment", Table(
        "Accuracy against each kind of session change alone (mean MAE over the sessions that draw it; metres)",
        ["change", "sessions", "PCC P1 MAE", "PCC P2 MAE", "fp P1 MAE", "fp P2 MAE"], kind_rows,
        notes=["A kind's row: the recording with only that session's changes of that kind (the scenario names them, "
               "session 0), the same walk and noise as session 0. The paper tests in its training room only."]))
    plots.bars(ws.plot_path("environment"), "MAE by kind of change alone (trained in session 0)", "MAE (m)",
               [r[0] for r in kind_rows],
               {f"{m} {p}": [r[2 + i] for r in kind_rows] for i, (m, p) in enumerate((m, p) for m in ("PCC", "fp")
                                                                                        for p in TEST_PEOPLE)})
    ws.close()
    return {"sessions": [0, *sessions], "pcc_p1_mae_m": [r[2] for r in session_rows],
            "kinds_pcc_p1_mae_m": {r[0]: r[2] for r in kind_rows}}
