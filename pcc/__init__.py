"""pcc-gateway: passive channel charting on a DW1000 UWB mesh, one import name for every stage.

`pcc.simulator`, `pcc.firmware_protocol`, `pcc.gateway`, `pcc.runtime` and `pcc.models` are the
design card's folders (setup.py maps them); `pcc` itself holds the CLI and what every stage shares
(`constants`, `dataset`, `errors`).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    #: the installed package's version (pyproject.toml), the one place it is written
    __version__ = version("pcc-gateway")
except PackageNotFoundError:  # pragma: no cover - running from a tree that was never installed
    __version__ = "0+unknown"
