"""Who this gateway is, to Home Assistant and the broker: an id made once and kept, and where its dashboard is.

The id names the MQTT topics (`<prefix>/<id>/...`) and every Home Assistant unique_id, so it must
not change when the host is renamed: it is made once (10 hex digits), written to
`<data_dir>/gateway_id` and read back at every start. `[mqtt] gateway_id` wins when set. A data
directory that already held a database before ids were kept keeps the one it had then, the host
name, so an upgrade does not orphan its entities.
"""

from __future__ import annotations

import logging
import re
import secrets
import socket
from pathlib import Path

log = logging.getLogger(__name__)

ID_FILE = "gateway_id"
_ID = re.compile(r"^[A-Za-z0-9_-]+$")


def host_name_id() -> str:
    """The host name, reduced to what a topic level and a Home Assistant id may hold (the default
    id before ids were kept)."""
    name = re.sub(r"[^a-z0-9_-]+", "_", socket.gethostname().lower()).strip("_")
    return name or "gateway"


def stable_gateway_id(data_dir: Path, configured: str | None = None) -> str:
    """`configured`, else the id kept in `data_dir`, else a new one, kept there from now on."""
    if configured:
        return configured
    path = Path(data_dir) / ID_FILE
    try:
        kept = path.read_text().strip()
        if _ID.match(kept):
            return kept
        log.warning("%s holds %r, not a gateway id; making a new one", path, kept[:40])
    except FileNotFoundError:
        pass
    new = host_name_id() if (Path(data_dir) / "pcc.db").is_file() else secrets.token_hex(5)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        part = path.with_name(ID_FILE + ".part")
        part.write_text(new + "\n")
        part.replace(path)
    except OSError as exc:
        log.warning("could not keep the gateway id in %s (%s): it changes at the next start", path, exc)
    return new


def dashboard_url(host: str, port: int, *, tls: bool = False) -> str:
    """Where a browser elsewhere on the network finds the dashboard: the listen address, or the
    host's name when listening on every address."""
    if host in ("0.0.0.0", "::", ""):
        host = socket.getfqdn() or socket.gethostname()
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"{'https' if tls else 'http'}://{host}:{port}/"
