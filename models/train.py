"""Offline training: passive channel charting from PDR distances (`pcc`) or fingerprinting (`fp`).

PCC: a Siamese pair of the same network sees the CIR of superframes n and k; the loss is
beta * (||f(x_n) - f(x_k)|| - d(n, k))^2, d the PDR distance between them and beta the
weight that trusts short spans more (`pcc.models.distances`). No position is used to train. The
chart it learns is the room up to a rotation, reflection and offset (and, in practice, some
shear), which an affine fit from K = 20 reference samples of the training recording maps to metres.

FP: the supervised upper bound, the same network trained with MSE to the reference positions
(normalised per axis; the de-normalisation is its chart -> metres transform).

Validation: the last 10 % of the training recording (in time) is held out; its metrics go into
`model.json`. Test people belong in `pcc evaluate`, never here.
"""

from __future__ import annotations

import math
import os
import platform
import resource
import time
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from pcc.dataset import read_meta
from pcc.errors import UserError
from pcc.models import metrics
from pcc.models.augment import Augmenter
from pcc.models.data import Prepared, background_from_recording, prepare, read_rows
from pcc.models.distances import DEFAULT_BETA_TAU_S, DistanceError, PairSampler
from pcc.models.export import export_onnx
from pcc.models.links import resolve_links
from pcc.models.networks import build_network, count_parameters
from pcc.runtime import affine
from pcc.runtime.environment import input_stats_of_recording
from pcc.runtime.model_dir import (
    MODEL_ONNX,
    InputStatsInfo,
    IoInfo,
    ModelInfo,
    TrainingInfo,
    TransformInfo,
    save_model_info,
)
from pcc.runtime.preprocessing import COMPLEX_RESIDUAL, PREPROCESSING_KIND

CHECKPOINT = "checkpoint.pt"
LR_PATIENCE_EPOCHS = 50
REFERENCE_HALF_WINDOW_S = 0.25  # each reference point averages the chart over +-0.25 s


@dataclass
class TrainConfig:
    data: Path
    out: Path
    method: str = "pcc"
    window_s: float = 10.0
    links: str = "full"
    arch: str = "lite"
    epochs: int = 20
    width: int | None = None
    device: str = "cpu"
    seed: int = 0
    lr: float = 1e-4
    batch_size: int = 128
    beta_tau_s: float | None = DEFAULT_BETA_TAU_S
    reference_points: int = 20
    max_minutes: float | None = None
    resume: bool = False
    threads: int = 1
    val_fraction: float = 0.1
    progress: bool = True
    normalise: str = PREPROCESSING_KIND  # pcc.runtime.preprocessing kind
    augment: tuple[str, ...] = ()  # pcc.models.augment kinds, applied to training batches only
    empty_room: Path | None = None  # complex_residual: an empty-room recording of the training room


@dataclass
class TrainResult:
    info: ModelInfo
    history: list[dict]
    out: Path


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _device(name: str) -> torch.device:
    if name == "cuda":
        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA GPU is available to torch on this machine (use --device cpu)")
        return torch.device("cuda")
    if name != "cpu":
        raise UserError(f"--device {name!r}: expected cpu or cuda")
    return torch.device("cpu")


def _batch(x: np.ndarray, idx: np.ndarray, device: torch.device, augment: Augmenter | None = None) -> torch.Tensor:
    rows = x[idx].astype(np.float32) if augment is None else augment(x[idx])
    return torch.from_numpy(rows).to(device, non_blocking=True)


