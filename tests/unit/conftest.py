"""Fixtures of the unit suite beyond tests/conftest.py: the databases (see tests/db.py)."""

from tests.db import database_url, migrated_engine, postgres_session_database  # noqa: F401
