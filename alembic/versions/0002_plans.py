"""Test plans and their executions: plans, plan versions, executions, execution steps.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13

Written by hand to match loadsim.storage.models, with the constraint and index names of
0001 (PostgreSQL's own names), so the schema comparison holds on both back ends.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TIMESTAMP = sa.DateTime(timezone=True)


def _pk(table: str) -> sa.PrimaryKeyConstraint:
    return sa.PrimaryKeyConstraint("id", name=f"{table}_pkey")


def _fk(table: str, column: str, target: str, ondelete: str | None = None) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint([column], [target], name=f"{table}_{column}_fkey", ondelete=ondelete)


def _index(table: str, column: str) -> None:
    op.create_index(f"ix_{table}_{column}", table, [column], unique=False)


def upgrade() -> None:
    op.create_table(
        "plans",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("owner_id", sa.Integer(), nullable=True),
        sa.Column("latest_version", sa.Integer(), nullable=False),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("plans"),
        _fk("plans", "owner_id", "users.id"),
    )
    _index("plans", "name")

    op.create_table(
        "plan_versions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("body", sa.JSON(), nullable=False),
        sa.Column("created_by", sa.Integer(), nullable=True),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        _pk("plan_versions"),
        sa.UniqueConstraint("plan_id", "version", name="plan_versions_plan_id_version_key"),
        _fk("plan_versions", "plan_id", "plans.id"),
        _fk("plan_versions", "created_by", "users.id"),
    )
    _index("plan_versions", "plan_id")

    op.create_table(
        "executions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("plan_version_id", sa.Integer(), nullable=False),
        sa.Column("plan_name", sa.String(length=200), nullable=False),
        sa.Column("operator_id", sa.Integer(), nullable=True),
        sa.Column("operator", sa.String(length=64), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("verdict", sa.String(length=8), nullable=True),
        sa.Column("message", sa.Text(), nullable=False),
        sa.Column("current", sa.Integer(), nullable=True),
        sa.Column("created_at", TIMESTAMP, nullable=False),
        sa.Column("started_at", TIMESTAMP, nullable=True),
        sa.Column("ended_at", TIMESTAMP, nullable=True),
        _pk("executions"),
        _fk("executions", "plan_version_id", "plan_versions.id"),
        _fk("executions", "operator_id", "users.id"),
    )
    for column in ("plan_version_id", "state", "created_at"):
        _index("executions", column)

    op.create_table(
        "execution_steps",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("execution_id", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("step_index", sa.Integer(), nullable=False),
        sa.Column("repeat_index", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("run_id", sa.String(length=64), nullable=True),
        sa.Column("measurements", sa.JSON(), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
        _pk("execution_steps"),
        sa.UniqueConstraint("execution_id", "index", name="execution_steps_execution_id_index_key"),
        _fk("execution_steps", "execution_id", "executions.id", ondelete="CASCADE"),
        _fk("execution_steps", "run_id", "runs.id"),
    )
    _index("execution_steps", "execution_id")


def downgrade() -> None:
    for table in ("execution_steps", "executions", "plan_versions", "plans"):
        op.drop_table(table)