def pcc_loss(f_n: torch.Tensor, f_k: torch.Tensor, distance_m: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    chart_distance = torch.sqrt(((f_n - f_k) ** 2).sum(dim=1) + 1e-12)
    return (beta * (chart_distance - distance_m) ** 2).mean()


@torch.no_grad()
def infer(net: torch.nn.Module, x: np.ndarray, device: torch.device, batch: int = 2048) -> np.ndarray:
    net.eval()
    out = [net(_batch(x, np.arange(s, min(len(x), s + batch)), device)).float().cpu().numpy() for s in range(0, len(x), batch)]
    return np.concatenate(out).astype(np.float64)


def reference_indices(n_frames: int, k: int) -> np.ndarray:
    """K reference frames spread evenly over the training part, as surveyed points would be."""
    return np.unique(np.linspace(0, n_frames - 1, k + 2)[1:-1].round().astype(np.intp))


def reference_windows(t: np.ndarray, idx: np.ndarray) -> list[slice]:
    """The frames within +-0.25 s of each reference frame: what one surveyed point covers."""
    lo = np.searchsorted(t, t[idx] - REFERENCE_HALF_WINDOW_S, side="left")
    hi = np.searchsorted(t, t[idx] + REFERENCE_HALF_WINDOW_S, side="right")
    return [slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True)]


def fit_reference_transform(chart: np.ndarray, windows: list[slice], positions: list[np.ndarray],
                            kind: str = "affine") -> affine.TransformFit:
    """Affine (or similarity) fit on K reference points, each the mean chart and position over its window.

    Averaging a few frames is what the gateway's interval calibration does (`POST /calibrate`
    with t_start/t_end), and it keeps one noisy frame from tilting the whole transform.
    `positions[i]` holds the reference positions of `windows[i]` only: channel-charting training
    reads nothing else of `position` before the model is fixed.
    """
    c = np.array([chart[w].mean(axis=0) for w in windows])
    p = np.array([pos.mean(axis=0) for pos in positions])
    return affine.fit_transform(c, p, kind)


def _reference_positions(path: Path, windows: list[slice]) -> list[np.ndarray] | None:
    """`position` in each reference window, read window by window; None if absent or not finite."""
    out = []
    for w in windows:
        rows = read_rows(path, "position", w)
        if rows is None or not np.isfinite(rows).all():
            return None
        out.append(rows)
    return out


def _check_inputs(cfg: TrainConfig, data: Prepared) -> None:
    if cfg.method == "pcc" and data.velocity is None:
        raise UserError(
            f"--method pcc needs PDR velocity, but recording {cfg.data} has no `velocity` dataset "
            "(run `pcc pdr --data FILE` first, or train the supervised baseline with --method fp)"
        )
    if cfg.method == "fp" and data.position is None:
        raise UserError(f"--method fp needs reference positions, but recording {cfg.data} has no `position` dataset")
    for name, arr in (("velocity", data.velocity), ("position", data.position)):
        if arr is not None and arr.shape != (len(data), 2):
            raise UserError(f"recording {cfg.data}: `{name}` has shape {arr.shape}, expected ({len(data)}, 2)")
    if cfg.method == "fp" and not np.isfinite(data.position).all():
        raise UserError(f"recording {cfg.data}: `position` contains NaN")


def _validate_config(cfg: TrainConfig) -> None:
    if cfg.method not in ("pcc", "fp"):
        raise UserError(f"--method {cfg.method!r}: expected pcc or fp")
    if cfg.epochs < 1:
        raise UserError(f"--epochs must be at least 1, got {cfg.epochs}")
    if not cfg.window_s > 0:
        raise UserError(f"--window-s must be positive, got {cfg.window_s}")
    if cfg.width is not None and cfg.width < 1:
        raise UserError(f"--width must be a positive integer, got {cfg.width}")
    if cfg.reference_points < 3:
        raise UserError(f"--reference-points must be at least 3 for an affine fit, got {cfg.reference_points}")


