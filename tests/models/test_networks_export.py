"""Network sizes, and the ONNX export against torch."""

import numpy as np
import pytest
import torch

from pcc.models.export import compare_onnx_torch, export_onnx, onnx_session
from pcc.models.networks import build_network, count_parameters


def test_paper_network_has_about_five_million_parameters_for_14_links():
    n = count_parameters(build_network("paper", 14))
    assert 4.5e6 < n < 6.0e6  # the paper quotes ~5.6 M; see models/networks.py for the reading
    assert build_network("paper", 14)(torch.rand(3, 14, 90)).shape == (3, 2)


def test_lite_is_small_and_width_scales_it():
    small, big = (count_parameters(build_network("lite", 14, width=w)) for w in (16, 32))
    assert small < big < 400_000
    assert build_network("lite", 5, width=8)(torch.rand(4, 5, 90)).shape == (4, 2)
    with pytest.raises(ValueError, match="unknown arch"):
        build_network("vgg", 14)


@pytest.mark.parametrize("arch", ["lite", "paper"])
def test_onnx_export_agrees_with_torch_within_1e_4_and_has_dynamic_batch(tmp_path, arch):
    torch.manual_seed(0)
    net = build_network(arch, 14, width=8)
    # move BatchNorm statistics away from their defaults so the check covers them
    net.train()
    with torch.no_grad():
        for _ in range(3):
            net(torch.rand(16, 14, 90))
    path = export_onnx(net, tmp_path / "model.onnx", 14)
    x = np.random.default_rng(1).random((37, 14, 90), dtype=np.float32)
    assert compare_onnx_torch(net, path, x) < 1e-4
    session = onnx_session(path)
    assert session.get_inputs()[0].name == "cir" and session.get_outputs()[0].name == "chart"
    for batch in (1, 5):
        assert session.run(["chart"], {"cir": x[:batch]})[0].shape == (batch, 2)
    import onnx

    assert onnx.load(str(path)).opset_import[0].version >= 17
