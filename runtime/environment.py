"""How far the room the gateway sees has drifted from the room the model was trained in.

The model directory keeps the mean and spread of every tap's level-normalised magnitude over its
training recording (`model.json` `input_stats`). The gateway keeps a slow running mean of the same
quantity over what it receives; the score is the median over links of the mean over taps of the
squared difference in units of the training spread. A walker's path averages out over a minute,
so what remains is the room itself: moved furniture, a door left open, clutter shifted by
centimetres (phases of multipath at 4.5 GHz change by a quarter turn per 1.7 cm). The receivers'
level control and node gain offsets divide out with the normalisation.

Measured on the simulator (docs/presence.md, `bench/test_presence.py`): the same room scores
0.005-0.02, a changed session 0.8-1.5; past ENVIRONMENT_WARNING_SCORE the gateway asks for
new reference points (`POST /calibrate`), or, for a `complex_residual` model that does not yet
subtract this room's own empty room, for the empty room (`gateway/service/pipeline/room_monitor.py`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcc.runtime.presence import SD_FLOOR, normalised_magnitudes

ENVIRONMENT_WARNING_SCORE = 0.2


@dataclass
class InputStats:
    mean: np.ndarray  # (L, T) float32
    var: np.ndarray  # (L, T) float32

    @classmethod
    def fit(cls, cir: np.ndarray, chunk: int = 4096) -> InputStats:
        """From (N, L, T) complex CIRs, in chunks (a 40-minute recording does not fit twice in memory)."""
        n = len(cir)
        if n < 2:
            raise ValueError("input statistics need at least two superframes")
        total = np.zeros(cir.shape[1:], np.float64)
        total_sq = np.zeros(cir.shape[1:], np.float64)
        for start in range(0, n, chunk):
            mag = normalised_magnitudes(np.asarray(cir[start: start + chunk])).astype(np.float64)
            total += mag.sum(axis=0)
            total_sq += (mag * mag).sum(axis=0)
        mean = total / n
        var = np.maximum(total_sq / n - mean * mean, SD_FLOOR**2)
        return cls(mean=mean.astype(np.float32), var=var.astype(np.float32))

    def score(self, live_mean: np.ndarray) -> float:
        d = (np.asarray(live_mean, np.float64) - self.mean) ** 2 / self.var
        return float(np.median(d.mean(axis=-1)))

    def to_info(self) -> dict:
        return {"mean": [[float(f"{v:.6g}") for v in row] for row in self.mean],
                "var": [[float(f"{v:.4g}") for v in row] for row in self.var]}

    @classmethod
    def from_info(cls, info) -> InputStats:
        return cls(mean=np.asarray(info.mean, np.float32), var=np.asarray(info.var, np.float32))


def input_stats_of_recording(path, links) -> InputStats:
    """The model's links of a recording's `cir`, read in chunks."""
    import h5py

    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        file_links = [str(x) for x in f.attrs["links"]]
        index = [file_links.index(link) for link in links]
        cir = f["cir"]
        n = min(len(cir), len(f["t"]))
        chunks = [InputStats.fit(cir[s: min(n, s + 8192)][:, index]) for s in range(0, n, 8192)]
        sizes = np.array([min(n, s + 8192) - s for s in range(0, n, 8192)], np.float64)
    w = sizes / sizes.sum()
    mean = sum(wi * c.mean.astype(np.float64) for wi, c in zip(w, chunks, strict=True))
    second = sum(wi * (c.var.astype(np.float64) + c.mean.astype(np.float64) ** 2) for wi, c in zip(w, chunks, strict=True))
    return InputStats(mean=mean.astype(np.float32), var=np.maximum(second - mean**2, SD_FLOOR**2).astype(np.float32))


def main(argv: list[str] | None = None) -> int:
    """`python -m pcc.runtime.environment --model DIR --data FILE.h5`: add `input_stats` to a model
    directory trained before they were written (the gateway then reports environment_change)."""
    import argparse

    from pcc.runtime.model_dir import InputStatsInfo, load_model_dir, save_model_info

    parser = argparse.ArgumentParser(prog="python -m pcc.runtime.environment", description=main.__doc__)
    parser.add_argument("--model", required=True)
    parser.add_argument("--data", required=True)
    args = parser.parse_args(argv)
    model = load_model_dir(args.model)
    stats = input_stats_of_recording(args.data, model.info.links)
    save_model_info(model.path, model.info.model_copy(update={"input_stats": InputStatsInfo(**stats.to_info())}))
    print(f"{args.model}: input_stats from {args.data}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
