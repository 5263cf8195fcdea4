"""`pcc evaluate`: a model directory on a recording, served exactly as the gateway serves it.

Inference goes through onnxruntime on `model.onnx` with the preprocessing rebuilt from
`model.json` (`CirPreprocessor.from_model_info`) and the chart -> metres transform stored there,
so the figures describe the file the gateway loads, not the torch model it came from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcc.errors import UserError
from pcc.models import metrics
from pcc.models.data import background_from_recording, prepare
from pcc.runtime import affine
from pcc.runtime.model_dir import ModelDir, load_model_dir
from pcc.runtime.preprocessing import CirPreprocessor


@dataclass
class Evaluation:
    summary: dict
    chart: np.ndarray  # (N, 2) raw chart
    estimate_m: np.ndarray  # (N, 2)
    position_m: np.ndarray  # (N, 2)
    errors_m: np.ndarray  # (N,)


def run_onnx(model: ModelDir, x: np.ndarray, batch: int = 1024) -> np.ndarray:
    from pcc.runtime.onnx_session import make_session

    session = make_session(model.onnx_path)
    io = model.info.io
    out = [session.run([io.output_name], {io.input_name: x[s : s + batch].astype(np.float32)})[0] for s in range(0, len(x), batch)]
    return np.concatenate(out).astype(np.float64)


def evaluate(model_path: str | Path, data_path: str | Path, max_chart_points: int = 2000, *,
             empty_room: str | Path | None = None) -> Evaluation:
    """`empty_room`: a recording of the data's room, empty, whose background a `complex_residual`
    model subtracts instead of its training day's (the gateway measures its own the same way)."""
    model = load_model_dir(model_path)
    info = model.info
    if info.transform is None:
        raise UserError(f"model {model_path} has no chart->metres transform in model.json: positions in metres cannot be scored")
    pre = CirPreprocessor.from_model_info(info)
    background = None
    if empty_room is not None:
        if not pre.needs_fp_index:
            raise UserError(f"--empty-room: model {model_path} ({pre.kind}) subtracts no background")
        background, _ = background_from_recording(empty_room, info.links)
    data = prepare(data_path, info.links, preprocessor=pre, background=background)
    if data.position is None:
        raise UserError(f"recording {data_path} has no `position` dataset: nothing to score the model against")
    if data.x.shape[2] != info.window_taps:
        raise UserError(f"recording {data_path} has {data.x.shape[2]}-tap windows, the model expects {info.window_taps}")
    finite = np.isfinite(data.position).all(axis=1)
    chart = run_onnx(model, data.x)
    estimate = affine.apply(np.array(info.transform.matrix), chart)
    position = data.position.astype(np.float64)
    errors = metrics.position_errors_m(estimate[finite], position[finite])
    mae, ce90 = metrics.mae_ce90(errors)
    summary = {
        "model": str(model_path),
        "data": str(data_path),
        "method": info.training.method if info.training else None,
        "arch": info.training.arch if info.training else None,
        "links": len(info.links),
        "mae_m": round(mae, 4),
        "ce90_m": round(ce90, 4),
        "median_m": round(float(np.median(errors)), 4),
        "n": int(finite.sum()),
    }
    if finite.sum() >= 50:
        quality = metrics.chart_quality(position[finite], chart[finite], max_points=max_chart_points)
        summary.update({k: round(v, 4) for k, v in quality.items()})
    return Evaluation(summary=summary, chart=chart, estimate_m=estimate, position_m=position, errors_m=errors)


def position_colours(position_m: np.ndarray) -> np.ndarray:
    """(N, 3) RGB in [0, 1] from the true position (red along x, blue along y): the paper's colouring.

    A chart coloured this way shows at a glance whether neighbours in the room stay neighbours.
    """
    lo, hi = np.nanmin(position_m, axis=0), np.nanmax(position_m, axis=0)
    uv = (position_m - lo) / np.maximum(hi - lo, 1e-9)
    return np.nan_to_num(np.clip(np.column_stack([uv[:, 0], 0.5 * np.ones(len(uv)), uv[:, 1]]), 0, 1))


def plot_evaluation(ev: Evaluation, path: str | Path) -> Path:
    """Reference path and chart coloured by true position (the paper's figures), and the error CDF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos, chart = ev.position_m, ev.chart
    colours = position_colours(pos)
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.5))
    axes[0].scatter(pos[:, 0], pos[:, 1], c=colours, s=2)
    axes[0].set(title="reference path", xlabel="x (m)", ylabel="y (m)", aspect="equal")
    axes[1].scatter(chart[:, 0], chart[:, 1], c=colours, s=2)
    axes[1].set(title="channel chart (colour: true position)", xlabel="u", ylabel="v", aspect="equal")
    axes[2].scatter(ev.estimate_m[:, 0], ev.estimate_m[:, 1], c=colours, s=2)
    axes[2].set(title="chart in metres (affine)", xlabel="x (m)", ylabel="y (m)", aspect="equal")
    e = np.sort(ev.errors_m)
    axes[3].plot(e, np.arange(1, len(e) + 1) / len(e))
    axes[3].axhline(0.9, color="grey", lw=0.5)
    axes[3].set(title=f"error CDF: MAE {ev.summary['mae_m']:.2f} m, CE90 {ev.summary['ce90_m']:.2f} m", xlabel="error (m)", ylabel="fraction")
    axes[3].grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise UserError(f"cannot write plot {path}: {exc}") from exc
    finally:
        plt.close(fig)
    return path
