"""The gateway's MQTT topic names (docs/contract.md, "MQTT"), in one place for the publisher and discovery."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topics:
    """`<prefix>/<gateway id>/...`; docs/mqtt.md describes each payload."""

    prefix: str
    gateway_id: str

    @property
    def base(self) -> str:
        return f"{self.prefix}/{self.gateway_id}"

    @property
    def status(self) -> str:
        return f"{self.base}/status"

    @property
    def position(self) -> str:
        return f"{self.base}/position"

    @property
    def occupancy(self) -> str:
        return f"{self.base}/occupancy"

    @property
    def people(self) -> str:
        return f"{self.base}/people"

    @property
    def event(self) -> str:
        return f"{self.base}/event"

    def zone_occupancy(self, zone_id: int) -> str:
        return f"{self.base}/zone/{int(zone_id)}/occupancy"

    @property
    def diagnostics(self) -> str:
        """The gateway's diagnostics (`mqtt.diagnostics`), retained JSON."""
        return f"{self.base}/diagnostics"

    def command(self, name: str) -> str:
        """Where Home Assistant (or anyone the broker's ACL lets write there) sends a command."""
        return f"{self.base}/command/{name}"

    @property
    def commands(self) -> str:
        """The subscription that takes every command."""
        return f"{self.base}/command/+"
