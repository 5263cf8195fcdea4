"""Repository functions over one SQLAlchemy engine.

Synchronous on purpose: the HTTP layer calls these through `asyncio.to_thread`, and the position
log is written in batches by one background task, so no database call ever runs on the event loop
between two superframes.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import create_engine, delete, event, insert, select, update
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from pcc.errors import UserError
from pcc.gateway.service.store.tables import (
    Calibration,
    LinkEvent,
    ModelRecord,
    NodeEvent,
    PositionRow,
    ZoneEventRow,
    ZoneRow,
)

REPO_ROOT = Path(__file__).resolve().parents[3]


def migrations_dir() -> Path:
    """Where the Alembic scripts are: `PCC_MIGRATIONS_DIR`, else the source tree's `migrations/`."""
    override = os.environ.get("PCC_MIGRATIONS_DIR")
    path = Path(override) if override else REPO_ROOT / "migrations"
    if not (path / "env.py").exists():
        raise UserError(f"database migrations not found in {path} (set PCC_MIGRATIONS_DIR)")
    return path


def sqlite_url_for(path: str | Path) -> str:
    return f"sqlite:///{Path(path).resolve()}"


def _alembic_config(url: str):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir()))
    # '%' is Alembic's interpolation character; a password may contain it.
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def migrate(url: str, revision: str = "head", *, downgrade: bool = False) -> None:
    """Run the Alembic migrations (the gateway does `upgrade head` at every start)."""
    from alembic import command

    make_engine(url).dispose()
    cfg = _alembic_config(url)
    try:
        if downgrade:
            command.downgrade(cfg, revision)
        else:
            command.upgrade(cfg, revision)
    except OperationalError as exc:
        raise UserError(f"cannot migrate database {make_url(url).render_as_string(hide_password=True)}: {exc.orig}") from exc


def make_engine(url: str) -> Engine:
    try:
        parsed = make_url(url)
    except ArgumentError as exc:
        raise UserError(f"--db: not a SQLAlchemy URL: {url!r}") from exc
    if parsed.get_backend_name() == "sqlite":
        database = parsed.database
        if database and database != ":memory:":
            folder = Path(database).parent
            if not folder.exists():
                raise UserError(f"--db: folder {folder} of the SQLite file does not exist")
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 15})

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record):  # WAL: readers never wait for the log writer
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        return engine
    try:
        return create_engine(url, pool_pre_ping=True)
    except ModuleNotFoundError as exc:
        raise UserError(f"--db: the driver for {parsed.get_backend_name()} is not installed ({exc})") from exc


@dataclass(frozen=True)
class CalibrationData:
    id: int
    created_t: float
    kind: str
    points: list
    matrix: list
    residuals_m: list
    rmse_m: float
    n_points: int
    model_hash: str | None
    active: bool

    @classmethod
    def of(cls, row: Calibration) -> CalibrationData:
        return cls(
            id=row.id,
            created_t=row.created_t,
            kind=row.kind,
            points=list(row.points),
            matrix=[list(r) for r in row.matrix],
            residuals_m=list(row.residuals_m),
            rmse_m=row.rmse_m,
            n_points=row.n_points,
            model_hash=row.model_hash,
            active=row.active,
        )


@dataclass(frozen=True)
class ModelData:
    id: int
    sha256: str
    path: str
    meta: dict
    registered_t: float
    activated_t: float | None
    active: bool

    @classmethod
    def of(cls, row: ModelRecord) -> ModelData:
        return cls(row.id, row.sha256, row.path, dict(row.meta), row.registered_t, row.activated_t, row.active)


