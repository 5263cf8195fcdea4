"""What every experiment shares: the recipe, the cache of recordings, models and evaluations, the outputs.

An experiment is a plan of recordings to simulate, models to train and evaluations to run, each
named by what it is (`P0-40min-seed0`, `pcc-full-w10`), under `DIR/cache/<recipe>/`. A step whose
result is already there is skipped, so a rerun after an interruption resumes where it stopped; a
training cut mid-way continues from its `checkpoint.pt` (`pcc train --resume`). Experiments that
run in the same DIR share their cache: the window sweep's 10 s model is the ablation's full mesh.

Everything is built from the project's own pieces: `pcc.simulator.recording.write_simulation` for the
recordings, `pcc.models.train.train` for the models (the same code as `pcc train`),
`pcc.models.evaluate.evaluate` for the scores (ONNX, as the gateway serves the model).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pcc.errors import UserError

#: the paper's protocol (the issue's summary of it): what every table compares our recipe with
PAPER_PROTOCOL = {
    "train": "P0, 40 min, PDR velocity",
    "test": "P1 20 min, P2 10 min",
    "network": "Siamese ResNet (5.6 M parameters)",
    "epochs": 500,
    "lr": 1e-4,
    "batch_size": 128,
    "reference_points": 20,
}
TRAIN_PERSON, TEST_PEOPLE = "P0", ("P1", "P2")
SEEDS = {"P0": 0, "P1": 1, "P2": 2}  # as make_model.sh: the shipped model's recordings
SCENARIO = "office"
EMPTY_ROOM_SEED = 100  # as make_model.sh: the shipped model's empty room


@dataclass(frozen=True)
class Recipe:
    """How much data and training an experiment spends on each model."""

    name: str
    arch: str
    epochs: int
    lr: float
    train_minutes: float
    test_minutes: tuple[float, float]  # P1, P2
    width: int | None = None
    batch_size: int = 128
    max_minutes: float | None = None  # wall-clock cap per training (then it exports what it has)
    device: str = "cpu"
    threads: int = 1
    #: the input (`pcc.runtime.preprocessing` kind); complex_residual subtracts an empty room of
    #: `empty_room_minutes` simulated in the training room, as `make model` does
    normalise: str = "magnitude_global_max"
    empty_room_minutes: float = 0.0
    #: the window sweep's windows (None: the paper's twelve)
    windows_s: tuple[float, ...] | None = None

    def differences(self) -> list[str]:
        """Where this recipe departs from the paper's protocol, one phrase each (for every table)."""
        out = []
        if self.arch != "paper":
            out.append(f"network `{self.arch}` (a 1-D ResNet, 0.28 M parameters) instead of the paper's 5.6 M-parameter ResNet")
        if self.width is not None:
            out.append(f"width {self.width}")
        if self.epochs != PAPER_PROTOCOL["epochs"] or self.lr != PAPER_PROTOCOL["lr"]:
            out.append(f"{self.epochs} epochs at lr {self.lr:g} instead of 500 at 1e-4")
        if self.max_minutes is not None:
            out.append(f"each training capped at {self.max_minutes:g} min of wall time")
        if (self.train_minutes, self.test_minutes) != (40, (20, 10)):
            out.append(f"P0 {self.train_minutes:g} min, P1 {self.test_minutes[0]:g} min, P2 {self.test_minutes[1]:g} min "
                       "instead of 40 / 20 / 10")
        if self.batch_size != PAPER_PROTOCOL["batch_size"]:
            out.append(f"batch {self.batch_size} instead of 128")
        if self.normalise != "magnitude_global_max":
            out.append(f"input `{self.normalise}` (the empty room, {self.empty_room_minutes:g} min, subtracted) "
                       "instead of magnitudes")
        if self.windows_s is not None:
            out.append(f"windows {', '.join(f'{w:g}' for w in self.windows_s)} s of the paper's twelve")
        out.append("simulated office (simulator/), not the paper's measured room")
        return out

    def describe(self) -> str:
        return (f"`{self.name}`: {self.arch}, {self.epochs} epochs, lr {self.lr:g}, batch {self.batch_size}, "
                f"P0 {self.train_minutes:g} min, P1/P2 {self.test_minutes[0]:g}/{self.test_minutes[1]:g} min, "
                f"device {self.device}")


#: `--recipe` names: `quick` (= `--quick`), `shipped` (the shipped model's data and epochs), `full`
RECIPES = ("quick", "shipped", "full")
#: the windows `shipped` sweeps: the paper's failures (1, 2 s), its knee (3, 5 s), 10 s and one long one
SHIPPED_WINDOWS_S = (1.0, 2.0, 3.0, 5.0, 10.0, 40.0)


