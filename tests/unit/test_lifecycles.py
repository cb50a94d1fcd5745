"""Runs, plan executions and step runs change state only through their transition tables."""

from __future__ import annotations

import ast
from pathlib import Path
from types import SimpleNamespace

import pytest

import loadsim
from loadsim.server.lifecycles import EXECUTIONS, RUN_END_EVENTS, RUNS, STEPS, TransitionError, advance, end_run_event
from loadsim.storage.models import EXECUTION_STATES, RUN_STATES, STEP_STATES

PACKAGE = Path(loadsim.__file__).parent


def test_the_tables_span_exactly_the_stored_states():
    assert RUNS.states == set(RUN_STATES)
    assert EXECUTIONS.states == set(EXECUTION_STATES)
    assert STEPS.states == set(STEP_STATES)


def test_a_run_starts_once_and_ends_once():
    run = SimpleNamespace(state="pending")
    assert advance(run, RUNS, "start") == "running"
    assert advance(run, RUNS, end_run_event("done")) == "done"
    with pytest.raises(TransitionError, match=r"^run: cannot start while done$"):
        advance(run, RUNS, "start")  # a late start cannot overwrite the end the recorder stored
    with pytest.raises(TransitionError, match=r"run: cannot fail while done"):
        advance(run, RUNS, "fail")
    assert run.state == "done"
    assert {s for s in RUNS.states if RUNS.final(s)} == set(RUN_END_EVENTS)
    with pytest.raises(ValueError, match="'pending' is not how a run ends"):
        end_run_event("pending")


def test_an_execution_pauses_resumes_and_ends():
    execution = SimpleNamespace(state="running")
    for event, state in (("next", "running"), ("pause", "paused"), ("next", "running"), ("pass", "passed")):
        assert advance(execution, EXECUTIONS, event) == state
    with pytest.raises(TransitionError, match=r"execution: cannot abort while passed"):
        advance(execution, EXECUTIONS, "abort")
    paused = SimpleNamespace(state="paused")
    with pytest.raises(TransitionError, match=r"execution: cannot pass while paused \(allowed: abort, error, interrupt, next\)"):
        advance(paused, EXECUTIONS, "pass")


def test_a_step_run_is_graded_once_and_a_pending_one_is_only_skipped():
    step = SimpleNamespace(state="pending")
    for event, state in (("pause", "paused"), ("start", "running"), ("fail", "failed")):
        assert advance(step, STEPS, event) == state
    with pytest.raises(TransitionError, match="step: cannot pass while failed"):
        advance(step, STEPS, "pass")
    with pytest.raises(TransitionError, match=r"step: cannot error while pending \(allowed: pause, skip, start\)"):
        advance(SimpleNamespace(state="pending"), STEPS, "error")


def _state_assignments(tree: ast.AST) -> list[ast.AST]:
    """Assignments to an attribute named ``state`` (not ``self.state``, which holds the console's
    state in the stream's hub) whose value is not a lifecycle's ``next(...)``."""
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Assign):
            continue
        targets = [t for target in node.targets for t in (target.elts if isinstance(target, ast.Tuple) else [target])]
        if not any(
            isinstance(t, ast.Attribute) and t.attr == "state" and not (isinstance(t.value, ast.Name) and t.value.id == "self")
            for t in targets
        ):
            continue
        value = node.value
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Attribute) and value.func.attr == "next":
            continue
        found.append(node)
    return found


@pytest.mark.parametrize("layer", ["server", "api"])
def test_no_state_is_set_but_through_a_table(layer):
    wrong = [
        f"{path.relative_to(PACKAGE)}:{node.lineno}"
        for path in sorted((PACKAGE / layer).rglob("*.py"))
        for node in _state_assignments(ast.parse(path.read_text()))
    ]
    assert wrong == [], "states set without their transition table: " + ", ".join(wrong)


def test_the_check_catches_a_plain_assignment():
    assert len(_state_assignments(ast.parse("run.state = 'done'\nrun.state, x = 'a', 1\nrun.state = RUNS.next(run.state, 'start')"))) == 2
