"""`pcc experiment NAME`: the paper's experiments and ours, each from one command (docs/results.md: "Experiments").

One module per experiment (`windows`, `ablation`, `references`, `pdr`, `environment`,
`smoothing`), each with `run(workspace, ...) -> summary`; `runner` holds what they share (the
recipe, the cache of recordings, models and evaluations, the tables), `plots` their figures.
"""

NAMES: tuple[str, ...] = ("windows", "ablation", "references", "pdr", "environment", "smoothing")
