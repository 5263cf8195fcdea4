"""Settings of the MQTT publisher: the `[mqtt]` table, `PCC_MQTT_*` variables, `--mqtt-url`.

Same layering as the service settings (`pcc.gateway.settings_file`): file, then environment, then the
command line, each winning over the one before. Unknown keys in the table are refused, so a typo
(`topic_prefx`) is an error at start, not a silently ignored setting. No URL: no MQTT.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from pcc.gateway.settings_file import load_table_settings

_TOPIC_LEVEL = re.compile(r"^[A-Za-z0-9_-]+$")
_TOPIC_PATH = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")


class MqttSettings(BaseSettings):
    """The MQTT publisher (docs/mqtt.md). Environment: `PCC_MQTT_URL`, `PCC_MQTT_USERNAME`, ..."""

    model_config = SettingsConfigDict(env_prefix="PCC_MQTT_", extra="forbid", frozen=True, allow_inf_nan=False)

    url: str | None = Field(None, description="mqtt://host:port (mqtts:// for TLS); user:password@ may be given here")
    username: str | None = None
    password: SecretStr | None = Field(None, repr=False)
    tls: bool = Field(False, description="TLS to the broker (implied by mqtts://)")
    ca_file: Path | None = Field(None, description="CA bundle for the broker's certificate (default: the system's)")
    cert_file: Path | None = Field(None, description="client certificate (mutual TLS)")
    key_file: Path | None = Field(None, description="client key (mutual TLS)")
    tls_insecure: bool = Field(False, description="do not check the broker's host name against its certificate")
    topic_prefix: str = Field("pcc", description="topics are <topic_prefix>/<gateway_id>/...")
    gateway_id: str | None = Field(None, description="this gateway in topics and Home Assistant; default: the id "
                                   "made once and kept in <data_dir>/gateway_id (pcc.gateway.service.identity)")
    device_name: str | None = Field(None, description="the Home Assistant device's name; default PCC gateway <id>")
    configuration_url: str | None = Field(None, description="the dashboard's address in Home Assistant's device page; "
                                          "default: the serve address")
    diagnostics_interval_s: float = Field(10.0, gt=0, le=3600, description="diagnostics (links, rate, latency) are "
                                          "published this often, and at once when a state in them changes")
    client_id: str | None = Field(None, description="MQTT client id; default pcc-<gateway_id>")
    position_rate_hz: float = Field(2.0, gt=0, le=1000, description="positions per second on MQTT; at or above "
                                    "the superframe rate (40) every position is sent")
    discovery: bool = Field(True, description="publish Home Assistant device discovery")
    discovery_prefix: str = "homeassistant"
    keepalive_s: int = Field(30, ge=5, le=3600)
    reconnect_min_s: float = Field(0.5, gt=0, le=60)
    reconnect_max_s: float = Field(30.0, gt=0, le=3600)
    timeout_s: float = Field(10.0, gt=0, le=600, description="how long to wait for the broker to answer a "
                             "connect or acknowledge a message before the connection counts as lost")
    queue_size: int = Field(256, ge=8, le=100_000, description="bus messages queued for the publisher")
    buffer_size: int = Field(1000, ge=1, le=1_000_000, description="events kept while the broker is away")

    @field_validator("topic_prefix", "discovery_prefix")
    @classmethod
    def _topic_path(cls, value: str) -> str:
        if not _TOPIC_PATH.match(value):
            raise ValueError(f"{value!r}: topic levels of letters, digits, '_' and '-' separated by '/' "
                             f"(no wildcards, no leading or trailing '/')")
        return value

    @field_validator("gateway_id")
    @classmethod
    def _topic_level(cls, value: str | None) -> str | None:
        if value is not None and not _TOPIC_LEVEL.match(value):
            raise ValueError(f"{value!r}: letters, digits, '_' and '-' only (it is one topic level)")
        return value

    @field_validator("url")
    @classmethod
    def _url(cls, value: str | None) -> str | None:
        if value is None:
            return None
        parts = urlsplit(value)
        if parts.scheme not in ("mqtt", "mqtts"):
            raise ValueError(f"{value!r}: expected mqtt://HOST:PORT or mqtts://HOST:PORT")
        try:
            port = parts.port
        except ValueError:
            port = -1
        if not parts.hostname or (port is not None and not 0 < port < 65536):
            raise ValueError(f"{value!r}: expected mqtt://HOST:PORT, e.g. mqtt://127.0.0.1:1883")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> MqttSettings:
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError("reconnect_max_s must be >= reconnect_min_s")
        if (self.cert_file is None) != (self.key_file is None):
            raise ValueError("cert_file and key_file go together (mutual TLS)")
        for name in ("ca_file", "cert_file", "key_file"):
            path = getattr(self, name)
            if path is not None and not path.is_file():
                raise ValueError(f"{name}: {path} does not exist")
        return self

    @property
    def enabled(self) -> bool:
        return self.url is not None

    @property
    def host(self) -> str:
        assert self.url is not None
        return urlsplit(self.url).hostname or ""

    @property
    def port(self) -> int:
        assert self.url is not None
        parts = urlsplit(self.url)
        return parts.port or (8883 if self.use_tls else 1883)

    @property
    def use_tls(self) -> bool:
        return self.tls or (self.url or "").startswith("mqtts://")

    def credentials(self) -> tuple[str | None, str | None]:
        """User name and password: the settings' own, else those in the URL."""
        parts = urlsplit(self.url or "")
        user = self.username if self.username is not None else (unquote(parts.username) if parts.username else None)
        if self.password is not None:
            password = self.password.get_secret_value()
        else:
            password = unquote(parts.password) if parts.password else None
        return user, password

    def effective_client_id(self) -> str:
        return self.client_id or f"pcc-{self.gateway_id}"

    def resolved(self, gateway_id: str, configuration_url: str | None = None) -> MqttSettings:
        """With the gateway's id (`pcc.gateway.service.identity`) and dashboard address filled in
        where the settings left them open."""
        return self.model_copy(update={"gateway_id": self.gateway_id or gateway_id,
                                       "configuration_url": self.configuration_url or configuration_url})

    def redacted_url(self) -> str:
        return f"{'mqtts' if self.use_tls else 'mqtt'}://{self.host}:{self.port}"


def load_mqtt_settings(path: str | Path | None = None, **overrides: Any) -> MqttSettings:
    """File `[mqtt]` table, then `PCC_MQTT_*` environment, then `overrides` (None values ignored)."""
    return load_table_settings(MqttSettings, path, "mqtt", overrides)
