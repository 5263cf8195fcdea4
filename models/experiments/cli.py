"""`pcc experiment NAME --out DIR [--quick | --recipe quick|shipped|full] [--device cpu|cuda]` (docs/contract.md).

Writes the experiment's tables (Markdown and JSON) and plots (PNG) under DIR, keeps its
recordings and models in DIR/cache/<recipe>/ so that a rerun resumes, shows its progress on
stderr, and prints one JSON object as its last line.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import click

from pcc.errors import UserError
from pcc.models.experiments import NAMES


@click.command(name="experiment")
@click.argument("name", type=click.Choice(NAMES), metavar="NAME")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="folder for the tables, plots and the cache")
@click.option("--quick", is_flag=True, help="less data and fewer epochs (docs/results.md: under an hour on two cores)")
@click.option("--recipe", "recipe", type=click.Choice(["quick", "shipped", "full"]), default=None,
              help="quick (= --quick), shipped (the shipped model's data and epochs, six windows; hours on one core), "
                   "full (the default)")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True,
              help="cuda trains the paper's network (and, without --quick, on the paper's protocol)")
@click.option("--quiet", is_flag=True, help="no progress bars")
def experiment(name: str, out: Path, quick: bool, recipe: str | None, device: str, quiet: bool) -> None:
    """Run experiment NAME: the paper's (windows, ablation) or ours (references, pdr, environment, smoothing)."""
    from pcc.models.experiments.runner import Workspace, recipe_for

    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA GPU is available to torch on this machine (use --device cpu)")
    module = importlib.import_module(f"pcc.models.experiments.{name}")
    if hasattr(module, "check"):
        module.check()  # an experiment that cannot run here says so before it simulates anything
    if quick and recipe not in (None, "quick"):
        raise UserError(f"--quick and --recipe {recipe} contradict each other: give one")
    workspace = Workspace(out, recipe_for(recipe or quick, device), progress=not quiet)
    try:
        summary = module.run(workspace)
    finally:
        workspace.close()
    click.echo(json.dumps(workspace.result(name, summary)))