def recipe_for(quick: bool | str, device: str) -> Recipe:
    """`--quick` (True) or a `--recipe` name, and `--device` -> the recipe (docs/results.md
    "Experiments" gives each one's time). False: `full`.

    CPU trains `lite` (about 150 times faster than `paper` here); a GPU trains the paper's network,
    and with `full` on the paper's protocol exactly. `shipped` is between quick and the paper:
    the shipped model's recipe (`make model`: 32 min of P0, 12 epochs at lr 1e-3, batch 32, the
    empty room subtracted in the complex domain, 5-minute tests) on six windows, so that its 10 s
    row is the shipped model's and a sweep can show the paper's trends on one core in hours.
    """
    if device not in ("cpu", "cuda"):
        raise UserError(f"--device {device!r}: expected cpu or cuda")
    name = "quick" if quick is True else "full" if quick is False else str(quick)
    if name not in RECIPES:
        raise UserError(f"--recipe {name!r}: expected one of {', '.join(RECIPES)}")
    quick = name == "quick"
    if name == "shipped":
        arch = "lite" if device == "cpu" else "paper"
        return Recipe(f"shipped-{arch}", arch, epochs=12, lr=1e-3, train_minutes=32, test_minutes=(5, 5), batch_size=32,
                      max_minutes=45 if device == "cpu" else None, device=device, normalise="complex_residual",
                      empty_room_minutes=1.0, windows_s=SHIPPED_WINDOWS_S)
    if device == "cpu":
        if quick:
            return Recipe("quick-lite", "lite", epochs=4, lr=1e-3, train_minutes=10, test_minutes=(3, 3), max_minutes=4)
        return Recipe("full-lite", "lite", epochs=12, lr=1e-3, train_minutes=40, test_minutes=(20, 10), max_minutes=20)
    if quick:
        return Recipe("quick-paper", "paper", epochs=30, lr=1e-3, train_minutes=10, test_minutes=(3, 3), device="cuda")
    return Recipe("paper", "paper", epochs=500, lr=1e-4, train_minutes=40, test_minutes=(20, 10), device="cuda")


