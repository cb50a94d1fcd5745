"""The audit log: every action on the machine, who did it and from where."""

from __future__ import annotations

from sqlalchemy.orm import Session

from loadsim.storage.models import AuditEntry, User

__all__ = ["log", "record"]


def record(session: Session, user: User | None, action: str, target: str = "", remote_addr: str = "", **details) -> None:
    """Record an action (committed with the caller's transaction)."""
    session.add(
        AuditEntry(
            user_id=user.id if user else None,
            username=user.username if user else "",
            action=action,
            target=target[:200],
            details=details,
            remote_addr=remote_addr,
        )
    )


def log(session: Session, user: User | None, action: str, target: str = "", remote_addr: str = "", **details) -> None:
    """Record an action that changed nothing stored (e.g. a command to the worker), committed now."""
    record(session, user, action, target, remote_addr, **details)
    session.commit()