class Store:
    """The gateway's database. `Store(url)` migrates to head before anything else touches it."""

    def __init__(self, url: str, *, run_migrations: bool = True) -> None:
        self.url = url
        self.engine = make_engine(url)  # validates the URL and the SQLite folder first
        if run_migrations:
            migrate(url)
        self._session = sessionmaker(self.engine, expire_on_commit=False)

    def close(self) -> None:
        self.engine.dispose()

    def session(self) -> Session:
        return self._session()

    # --- calibrations -------------------------------------------------------------------------
    def add_calibration(
        self,
        *,
        kind: str,
        points: list,
        matrix: list,
        residuals_m: list,
        rmse_m: float,
        model_hash: str | None,
        activate: bool = True,
        created_t: float | None = None,
    ) -> CalibrationData:
        with self.session() as s, s.begin():
            if activate:
                s.execute(update(Calibration).where(Calibration.active.is_(True)).values(active=False))
            row = Calibration(
                created_t=time.time() if created_t is None else created_t,
                kind=kind,
                points=points,
                matrix=matrix,
                residuals_m=residuals_m,
                rmse_m=float(rmse_m),
                n_points=len(points),
                model_hash=model_hash,
                active=activate,
            )
            s.add(row)
            s.flush()
            return CalibrationData.of(row)

    def active_calibration(self) -> CalibrationData | None:
        with self.session() as s:
            row = s.scalars(
                select(Calibration).where(Calibration.active.is_(True)).order_by(Calibration.id.desc())
            ).first()
            return CalibrationData.of(row) if row else None

    def activate_calibration_for_model(self, model_hash: str) -> CalibrationData | None:
        """Make the newest calibration fitted for this model the active one (None if it has none)."""
        with self.session() as s, s.begin():
            row = s.scalars(
                select(Calibration).where(Calibration.model_hash == model_hash).order_by(Calibration.id.desc())
            ).first()
            if row is None:
                s.execute(update(Calibration).where(Calibration.active.is_(True)).values(active=False))
                return None
            s.execute(update(Calibration).where(Calibration.id != row.id).values(active=False))
            row.active = True
            s.flush()
            return CalibrationData.of(row)

    def calibration(self, calibration_id: int) -> CalibrationData | None:
        with self.session() as s:
            row = s.get(Calibration, calibration_id)
            return CalibrationData.of(row) if row else None

    def activate_calibration(self, calibration_id: int) -> CalibrationData | None:
        """Make this stored calibration the active one (None, and nothing changed, if there is none)."""
        with self.session() as s, s.begin():
            row = s.get(Calibration, calibration_id)
            if row is None:
                return None
            s.execute(update(Calibration).where(Calibration.id != row.id).values(active=False))
            row.active = True
            s.flush()
            return CalibrationData.of(row)

    def calibrations(self, limit: int = 50) -> list[CalibrationData]:
        with self.session() as s:
            rows = s.scalars(select(Calibration).order_by(Calibration.id.desc()).limit(limit))
            return [CalibrationData.of(r) for r in rows]

    # --- model registry -----------------------------------------------------------------------
    def register_model(self, *, sha256: str, path: str, meta: dict, activate: bool) -> ModelData:
        """Insert or update the model with this hash; activating it deactivates the others."""
        now = time.time()
        with self.session() as s, s.begin():
            row = s.scalars(select(ModelRecord).where(ModelRecord.sha256 == sha256)).first()
            if row is None:
                row = ModelRecord(sha256=sha256, path=path, meta=meta, registered_t=now, active=False)
                s.add(row)
            else:
                row.path = path
                row.meta = meta
            if activate:
                s.execute(update(ModelRecord).where(ModelRecord.sha256 != sha256).values(active=False))
                row.active = True
                row.activated_t = now
            s.flush()
            return ModelData.of(row)

    def active_model(self) -> ModelData | None:
        with self.session() as s:
            row = s.scalars(select(ModelRecord).where(ModelRecord.active.is_(True))).first()
            return ModelData.of(row) if row else None

    def models(self) -> list[ModelData]:
        with self.session() as s:
            return [ModelData.of(r) for r in s.scalars(select(ModelRecord).order_by(ModelRecord.id))]

    # --- position log -------------------------------------------------------------------------
    def log_positions(self, rows: Sequence[dict]) -> int:
        """One executemany for a batch of positions (keys as `PositionRow`'s columns)."""
        if not rows:
            return 0
        with self.session() as s, s.begin():
            s.execute(insert(PositionRow), list(rows))
        return len(rows)

    def prune_positions(self, older_than_t: float) -> int:
        with self.session() as s, s.begin():
            result = s.execute(delete(PositionRow).where(PositionRow.t < older_than_t))
            return int(result.rowcount or 0)

    def thin_positions(self, t_start: float, t_end: float, step_s: float) -> int:
        """Keep the first row (lowest id) of each `step_s` bucket of t in [t_start, t_end), delete the rest.

        Buckets are floor(t / step_s), aligned like the callers' ranges, so no bucket is split
        between two calls: FLOOR in PostgreSQL (where a cast rounds), a truncating cast in SQLite
        (whose floor() needs the optional math functions); t is positive Unix time."""
        from sqlalchemy import BigInteger, cast, func

        scaled = PositionRow.t / step_s
        bucket = func.floor(scaled) if self.engine.dialect.name == "postgresql" else cast(scaled, BigInteger)
        in_range = (PositionRow.t >= t_start) & (PositionRow.t < t_end)
        keep = select(func.min(PositionRow.id)).where(in_range).group_by(bucket)
        with self.session() as s, s.begin():
            result = s.execute(delete(PositionRow).where(in_range, PositionRow.id.not_in(keep)))
            return int(result.rowcount or 0)

    def positions(self, t_start: float, t_end: float, limit: int = 100_000) -> list[PositionRow]:
        with self.session() as s:
            return list(
                s.scalars(
                    select(PositionRow)
                    .where(PositionRow.t >= t_start, PositionRow.t <= t_end)
                    .order_by(PositionRow.t)
                    .limit(limit)
                )
            )

    def positions_downsampled(self, t_start: float, t_end: float, max_points: int) -> tuple[list[PositionRow], int]:
        """At most `max_points` rows of [t_start, t_end], evenly spaced in row order (the log holds one
        row per superframe, so that is even in time), and how many rows the span holds."""
        from sqlalchemy import func

        span = (PositionRow.t >= t_start, PositionRow.t <= t_end)
        with self.session() as s:
            total = int(s.scalar(select(func.count()).select_from(PositionRow).where(*span)) or 0)
            query = select(PositionRow).where(*span).order_by(PositionRow.t)
            if total <= max_points:
                return list(s.scalars(query)), total
            step = total / max_points
            rows = list(s.scalars(query))
            return [rows[int(i * step)] for i in range(max_points)], total

    def count_positions(self) -> int:
        from sqlalchemy import func

        with self.session() as s:
            return int(s.scalar(select(func.count()).select_from(PositionRow)) or 0)

    # --- node and link events -----------------------------------------------------------------
    def log_node_events(self, events: Iterable[dict]) -> None:
        events = list(events)
        if events:
            with self.session() as s, s.begin():
                s.execute(insert(NodeEvent), events)

    def log_link_events(self, events: Iterable[dict]) -> None:
        events = list(events)
        if events:
            with self.session() as s, s.begin():
                s.execute(insert(LinkEvent), events)

    def node_events(self, limit: int = 100) -> list[NodeEvent]:
        with self.session() as s:
            return list(s.scalars(select(NodeEvent).order_by(NodeEvent.id.desc()).limit(limit)))

    def link_events(self, limit: int = 100) -> list[LinkEvent]:
        with self.session() as s:
            return list(s.scalars(select(LinkEvent).order_by(LinkEvent.id.desc()).limit(limit)))

    # --- zones and zone events ----------------------------------------------------------------
    @staticmethod
    def _zone(row: ZoneRow) -> dict:
        return {"id": row.id, "name": row.name, "polygon": [list(p) for p in row.polygon], "margin_m": row.margin_m,
                "dwell_s": row.dwell_s}

    def zones(self) -> list[dict]:
        with self.session() as s:
            return [self._zone(r) for r in s.scalars(select(ZoneRow).order_by(ZoneRow.id))]

    def add_zone(self, *, name: str, polygon: list, margin_m: float, dwell_s: float) -> dict:
        now = time.time()
        with self.session() as s, s.begin():
            row = ZoneRow(name=name, polygon=polygon, margin_m=float(margin_m), dwell_s=float(dwell_s), created_t=now,
                          updated_t=now)
            s.add(row)
            s.flush()
            return self._zone(row)

    def update_zone(self, zone_id: int, *, name: str, polygon: list, margin_m: float, dwell_s: float) -> dict | None:
        with self.session() as s, s.begin():
            row = s.get(ZoneRow, zone_id)
            if row is None:
                return None
            row.name, row.polygon, row.margin_m, row.dwell_s = name, polygon, float(margin_m), float(dwell_s)
            row.updated_t = time.time()
            s.flush()
            return self._zone(row)

    def delete_zone(self, zone_id: int) -> bool:
        """The zone and its events, in one transaction."""
        with self.session() as s, s.begin():
            row = s.get(ZoneRow, zone_id)
            if row is None:
                return False
            s.execute(delete(ZoneEventRow).where(ZoneEventRow.zone_id == zone_id))
            s.delete(row)
            return True

    def log_zone_events(self, events: Iterable[dict]) -> None:
        """Rows with zone_id, name, event, t."""
        events = list(events)
        if events:
            with self.session() as s, s.begin():
                s.execute(insert(ZoneEventRow), events)

    def zone_events(self, zone_id: int, t_start: float | None = None, t_end: float | None = None,
                    limit: int = 10_000) -> list[dict]:
        query = select(ZoneEventRow).where(ZoneEventRow.zone_id == zone_id)
        if t_start is not None:
            query = query.where(ZoneEventRow.t >= t_start)
        if t_end is not None:
            query = query.where(ZoneEventRow.t <= t_end)
        with self.session() as s:
            rows = s.scalars(query.order_by(ZoneEventRow.t, ZoneEventRow.id).limit(limit))
            return [{"type": "zone", "zone": r.zone_id, "name": r.name, "event": r.event, "t": r.t} for r in rows]
