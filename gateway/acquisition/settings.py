"""The mesh configuration: what the gateway needs to know before it opens a single serial port.

Validated once, at the edge (a TOML file, then `PCC_*` environment variables, then command-line
overrides, each winning over the one before), and handed inwards as a typed, frozen object. A bad
value is refused at start with a message naming the field (`nodes.3.url`, `guard_s`), never
discovered an hour later as a stalled superframe.

The file may hold the mesh at its top level or in a `[mesh]` table; tables of other areas beside it
(`[serve]` of `pcc serve`) are left to them, while unknown keys of the mesh are refused, as they are
almost always typos.
Environment variables use `__` for nesting: `PCC_SUPERFRAME_RATE_HZ=40`, `PCC_RADIO__CHANNEL=5`,
`PCC_NODE_URLS=socket://127.0.0.1:7000,socket://127.0.0.1:7001,...`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from pcc.constants import FIRST_PATH_TAP, LINKS, WINDOW_TAPS
from pcc.errors import UserError
from pcc.gateway.acquisition.tdma import compute_slot_table
from pcc.gateway.settings_file import check_sections, file_layer, layered_sources, read_toml_file, table

CIR_TAPS = WINDOW_TAPS

DEFAULT_LINKS = LINKS

# Node positions of the default mesh: the office of simulator/scenarios/office.toml (metres, room
# frame; 0-3 transceivers at the corners of the walking zone, 4-5 receivers on the long sides).
# Only used to describe the mesh in recordings; a real installation sets its own.
_DEFAULT_POSITIONS_M: tuple[tuple[float, float, float], ...] = (
    (2.4, 1.4, 1.5), (8.6, 1.4, 1.5), (8.6, 6.6, 1.5), (2.4, 6.6, 1.5), (5.5, 1.2, 1.5), (5.5, 6.8, 1.5),
)  # fmt: skip

# DW1000 user manual, table 55 and section 9.3: preamble symbol duration per PRF.
_SYMBOL_S = {16: 993.59e-9, 64: 1017.63e-9}
_SFD_SYMBOLS = {110: 64, 850: 8, 6800: 8}


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class NodeConfig(_Frozen):
    """One node: how to reach it and where it hangs."""

    id: int = Field(ge=0, le=254)
    role: Literal["transceiver", "receiver"]
    url: str = Field(min_length=1, description="pyserial URL: /dev/ttyACM0, socket://host:port, a pty path")
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    baudrate: int = Field(default=921_600, gt=0)

    @field_validator("url")
    @classmethod
    def _url_shape(cls, url: str) -> str:
        """Catch the usual slips here, rather than as a pyserial traceback at connect time."""
        url = url.strip()
        if url.startswith(("socket://", "rfc2217://")):
            from urllib.parse import urlsplit

            parts = urlsplit(url)
            try:
                port = parts.port
            except ValueError:
                port = None
            if not parts.hostname or port is None or not 0 < port < 65536:
                raise ValueError(f"{url!r}: expected {parts.scheme}://HOST:PORT, e.g. socket://127.0.0.1:7000")
        elif "://" not in url and not url.startswith("/") and not url.upper().startswith("COM"):
            raise ValueError(f"{url!r}: not a device path (/dev/ttyACM0), COMn, or a pyserial URL (socket://host:port)")
        return url


def _int_from_text(value: Any) -> Any:
    """Environment variables arrive as text; the Literal choices below are integers."""
    if isinstance(value, str) and value.strip().lstrip("-").isdigit():
        return int(value)
    return value


def _choice(*values: int) -> Any:
    return Annotated[Literal[values], BeforeValidator(_int_from_text)]  # type: ignore[valid-type]


class RadioConfig(_Frozen):
    """DW1000 settings pushed to every node in CONFIG."""

    channel: _choice(1, 2, 3, 4, 5, 7) = 3
    prf_mhz: _choice(16, 64) = 64
    preamble_length: _choice(64, 128, 256, 512, 1024, 1536, 2048, 4096) = 128
    data_rate_kbps: _choice(110, 850, 6800) = 6800
    preamble_code: int = Field(default=9, ge=1, le=24)
    sfd: Literal["standard", "decawave"] = "standard"
    cir_taps: int = Field(default=CIR_TAPS, ge=CIR_TAPS, le=CIR_TAPS)
    taps_before_first_path: int = Field(default=FIRST_PATH_TAP, ge=0, lt=CIR_TAPS)
    payload_bytes: int = Field(default=16, ge=1, le=127)

    @model_validator(mode="after")
    def _code_matches_prf(self) -> RadioConfig:
        allowed = range(1, 9) if self.prf_mhz == 16 else range(9, 25)
        if self.preamble_code not in allowed:
            raise ValueError(
                f"preamble_code {self.preamble_code} is not valid at prf_mhz {self.prf_mhz} "
                f"(use {allowed.start} ... {allowed.stop - 1})"
            )
        return self

    @property
    def sfd_mode(self) -> int:
        """CONFIG's sfd_mode: 0 IEEE standard SFD, 1 Decawave SFD."""
        return 0 if self.sfd == "standard" else 1

    def frame_airtime_s(self) -> float:
        """Rough on-air time of one ranging frame (preamble + SFD + PHR + payload), for slot checks."""
        symbol_s = _SYMBOL_S[self.prf_mhz]
        preamble_s = (self.preamble_length + _SFD_SYMBOLS[self.data_rate_kbps]) * symbol_s
        phr_rate_bps = 110e3 if self.data_rate_kbps == 110 else 850e3
        phr_s = 21 / phr_rate_bps
        # Reed-Solomon adds 48 parity bits per 330 data bits; 2 bytes of FCS.
        payload_bits = (self.payload_bytes + 2) * 8 * (1 + 48 / 330)
        return preamble_s + phr_s + payload_bits / (self.data_rate_kbps * 1e3)


