"""`pcc experiment references`: how many reference points the chart -> metres fit needs, and where.

One PCC model (full mesh, window 10 s) is trained once; only its affine transform is refitted,
from K = 2 .. 50 reference samples of P0's training part, picked three ways:

* `random`: K frames drawn uniformly (repeated `DRAWS` times: the table gives the median and the
  10th-90th percentile range over the draws), as someone who calibrates wherever they happen to be;
* `spread`: K frames spread over the walking zone, by farthest-point sampling of the true positions
  (the first point the one nearest the zone's centre), as a surveyor would place them;
* `even in time`: what `pcc train` does (K frames evenly spaced in time).

Each reference point is the mean chart and position over +-0.25 s around its frame
(`pcc.models.train.fit_reference_transform`, what `POST /calibrate` with intervals does). K = 2 cannot
determine an affine map (6 unknowns): it uses the similarity fit (4 unknowns, `pcc.runtime.affine`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pcc.models.experiments import plots
from pcc.models.experiments.runner import Table, Workspace, score
from pcc.models.train import fit_reference_transform, reference_indices, reference_windows
from pcc.runtime import affine

COUNTS: tuple[int, ...] = (2, 3, 4, 5, 7, 10, 15, 20, 30, 40, 50)
DRAWS = 20
STRATEGIES = ("random", "spread", "even in time")
VAL_FRACTION = 0.1  # pcc train's held-out tail of P0: references come from the training part only


def spread_indices(position_m: np.ndarray, k: int) -> np.ndarray:
    """K frames whose positions cover the zone: farthest-point sampling, deterministic."""
    centre = position_m.mean(axis=0)
    chosen = [int(np.argmin(np.linalg.norm(position_m - centre, axis=1)))]
    nearest = np.linalg.norm(position_m - position_m[chosen[0]], axis=1)
    while len(chosen) < k:
        i = int(np.argmax(nearest))
        chosen.append(i)
        nearest = np.minimum(nearest, np.linalg.norm(position_m - position_m[i], axis=1))
    return np.sort(np.array(chosen, dtype=np.intp))


def fit(chart: np.ndarray, position_m: np.ndarray, t: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The 2 x 3 chart -> metres matrix from these reference frames (similarity below 3 points)."""
    windows = reference_windows(t, idx)
    return fit_reference_transform(chart, windows, [position_m[w] for w in windows],
                                   kind="affine" if len(idx) >= 3 else "similarity").matrix


def steps() -> int:
    return 3 + 1


def run(ws: Workspace, counts: Sequence[int] = COUNTS, draws: int = DRAWS, seed: int = 0) -> dict:
    ws.plan(steps(), "experiment references")
    tests = ws.test_recordings()
    train = ws.train_recording()
    model = ws.standard_model("pcc", window_s=10.0)
    ref = ws.evaluation(model, train)
    n_train = len(ref.t) - int(VAL_FRACTION * len(ref.t))
    chart, pos, t = ref.chart[:n_train], ref.position_m[:n_train], ref.t[:n_train]
    test_evs = {p: ws.evaluation(model, d) for p, d in tests.items()}
    rng = np.random.default_rng(seed)

    def scores_for(matrix: np.ndarray) -> dict[str, dict]:
        return {p: score(affine.apply(matrix, ev.chart), ev.position_m) for p, ev in test_evs.items()}

    rows, curves = [], {s: {"P1": [], "P2": []} for s in STRATEGIES}
    for k in counts:
        kind = "affine" if k >= 3 else "similarity"
        picks = {
            "random": [np.sort(rng.choice(n_train, size=k, replace=False)) for _ in range(draws)],
            "spread": [spread_indices(pos, k)],
            "even in time": [reference_indices(n_train, k)],
        }
        for strategy, index_sets in picks.items():
            runs = []
            for idx in index_sets:
                try:
                    runs.append(scores_for(fit(chart, pos, t, idx)))
                except affine.CalibrationError:
                    continue  # a degenerate draw (collinear points): counted as a failure below
            cells = []
            for p in ("P1", "P2"):
                mae = np.array([r[p]["mae_m"] for r in runs])
                ce90 = np.array([r[p]["ce90_m"] for r in runs])
                med = float(np.median(mae)) if len(mae) else float("nan")
                curves[strategy][p].append(med)
                rng_txt = f"{np.percentile(mae, 10):.2f}-{np.percentile(mae, 90):.2f}" if len(mae) > 1 else "-"
                cells += [med, float(np.median(ce90)) if len(ce90) else float("nan"), rng_txt]
            rows.append([k, strategy, kind, *cells, f"{len(index_sets) - len(runs)} of {len(index_sets)}"])
    table = Table(
        "Accuracy against the number and placement of reference points (PCC, full mesh, window 10 s; metres)",
        ["K", "placement", "fit", "P1 MAE", "P1 CE90", "P1 MAE p10-p90", "P2 MAE", "P2 CE90", "P2 MAE p10-p90",
         "degenerate fits"],
        rows,
        notes=[f"`random`: median over {draws} draws (p10-p90: the spread between draws); `spread`: farthest-point "
               "sampling over the zone; `even in time`: pcc train's choice. References from P0's training part; the "
               "paper uses K = 20 and does not vary it. One model for every row: only the transform changes."],
    )
    ws.write_table("references", table)
    for p in ("P1", "P2"):
        plots.lines(ws.plot_path(f"references-{p}"), f"{p}: MAE against the number of reference points",
                    "reference points K", "MAE (m)",
                    [plots.Series(s, list(counts), curves[s][p], ("o-", "s-", "^-")[j]) for j, s in enumerate(STRATEGIES)],
                    references={f"model's own transform (K=20, even), {p}": test_evs[p].summary["mae_m"]},
                    logx=True, xticks=list(counts))
    ws.close()
    return {"counts": list(counts), **{f"{s.replace(' ', '_')}_p1_mae_m": curves[s]["P1"] for s in STRATEGIES}}