def train(cfg: TrainConfig) -> TrainResult:
    """Train, export `model.onnx`, write `model.json`; returns what was written."""
    _validate_config(cfg)
    started = time.time()
    device = _device(cfg.device)
    torch.set_num_threads(max(1, cfg.threads))
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)

    meta = read_meta(cfg.data)
    links = resolve_links(cfg.links, meta.links, meta.nodes)
    background = None
    if cfg.empty_room is not None:
        background, empty_first_tap = background_from_recording(cfg.empty_room, links)
        if empty_first_tap != meta.first_path_tap:
            raise UserError(f"--empty-room {cfg.empty_room} aligns its windows on tap {empty_first_tap}, the training "
                            f"recording on tap {meta.first_path_tap}: record both with the same mesh settings")
    elif cfg.normalise == COMPLEX_RESIDUAL:
        raise UserError("--normalise complex_residual needs --empty-room FILE.h5: a recording of the training room "
                        "with nobody in it (pcc record, or pcc simulate --person none)")
    data = prepare(cfg.data, links, kind=cfg.normalise, background=background,
                   with_position=cfg.method == "fp")  # pcc: label-free, see below
    augment = Augmenter(cfg.augment, seed=cfg.seed) if cfg.augment else None
    _check_inputs(cfg, data)
    n_total = len(data)
    n_val = int(cfg.val_fraction * n_total)
    n_train = n_total - n_val
    if n_train < 2:
        raise UserError(f"recording {cfg.data} has only {n_total} frames: too few to train on")

    sampler = val_pairs = None
    if cfg.method == "pcc":
        try:
            sampler = PairSampler(data.t[:n_train], data.velocity[:n_train], window_s=cfg.window_s, beta_tau_s=cfg.beta_tau_s, seed=cfg.seed)
        except DistanceError as exc:
            raise UserError(f"recording {cfg.data}: {exc}") from exc
        if n_val >= 2:
            try:
                vs = PairSampler(data.t[n_train:], data.velocity[n_train:], window_s=cfg.window_s, beta_tau_s=cfg.beta_tau_s, seed=cfg.seed + 1)
                val_pairs = vs.batch(min(4096, 8 * n_val))
            except DistanceError:
                val_pairs = None
        target_matrix = None
    else:
        pos_train = data.position[:n_train].astype(np.float64)
        mean, std = pos_train.mean(axis=0), np.maximum(pos_train.std(axis=0), 1e-6)
        target = ((data.position - mean) / std).astype(np.float32)
        target_matrix = np.array([[std[0], 0.0, mean[0]], [0.0, std[1], mean[1]]])

    net = build_network(cfg.arch, len(links), data.x.shape[2], cfg.width).to(device)
    width = cfg.width or (net.stem[0].out_channels if cfg.arch == "lite" else net.features[0].out_channels)
    optimiser = torch.optim.AdamW(net.parameters(), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimiser, mode="min", factor=0.5, patience=LR_PATIENCE_EPOCHS)
    history: list[dict] = []
    best: dict = {"loss": float("inf"), "epoch": 0, "state": None}
    start_epoch = 0
    cfg.out.mkdir(parents=True, exist_ok=True)
    ckpt_path = cfg.out / CHECKPOINT
    signature = {"method": cfg.method, "arch": cfg.arch, "width": width, "links": links, "n_frames": n_total, "seed": cfg.seed,
                 "normalise": cfg.normalise, "augment": list(cfg.augment)}
    if cfg.resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location=device, weights_only=False)
        if ckpt["signature"] != signature:
            raise UserError(f"--resume: {ckpt_path} was written for {ckpt['signature']}, not this run {signature}")
        net.load_state_dict(ckpt["net"])
        optimiser.load_state_dict(ckpt["optimiser"])
        scheduler.load_state_dict(ckpt["scheduler"])
        history = ckpt["history"]
        best = ckpt["best"]
        start_epoch = ckpt["epoch"]
        rng.bit_generator.state = ckpt["rng"]
        if sampler is not None:
            sampler.rng.bit_generator.state = ckpt["sampler_rng"]
        torch.set_rng_state(ckpt["torch_rng"])

    steps_per_epoch = math.ceil(n_train / cfg.batch_size)
    deadline = None if cfg.max_minutes is None else started + 60.0 * cfg.max_minutes
    bar = tqdm(
        total=cfg.epochs * steps_per_epoch,
        initial=start_epoch * steps_per_epoch,
        desc=f"train {cfg.method}/{cfg.arch}",
        unit="step",
        disable=not cfg.progress,
        mininterval=1.0,
        dynamic_ncols=True,
    )
    pairs_seen, train_time = 0, 0.0
    epoch = start_epoch
    stopped_early = False
    for epoch in range(start_epoch, cfg.epochs):
        net.train()
        t0 = time.time()
        losses = []
        if sampler is not None:
            batches = ((b.n, b.k, b.distance_m, b.beta) for b in sampler.epoch(cfg.batch_size))
        else:
            order = rng.permutation(n_train)
            batches = ((order[s : s + cfg.batch_size], None, None, None) for s in range(0, n_train, cfg.batch_size))
        for n_idx, k_idx, dist, beta in batches:
            if sampler is not None:
                x = _batch(data.x, np.concatenate([n_idx, k_idx]), device, augment)
                f = net(x)
                loss = pcc_loss(f[: len(n_idx)], f[len(n_idx) :], torch.from_numpy(dist).to(device), torch.from_numpy(beta).to(device))
            else:
                if len(n_idx) < 2:  # BatchNorm needs two samples
                    continue
                loss = torch.nn.functional.mse_loss(net(_batch(data.x, n_idx, device, augment)), torch.from_numpy(target[n_idx]).to(device))
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            losses.append(float(loss.detach()))
            pairs_seen += len(n_idx)
            bar.update(1)
            bar.set_postfix(loss=f"{losses[-1]:.4f}", epoch=epoch + 1, lr=f"{optimiser.param_groups[0]['lr']:.1e}", refresh=False)
            if deadline is not None and time.time() > deadline:
                stopped_early = True
                break
        train_time += time.time() - t0
        train_loss = float(np.mean(losses)) if losses else float("nan")
        val_loss = _validation_loss(net, data, cfg, device, n_train, val_pairs, target if sampler is None else None)
        scheduler.step(val_loss if val_loss is not None else train_loss)
        history.append({"epoch": epoch + 1, "train_loss": train_loss, "val_loss": val_loss, "lr": optimiser.param_groups[0]["lr"]})
        monitored = val_loss if val_loss is not None else train_loss
        if np.isfinite(monitored) and monitored < best["loss"]:
            best = {"loss": monitored, "epoch": epoch + 1, "state": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}}
        _save_checkpoint(ckpt_path, net, optimiser, scheduler, history, epoch + 1, rng, sampler, signature, best)
        if stopped_early:
            break
    bar.close()
    epochs_done = history[-1]["epoch"] if history else 0
    if best["state"] is not None:
        # the weights of the epoch with the lowest validation loss: a late unstable step (AdamW at
        # a high rate can jump) must not be what ships
        net.load_state_dict(best["state"])

    # ----- chart -> metres, validation metrics, export -------------------------------------
    chart = infer(net, data.x, device)
    transform = None
    val_metrics: dict[str, float] = {}
    if target_matrix is not None:
        transform = TransformInfo(kind="affine", matrix=target_matrix.tolist(), rmse_m=0.0, n_points=n_train, source="fp target normalisation")
    else:
        # label-free: the weights are fixed by now (pairs from `velocity`, the epoch chosen by the
        # velocity-pair validation loss); the truth enters only at the K reference windows
        ref = reference_indices(n_train, cfg.reference_points)
        windows = reference_windows(data.t, ref)
        ref_positions = _reference_positions(cfg.data, windows)
        if ref_positions is not None:
            try:
                fit = fit_reference_transform(chart, windows, ref_positions)
                transform = TransformInfo(**fit.to_dict(), source=f"{len(ref)} reference points of the training recording")
            except affine.CalibrationError as exc:
                tqdm.write(f"warning: no chart->metres transform: {exc}")
    # the held-out split's truth, after everything is chosen: a report, never a decision
    val_position = data.position[n_train:] if data.position is not None else read_rows(cfg.data, "position", slice(n_train, None))
    if transform is not None and val_position is not None and np.isfinite(val_position).all() and n_val >= 10:
        est = affine.apply(np.array(transform.matrix), chart[n_train:])
        errors = metrics.position_errors_m(est, val_position)
        mae, ce90 = metrics.mae_ce90(errors)
        val_metrics.update({"val_mae_m": mae, "val_ce90_m": ce90, "val_n": float(n_val)})
        if n_val >= 50:
            val_metrics.update({f"val_{k}": v for k, v in metrics.chart_quality(val_position, chart[n_train:]).items()})
    if history:
        val_metrics["final_train_loss"] = history[-1]["train_loss"]
        if history[-1]["val_loss"] is not None:
            val_metrics["final_val_loss"] = history[-1]["val_loss"]
        if best["state"] is not None:
            val_metrics["best_val_loss"] = best["loss"]

    export_onnx(net, cfg.out / MODEL_ONNX, len(links), data.x.shape[2], check_inputs=data.x[: min(64, n_total)].astype(np.float32))
    info = ModelInfo(
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
        links=links,
        window_taps=data.x.shape[2],
        first_path_tap=meta.first_path_tap,
        rate_hz=meta.rate_hz,
        preprocessing=data.preprocessor.to_info(),
        io=IoInfo(input_shape=[None, len(links), data.x.shape[2]]),
        transform=transform,
        input_stats=InputStatsInfo(**input_stats_of_recording(cfg.data, links).to_info()),
        training=TrainingInfo(
            method=cfg.method,
            arch=cfg.arch,
            width=int(width),
            epochs=cfg.epochs,
            epochs_done=epochs_done,
            window_s=cfg.window_s,
            links_subset=cfg.links,
            seed=cfg.seed,
            lr=cfg.lr,
            batch_size=cfg.batch_size,
            device=str(device),
            data=str(cfg.data),
            n_samples=n_total,
            n_parameters=count_parameters(net),
            reference_points=cfg.reference_points,
            augment=list(augment.kinds) if augment else [],
            beta_tau_s=cfg.beta_tau_s if cfg.method == "pcc" else None,
            max_minutes=cfg.max_minutes,
            duration_s=round(time.time() - started, 1),
            pairs_per_s=round(pairs_seen / train_time, 1) if train_time > 0 else None,
            peak_rss_mb=round(peak_rss_mb(), 1),
            final_loss=history[-1]["train_loss"] if history else None,
            best_epoch=best["epoch"] or None,
            torch_version=f"{torch.__version__} ({platform.machine()}, {os.cpu_count()} cpus, {torch.get_num_threads()} threads)",
        ),
        metrics={k: round(float(v), 5) for k, v in val_metrics.items() if v is not None and np.isfinite(v)},
    )
    save_model_info(cfg.out, info)
    return TrainResult(info=info, history=history, out=cfg.out)