class TimingConfig(_Frozen):
    """Timeouts of the gateway's side of the protocol; all in seconds."""

    epoch_deadline_s: float = Field(default=0.060, gt=0, description="from SYNC to emitting an incomplete epoch")
    node_timeout_s: float = Field(default=0.5, gt=0, description="silence after which a node counts as lost")
    probe_after_s: float = Field(
        default=0.2, gt=0, description="silence after which the gateway sends HELLO to check the node is there"
    )
    ack_timeout_s: float = Field(default=0.1, gt=0, description="first retransmission timeout (PROTOCOL.md 3.1)")
    ack_timeout_max_s: float = Field(default=0.8, gt=0, description="retransmission timeout doubles up to this")
    command_retries: int = Field(default=5, ge=0, le=20, description="retransmissions before a node is unresponsive")
    connect_timeout_s: float = Field(default=1.0, gt=0)
    start_timeout_s: float = Field(default=5.0, gt=0, description="start() waits this long for every node to run")
    reconnect_backoff_min_s: float = Field(default=0.1, gt=0)
    reconnect_backoff_max_s: float = Field(default=0.8, gt=0)
    hold_frames: int = Field(default=3, ge=0, le=255, description="superframes a missing link keeps its last CIR")
    ring_capacity: int = Field(default=16, ge=4, le=4096)
    thread_nice: int | None = Field(
        default=None, ge=-20, le=19,
        description="nice value of the acquisition's thread alone (Linux); below 0 needs CAP_SYS_NICE (root); on a "
                    "shared box, ahead of the serving threads and other processes. None: as the process")

    @model_validator(mode="after")
    def _backoff_order(self) -> TimingConfig:
        if self.reconnect_backoff_max_s < self.reconnect_backoff_min_s:
            raise ValueError("timing.reconnect_backoff_max_s must be >= timing.reconnect_backoff_min_s")
        if self.ack_timeout_max_s < self.ack_timeout_s:
            raise ValueError("timing.ack_timeout_max_s must be >= timing.ack_timeout_s")
        if self.probe_after_s >= self.node_timeout_s:
            raise ValueError("timing.probe_after_s must be shorter than timing.node_timeout_s")
        return self


