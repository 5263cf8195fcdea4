"""Model directories for the API benchmarks: the shipped model, or a `lite` / `paper` network
with random weights exported by the models package (latency does not depend on the weights)."""

from __future__ import annotations

from pathlib import Path

from pcc.gateway.service.gateway import find_default_model


def network_model_dir(path: Path, arch: str, n_links: int = 14, *, like: Path | None = None) -> Path:
    """`arch` with random weights; `like`: take model.json (links, normalisation constants,
    transform) from that real model directory, so that real recordings preprocess as they would
    for a trained network (what int8 calibration needs), else the test fixture's constants."""
    import torch

    from pcc.models.export import export_onnx
    from pcc.models.networks import DEFAULT_WIDTH, build_network, count_parameters
    from pcc.runtime.model_dir import load_model_dir, save_model_info
    from tests.support.gateway import make_model_dir

    torch.manual_seed(0)
    torch.set_num_threads(1)
    net = build_network(arch, n_links)
    if like is None:
        make_model_dir(path)  # model.json in the real format (links, window, normalisation)
    else:
        info = load_model_dir(like).info
        training = info.training and info.training.model_copy(update={
            "arch": arch, "width": DEFAULT_WIDTH[arch], "epochs_done": 0, "n_parameters": count_parameters(net),
            "data": "random initial weights (for latency figures only)"})
        save_model_info(path, info.model_copy(update={"training": training, "metrics": {}}))
    export_onnx(net, path / "model.onnx", n_links)
    return path


def shipped_or_lite(path: Path) -> tuple[Path, str]:
    shipped = find_default_model()
    if shipped is not None:
        return shipped, f"shipped ({shipped})"
    return network_model_dir(path, "lite"), "lite, random weights (no shipped model in models/pretrained yet)"
