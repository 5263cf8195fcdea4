"""models: offline passive channel charting (training, evaluation, export) and the torch-free
pieces the gateway shares (`pcc.runtime.preprocessing`, `pcc.runtime.model_dir`, `pcc.runtime.affine`).

This package's import must stay torch-free: the gateway imports its submodules on machines
without torch. Torch lives only in `pcc.models.networks`, `pcc.models.train`, `pcc.models.export` and
`pcc.models.cli`.
"""