def default_nodes() -> list[NodeConfig]:
    return [
        NodeConfig(
            id=i,
            role="transceiver" if i < 4 else "receiver",
            url=f"socket://127.0.0.1:{7000 + i}",
            x=p[0],
            y=p[1],
            z=p[2],
        )
        for i, p in enumerate(_DEFAULT_POSITIONS_M)
    ]


class MeshConfig(BaseSettings):
    """The whole mesh: nodes, links, radio, TDMA timing.

    `superframe_rate_hz` sets the period; every transmitter gets one `slot_length_s` slot, with
    `guard_s` before each and after the last, and the table must fit into the period minus
    `sync_margin_s` (time the gateway needs to send SYNC and the nodes to start their clocks).
    """

    model_config = SettingsConfigDict(
        env_prefix="PCC_",
        env_nested_delimiter="__",
        extra="forbid",
        frozen=True,
        case_sensitive=False,
        allow_inf_nan=False,
    )

    nodes: list[NodeConfig] = Field(default_factory=default_nodes)
    links: list[str] = Field(default_factory=lambda: list(DEFAULT_LINKS))
    radio: RadioConfig = Field(default_factory=RadioConfig)
    timing: TimingConfig = Field(default_factory=TimingConfig)
    superframe_rate_hz: float = Field(default=40.0, gt=0, le=1000)
    # Defaults reproduce PROTOCOL.md 3.4: transmitters at 1, 3, 5, 7 ms after SYNC, reports from 9 ms.
    slot_length_s: float = Field(default=0.0015, gt=0)
    guard_s: float = Field(default=0.0005, ge=0)
    sync_margin_s: float = Field(default=0.0005, ge=0)
    node_urls: Annotated[list[str] | None, NoDecode] = Field(
        default=None, description="serial URLs of nodes 0, 1, ... in order; replaces each node's url"
    )

    @classmethod
    def settings_customise_sources(
        cls, settings_cls, init_settings, env_settings, dotenv_settings, file_secret_settings
    ):
        return layered_sources(settings_cls, init_settings, env_settings)

    @model_validator(mode="before")
    @classmethod
    def _apply_node_urls(cls, data: Any) -> Any:
        """`node_urls` replaces the nodes' URLs before validation, so each is checked as `nodes.i.url`."""
        if not isinstance(data, dict) or data.get("node_urls") is None:
            return data
        urls = data["node_urls"]
        if isinstance(urls, str):
            urls = [u.strip() for u in urls.split(",") if u.strip()]
        nodes = data.get("nodes")
        if nodes is None:
            nodes = [n.model_dump() for n in default_nodes()]
        nodes = [n.model_dump() if isinstance(n, BaseModel) else dict(n) for n in nodes]
        if len(urls) != len(nodes):
            raise ValueError(f"node_urls gives {len(urls)} URLs for {len(nodes)} nodes; give one per node, in order")
        for node, url in zip(nodes, urls, strict=True):
            node["url"] = url
        return {**data, "nodes": nodes, "node_urls": None}

    @field_validator("links")
    @classmethod
    def _link_syntax(cls, links: list[str]) -> list[str]:
        if not links:
            raise ValueError("at least one link is needed")
        seen = set()
        for i, link in enumerate(links):
            parts = link.split("-")
            if len(parts) != 2 or not all(p.isdigit() for p in parts):
                raise ValueError(f"link {i} ({link!r}) is not of the form 'tx-rx', e.g. '0-4'")
            if parts[0] == parts[1]:
                raise ValueError(f"link {i} ({link!r}) has the same node as transmitter and receiver")
            if link in seen:
                raise ValueError(f"link {link!r} is listed twice")
            seen.add(link)
        return links

    @model_validator(mode="after")
    def _consistent(self) -> MeshConfig:
        ids = [n.id for n in self.nodes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"nodes: ids must be unique, got {ids}")
        urls = [n.url for n in self.nodes]
        if len(set(urls)) != len(urls):
            raise ValueError("nodes: two nodes share one serial url")
        roles = {n.id: n.role for n in self.nodes}
        for link in self.links:
            tx, rx = (int(p) for p in link.split("-"))
            for what, node in (("transmitter", tx), ("receiver", rx)):
                if node not in roles:
                    raise ValueError(f"links: link {link} names {what} {node}, which is not in nodes")
            if roles[tx] != "transceiver":
                raise ValueError(f"links: link {link} has node {tx} as transmitter, but its role is receiver")
        if self.radio.frame_airtime_s() > self.slot_length_s:
            raise ValueError(
                f"slot_length_s = {self.slot_length_s * 1e3:.3f} ms is shorter than one frame on air "
                f"({self.radio.frame_airtime_s() * 1e3:.3f} ms with these radio settings)"
            )
        need = math.ceil(self.timing.epoch_deadline_s * self.superframe_rate_hz) + 2
        if self.timing.ring_capacity < need:
            raise ValueError(
                f"timing.ring_capacity: {self.timing.ring_capacity} superframes cannot hold them until "
                f"timing.epoch_deadline_s = {self.timing.epoch_deadline_s} s at {self.superframe_rate_hz:g} Hz; "
                f"use at least {need}"
            )
        # The slot table must fit the period (raises with the figures when it does not).
        compute_slot_table(self)
        return self

    # -- derived, read-only views ------------------------------------------------------------
    @property
    def period_s(self) -> float:
        return 1.0 / self.superframe_rate_hz

    @property
    def link_pairs(self) -> list[tuple[int, int]]:
        return [tuple(int(p) for p in link.split("-")) for link in self.links]  # type: ignore[misc]

    @property
    def transmitters(self) -> list[int]:
        """Nodes that transmit on at least one link, in the order of first use."""
        out: list[int] = []
        for tx, _ in self.link_pairs:
            if tx not in out:
                out.append(tx)
        return out

    @property
    def first_path_tap(self) -> int:
        return self.radio.taps_before_first_path

    def node(self, node_id: int) -> NodeConfig:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)


