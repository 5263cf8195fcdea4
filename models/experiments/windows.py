"""`pcc experiment windows`: the paper's Table I, PCC accuracy against the pair window, fp as the line to beat.

PCC on the full mesh is trained once per window length (the longest time span of a training pair,
`pcc train --window-s`) on P0 and scored on P1 and P2; the supervised baseline (`--method fp`) has
no window and is drawn as a reference line. The charts at 2, 10 and 40 s, coloured by true
position, are the paper's Fig. 3 and 4: short windows only see local structure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pcc.models.experiments import plots
from pcc.models.experiments.runner import Table, Workspace, epochs_done, score

WINDOWS_S: tuple[float, ...] = (1, 2, 3, 4, 5, 10, 20, 30, 40, 50, 60, 70)
CHART_WINDOWS_S: tuple[float, ...] = (2, 10, 40)

#: Table I of the paper: window (s) -> (P1 MAE, P1 CE90, P2 MAE, P2 CE90), metres
PAPER_TABLE_I: dict[float, tuple[float, float, float, float]] = {
    1: (1.76, 2.92, 6.90, 13.66), 2: (1.43, 2.11, 1.29, 2.21), 3: (0.35, 0.63, 0.30, 0.53),
    4: (0.30, 0.53, 0.28, 0.49), 5: (0.29, 0.51, 0.23, 0.41), 10: (0.28, 0.50, 0.24, 0.42),
    20: (0.29, 0.52, 0.28, 0.50), 30: (0.26, 0.46, 0.21, 0.38), 40: (0.25, 0.43, 0.21, 0.37),
    50: (0.26, 0.46, 0.22, 0.40), 60: (0.25, 0.45, 0.22, 0.38), 70: (0.27, 0.48, 0.22, 0.40),
}
#: Table II of the paper, full mesh: fp MAE and CE90 for P1 and P2
PAPER_FP_FULL = (0.17, 0.31, 0.13, 0.23)

COLUMNS = ["window (s)", "epochs", "P1 MAE", "P1 CE90", "P2 MAE", "P2 CE90",
           "paper P1 MAE", "paper P1 CE90", "paper P2 MAE", "paper P2 CE90"]


def steps(windows_s: Sequence[float]) -> int:
    return 3 + len(windows_s) + 1  # three recordings, one model per window, fp


def run(ws: Workspace, windows_s: Sequence[float] | None = None, chart_windows_s: Sequence[float] = CHART_WINDOWS_S) -> dict:
    """The sweep over `windows_s` (default: the recipe's, else the paper's twelve)."""
    windows_s = sorted({float(w) for w in (windows_s or ws.recipe.windows_s or WINDOWS_S)})
    ws.plan(steps(windows_s), "experiment windows")
    tests = ws.test_recordings()
    ws.train_recording()
    models = {w: ws.standard_model("pcc", window_s=w) for w in windows_s}
    fp = ws.standard_model("fp")

    rows = []
    for w, model in models.items():
        s = ws.scores(model, tests)
        rows.append([f"{w:g}", epochs_done(model), s["P1"]["mae_m"], s["P1"]["ce90_m"], s["P2"]["mae_m"], s["P2"]["ce90_m"],
                     *PAPER_TABLE_I.get(w, (None,) * 4)])
    f = ws.scores(fp, tests)
    fp_row = ["fp (no window)", epochs_done(fp), f["P1"]["mae_m"], f["P1"]["ce90_m"], f["P2"]["mae_m"], f["P2"]["ce90_m"], *PAPER_FP_FULL]
    # the floor of a chart that learned nothing: always answer the test walk's own mean position
    walks = {p: ws.evaluation(fp, d).position_m for p, d in tests.items()}
    flat = {p: score(np.broadcast_to(pos.mean(axis=0), pos.shape), pos) for p, pos in walks.items()}
    mean_row = ["mean position (no model)", None, flat["P1"]["mae_m"], flat["P1"]["ce90_m"], flat["P2"]["mae_m"],
                flat["P2"]["ce90_m"], None, None, None, None]
    table = Table(
        "PCC accuracy against the window length, full mesh (paper Table I; metres)",
        COLUMNS, [*rows, fp_row, mean_row],
        notes=["Train P0, test P1 and P2 (never seen in training); chart -> metres: the affine fit from 20 reference "
               "points of P0's recording stored in each model; fp: the same network, supervised."],
    )
    ws.write_table("windows", table)

    x = list(models)
    for metric, col in (("MAE", 2), ("CE90", 3)):
        series = [plots.Series(f"ours {p} {metric}", x, [r[col + 2 * i] for r in rows]) for i, p in enumerate(("P1", "P2"))]
        series += [plots.Series(f"paper {p} {metric}", [w for w in x if w in PAPER_TABLE_I],
                                [PAPER_TABLE_I[w][col - 2 + 2 * i] for w in x if w in PAPER_TABLE_I], "x--")
                   for i, p in enumerate(("P1", "P2"))]
        plots.lines(ws.plot_path(f"windows-{metric.lower()}"), f"PCC {metric} against the window (full mesh)",
                    "window (s)", f"{metric} (m)", series,
                    references={f"fp P1 {metric}": fp_row[col], f"fp P2 {metric}": fp_row[col + 2],
                                f"mean position P1 {metric}": mean_row[col]},
                    logx=True, xticks=x)
    shown = [w for w in chart_windows_s if float(w) in models]
    for person, data in tests.items():
        evs = {f"PCC, window {w:g} s": ws.evaluation(models[float(w)], data) for w in shown}
        evs["fp"] = ws.evaluation(fp, data)
        plots.charts(ws.plot_path(f"windows-charts-{person}"), f"charts of {person} (colour: true position)", evs)
    ws.close()
    best = min(zip(x, rows, strict=True), key=lambda wr: wr[1][2])
    return {"windows_s": x, "p1_mae_m": [r[2] for r in rows], "p2_mae_m": [r[4] for r in rows],
            "best_window_s": best[0], "fp_p1_mae_m": fp_row[2], "fp_p2_mae_m": fp_row[4]}
