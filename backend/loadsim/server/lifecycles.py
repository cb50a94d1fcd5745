"""The lifecycles of runs, plan executions and their step runs, campaigns and drive iterations, as transition tables.

Every change of a stored state goes through :func:`advance`, so a refused change is named
("run: cannot start while done (allowed: ...)") instead of silently overwriting a state
another thread set, as the bench's table (:mod:`loadsim.runtime.states`) does for the worker.
"""

from __future__ import annotations

from loadsim.lifecycle import Lifecycle, TransitionError

__all__ = [
    "CAMPAIGNS",
    "DRIVES",
    "EXECUTIONS",
    "RUNS",
    "RUN_END_EVENTS",
    "STEPS",
    "TransitionError",
    "advance",
    "advance_stored",
    "end_run_event",
]

#: How a run ends (its journal's end state, or the server's verdict) -> the run's event.
RUN_END_EVENTS = {"done": "finish", "stopped": "stop", "aborted": "abort", "tripped": "trip", "failed": "fail", "interrupted": "interrupt"}

RUNS = Lifecycle(
    "run",
    {
        ("pending", "start"): "running",
        ("pending", "fail"): "failed",
        ("pending", "interrupt"): "interrupted",  # the server stopped between storing it and its start
        **{("running", event): end for end, event in RUN_END_EVENTS.items()},
    },
)

EXECUTIONS = Lifecycle(
    "execution",
    {
        **{(state, "next"): "running" for state in ("running", "paused")},  # the next step run begins (after a continue)
        ("running", "pause"): "paused",
        ("running", "pass"): "passed",
        ("running", "fail"): "failed",
        **{(state, "abort"): "aborted" for state in ("running", "paused")},
        **{(state, "error"): "error" for state in ("running", "paused")},
        **{(state, "interrupt"): "interrupted" for state in ("running", "paused")},
    },
)

STEPS = Lifecycle(
    "step",
    {
        ("pending", "pause"): "paused",  # an operator's continue is awaited before it
        **{(state, "start"): "running" for state in ("pending", "paused")},
        ("running", "pass"): "passed",
        ("running", "fail"): "failed",
        **{(state, "error"): "error" for state in ("running", "paused")},
        **{(state, "abort"): "aborted" for state in ("running", "paused")},
        ("pending", "skip"): "skipped",
    },
)

#: A stored piece of background work (a campaign, a drive iteration): what it keeps when cancelled is its own.
_BACKGROUND = {
    ("queued", "start"): "running",
    **{(state, "cancel"): "cancelled" for state in ("queued", "running")},
    **{(state, "fail"): "failed" for state in ("queued", "running")},
    ("running", "finish"): "done",
    **{(state, "interrupt"): "interrupted" for state in ("queued", "running")},  # the server stopped under it
}
CAMPAIGNS = Lifecycle("campaign", _BACKGROUND)
DRIVES = Lifecycle("drive", _BACKGROUND)


def advance(row, lifecycle: Lifecycle, event: str) -> str:
    """Set ``row.state`` to the state after ``event``; TransitionError (naming both) if refused."""
    row.state = lifecycle.next(row.state, event)
    return row.state


def advance_stored(sessions, model, row_id, lifecycle: Lifecycle, event: str, **values) -> None:
    """In a transaction of its own: take the stored ``model`` row ``row_id`` through ``event`` and set ``values``."""
    with sessions.begin() as session:
        row = session.get(model, row_id)
        advance(row, lifecycle, event)
        for name, value in values.items():
            setattr(row, name, value)


def end_run_event(end_state: str) -> str:
    """The run event for an end state; ValueError for a state no run ends in."""
    try:
        return RUN_END_EVENTS[end_state]
    except KeyError:
        raise ValueError(f"{end_state!r} is not how a run ends (one of {', '.join(RUN_END_EVENTS)})") from None