def _field_path(loc: tuple) -> str:
    return ".".join(str(p) for p in loc) or "(configuration)"


def _format_errors(exc: ValidationError, origin: str) -> str:
    parts = []
    for err in exc.errors():
        msg = err["msg"].removeprefix("Value error, ")
        loc = tuple(err["loc"])
        # model-level checks already start their message with the field(s) they concern
        parts.append(f"{_field_path(loc)}: {msg}" if loc else msg)
    return f"invalid mesh configuration ({origin}): " + "; ".join(parts)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The mesh part of a TOML file: its `[mesh]` table if it has one, else the top level."""
    data = read_toml_file(path)
    check_sections(data, path, set(MeshConfig.model_fields))
    if "mesh" in data:
        return table(data, "mesh", path)
    # The mesh at the top level: other areas' tables ([serve], ...) are theirs; unknown plain
    # keys stay in, to be refused as typos.
    return {k: v for k, v in data.items() if not isinstance(v, dict) or k in MeshConfig.model_fields}


def load_mesh_config(path: str | Path | None = None, **overrides: Any) -> MeshConfig:
    """Build the configuration: file, then `PCC_*` environment, then `overrides` (command line).

    Overrides that are None are ignored, so a CLI can pass its options straight through.
    Raises UserError naming the offending field.
    """
    file_data = read_toml(path) if path is not None else {}
    init = {k: v for k, v in overrides.items() if v is not None}
    origin = str(path) if path is not None else "defaults, environment and options"
    try:
        with file_layer(file_data):
            return MeshConfig(**init)
    except ValidationError as exc:
        raise UserError(_format_errors(exc, origin)) from None
    except ValueError as exc:  # a settings source failed to parse an environment variable
        raise UserError(f"invalid mesh configuration ({origin}): {exc}") from None