@torch.no_grad()
def _validation_loss(net, data: Prepared, cfg: TrainConfig, device, n_train: int, val_pairs, target) -> float | None:
    net.eval()
    if val_pairs is not None:
        x = _batch(data.x, np.concatenate([val_pairs.n + n_train, val_pairs.k + n_train]), device)
        f = net(x)
        m = len(val_pairs.n)
        loss = pcc_loss(f[:m], f[m:], torch.from_numpy(val_pairs.distance_m).to(device), torch.from_numpy(val_pairs.beta).to(device))
        return float(loss)
    if target is not None and len(data) - n_train >= 2:
        pred = infer(net, data.x[n_train:], device)
        return float(np.mean((pred - target[n_train:]) ** 2))
    return None


def _save_checkpoint(path: Path, net, optimiser, scheduler, history, epoch, rng, sampler, signature, best) -> None:
    tmp = path.with_suffix(".pt.tmp")
    torch.save(
        {
            "net": net.state_dict(),
            "optimiser": optimiser.state_dict(),
            "scheduler": scheduler.state_dict(),
            "history": history,
            "epoch": epoch,
            "rng": rng.bit_generator.state,
            "sampler_rng": None if sampler is None else sampler.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "signature": signature,
            "best": best,
        },
        tmp,
    )
    tmp.replace(path)


def config_dict(cfg: TrainConfig) -> dict:
    d = asdict(cfg)
    return {k: str(v) if isinstance(v, Path) else v for k, v in d.items()}
