"""The bench as the services see it: the worker's commands and the lease's rule."""

from __future__ import annotations

from loadsim.runtime.channel import ChannelError
from loadsim.runtime.status import WorkerStatus
from loadsim.server.errors import Conflict

__all__ = ["require_lease", "worker_call", "worker_status"]


def require_lease(state, user) -> None:
    """Conflict unless ``user`` holds the bench's lease."""
    if not state.lease.held_by(user.id):
        holder = state.lease.describe()
        who = f"held by {holder['username']}" if holder else "not taken"
        raise Conflict(f"take the bench's lease first (it is {who})")


def worker_call(state, command: str, **args) -> dict:
    """A command to the worker; its refusal (or its absence) is a Conflict. A fault inside the
    worker (WorkerInternalError) is not a refusal and goes on to the caller."""
    try:
        return state.worker.request(command, **args)
    except ChannelError as exc:
        raise Conflict(str(exc)) from None


def worker_status(state) -> WorkerStatus:
    """The worker's status now, asked of it (not the last heartbeat's); Conflict if it does not answer."""
    try:
        return state.worker.request_status()
    except ChannelError as exc:
        raise Conflict(str(exc)) from None
