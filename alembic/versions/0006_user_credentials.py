"""Usernames are unique regardless of case (stored casefolded); users may be made to change their password.

Revision ID: 0006
Revises: 0004
Create Date: 2026-12-15

Existing usernames are casefolded. Where two fold to the same name ("Ann" and "ann"), the
oldest user keeps it and each later one becomes ``<name>-<id>`` (so the clash is visible and
nobody's login silently becomes someone else's). The downgrade drops the column; the names
stay casefolded, which the earlier code reads as well.

API tokens now expire (a year at most): those made before, which never did, expire a
year after this upgrade.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime, timedelta

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | Sequence[str] | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

USERNAME_MAX_CHARS = 64
API_TOKEN_MAX_DAYS = 365


def _fold_usernames() -> None:
    users = sa.table("users", sa.column("id", sa.Integer()), sa.column("username", sa.String(USERNAME_MAX_CHARS)))
    connection = op.get_bind()
    rows = connection.execute(sa.select(users.c.id, users.c.username).order_by(users.c.id)).all()
    kept: set[str] = set()
    wanted: dict[int, str] = {}
    for user_id, name in rows:
        folded, n = name.casefold(), 0
        while folded in kept:  # a later user of a name taken: <name>-<id>, and -<id>-<n> should that be taken too
            n += 1
            tail = f"-{user_id}" + (f"-{n}" if n > 1 else "")
            folded = name.casefold()[: USERNAME_MAX_CHARS - len(tail)] + tail
        kept.add(folded)
        if folded != name:
            wanted[user_id] = folded
    # Two passes, so that no intermediate state breaks the unique constraint.
    for user_id in wanted:
        connection.execute(users.update().where(users.c.id == user_id).values(username=f"#0006-renaming-{user_id}"))
    for user_id, folded in wanted.items():
        connection.execute(users.update().where(users.c.id == user_id).values(username=folded))


def upgrade() -> None:
    with op.batch_alter_table("users") as batch:
        batch.add_column(sa.Column("must_change_password", sa.Boolean(), nullable=False, server_default=sa.false()))
    with op.batch_alter_table("users") as batch:
        batch.alter_column("must_change_password", existing_type=sa.Boolean(), existing_nullable=False, server_default=None)
    _fold_usernames()
    tokens = sa.table("api_tokens", sa.column("expires_at", sa.DateTime(timezone=True)), sa.column("kind", sa.String(16)))
    expires_at = datetime.now(UTC) + timedelta(days=API_TOKEN_MAX_DAYS)
    op.execute(tokens.update().where(tokens.c.kind == "api", tokens.c.expires_at.is_(None)).values(expires_at=expires_at))


def downgrade() -> None:
    with op.batch_alter_table("users") as batch:
        batch.drop_column("must_change_password")
