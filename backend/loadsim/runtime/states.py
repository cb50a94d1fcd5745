"""The bench state machine: the one source of truth for bench and run states.

Every allowed transition is a row of :data:`TRANSITIONS`; any other is refused with the
reason. The API's run states derive from these.
"""

from __future__ import annotations

from typing import Literal

from loadsim.lifecycle import Lifecycle, TransitionError

__all__ = ["BENCH", "TRANSITIONS", "BenchState", "RunEnd", "TransitionError", "transition"]

BenchState = Literal["offline", "idle", "armed", "running", "unloading", "tripped"]
#: How a run ends.
RunEnd = Literal["done", "stopped", "aborted", "tripped", "failed"]

_ACTIVE: tuple[BenchState, ...] = ("idle", "armed", "running", "unloading")

#: (state, event) -> next state.
TRANSITIONS: dict[tuple[str, str], BenchState] = {
    ("offline", "connect"): "idle",
    ("idle", "arm"): "armed",
    ("armed", "start"): "running",
    ("armed", "stop"): "unloading",
    ("armed", "abort"): "unloading",
    ("armed", "disarm"): "idle",  # no force held: the valve closes at once
    ("armed", "unload"): "unloading",  # a disarm holding a force ramps it down first
    ("running", "finish"): "unloading",
    ("running", "stop"): "unloading",
    ("running", "abort"): "unloading",
    ("unloading", "abort"): "unloading",
    ("unloading", "unloaded"): "idle",
    ("tripped", "reset"): "idle",
    ("tripped", "trip"): "tripped",
    **{(state, "trip"): "tripped" for state in ("offline", *_ACTIVE)},
    **{(state, "fail"): "tripped" for state in ("offline", *_ACTIVE, "tripped")},
}


#: The bench's lifecycle; refusals read "bench: cannot EVENT while STATE (allowed: ...)".
BENCH = Lifecycle("bench", TRANSITIONS)


def transition(state: BenchState, event: str) -> BenchState:
    """The state after ``event``, or TransitionError saying why not."""
    return BENCH.next(state, event)