@dataclass
class Table:
    """One result table: written as Markdown (for docs/experiments/) and JSON (for scripts)."""

    title: str
    columns: list[str]
    rows: list[list]
    notes: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        def cell(v) -> str:
            if v is None:
                return "-"
            if isinstance(v, float):
                return f"{v:.3f}" if math.isfinite(v) else "-"
            return str(v)

        lines = [f"### {self.title}", "", "| " + " | ".join(self.columns) + " |", "|" + " --- |" * len(self.columns)]
        lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in self.rows]
        if self.notes:
            lines += [""] + [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def records(self) -> list[dict]:
        return [dict(zip(self.columns, row, strict=True)) for row in self.rows]


@dataclass
class CachedEvaluation:
    """What `pcc.models.evaluate.evaluate` returns, kept on disk (npz) so that reruns skip it."""

    summary: dict
    chart: np.ndarray
    estimate_m: np.ndarray
    position_m: np.ndarray
    errors_m: np.ndarray
    t: np.ndarray


def score(estimate_m: np.ndarray, position_m: np.ndarray) -> dict[str, float]:
    """MAE and CE90 (m) of estimates against the reference, NaN rows left out (`pcc.models.metrics`)."""
    from pcc.models import metrics

    finite = np.isfinite(position_m).all(axis=1) & np.isfinite(estimate_m).all(axis=1)
    mae, ce90 = metrics.mae_ce90(metrics.position_errors_m(estimate_m[finite], position_m[finite]))
    return {"mae_m": round(mae, 4), "ce90_m": round(ce90, 4)}


def epochs_done(model_dir: Path) -> int:
    """How many epochs a model got (fewer than the recipe's where the wall-time cap stopped it)."""
    return int(json.loads((model_dir / "model.json").read_text())["training"]["epochs_done"])


def read_times(path: Path) -> np.ndarray:
    import h5py

    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        return np.asarray(f["t"][...], dtype=np.float64)


class Workspace:
    """The cache of one recipe under DIR and the outputs of the experiments that use it.

    Counters (`simulated`, `trained`, `reused`) say what a run actually did: a resumed run that
    finds everything trains nothing.
    """

    def __init__(self, out: Path, recipe: Recipe, *, progress: bool = True) -> None:
        self.out = Path(out)
        self.recipe = recipe
        self.progress = progress
        self.cache = self.out / "cache" / recipe.name
        for sub in ("recordings", "models", "evaluations"):
            try:
                (self.cache / sub).mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UserError(f"--out {self.out}: cannot create the cache folder: {exc}") from exc
        if not os.access(self.out, os.W_OK):
            raise UserError(f"--out {self.out}: not writable")
        self._check_recipe()
        self.simulated = self.trained = self.reused = 0
        self.outputs: list[Path] = []
        self._recordings_seen: set[str] = set()
        self._models_seen: set[str] = set()
        self.epochs_done: dict[str, tuple[int, float]] = {}  # model key -> (epochs trained, seconds)
        self._bar: tqdm | None = None
        self.started = time.monotonic()

    def _check_recipe(self) -> None:
        """The cache folder holds one recipe; a changed definition under the same name would mix results."""
        stamp = self.cache / "recipe.json"
        mine = json.loads(json.dumps(asdict(self.recipe)))  # tuples as lists, as on disk
        if stamp.exists():
            # a cache stamped before a field existed holds that field's default
            defaults = {f: json.loads(json.dumps(asdict(Recipe("", "", 0, 0.0, 0.0, (0.0, 0.0)))[f]))
                        for f in ("normalise", "empty_room_minutes", "windows_s")}
            theirs = {**defaults, **json.loads(stamp.read_text())}
            if theirs != mine:
                raise UserError(f"--out {self.out}: its cache {self.cache} was made with a different recipe "
                                f"{theirs}; delete that folder or choose another --out")
        else:
            stamp.write_text(json.dumps(mine, indent=1))

    # ------------------------------------------------------------------ progress
    def plan(self, steps: int, desc: str) -> None:
        """Start the experiment's progress bar: `steps` recordings and models to make or find."""
        self._bar = tqdm(total=steps, desc=desc, unit="step", disable=not self.progress, position=0,
                         dynamic_ncols=True, mininterval=1.0)

    def plan_more(self, steps: int) -> None:
        """Steps found on the way (the changes a session draws are known once it is simulated)."""
        if self._bar is not None:
            self._bar.total += steps
            self._bar.refresh()

    def _advance(self, what: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(what, refresh=False)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    # ------------------------------------------------------------------ recordings
    def recording_path(self, stem: str) -> Path:
        return self.cache / "recordings" / f"{stem}.h5"

    def make_recording(self, stem: str, write: Callable[[Path], None]) -> Path:
        """A cached recording: `write(tmp_path)` makes it once; the rename marks it complete."""
        path = self.recording_path(stem)
        if stem in self._recordings_seen:
            return path
        if not path.exists():
            tmp = path.with_suffix(".part.h5")
            tmp.unlink(missing_ok=True)
            write(tmp)
            tmp.replace(path)
            self.simulated += 1
        self._recordings_seen.add(stem)
        self._advance(stem)
        return path

    def simulated_recording(self, person, minutes: float, seed: int, *, tag: str = "", pdr: bool = True) -> Path:
        """`pcc simulate`'s recording (streamed chunk by chunk); `person` a name or a `Person`."""
        from pcc.simulator.config import load_person, load_scenario
        from pcc.simulator.mesh import MeshSimulator
        from pcc.simulator.recording import write_simulation

        name = person if isinstance(person, str) else person.name
        stem = f"{name}-{minutes:g}min-seed{seed}" + (f"-{tag}" if tag else "")

        def write(path: Path) -> None:
            sim = MeshSimulator(load_scenario(SCENARIO), load_person(person), seed=seed)
            write_simulation(path, sim, minutes, pdr=pdr)

        return self.make_recording(stem, write)

    def train_recording(self) -> Path:
        return self.simulated_recording(TRAIN_PERSON, self.recipe.train_minutes, SEEDS[TRAIN_PERSON])

    def empty_recording(self) -> Path | None:
        """The training room with nobody in it (`make model`'s none-1min-seed100), for recipes
        whose input subtracts it; None for the others."""
        minutes = self.recipe.empty_room_minutes
        if not minutes:
            return None
        from pcc.simulator.config import load_scenario
        from pcc.simulator.mesh import MeshSimulator
        from pcc.simulator.recording import write_simulation

        def write(path: Path) -> None:
            write_simulation(path, MeshSimulator(load_scenario(SCENARIO), None, seed=EMPTY_ROOM_SEED), minutes, pdr=False)

        return self.make_recording(f"none-{minutes:g}min-seed{EMPTY_ROOM_SEED}", write)

    def test_recordings(self) -> dict[str, Path]:
        return {p: self.simulated_recording(p, m, SEEDS[p]) for p, m in zip(TEST_PEOPLE, self.recipe.test_minutes, strict=True)}

    # ------------------------------------------------------------------ models
    def model(self, key: str, data: Path, *, method: str = "pcc", window_s: float = 10.0, links: str = "full",
              seed: int = 0) -> Path:
        """A model directory trained by `pcc.models.train.train` with this recipe, or the cached one."""
        from pcc.models.train import CHECKPOINT, TrainConfig, train
        from pcc.runtime.model_dir import MODEL_JSON, MODEL_ONNX

        out = self.cache / "models" / key
        if key in self._models_seen:
            return out
        self._models_seen.add(key)
        if (out / MODEL_JSON).exists() and (out / MODEL_ONNX).exists():
            self.reused += 1
        else:
            r = self.recipe
            # the fp baseline keeps plain magnitudes, as make_model.sh's
            normalise = r.normalise if method == "pcc" else "magnitude_global_max"
            empty = self.empty_recording() if normalise != "magnitude_global_max" else None
            cfg = TrainConfig(
                data=data, out=out, method=method, window_s=window_s, links=links, arch=r.arch, epochs=r.epochs,
                width=r.width, device=r.device, seed=seed, lr=r.lr, batch_size=r.batch_size, max_minutes=r.max_minutes,
                threads=r.threads, resume=(out / CHECKPOINT).exists(), progress=self.progress,
                normalise=normalise, empty_room=empty,
            )
            train(cfg)
            self.trained += 1
        info = json.loads((out / MODEL_JSON).read_text())["training"]
        self.epochs_done[key] = (info["epochs_done"], info["duration_s"])
        self._advance(key)
        return out

    def standard_model(self, method: str = "pcc", window_s: float = 10.0, links: str = "full") -> Path:
        """A model trained on the standard P0 recording, named so that every experiment finds it."""
        key = f"{method}-{links}" + (f"-w{window_s:g}" if method == "pcc" else "")
        return self.model(key, self.train_recording(), method=method, window_s=window_s, links=links)

    # ------------------------------------------------------------------ evaluations
    def evaluation(self, model_dir: Path, data: Path) -> CachedEvaluation:
        """`pcc.models.evaluate.evaluate` of a model on a recording, cached beside the models."""
        from pcc.models.evaluate import evaluate

        path = self.cache / "evaluations" / f"{model_dir.name}__{data.stem}.npz"
        if path.exists() and path.stat().st_mtime >= (model_dir / "model.onnx").stat().st_mtime:
            z = np.load(path)
            return CachedEvaluation(json.loads(str(z["summary"])), z["chart"], z["estimate_m"], z["position_m"],
                                    z["errors_m"], z["t"])
        ev = evaluate(model_dir, data)
        cached = CachedEvaluation(ev.summary, ev.chart, ev.estimate_m, ev.position_m, ev.errors_m, read_times(data))
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, summary=json.dumps(ev.summary), chart=cached.chart, estimate_m=cached.estimate_m,
                 position_m=cached.position_m, errors_m=cached.errors_m, t=cached.t)
        tmp.replace(path)
        return cached

    def scores(self, model_dir: Path, tests: dict[str, Path]) -> dict[str, dict]:
        """{person: {"mae_m", "ce90_m"}} of one model on the test recordings."""
        return {p: {k: self.evaluation(model_dir, d).summary[k] for k in ("mae_m", "ce90_m")} for p, d in tests.items()}

    # ------------------------------------------------------------------ outputs
    def write_table(self, stem: str, table: Table) -> list[Path]:
        """DIR/stem.md and DIR/stem.json; the Markdown carries the recipe and where it departs from the paper."""
        md = self.out / f"{stem}.md"
        js = self.out / f"{stem}.json"
        notes = [f"Our recipe {self.recipe.describe()}; differs from the paper's protocol in: "
                 + "; ".join(self.recipe.differences()) + "."]
        if self.epochs_done:
            done = [e for e, _ in self.epochs_done.values()]
            minutes = [d / 60 for _, d in self.epochs_done.values()]
            capped = sum(e < self.recipe.epochs for e in done)
            epochs = f"{min(done)}" if min(done) == max(done) else f"{min(done)}-{max(done)}"
            notes.append(f"{len(done)} models, {epochs} epochs each"
                         + (f" ({capped} stopped by the {self.recipe.max_minutes:g}-minute cap)" if capped else "")
                         + f", {min(minutes):.1f}-{max(minutes):.1f} min of training each.")
        notes.append(f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, torch threads {self.recipe.threads}; "
                     f"cache {self.cache}.")
        full = Table(table.title, table.columns, table.rows, table.notes + notes)
        md.write_text(full.markdown())
        js.write_text(json.dumps({"title": table.title, "recipe": asdict(self.recipe), "paper_protocol": PAPER_PROTOCOL,
                                  "differences": self.recipe.differences(), "notes": table.notes,
                                  "rows": full.records()}, indent=1))
        self.outputs += [md, js]
        return [md, js]

    def plot_path(self, stem: str) -> Path:
        path = self.out / f"{stem}.png"
        self.outputs.append(path)
        return path

    def result(self, name: str, summary: dict) -> dict:
        """The one JSON object an experiment prints as its last line."""
        return {
            "experiment": name,
            "recipe": self.recipe.name,
            "out": str(self.out),
            "outputs": [str(p) for p in self.outputs],
            "simulated": self.simulated,
            "trained": self.trained,
            "reused": self.reused,
            "wall_s": round(time.monotonic() - self.started, 1),
            **summary,
        }
