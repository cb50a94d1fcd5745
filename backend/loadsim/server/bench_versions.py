"""The bench's configuration versions: numbered, never changed once written; the newest is in force from the next start."""

from __future__ import annotations

from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from loadsim.errors import describe_validation_error
from loadsim.physics.bench import BenchConfig
from loadsim.server import audit
from loadsim.server.errors import Invalid
from loadsim.storage.models import BenchConfigVersion, User

__all__ = ["add_version", "config_versions", "latest_version", "new_version"]


def config_versions(session: Session, bench_id: int) -> list[BenchConfigVersion]:
    """Every configuration version of the bench, oldest first."""
    return list(
        session.scalars(select(BenchConfigVersion).where(BenchConfigVersion.bench_id == bench_id).order_by(BenchConfigVersion.version))
    )


def latest_version(session: Session, bench_id: int) -> BenchConfigVersion | None:
    query = select(BenchConfigVersion).where(BenchConfigVersion.bench_id == bench_id).order_by(BenchConfigVersion.version.desc())
    return session.scalars(query).first()


def add_version(session: Session, bench_id: int, config: BenchConfig, comment: str, created_by: int | None = None) -> BenchConfigVersion:
    """The bench's next configuration version, added to the session and flushed (its id known)."""
    latest = latest_version(session, bench_id)
    row = BenchConfigVersion(
        bench_id=bench_id,
        version=(latest.version + 1) if latest else 1,
        config=config.model_dump(mode="json"),
        comment=comment,
        created_by=created_by,
    )
    session.add(row)
    session.flush()
    return row


def new_version(session: Session, bench_id: int, user: User, config: dict, comment: str, remote_addr: str) -> BenchConfigVersion:
    """An admin's new configuration version (a whole bench configuration, validated; Invalid naming the key otherwise)."""
    try:
        valid = BenchConfig.model_validate(config)
    except ValidationError as exc:
        raise Invalid(["body", "config"], describe_validation_error(exc)) from None
    row = add_version(session, bench_id, valid, comment, user.id)
    audit.record(session, user, "bench_config_version", str(row.version), remote_addr, comment=comment)
    session.commit()
    return row
