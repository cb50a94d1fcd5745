"""What the server sets up in the database at start-up: the bench and its configuration
version, the shipped profile library, and a first admin when there are no users."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from loadsim.physics.bench import BenchConfig
from loadsim.profiles import list_profiles
from loadsim.server import versions
from loadsim.server.bench_versions import add_version, latest_version
from loadsim.server.profiles import library_profile
from loadsim.server.security import hash_password, new_password
from loadsim.storage.models import Bench, Profile, ProfileVersion, User

__all__ = ["ensure_bench", "sync_library", "ensure_admin"]


def ensure_bench(session: Session, config: BenchConfig, explicit: bool) -> tuple[BenchConfig, int, int]:
    """The bench in force and its row and configuration version ids.

    The database's newest version is in force (an admin may have added one with
    POST /bench/config); a bench file given explicitly becomes a new version when it
    differs, and seeds version 1 of an empty database.
    """
    bench = session.scalars(select(Bench).order_by(Bench.id)).first()
    if bench is None:
        bench = Bench(name=config.name)
        session.add(bench)
        session.flush()
    latest = latest_version(session, bench.id)
    if latest is None or (explicit and latest.config != config.model_dump(mode="json")):
        latest = add_version(session, bench.id, config, "from the bench file at start-up")
    return BenchConfig.model_validate(latest.config), bench.id, latest.id


def sync_library(session: Session) -> int:
    """Shipped profiles appear read-only; a changed file becomes a new version."""
    count = 0
    for key, profile in list_profiles():
        row = library_profile(session, key)
        body = profile.model_dump(mode="json")
        if row is None:
            versions.create(session, Profile(name=profile.name, source="library", library_key=key), ProfileVersion.profile_id, body, None)
        else:
            latest = session.scalar(
                select(ProfileVersion).where(ProfileVersion.profile_id == row.id, ProfileVersion.version == row.latest_version)
            )
            if latest is None or latest.body != body:
                versions.add_version(session, row, ProfileVersion.profile_id, profile.name, body, None)
        count += 1
    return count


def ensure_admin(session: Session) -> str | None:
    """With no users at all, create ``admin`` with a random password and return it (once);
    it must be changed at the first login."""
    if session.scalar(select(func.count(User.id))):
        return None
    password = new_password()
    session.add(User(username="admin", password_hash=hash_password(password), role="admin", must_change_password=True))
    return password
