"""Tables. Times are Unix seconds (float); JSON columns hold small, self-describing documents."""

from __future__ import annotations

from sqlalchemy import JSON, Boolean, Float, Index, Integer, String
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class Base(DeclarativeBase):
    pass


class Calibration(Base):
    """One fitted chart -> metres transform. Exactly one row is active once any fit succeeded."""

    __tablename__ = "calibrations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    created_t: Mapped[float] = mapped_column(Float, nullable=False)
    kind: Mapped[str] = mapped_column(String(16), nullable=False)  # affine | similarity
    points: Mapped[list] = mapped_column(JSON, nullable=False)  # [{x, y, chart: [u, v], ...}]
    matrix: Mapped[list] = mapped_column(JSON, nullable=False)  # [[a, b, c], [d, e, f]]
    residuals_m: Mapped[list] = mapped_column(JSON, nullable=False)  # one per point
    rmse_m: Mapped[float] = mapped_column(Float, nullable=False)
    n_points: Mapped[int] = mapped_column(Integer, nullable=False)
    model_hash: Mapped[str | None] = mapped_column(String(64), nullable=True)
    active: Mapped[bool] = mapped_column(Boolean, nullable=False, default=False)


class ModelRecord(Base):
    """A model directory the gateway has loaded; `active` marks the one serving."""

    __tablename__ = "models"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    sha256: Mapped[str] = mapped_column(String(64), nullable=False, unique=True)
    path: Mapped[str] = mapped_column(String(1024), nullable=False)
    meta: Mapped[dict] = mapped_column(JSON, nullable=False)
    registered_t: Mapped[float] = mapped_column(Float, nullable=False)
    activated_t: Mapped[float | None] = mapped_column(Float, nullable=True)
    active: Mapped[bool] = mapped_column(Boolean, nullable=False, default=False)


class PositionRow(Base):
    """The position log: one row per superframe position, pruned by the retention setting."""

    __tablename__ = "positions"
    __table_args__ = (Index("ix_positions_t", "t"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    seq: Mapped[int] = mapped_column(Integer, nullable=False)
    t: Mapped[float] = mapped_column(Float, nullable=False)
    x: Mapped[float | None] = mapped_column(Float, nullable=True)
    y: Mapped[float | None] = mapped_column(Float, nullable=True)
    u: Mapped[float] = mapped_column(Float, nullable=False)
    v: Mapped[float] = mapped_column(Float, nullable=False)
    calibrated: Mapped[bool] = mapped_column(Boolean, nullable=False)
    quality: Mapped[float] = mapped_column(Float, nullable=False)
    n_links: Mapped[int] = mapped_column(Integer, nullable=False)


class NodeEvent(Base):
    """A node changed state (connected, lost, reconfigured ...)."""

    __tablename__ = "node_events"
    __table_args__ = (Index("ix_node_events_t", "t"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    t: Mapped[float] = mapped_column(Float, nullable=False)
    node_id: Mapped[int] = mapped_column(Integer, nullable=False)
    event: Mapped[str] = mapped_column(String(32), nullable=False)
    detail: Mapped[dict] = mapped_column(JSON, nullable=False, default=dict)


class LinkEvent(Base):
    """A link went missing or came back."""

    __tablename__ = "link_events"
    __table_args__ = (Index("ix_link_events_t", "t"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    t: Mapped[float] = mapped_column(Float, nullable=False)
    link: Mapped[str] = mapped_column(String(16), nullable=False)
    event: Mapped[str] = mapped_column(String(32), nullable=False)
    detail: Mapped[dict] = mapped_column(JSON, nullable=False, default=dict)


class ZoneRow(Base):
    """A zone: a named polygon in room metres with its hysteresis (gateway/service/zones/geometry.py)."""

    __tablename__ = "zones"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(64), nullable=False, unique=True)
    polygon: Mapped[list] = mapped_column(JSON, nullable=False)  # [[x, y], ...] in metres
    margin_m: Mapped[float] = mapped_column(Float, nullable=False)
    dwell_s: Mapped[float] = mapped_column(Float, nullable=False)
    created_t: Mapped[float] = mapped_column(Float, nullable=False)
    updated_t: Mapped[float] = mapped_column(Float, nullable=False)


class ZoneEventRow(Base):
    """Someone entered or left a zone (deleted with the zone)."""

    __tablename__ = "zone_events"
    __table_args__ = (Index("ix_zone_events_zone_t", "zone_id", "t"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    zone_id: Mapped[int] = mapped_column(Integer, nullable=False)
    name: Mapped[str] = mapped_column(String(64), nullable=False)  # the zone's name at the time
    event: Mapped[str] = mapped_column(String(8), nullable=False)  # enter | exit
    t: Mapped[float] = mapped_column(Float, nullable=False)
