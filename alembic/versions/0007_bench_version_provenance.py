"""A bench configuration version may say where it came from (an accepted identification: its runs, fit and residuals, and the diff against the version it came from).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17

Versions stored before have none (NULL): they were written by hand or at first start.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | Sequence[str] | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("bench_config_versions") as batch:
        batch.add_column(sa.Column("provenance", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("bench_config_versions") as batch:
        batch.drop_column("provenance")
