"""`pcc simulate --plot`: the room, nodes, links and walk, and a CIR waterfall of one link."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pcc.dataset import read_recording
from pcc.errors import UserError
from pcc.simulator.config import Scenario, parse_link


def plot_recording(recording_path: Path, png: Path, scenario: Scenario, walk=None, *, link: str | None = None,
                   max_frames: int = 1200) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = read_recording(recording_path, slice(0, max_frames))
    if link is None:
        # the link the walker disturbs most: largest change of its magnitudes over time
        mag = np.abs(rec.cir)
        change = np.mean(np.std(mag, axis=0), axis=1) / np.mean(mag, axis=(0, 2))
        link = rec.meta.links[int(np.argmax(change))]
    li = rec.meta.links.index(link)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.3, 1]})
    sx, sy, _ = scenario.room.size_m
    ax.add_patch(plt.Rectangle((0, 0), sx, sy, fill=False, lw=2, color="k"))
    (x0, x1), (y0, y1) = scenario.zone.x_m, scenario.zone.y_m
    ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=True, alpha=0.08, color="tab:green", label="walking zone"))
    for name in rec.meta.links:
        tx, rx = (scenario.node(i) for i in parse_link(name))
        ax.plot([tx.x, rx.x], [tx.y, rx.y], color="tab:red" if name == link else "0.75", lw=1.8 if name == link else 0.7,
                zorder=1)
    for node in scenario.nodes:
        ax.scatter(node.x, node.y, marker="s" if node.role == "transceiver" else "^", s=70,
                   color="tab:blue" if node.role == "transceiver" else "tab:orange", zorder=3)
        ax.annotate(str(node.id), (node.x, node.y), textcoords="offset points", xytext=(5, 5))
    for sc in scenario.scatterers:
        ax.scatter(sc.x, sc.y, marker="x", color="0.3", s=25)
    pos = walk.position if walk is not None else rec.position
    if pos is not None:
        ax.plot(pos[:, 0], pos[:, 1], color="tab:purple", lw=0.8, label="walk")
    ax.set_aspect("equal")
    ax.set_xlim(-0.3, sx + 0.3)
    ax.set_ylim(-0.3, sy + 0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{scenario.name}: nodes (squares transceivers, triangles receivers), 14 links")
    ax.legend(loc="upper right", fontsize=8)
    mag_db = 20 * np.log10(np.abs(rec.cir[:, li, :]) + 1.0)
    t = rec.t - rec.t[0]
    im = bx.imshow(mag_db, aspect="auto", origin="lower", cmap="viridis",
                   extent=(-0.5, mag_db.shape[1] - 0.5, t[0], t[-1] if len(t) > 1 else 1.0))
    bx.axvline(rec.meta.first_path_tap, color="w", lw=0.6, ls="--")
    bx.set_xlabel("window tap (1.0016 ns)")
    bx.set_ylabel("time (s)")
    bx.set_title(f"|CIR| of link {link} (dB accumulator units)")
    fig.colorbar(im, ax=bx)
    fig.tight_layout()
    try:
        fig.savefig(png, dpi=110)
    except OSError as exc:
        raise UserError(f"cannot write plot {png}: {exc}") from exc
    finally:
        plt.close(fig)
