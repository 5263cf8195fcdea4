"""The experiments' two kinds of figure: charts coloured by true position, and accuracy against a knob.

matplotlib with the Agg backend (no display); every function writes one PNG and returns its path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcc.models.evaluate import position_colours
from pcc.models.experiments.runner import CachedEvaluation


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclass(frozen=True)
class Series:
    label: str
    x: Sequence[float]
    y: Sequence[float]
    style: str = "o-"


def save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    pyplot().close(fig)
    return path


def charts(path: Path, title: str, evaluations: Mapping[str, CachedEvaluation], max_points: int = 6000) -> Path:
    """The reference path and one chart per model, every point coloured by its true position.

    The paper's Fig. 3 and 4: a chart that kept the room's geometry shows the same colour gradient
    as the path; one that kept only local structure shows patches of colour in the wrong places.
    """
    plt = pyplot()
    first = next(iter(evaluations.values()))
    step = max(1, len(first.position_m) // max_points)
    pos = first.position_m[::step]
    colours = position_colours(pos)
    n = len(evaluations) + 1
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.8))
    axes[0].scatter(pos[:, 0], pos[:, 1], c=colours, s=1.5)
    axes[0].set(title="reference path", xlabel="x (m)", ylabel="y (m)", aspect="equal")
    for ax, (label, ev) in zip(axes[1:], evaluations.items(), strict=True):
        chart = ev.chart[::step]
        ax.scatter(chart[:, 0], chart[:, 1], c=position_colours(ev.position_m[::step]), s=1.5)
        ax.set(title=f"{label}\nMAE {ev.summary['mae_m']:.2f} m, CE90 {ev.summary['ce90_m']:.2f} m",
               xlabel="u", ylabel="v", aspect="equal")
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10)
    return save(fig, path)


def lines(path: Path, title: str, xlabel: str, ylabel: str, series: Sequence[Series],
          references: Mapping[str, float] | None = None, logx: bool = False,
          xticks: Sequence[float] | None = None) -> Path:
    """Accuracy against a swept parameter; `references` are horizontal lines (fp, untouched, ...)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for s in series:
        ax.plot(list(s.x), list(s.y), s.style, label=s.label, ms=4)
    for i, (label, y) in enumerate((references or {}).items()):
        if y is not None and np.isfinite(y):
            ax.axhline(y, ls=":", color=f"C{(len(series) + i) % 10}", label=label)
    if logx:
        ax.set_xscale("log")
    if xticks is not None:
        ax.set_xticks(list(xticks))
        ax.set_xticklabels([f"{v:g}" for v in xticks], fontsize=8)
    ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def bars(path: Path, title: str, ylabel: str, labels: Sequence[str], groups: Mapping[str, Sequence[float]]) -> Path:
    """Grouped bars: one group per label (configuration), one bar per series (PCC, fp, paper ...)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(7.0, 0.8 * len(labels) * max(1, len(groups)) / 2), 4.5))
    x = np.arange(len(labels))
    width = 0.8 / max(1, len(groups))
    for i, (name, values) in enumerate(groups.items()):
        y = np.array([np.nan if v is None else v for v in values], dtype=float)
        ax.bar(x + (i - (len(groups) - 1) / 2) * width, y, width, label=name)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=30, fontsize=8)
    ax.set(title=title, ylabel=ylabel)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return save(fig, path)
