"""The bench state machine: exactly the transitions of the issue, everything else refused."""

from __future__ import annotations

import itertools
import typing

import pytest

from loadsim.runtime.states import TRANSITIONS, BenchState, TransitionError, transition

STATES: tuple[str, ...] = typing.get_args(BenchState)
ACTIVE = ("idle", "armed", "running", "unloading")

#: The transitions the issue asks for, written out independently of the code's table.
EXPECTED: dict[tuple[str, str], str] = {
    ("offline", "connect"): "idle",
    ("idle", "arm"): "armed",
    ("armed", "start"): "running",
    ("armed", "stop"): "unloading",
    ("armed", "abort"): "unloading",
    ("armed", "disarm"): "idle",
    ("armed", "unload"): "unloading",
    ("running", "finish"): "unloading",
    ("running", "stop"): "unloading",
    ("running", "abort"): "unloading",
    ("unloading", "abort"): "unloading",
    ("unloading", "unloaded"): "idle",
    ("tripped", "reset"): "idle",
    ("tripped", "trip"): "tripped",
    ("tripped", "fail"): "tripped",
    **{(state, "trip"): "tripped" for state in ("offline", *ACTIVE)},
    **{(state, "fail"): "tripped" for state in ("offline", *ACTIVE)},
}
EVENTS = sorted({event for _, event in EXPECTED} | {"start", "reset", "connect", "disarm", "bogus"})


def test_states_are_the_issues_six():
    """The bench has exactly the states the issue names, no hidden ones."""
    assert set(STATES) == {"offline", "idle", "armed", "running", "unloading", "tripped"}


def test_table_is_exactly_the_specified_one():
    """No transition exists beyond those specified (a stray row could skip the unload)."""
    assert dict(TRANSITIONS) == EXPECTED
    assert set(TRANSITIONS.values()) <= set(STATES)


@pytest.mark.parametrize(("state", "event"), sorted(EXPECTED))
def test_allowed_transition(state, event):
    """Every specified transition is taken to the specified state."""
    assert transition(state, event) == EXPECTED[(state, event)]


REFUSED = [(s, e) for s, e in itertools.product(STATES, EVENTS) if (s, e) not in EXPECTED]


@pytest.mark.parametrize(("state", "event"), REFUSED)
def test_other_transitions_refused_with_reason(state, event):
    """Any other (state, event) is refused, and the reason names the state and the event."""
    with pytest.raises(TransitionError) as info:
        transition(state, event)
    message = str(info.value)
    assert state in message and event in message
    allowed = sorted(e for (s, e) in EXPECTED if s == state)
    for name in allowed:  # the reason also says what would have been allowed
        assert name in message


def test_transition_error_is_a_value_error():
    """Refusals are ordinary ValueErrors, so command handlers can turn them into replies."""
    assert issubclass(TransitionError, ValueError)


@pytest.mark.parametrize("state", ACTIVE)
def test_any_active_state_can_trip(state):
    """An interlock can trip the bench from every active state (and a worker error too)."""
    assert transition(state, "trip") == "tripped"
    assert transition(state, "fail") == "tripped"


def test_tripped_stays_tripped_on_further_trips():
    """A second trip or a failure while tripped keeps the bench latched in tripped."""
    assert transition("tripped", "trip") == "tripped"
    assert transition("tripped", "fail") == "tripped"


@pytest.mark.parametrize("event", [e for e in EVENTS if e != "reset"])
def test_tripped_leaves_only_by_reset(event):
    """A trip latches: no event but reset brings tripped back to idle (or anywhere else)."""
    try:
        after = transition("tripped", event)
    except TransitionError:
        return
    assert after == "tripped"


def test_tripped_to_idle_only_by_reset_anywhere_in_the_table():
    """The only row out of tripped is reset, and reset exists only from tripped."""
    assert [e for (s, e), to in TRANSITIONS.items() if s == "tripped" and to != "tripped"] == ["reset"]
    assert [s for (s, e) in TRANSITIONS if e == "reset"] == ["tripped"]


def test_running_ends_only_through_unloading_or_trip():
    """A running bench never goes straight to idle or armed: every end passes the unload."""
    exits = {to for (s, _), to in TRANSITIONS.items() if s == "running"}
    assert exits == {"unloading", "tripped"}


def test_unloading_cannot_be_left_by_stop_or_start():
    """An unload in progress can only finish (or be aborted, or trip); start and stop are refused."""
    for event in ("start", "stop", "arm", "reset"):
        with pytest.raises(TransitionError, match=f"cannot {event} while unloading"):
            transition("unloading", event)


def test_offline_only_connects():
    """Before the worker takes the bench, connect is the only command it accepts (a trip or a
    failure may still latch: any state -> tripped)."""
    assert sorted(e for (s, e) in TRANSITIONS if s == "offline") == ["connect", "fail", "trip"]
    with pytest.raises(TransitionError, match="cannot start while offline"):
        transition("offline", "start")
