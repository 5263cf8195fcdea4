"""The real migrations on a real SQLite file and a real PostgreSQL server."""

from __future__ import annotations

import pytest
from sqlalchemy import create_engine, inspect

from pcc.errors import UserError
from pcc.gateway.service.store import Store, migrate

TABLES = {"calibrations", "models", "positions", "node_events", "link_events", "zones", "zone_events"}


def _tables(url: str) -> set[str]:
    engine = create_engine(url)
    try:
        return set(inspect(engine).get_table_names()) - {"alembic_version"}
    finally:
        engine.dispose()


def check_migration_round_trip(url: str) -> None:
    migrate(url)
    assert _tables(url) == TABLES
    store = Store(url, run_migrations=False)
    store.add_calibration(kind="affine", points=[{"x": 0.0, "y": 0.0, "chart": [0.0, 0.0]}] * 3,
                          matrix=[[1, 0, 0], [0, 1, 0]], residuals_m=[0, 0, 0], rmse_m=0.0, model_hash=None)
    store.close()
    migrate(url, "0001", downgrade=True)
    assert _tables(url) == {"calibrations", "models"}
    migrate(url, "base", downgrade=True)
    assert _tables(url) == set()
    migrate(url)
    assert _tables(url) == TABLES
    store = Store(url)
    assert store.active_calibration() is None  # the downgrade dropped it with its table
    store.close()


def test_migrations_upgrade_downgrade_upgrade_sqlite(sqlite_url):
    check_migration_round_trip(sqlite_url)


@pytest.mark.postgres
def test_migrations_upgrade_downgrade_upgrade_postgres(postgres_url):
    check_migration_round_trip(postgres_url)
    store = Store(postgres_url)
    try:
        check_repository(store)
    finally:
        store.close()
        migrate(postgres_url, "base", downgrade=True)


def check_repository(store: Store) -> None:
    a = store.add_calibration(kind="affine", points=[{"x": 1.0, "y": 2.0, "chart": [0.1, 0.2]}],
                              matrix=[[1, 0, 0], [0, 1, 0]], residuals_m=[0.01], rmse_m=0.01, model_hash="ab")
    b = store.add_calibration(kind="similarity", points=[], matrix=[[2, 0, 1], [0, 2, 1]],
                              residuals_m=[], rmse_m=0.0, model_hash="ab")
    active = store.active_calibration()
    assert active is not None and active.id == b.id and active.matrix == [[2, 0, 1], [0, 2, 1]]
    assert [c.id for c in store.calibrations()] == [b.id, a.id]
    assert not store.calibrations()[1].active

    store.register_model(sha256="1" * 64, path="/m1", meta={"links": 14}, activate=True)
    store.register_model(sha256="2" * 64, path="/m2", meta={}, activate=True)
    store.register_model(sha256="1" * 64, path="/m1b", meta={"links": 14}, activate=False)
    assert store.active_model().sha256 == "2" * 64
    assert len(store.models()) == 2

    rows = [dict(seq=i, t=100.0 + i, x=float(i), y=None, u=0.0, v=0.0, calibrated=False, quality=0.5, n_links=14)
            for i in range(50)]
    assert store.log_positions(rows) == 50
    assert store.prune_positions(older_than_t=120.0) == 20
    assert store.count_positions() == 30
    assert [p.seq for p in store.positions(130.0, 132.0)] == [30, 31, 32]

    store.log_node_events([{"t": 1.0, "node_id": 3, "event": "lost", "detail": {"after_s": 1.0}}])
    store.log_link_events([{"t": 1.0, "link": "0-4", "event": "missing", "detail": {}}])
    assert store.node_events()[0].event == "lost"
    assert store.link_events()[0].link == "0-4"


def test_repository_sqlite(sqlite_url):
    store = Store(sqlite_url)
    try:
        check_repository(store)
    finally:
        store.close()


def test_bad_urls_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="not a SQLAlchemy URL"):
        Store("no-such-scheme")
    with pytest.raises(UserError, match="does not exist"):
        Store(f"sqlite:///{tmp_path}/missing/folder/x.db")
