"""Initial schema: users, tokens, benches, profiles, runs, trace chunks, events, audit log.

Revision ID: 0001
Revises:
Create Date: 2024-12-13

Written by hand to match loadsim.storage.models exactly (tests/unit/test_storage_db.py
compares the migrated schema with the models on SQLite and PostgreSQL). Constraints carry the
names PostgreSQL would give them (``<table>_pkey``, ``<table>_<columns>_key``,
``<table>_<column>_fkey``) and indexes SQLAlchemy's ``ix_<table>_<column>``, so that later
migrations can name them on both back ends. Defaults are the models' (on the Python side):
the tables have no server defaults.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TIMESTAMP = sa.DateTime(timezone=True)


def _pk(table: str, *columns: str) -> sa.PrimaryKeyConstraint:
    return sa.PrimaryKeyConstraint(*columns, name=f"{table}_pkey")


def _unique(table: str, *columns: str) -> sa.UniqueConstraint:
    return sa.UniqueConstraint(*columns, name=f"{table}_{'_'.join(columns)}_key")


def _fk(table: str, column: str, target: str, ondelete: str | None = None) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint([column], [target], name=f"{table}_{column}_fkey", ondelete=ondelete)


def _index(table: str, column: str) -> None:
    op.create_index(f"ix_{table}_{column}", table, [column], unique=False)


def upgrade() -> None:
    op.create_table(
        "users",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("username", sa.String(length=64), nullable=False),
        sa.Column("password_hash", sa.String(length=255), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("disabled", sa.Boolean(), nullable=False),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("users", "id"),
        _unique("users", "username"),
    )

    op.create_table(
        "api_tokens",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("token_sha256", sa.String(length=64), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        sa.Column("expires_at", TIMESTAMP, nullable=True),
        sa.Column("revoked", sa.Boolean(), nullable=False),
        _pk("api_tokens", "id"),
        _fk("api_tokens", "user_id", "users.id", ondelete="CASCADE"),
        _unique("api_tokens", "token_sha256"),
    )
    _index("api_tokens", "user_id")

    op.create_table(
        "benches",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("benches", "id"),
        _unique("benches", "name"),
    )

    op.create_table(
        "bench_config_versions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("bench_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("comment", sa.Text(), nullable=False),
        sa.Column("created_by", sa.Integer(), nullable=True),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("bench_config_versions", "id"),
        _fk("bench_config_versions", "bench_id", "benches.id"),
        _fk("bench_config_versions", "created_by", "users.id"),
        _unique("bench_config_versions", "bench_id", "version"),
    )
    _index("bench_config_versions", "bench_id")

    op.create_table(
        "profiles",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("library_key", sa.String(length=300), nullable=True),
        sa.Column("owner_id", sa.Integer(), nullable=True),
        sa.Column("latest_version", sa.Integer(), nullable=False),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("profiles", "id"),
        _fk("profiles", "owner_id", "users.id"),
        _unique("profiles", "library_key"),
    )

    op.create_table(
        "profile_versions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("profile_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("body", sa.JSON(), nullable=False),
        sa.Column("created_by", sa.Integer(), nullable=True),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("profile_versions", "id"),
        _fk("profile_versions", "profile_id", "profiles.id"),
        _fk("profile_versions", "created_by", "users.id"),
        _unique("profile_versions", "profile_id", "version"),
    )
    _index("profile_versions", "profile_id")

    op.create_table(
        "runs",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("bench_id", sa.Integer(), nullable=False),
        sa.Column("bench_config_version_id", sa.Integer(), nullable=False),
        sa.Column("profile_version_id", sa.Integer(), nullable=True),
        sa.Column("operator_id", sa.Integer(), nullable=True),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("profile_name", sa.String(length=200), nullable=False),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        sa.Column("started_at", TIMESTAMP, nullable=True),
        sa.Column("ended_at", TIMESTAMP, nullable=True),
        sa.Column("bench_snapshot", sa.JSON(), nullable=False),
        sa.Column("controller", sa.JSON(), nullable=False),
        sa.Column("profile_snapshot", sa.JSON(), nullable=False),
        sa.Column("limits", sa.JSON(), nullable=False),
        sa.Column("allow_saturation", sa.Boolean(), nullable=False),
        sa.Column("period_s", sa.Float(), nullable=False),
        sa.Column("channels", sa.JSON(), nullable=False),
        sa.Column("samples", sa.BigInteger(), nullable=False),
        sa.Column("duration_s", sa.Float(), nullable=False),
        sa.Column("timing", sa.JSON(), nullable=True),
        sa.Column("trip_cause", sa.JSON(), nullable=True),
        sa.Column("metrics", sa.JSON(), nullable=True),
        sa.Column("journal_path", sa.Text(), nullable=False),
        _pk("runs", "id"),
        _fk("runs", "bench_id", "benches.id"),
        _fk("runs", "bench_config_version_id", "bench_config_versions.id"),
        _fk("runs", "profile_version_id", "profile_versions.id"),
        _fk("runs", "operator_id", "users.id"),
    )
    _index("runs", "bench_id")
    _index("runs", "operator_id")
    _index("runs", "state")
    _index("runs", "created_at")

    op.create_table(
        "trace_chunks",
        # BIGSERIAL on PostgreSQL; INTEGER PRIMARY KEY (the 64-bit rowid) on SQLite.
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("run_id", sa.String(length=64), nullable=False),
        sa.Column("first_tick", sa.BigInteger(), nullable=False),
        sa.Column("rows", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        _pk("trace_chunks", "id"),
        _fk("trace_chunks", "run_id", "runs.id", ondelete="CASCADE"),
        _unique("trace_chunks", "run_id", "first_tick"),
    )
    _index("trace_chunks", "run_id")

    op.create_table(
        "run_events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.String(length=64), nullable=False),
        sa.Column("tick", sa.BigInteger(), nullable=True),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("body", sa.JSON(), nullable=False),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("run_events", "id"),
        _fk("run_events", "run_id", "runs.id", ondelete="CASCADE"),
    )
    _index("run_events", "run_id")

    op.create_table(
        "audit_log",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("at", TIMESTAMP, nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=True),
        sa.Column("username", sa.String(length=64), nullable=False),
        sa.Column("action", sa.String(length=64), nullable=False),
        sa.Column("target", sa.String(length=200), nullable=False),
        sa.Column("details", sa.JSON(), nullable=False),
        sa.Column("remote_addr", sa.String(length=64), nullable=False),
        _pk("audit_log", "id"),
        _fk("audit_log", "user_id", "users.id"),
    )
    _index("audit_log", "at")


def downgrade() -> None:
    # Children before parents; dropping a table drops its indexes and constraints.
    for table in (
        "audit_log",
        "run_events",
        "trace_chunks",
        "runs",
        "profile_versions",
        "profiles",
        "bench_config_versions",
        "benches",
        "api_tokens",
        "users",
    ):
        op.drop_table(table)
