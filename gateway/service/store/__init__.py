"""Persistence: SQLAlchemy 2 models, Alembic migrations run at start, repository functions.

A SQLite file by default, any SQLAlchemy URL (PostgreSQL) otherwise. Everything the gateway must
find again after a restart lives here: the calibrations, the model registry, the position log and
the node and link events.
"""

from pcc.gateway.service.store.store import Store, migrate, sqlite_url_for
from pcc.gateway.service.store.tables import (
    Base,
    Calibration,
    LinkEvent,
    ModelRecord,
    NodeEvent,
    PositionRow,
    ZoneEventRow,
    ZoneRow,
)

__all__ = [
    "Base",
    "Calibration",
    "LinkEvent",
    "ModelRecord",
    "NodeEvent",
    "PositionRow",
    "Store",
    "ZoneEventRow",
    "ZoneRow",
    "migrate",
    "sqlite_url_for",
]
