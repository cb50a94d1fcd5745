"""Versioned documents (profiles, plans): a row with ``latest_version`` and its immutable,
numbered versions, each pointing back at it through a foreign key column."""

from __future__ import annotations

from collections import defaultdict

from sqlalchemy import select

from loadsim.server.errors import NotFound

__all__ = ["version_numbers", "latest_versions", "load_version", "create", "add_version"]


def version_numbers(session, back_reference, owner_ids: list[int]) -> dict[int, list[int]]:
    """Every version number of each document of ``owner_ids``, in one query; ``back_reference`` is e.g. ``PlanVersion.plan_id``."""
    model = back_reference.class_
    numbers: dict[int, list[int]] = defaultdict(list)
    query = select(back_reference, model.version).where(back_reference.in_(owner_ids)).order_by(back_reference, model.version)
    for owner_id, number in session.execute(query):
        numbers[owner_id].append(number)
    return numbers


def latest_versions(session, owner_model, back_reference, *order_by) -> list[tuple]:
    """Every document with its latest version and all its version numbers, in two queries (not
    three per document), ordered by ``order_by``."""
    model = back_reference.class_
    latest = (back_reference == owner_model.id) & (model.version == owner_model.latest_version)
    rows = session.execute(select(owner_model, model).join(model, latest).order_by(*order_by)).all()
    numbers = version_numbers(session, back_reference, [owner.id for owner, _ in rows])
    return [(owner, version, numbers[owner.id]) for owner, version in rows]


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
