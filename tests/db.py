"""Database fixtures: a test that asks for ``database_url`` runs once on SQLite, once on PostgreSQL.

- ``sqlite``: a fresh database file in the test's ``tmp_path``.
- ``postgresql``: a database made for the test session on the server at
  ``$LOADSIM_TEST_POSTGRES_URL`` (its role needs CREATEDB; ``source .ci/postgres`` starts such a
  server), dropped at the end; before each test its ``public`` schema is dropped and made anew,
  and connections left open by earlier tests are closed.

Without ``$LOADSIM_TEST_POSTGRES_URL`` the PostgreSQL runs are skipped, except under CI
(``$CI`` set and not false), where they fail: CI must test against a real PostgreSQL.

The databases are empty: ``migrated_engine`` gives an engine on one brought to the newest
migration. Import the fixtures into a conftest: ``from tests.db import database_url``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from uuid import uuid4

import pytest
from sqlalchemy import Engine, create_engine, exc, make_url
from sqlalchemy.pool import NullPool

from loadsim.storage.db import make_engine, mask_url, normalize_url, upgrade_to_head

__all__ = [
    "POSTGRES_URL_ENV",
    "BACKENDS",
    "running_in_ci",
    "postgres_session_database",
    "scratch_postgres_database",
    "database_url",
    "migrated_engine",
    "reset_postgres_schema",
]

POSTGRES_URL_ENV = "LOADSIM_TEST_POSTGRES_URL"
BACKENDS = ("sqlite", "postgresql")


def running_in_ci() -> bool:
    """Whether ``$CI`` says this is a CI run (set, and not ``0``/``false``/``no``)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _reason(error: BaseException) -> str:
    original = getattr(error, "orig", None) or error
    lines = str(original).strip().splitlines()
    return lines[0] if lines else type(original).__name__


def _admin_engine(url: str) -> Engine:
    return create_engine(url, isolation_level="AUTOCOMMIT", poolclass=NullPool, connect_args={"connect_timeout": 10})


@contextlib.contextmanager
def scratch_postgres_database(prefix: str) -> Iterator[str]:
    """URL of a new, empty database on ``$LOADSIM_TEST_POSTGRES_URL``'s server, dropped afterwards.

    Skips without that variable, except under CI, where it fails.
    """
    configured = os.environ.get(POSTGRES_URL_ENV, "").strip()
    if not configured:
        reason = f"${POSTGRES_URL_ENV} is not set (`source .ci/postgres` starts a throw-away PostgreSQL)"
        if running_in_ci():
            pytest.fail(f"CI must test on PostgreSQL, but {reason}", pytrace=False)
        pytest.skip(reason)
    server = make_url(normalize_url(configured))
    name = f"{prefix}_{uuid4().hex[:12]}"
    admin = _admin_engine(server.render_as_string(hide_password=False))
    try:
        with admin.connect() as connection:
            connection.exec_driver_sql(f'CREATE DATABASE "{name}"')
    except exc.DBAPIError as error:
        admin.dispose()
        pytest.fail(
            f"cannot make a test database on {mask_url(server)} (${POSTGRES_URL_ENV}): {_reason(error)}",
            pytrace=False,
        )
    try:
        yield server.set(database=name).render_as_string(hide_password=False)
    finally:
        with contextlib.suppress(exc.DBAPIError), admin.connect() as connection:
            connection.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.dispose()


@pytest.fixture(scope="session")
def postgres_session_database() -> Iterator[str]:
    """URL of a database made for this session on ``$LOADSIM_TEST_POSTGRES_URL``'s server."""
    with scratch_postgres_database("loadsim_test") as url:
        yield url


def reset_postgres_schema(url: str) -> None:
    """Empty a PostgreSQL database: close its other connections, then drop and remake ``public``."""
    engine = _admin_engine(url)
    try:
        with engine.connect() as connection:
            connection.exec_driver_sql(
                "SELECT pg_terminate_backend(pid) FROM pg_stat_activity"
                " WHERE datname = current_database() AND pid <> pg_backend_pid()"
                " AND usename = current_user AND backend_type = 'client backend'"  # not autovacuum, say
            )
            connection.exec_driver_sql("SET lock_timeout = '10s'")
            connection.exec_driver_sql("DROP SCHEMA IF EXISTS public CASCADE")
            connection.exec_driver_sql("CREATE SCHEMA public")
    finally:
        engine.dispose()


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """URL of an empty database, once per back end (test ids ``[sqlite]``, ``[postgresql]``: ``-k``)."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'loadsim.db'}"
    url = request.getfixturevalue("postgres_session_database")
    reset_postgres_schema(url)
    return url


@pytest.fixture
def migrated_engine(database_url: str) -> Iterator[Engine]:
    """An engine (:func:`loadsim.storage.db.make_engine`) on ``database_url`` at the newest migration."""
    upgrade_to_head(database_url)
    engine = make_engine(database_url)
    try:
        yield engine
    finally:
        engine.dispose()
