"""Alembic environment: the URL comes from the caller (pcc.gateway.service.store.store.migrate) or PCC_DB_URL."""

from __future__ import annotations

import os

from alembic import context
from sqlalchemy import engine_from_config, pool

from pcc.gateway.service.store.tables import Base

config = context.config
url = config.get_main_option("sqlalchemy.url") or os.environ.get("PCC_DB_URL")
if not url:
    raise SystemExit("no database URL: set PCC_DB_URL (e.g. sqlite:///data/pcc.db)")
target_metadata = Base.metadata


def run_migrations_offline() -> None:
    context.configure(url=url, target_metadata=target_metadata, literal_binds=True, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    section = dict(config.get_section(config.config_ini_section) or {})
    section["sqlalchemy.url"] = url
    connectable = engine_from_config(section, prefix="sqlalchemy.", poolclass=pool.NullPool)
    with connectable.connect() as connection:
        # batch mode: SQLite cannot ALTER most things, Alembic rebuilds the table instead
        context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True)
        with context.begin_transaction():
            context.run_migrations()
    connectable.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
