"""The networks that map one superframe's CIR magnitudes (L links x 90 taps) to a 2-D chart point.

Both take the preprocessed tensor (N, L, 90) float32 (`pcc.runtime.preprocessing`) and return (N, 2).
Training wraps them Siamese-fashion (the same weights applied to both frames of a pair); at
serving time a single branch is exported to ONNX.

``paper``
    The residual network of the paper. The input is read as a one-channel image of L rows
    (links) by 90 columns (taps): a 1x1 convolution lifts it to 64 channels, then three groups
    of three residual blocks at 64, 128 and 256 channels, 3x3 kernels with padding 1. Between
    groups a separate 3x3 convolution with stride 2 halves both axes and widens the channels;
    global average pooling and a 256 -> 200 -> 2 head finish it. 5.1 M parameters at width 64
    (the paper quotes about 5.6 M; it does not spell out its down-sampling layers or head, and
    this reading is the closest we found). Too slow to train on two CPU cores; a GPU job.

``lite``
    For two CPU cores and a small gateway. Links are channels and taps the one spatial axis of
    a 1-D residual network: the link order has no spatial meaning, so a 2-D kernel sliding
    across it buys nothing, while a 1-D convolution over delay sees every link at once. A 1x1
    convolution lifts L links to `width` channels, then three groups of one residual block at
    width, 2 width, 4 width with stride 2 between them (kernel 5, padding 2), and a head on the
    flattened features: with only three down-samplings the tap axis keeps where along the delay
    a reflection appears, which is what locates the person, and which global pooling would
    discard. About 0.28 M parameters at width 32, ~150 times faster to train than `paper` on a CPU.
"""

from __future__ import annotations

import torch
from torch import nn

ARCHS = ("paper", "lite")
DEFAULT_WIDTH = {"paper": 64, "lite": 32}


class _Block2d(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(channels),
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))


class PaperNet(nn.Module):
    """The paper's ResNet over the (links x taps) image."""

    def __init__(self, n_links: int, n_taps: int = 90, width: int = 64, blocks_per_group: int = 3) -> None:
        super().__init__()
        del n_links, n_taps  # fully convolutional up to the global pooling
        widths = [width, 2 * width, 4 * width]
        layers: list[nn.Module] = [nn.Conv2d(1, widths[0], 1), nn.BatchNorm2d(widths[0]), nn.ReLU(inplace=True)]
        for g, c in enumerate(widths):
            if g > 0:
                layers += [nn.Conv2d(widths[g - 1], c, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            layers += [_Block2d(c) for _ in range(blocks_per_group)]
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Linear(widths[-1], 200), nn.ReLU(inplace=True), nn.Linear(200, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.features(x.unsqueeze(1))
        return self.head(h.mean(dim=(2, 3)))


class _Block1d(nn.Module):
    def __init__(self, c_in: int, c_out: int, stride: int, kernel: int = 5) -> None:
        super().__init__()
        pad = kernel // 2
        self.body = nn.Sequential(
            nn.Conv1d(c_in, c_out, kernel, stride=stride, padding=pad, bias=False),
            nn.BatchNorm1d(c_out),
            nn.ReLU(inplace=True),
            nn.Conv1d(c_out, c_out, kernel, padding=pad, bias=False),
            nn.BatchNorm1d(c_out),
        )
        self.skip = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv1d(c_in, c_out, 1, stride=stride, bias=False), nn.BatchNorm1d(c_out))
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.skip(x) + self.body(x))


class LiteNet(nn.Module):
    """A 1-D ResNet over taps with links as channels (module docstring)."""

    def __init__(self, n_links: int, n_taps: int = 90, width: int = 32, hidden: int = 64) -> None:
        super().__init__()
        widths = [width, 2 * width, 4 * width]
        self.stem = nn.Sequential(nn.Conv1d(n_links, width, 1), nn.BatchNorm1d(width), nn.ReLU(inplace=True))
        self.groups = nn.Sequential(
            _Block1d(widths[0], widths[0], stride=2),
            _Block1d(widths[0], widths[1], stride=2),
            _Block1d(widths[1], widths[2], stride=2),
        )
        taps = n_taps
        for _ in range(3):
            taps = (taps - 1) // 2 + 1
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(widths[2] * taps, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, 2),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.groups(self.stem(x)))


def build_network(arch: str, n_links: int, n_taps: int = 90, width: int | None = None) -> nn.Module:
    """The network named `arch` for `n_links` links; `width` scales every channel count."""
    if arch not in ARCHS:
        raise ValueError(f"unknown arch {arch!r}; expected one of {', '.join(ARCHS)}")
    width = DEFAULT_WIDTH[arch] if width is None else int(width)
    if width < 1:
        raise ValueError(f"width must be a positive integer, got {width}")
    if arch == "paper":
        return PaperNet(n_links, n_taps, width=width)
    return LiteNet(n_links, n_taps, width=width)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
