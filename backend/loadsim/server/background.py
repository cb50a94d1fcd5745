"""Stored background work: a row (a campaign, a drive iteration) whose work runs as a job of the
job service, with the cancel and the start-up interruption they share."""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime

from sqlalchemy.orm import Session, sessionmaker

from loadsim.lifecycle import Lifecycle
from loadsim.server import audit
from loadsim.server.errors import Conflict, NotFound
from loadsim.server.jobs import Job, JobService
from loadsim.server.lifecycles import advance
from loadsim.storage.models import User

__all__ = ["cancel_stored", "interrupt_live", "job_of"]


def job_of(jobs: JobService, row) -> Job | None:
    """The background job doing the row's work, while the server still keeps it."""
    try:
        return jobs.get(row.job_id) if row.job_id else None
    except NotFound:
        return None


def cancel_stored(state, session: Session, user: User, row, lifecycle: Lifecycle, noun: str, remote_addr: str):
    """Cancel the live work of ``row`` (its starter or an admin) and audit it as ``<lifecycle>_cancelled``;
    Conflict once it has ended. Work still queued never runs; running work stops at its next progress report."""
    job = job_of(state.jobs, row)
    if lifecycle.final(row.state) or job is None:
        raise Conflict(f"{lifecycle.name} {row.id} is {row.state}: only a queued or running {noun} can be cancelled")
    job = state.jobs.cancel(job.id, user.id, admin=user.role == "admin")
    if job.state == "cancelled":  # still queued: its work never runs
        advance(row, lifecycle, "cancel")
        row.ended_at = datetime.now(UTC)
    audit.record(session, user, f"{lifecycle.name}_cancelled", str(row.id), remote_addr, job_id=job.id)
    session.commit()
    return row


def interrupt_live(sessions: sessionmaker, live_rows: Callable[[Session], list], lifecycle: Lifecycle) -> list[int]:
    """At start-up: the rows the last server left queued or running marked ``interrupted`` (what they stored stays)."""
    with sessions.begin() as session:
        rows = live_rows(session)
        for row in rows:
            advance(row, lifecycle, "interrupt")
            row.ended_at = datetime.now(UTC)
        return [row.id for row in rows]
