"""Alembic environment: runs loadsim's migrations against the URL the caller names.

The URL comes from ``config.attributes["url"]`` (set by
:func:`loadsim.storage.db.upgrade_to_head`), else ``-x url=...``, else
``$LOADSIM_DATABASE_URL``; ``postgresql://`` URLs use psycopg 3. A caller may instead hand an
open connection in ``config.attributes["connection"]`` (on SQLite with foreign keys off).

The whole upgrade is one transaction, so a failed migration leaves the schema as it was, and
two processes starting at once migrate one after the other: on PostgreSQL under an advisory
lock, on SQLite under the write lock (``BEGIN IMMEDIATE``). SQLite runs in batch mode (tables
are rebuilt to alter them), with foreign keys off meanwhile and ``PRAGMA foreign_key_check``
before the commit.
"""

from __future__ import annotations

import os
from logging.config import fileConfig

from alembic import context
from alembic.util import CommandError
from sqlalchemy import Connection, create_engine, event, pool, text

from loadsim.storage.db import DATABASE_URL_ENV, normalize_url
from loadsim.storage.models import Base

config = context.config
if config.config_file_name is not None and config.attributes.get("configure_logger", True):
    fileConfig(config.config_file_name, disable_existing_loggers=False)

target_metadata = Base.metadata
#: pg_advisory_xact_lock key held during an upgrade (any constant unique to loadsim).
MIGRATION_LOCK_KEY = 0x6C6F616473696D  # "loadsim"


def database_url() -> str:
    url = config.attributes.get("url") or context.get_x_argument(as_dictionary=True).get("url") or os.environ.get(DATABASE_URL_ENV)
    if not url:
        raise CommandError(f"no database URL: set {DATABASE_URL_ENV} or pass -x url=...")
    return normalize_url(url)


def run_migrations_offline() -> None:
    """Print the SQL of the migrations (``alembic upgrade head --sql``)."""
    url = database_url()
    context.configure(
        url=url,
        target_metadata=target_metadata,
        literal_binds=True,
        dialect_opts={"paramstyle": "named"},
        render_as_batch=url.startswith("sqlite"),
    )
    with context.begin_transaction():
        context.run_migrations()


def _migrate(connection: Connection) -> None:
    sqlite = connection.dialect.name == "sqlite"
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=sqlite,
        transactional_ddl=True,
        compare_type=True,
        compare_server_default=True,
    )
    with context.begin_transaction():
        if connection.dialect.name == "postgresql":
            connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
        context.run_migrations()
        if sqlite:
            broken = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
            if broken:
                raise RuntimeError(f"migration left rows with dangling foreign keys: {broken[:5]}")


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _migrate(connection)
        return
    url = database_url()
    if url.startswith("sqlite"):
        engine = create_engine(url, poolclass=pool.NullPool, connect_args={"timeout": 60})

        @event.listens_for(engine, "connect")
        def _sqlite_connect(dbapi_connection, _record):
            # A table rebuilt in batch mode is dropped and re-created: with foreign keys on,
            # the drop would cascade into the rows that refer to it.
            dbapi_connection.execute("PRAGMA foreign_keys=OFF")
            # Let SQLAlchemy, not the driver, begin transactions (the driver would not for DDL) ...
            dbapi_connection.isolation_level = None

        @event.listens_for(engine, "begin")
        def _sqlite_begin(connection):
            # ... and take the write lock at once: one upgrade at a time, each all or nothing.
            connection.exec_driver_sql("BEGIN IMMEDIATE")
    else:
        engine = create_engine(url, poolclass=pool.NullPool)
    try:
        with engine.connect() as connection:
            _migrate(connection)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
