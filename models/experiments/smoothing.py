"""`pcc experiment smoothing`: the gateway's Kalman filter on and off, offline.

The positions a model gives frame by frame (chart -> metres, exactly what `pcc evaluate` scores)
go through the gateway's own constant-velocity Kalman filter (`ConstantVelocityKalman` in
gateway/service/pipeline/positions.py, the filter `pcc serve` runs with smoothing on), one superframe at a
time with the recording's times, at its default settings and a few others. Nothing is retrained:
the same PCC and fp models (full mesh, window 10 s) as the other experiments.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pcc.models.experiments import plots
from pcc.models.experiments.runner import CachedEvaluation, Table, Workspace, score
from pcc.runtime.kalman import ConstantVelocityKalman

#: (accel_sigma_mps2, measurement_sigma_m); the first is the gateway's default
SETTINGS: tuple[tuple[float, float], ...] = ((1.0, 0.25), (0.5, 0.25), (2.0, 0.25), (1.0, 0.1), (1.0, 0.5))
SNIPPET_S = 30.0


def smooth(t_s: np.ndarray, estimate_m: np.ndarray, accel_sigma_mps2: float, measurement_sigma_m: float) -> np.ndarray:
    """The filtered track, frame by frame as the gateway runs it (NaN frames pass through unfiltered)."""
    kf = ConstantVelocityKalman(accel_sigma_mps2=accel_sigma_mps2, measurement_sigma_m=measurement_sigma_m)
    out = np.array(estimate_m, dtype=np.float64, copy=True)
    for i, (t, z) in enumerate(zip(t_s, estimate_m, strict=True)):
        if np.isfinite(z).all():
            out[i] = kf.update(float(t), z)
    return out


def _snippet(ws: Workspace, person: str, ev: CachedEvaluation, smoothed: np.ndarray) -> None:
    plt = plots.pyplot()
    n = int(np.searchsorted(ev.t, ev.t[0] + SNIPPET_S))
    tt = ev.t[:n] - ev.t[0]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, axis in zip(axes[:2], ("x", "y"), strict=True):
        j = "xy".index(axis)
        ax.plot(tt, ev.position_m[:n, j], "k-", lw=1.5, label="true")
        ax.plot(tt, ev.estimate_m[:n, j], ".", ms=2, alpha=0.5, label="raw (Kalman off)")
        ax.plot(tt, smoothed[:n, j], "-", lw=1, label="Kalman (gateway default)")
        ax.set(title=f"{person}: {axis} over the first {SNIPPET_S:g} s", xlabel="t (s)", ylabel=f"{axis} (m)")
        ax.legend(fontsize=7)
    for label, est in (("raw", ev.estimate_m), ("Kalman", smoothed)):
        e = np.sort(np.linalg.norm(est - ev.position_m, axis=1))
        axes[2].plot(e, np.arange(1, len(e) + 1) / len(e), label=label)
    axes[2].axhline(0.9, color="grey", lw=0.5)
    axes[2].set(title=f"{person}: error CDF (PCC)", xlabel="error (m)", ylabel="fraction")
    axes[2].legend(fontsize=7)
    axes[2].grid(alpha=0.3)
    plots.save(fig, ws.plot_path(f"smoothing-{person}"))


def run(ws: Workspace, settings: Sequence[tuple[float, float]] = SETTINGS) -> dict:
    ws.plan(3 + 2, "experiment smoothing")
    tests = ws.test_recordings()
    ws.train_recording()
    models = {m: ws.standard_model(m, window_s=10.0) for m in ("pcc", "fp")}
    rows, summary = [], {}
    for method, model in models.items():
        evs = {p: ws.evaluation(model, d) for p, d in tests.items()}
        off = {p: score(ev.estimate_m, ev.position_m) for p, ev in evs.items()}
        rows.append([method, "off", "-", "-", off["P1"]["mae_m"], off["P1"]["ce90_m"], off["P2"]["mae_m"], off["P2"]["ce90_m"]])
        summary[f"{method}_off_p1_mae_m"] = off["P1"]["mae_m"]
        for k, (accel, meas) in enumerate(settings):
            tracks = {p: smooth(ev.t, ev.estimate_m, accel, meas) for p, ev in evs.items()}
            on = {p: score(tracks[p], ev.position_m) for p, ev in evs.items()}
            rows.append([method, "on (gateway default)" if k == 0 else "on", accel, meas,
                         on["P1"]["mae_m"], on["P1"]["ce90_m"], on["P2"]["mae_m"], on["P2"]["ce90_m"]])
            if k == 0:
                summary[f"{method}_kalman_p1_mae_m"] = on["P1"]["mae_m"]
                if method == "pcc":
                    for p, ev in evs.items():
                        _snippet(ws, p, ev, tracks[p])
    table = Table(
        "Kalman smoothing on and off (the gateway's filter, offline on chart -> metres positions; metres)",
        ["model", "Kalman", "accel sd (m/s^2)", "measurement sd (m)", "P1 MAE", "P1 CE90", "P2 MAE", "P2 CE90"], rows,
        notes=["Filter: gateway ConstantVelocityKalman, updated once per 25 ms superframe. The paper reports raw "
               "per-frame positions only."],
    )
    ws.write_table("smoothing", table)
    ws.close()
    return summary
