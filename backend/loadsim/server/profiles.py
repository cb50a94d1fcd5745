"""The profile library as the services read it: stored profiles, their versions, the shipped ones by key."""

from __future__ import annotations

from sqlalchemy import select

from loadsim.server import versions
from loadsim.storage.models import Profile, ProfileVersion

__all__ = ["library_profile", "load_version"]


def load_version(session, profile_id: int, version: int | None = None) -> tuple[Profile, ProfileVersion]:
    """A stored profile and one of its versions (default the latest); NotFound naming what is missing."""
    return versions.load_version(session, Profile, ProfileVersion.profile_id, profile_id, version, "profile")


def library_profile(session, key: str) -> Profile | None:
    """The stored row of the shipped library's profile ``key`` (e.g. thesis/loading-3kn-5hz), or None."""
    return session.scalar(select(Profile).where(Profile.library_key == key))
