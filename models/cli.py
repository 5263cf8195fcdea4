"""`pcc train` and `pcc evaluate` (docs/contract.md). Both end with one JSON line on stdout."""

from __future__ import annotations

import json
from pathlib import Path

import click

from pcc.models.augment import AUGMENT_KINDS, parse_augment
from pcc.models.links import subset_names
from pcc.runtime.preprocessing import PREPROCESSING_KIND, PREPROCESSING_KINDS


@click.command()
@click.option("--data", "data", required=True, type=click.Path(path_type=Path), help="training recording (HDF5)")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="model directory to write")
@click.option("--method", type=click.Choice(["pcc", "fp"]), default="pcc", show_default=True, help="pcc: PDR distances; fp: supervised positions")
@click.option("--window-s", type=float, default=10.0, show_default=True, help="longest time span of a training pair")
@click.option("--links", "links", type=click.Choice(subset_names()), default="full", show_default=True, help="link subset (models/link_subsets.toml)")
@click.option("--arch", type=click.Choice(["paper", "lite"]), default="lite", show_default=True)
@click.option("--epochs", type=int, default=20, show_default=True)
@click.option("--width", type=int, default=None, help="channels of the first group (paper 64, lite 32)")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--lr", type=float, default=1e-4, show_default=True, help="AdamW learning rate")
@click.option("--batch-size", type=int, default=128, show_default=True, help="pairs (pcc) or frames (fp) per step")
@click.option("--beta-tau-s", type=float, default=5.0, show_default=True, help="span at which a pair's weight halves")
@click.option("--reference-points", type=int, default=20, show_default=True, help="K samples of the training recording for the affine fit")
@click.option("--max-minutes", type=float, default=None, help="stop training after this wall time (then export)")
@click.option("--threads", type=int, default=1, show_default=True, help="torch CPU threads (1 is fastest on shared cores)")
@click.option("--normalise", type=click.Choice(PREPROCESSING_KINDS), default=PREPROCESSING_KIND, show_default=True,
              help="input normalisation (runtime/preprocessing.py): link_energy divides out each link's level; "
              "complex_residual subtracts the empty room (needs --empty-room)")
@click.option("--empty-room", "empty_room", type=click.Path(path_type=Path), default=None,
              help="a recording of the training room with nobody in it (complex_residual's background)")
@click.option("--augment", default="", help=f"comma-separated training augmentations: {', '.join(AUGMENT_KINDS)} (models/augment.py)")
@click.option("--resume", is_flag=True, help="continue from DIR/checkpoint.pt")
@click.option("--int8-out", "int8_out", type=click.Path(path_type=Path), default=None,
              help="also write an int8 model directory here, calibrated on the training recording (pcc quantize)")
@click.option("--quiet", is_flag=True, help="no progress bar")
def train(data, out, method, window_s, links, arch, epochs, width, device, seed, lr, batch_size, beta_tau_s, reference_points, max_minutes, threads, normalise, empty_room, augment, resume, int8_out, quiet):
    """Train a chart (or the supervised baseline); writes DIR/model.onnx and DIR/model.json."""
    from pcc.models.train import TrainConfig
    from pcc.models.train import train as run_training

    if batch_size < 2:
        raise click.BadParameter("must be at least 2", param_hint="--batch-size")
    try:
        augment_kinds = tuple(parse_augment(augment))
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--augment") from exc
    cfg = TrainConfig(
        data=data, out=out, method=method, window_s=window_s, links=links, arch=arch, epochs=epochs, width=width,
        device=device, seed=seed, lr=lr, batch_size=batch_size, beta_tau_s=beta_tau_s, reference_points=reference_points,
        max_minutes=max_minutes, threads=threads, resume=resume, progress=not quiet, normalise=normalise,
        augment=augment_kinds, empty_room=empty_room,
    )
    result = run_training(cfg)
    t = result.info.training
    summary = {
        "out": str(out),
        "method": t.method,
        "arch": t.arch,
        "links": len(result.info.links),
        "epochs_done": t.epochs_done,
        "best_epoch": t.best_epoch,
        "n_samples": t.n_samples,
        "n_parameters": t.n_parameters,
        "pairs_per_s": t.pairs_per_s,
        "peak_rss_mb": t.peak_rss_mb,
        "duration_s": t.duration_s,
        "transform_rmse_m": None if result.info.transform is None else round(result.info.transform.rmse_m, 4),
        **result.info.metrics,
    }
    if int8_out is not None:
        from pcc.models.quantize import quantize_model_dir

        summary["int8"] = _quantize_summary(quantize_model_dir(out, data, int8_out))
    click.echo(json.dumps(summary))


def _quantize_summary(result) -> dict:
    q = result.info.quantization
    return {"out": str(result.out), "calibration_frames": q.calibration_frames, "chart_diff_mean": q.chart_diff_mean,
            "chart_diff_p99": q.chart_diff_p99, "seconds": round(result.seconds, 2)}


@click.command()
@click.option("--model", "model", required=True, type=click.Path(path_type=Path), help="fp32 model directory")
@click.option("--data", "data", required=True, type=click.Path(path_type=Path),
              help="recording whose CIRs calibrate the activation ranges (the training recording)")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="int8 model directory to write")
@click.option("--frames", type=int, default=1000, show_default=True, help="calibration frames, spread over the recording")
@click.option("--method", type=click.Choice(["minmax", "percentile", "entropy"]), default="minmax", show_default=True,
              help="how activation ranges are taken from the calibration frames")
def quantize(model, data, out, frames, method):
    """Static int8 (QDQ) quantisation of a model directory; the last line is JSON."""
    from pcc.models.quantize import quantize_model_dir

    click.echo(json.dumps(_quantize_summary(quantize_model_dir(model, data, out, frames=frames, method=method))))


@click.command()
@click.option("--model", "model", required=True, type=click.Path(path_type=Path), help="model directory")
@click.option("--data", "data", required=True, type=click.Path(path_type=Path), help="recording with reference positions")
@click.option("--plot", "plot", type=click.Path(path_type=Path), default=None, help="PNG: path, chart, error CDF")
@click.option("--empty-room", "empty_room", type=click.Path(path_type=Path), default=None,
              help="complex_residual models: an empty-room recording of the data's room and day, subtracted instead "
              "of the model's training day (what the gateway measures in its own room)")
def evaluate(model, data, plot, empty_room):
    """Score a model directory (ONNX, as the gateway serves it) on a recording: MAE, CE90, chart quality."""
    from pcc.models.evaluate import evaluate as run_evaluation
    from pcc.models.evaluate import plot_evaluation

    ev = run_evaluation(model, data, empty_room=empty_room)
    if plot is not None:
        plot_evaluation(ev, plot)
        ev.summary["plot"] = str(plot)
    click.echo(json.dumps(ev.summary))
