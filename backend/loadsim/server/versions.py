"""Versioned documents (profiles, plans): a row with ``latest_version`` and its immutable,
numbered versions, each pointing back at it through a foreign key column."""

from __future__ import annotations

from sqlalchemy import select

from loadsim.server.errors import NotFound

__all__ = ["version_numbers", "load_version", "create", "add_version"]


def version_numbers(session, back_reference, owner_id: int) -> list[int]:
    """Every version number of the document ``owner_id``; ``back_reference`` is e.g. ``PlanVersion.plan_id``."""
    model = back_reference.class_
    return list(session.scalars(select(model.version).where(back_reference == owner_id).order_by(model.version)))


def load_version(session, owner_model, back_reference, owner_id: int, version: int | None, noun: str):
    """The document and one of its versions (default the latest), or NotFound naming what is missing."""
    owner = session.get(owner_model, owner_id)
    if owner is None:
        raise NotFound(f"no {noun} {owner_id}")
    number = version or owner.latest_version
    model = back_reference.class_
    found = session.scalar(select(model).where(back_reference == owner.id, model.version == number))
    if found is None:
        raise NotFound(f"{noun} {owner_id} has no version {number}")
    return owner, found


def create(session, owner, back_reference, body: dict, user_id: int | None):
    """A new document ``owner`` (a row not yet added) with ``body`` as its version 1, both added to the session."""
    owner.latest_version = 1
    session.add(owner)
    session.flush()
    version = back_reference.class_(version=1, body=body, created_by=user_id, **{back_reference.key: owner.id})
    session.add(version)
    return version


def add_version(session, owner, back_reference, name: str, body: dict, user_id: int | None):
    """A new latest version of ``owner`` (renamed ``name``), added to the session."""
    owner.latest_version += 1
    owner.name = name
    version = back_reference.class_(version=owner.latest_version, body=body, created_by=user_id, **{back_reference.key: owner.id})
    session.add(version)
    return version
