"""`pcc experiment ablation`: the paper's Table II, PCC and fp on each mesh configuration, window 10 s.

The configurations are the named link subsets of `pcc train --links` (`models/link_subsets.toml`:
our reading of the paper's names, since its exact subsets are not published). Each is trained
from the same P0 recording, keeping only its links, and scored on P1 and P2. The charts of st_0,
st_1, ac_2_s and ac_2_l show what is left of the room with fewer links.
"""

from __future__ import annotations

from collections.abc import Sequence

from pcc.models.experiments import plots
from pcc.models.experiments.runner import Table, Workspace, epochs_done
from pcc.models.links import subset_names

CHART_CONFIGS: tuple[str, ...] = ("st_0", "st_1", "ac_2_s", "ac_2_l")

#: Table II of the paper, window 10 s: config -> (PCC P1 MAE, PCC P1 CE90, PCC P2 MAE, PCC P2 CE90,
#: fp P1 MAE, fp P1 CE90, fp P2 MAE, fp P2 CE90), metres
PAPER_TABLE_II: dict[str, tuple[float, ...]] = {
    "full": (0.28, 0.50, 0.24, 0.42, 0.17, 0.31, 0.13, 0.23),
    "st_0": (0.29, 0.55, 0.24, 0.44, 0.22, 0.40, 0.16, 0.28),
    "st_1": (0.46, 0.83, 0.40, 0.73, 0.34, 0.71, 0.28, 0.61),
    "st_2": (0.32, 0.61, 0.30, 0.57, 0.24, 0.47, 0.21, 0.42),
    "st_3": (0.30, 0.56, 0.29, 0.52, 0.22, 0.39, 0.19, 0.37),
    "ac_5": (0.31, 0.55, 0.27, 0.49, 0.22, 0.41, 0.17, 0.31),
    "ac_4": (0.32, 0.59, 0.28, 0.52, 0.25, 0.49, 0.20, 0.39),
    "ac_3": (0.39, 0.75, 0.34, 0.66, 0.34, 0.72, 0.26, 0.52),
    "ac_2_s": (0.43, 0.85, 0.38, 0.74, 0.35, 0.69, 0.29, 0.57),
    "ac_2_l": (0.89, 1.70, 0.75, 1.47, 0.99, 2.40, 0.87, 2.10),
}

COLUMNS = ["config", "links", "epochs PCC / fp", "PCC MAE P1 / P2", "PCC CE90 P1 / P2", "fp MAE P1 / P2", "fp CE90 P1 / P2",
           "paper PCC MAE", "paper PCC CE90", "paper fp MAE", "paper fp CE90"]


def _pair(a, b) -> str:
    return "-" if a is None else f"{a:.2f} / {b:.2f}"


def steps(configs: Sequence[str]) -> int:
    return 3 + 2 * len(configs)


def run(ws: Workspace, configs: Sequence[str] | None = None) -> dict:
    from pcc.runtime.model_dir import load_model_dir

    configs = list(configs or subset_names())
    ws.plan(steps(configs), "experiment ablation")
    tests = ws.test_recordings()
    ws.train_recording()
    models = {(c, m): ws.standard_model(m, window_s=10.0, links=c) for c in configs for m in ("pcc", "fp")}

    rows, figures = [], {}
    for c in configs:
        s = {m: ws.scores(models[c, m], tests) for m in ("pcc", "fp")}
        p = PAPER_TABLE_II.get(c, (None,) * 8)
        n_links = len(load_model_dir(models[c, "pcc"]).info.links)
        rows.append([c, n_links, f"{epochs_done(models[c, 'pcc'])} / {epochs_done(models[c, 'fp'])}",
                     *(_pair(s[m]["P1"][k], s[m]["P2"][k]) for m in ("pcc", "fp") for k in ("mae_m", "ce90_m")),
                     _pair(p[0], p[2]), _pair(p[1], p[3]), _pair(p[4], p[6]), _pair(p[5], p[7])])
        figures[c] = s
    table = Table(
        "PCC and fp on each mesh configuration, window 10 s (paper Table II; MAE / CE90 in metres, P1 / P2)",
        COLUMNS, rows,
        notes=["Configurations from models/link_subsets.toml: st_i = the 5 links with transceiver i at one end (the "
               "paper counts 6 for its star topologies); ac_n = every link among n nodes; ac_2_s / ac_2_l = the "
               "shortest / longest single link of our layout. Our reading of the paper's names."],
    )
    ws.write_table("ablation", table)
    for k, label in (("mae_m", "MAE"), ("ce90_m", "CE90")):
        groups = {f"{m} {p}": [figures[c][m][p][k] for c in configs] for m in ("pcc", "fp") for p in ("P1", "P2")}
        col = 0 if k == "mae_m" else 1
        groups["paper PCC P1"] = [PAPER_TABLE_II.get(c, (None,) * 8)[col] for c in configs]
        groups["paper fp P1"] = [PAPER_TABLE_II.get(c, (None,) * 8)[4 + col] for c in configs]
        plots.bars(ws.plot_path(f"ablation-{label.lower()}"), f"{label} by mesh configuration (window 10 s)",
                   f"{label} (m)", configs, groups)
    shown = [c for c in CHART_CONFIGS if c in configs]
    if shown:
        for person, data in tests.items():
            plots.charts(ws.plot_path(f"ablation-charts-{person}"), f"PCC charts of {person} by configuration",
                         {f"{c} ({len(load_model_dir(models[c, 'pcc']).info.links)} links)": ws.evaluation(models[c, "pcc"], data)
                          for c in shown})
    ws.close()
    return {"configs": configs,
            "pcc_p1_mae_m": [figures[c]["pcc"]["P1"]["mae_m"] for c in configs],
            "fp_p1_mae_m": [figures[c]["fp"]["P1"]["mae_m"] for c in configs]}
