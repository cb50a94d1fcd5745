"""The executor on a fake worker: the run a step asks for, and the failure paths (an
unexpected exception, a bench that is never ready, and executions a dead server left
behind). (Real runs: tests/api/test_plans.py.)"""

from __future__ import annotations

import threading
from types import SimpleNamespace

import pytest
from sqlalchemy import select

from loadsim.plans import PlanBody, Step
from loadsim.runtime.status import WorkerStatus
from loadsim.server import executor as executor_module
from loadsim.server.errors import Conflict, Invalid
from loadsim.server.executor import Executor, interrupt_orphans
from loadsim.server.lease import Lease
from loadsim.storage.db import session_factory
from loadsim.storage.models import Execution, ExecutionStep, Plan, PlanVersion, Profile, User
from tests.api.live import wait_until

BODY = {"name": "battery", "steps": [{"name": "sweep", "profile_key": "thesis/force-tracking-chirp", "repeat": 2}]}


class FakeWorker:
    def __init__(self, state: str):
        self.status = WorkerStatus(state=state)
        self.commands: list[str] = []
        self.lock = threading.Lock()

    def request(self, command: str, **_args) -> dict:
        with self.lock:
            self.commands.append(command)
        return {"state": self.status.state}


@pytest.fixture
def setup(migrated_engine):
    sessions = session_factory(migrated_engine)
    with sessions() as session:
        user = User(username="ann", password_hash="x", role="operator")
        session.add(user)
        session.flush()
        plan = Plan(name="battery", owner_id=user.id)
        session.add(plan)
        session.flush()
        session.add(PlanVersion(plan_id=plan.id, version=1, body=BODY, created_by=user.id))
        session.add(Profile(name="chirp", source="library", library_key="thesis/force-tracking-chirp"))
        session.commit()
    return sessions


def start(sessions, bench_state: str, worker: type[FakeWorker] = FakeWorker) -> tuple[Executor, SimpleNamespace, int]:
    state = SimpleNamespace(sessions=sessions, lease=Lease(30.0), worker=worker(bench_state))
    executor = Executor(state)
    with sessions() as session:
        user = session.scalars(select(User)).one()
        version = session.scalars(select(PlanVersion)).one()
        execution = executor.start(session, version, PlanBody.model_validate(version.body), user)
        assert state.lease.describe()["purpose"] == "plan battery"
        return executor, state, execution.id


def ended(sessions, executor: Executor, execution_id: int) -> tuple[Execution, list[ExecutionStep]]:
    wait_until(lambda: executor.active_id() is None, 10, what="the execution's thread to end")
    with sessions() as session:
        execution = session.get(Execution, execution_id)
        rows = session.scalars(select(ExecutionStep).where(ExecutionStep.execution_id == execution_id).order_by(ExecutionStep.index)).all()
        return execution, rows


def test_a_step_s_run_asks_for_the_response_at_the_frequencies_its_criteria_name(setup):
    criteria = [{"metric": m, "lower": -1} for m in ("gain_db_at_hz[10]", "phase_deg_at_hz[2.5]", "gain_db_at_hz[2.5]", "rms_error_n")]
    step = Step.model_validate({**BODY["steps"][0], "criteria": criteria})
    executor = Executor(SimpleNamespace())
    with setup() as session:
        body = executor._run_in(session, step)
        assert (body.profile_id, body.response_at_hz) == (session.scalars(select(Profile.id)).one(), [2.5, 10.0])
        with pytest.raises(Invalid, match="no library profile 'thesis/no-such'") as missing:
            executor._run_in(session, step.model_copy(update={"profile_key": "thesis/no-such"}))
    assert missing.value.loc == ["steps", "profile_key"]


def test_an_unexpected_exception_ends_the_execution_in_error_and_unloads_the_bench(setup, monkeypatch, caplog):
    def broken(*_args, **_kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(executor_module, "start_run", broken)
    executor, state, execution_id = start(setup, "armed")
    execution, rows = ended(setup, executor, execution_id)
    logged = [r for r in caplog.records if r.exc_info]
    assert [(r.name, r.exc_info[0]) for r in logged] == [("loadsim.executor", ZeroDivisionError)]  # once, with its traceback
    assert f"execution {execution_id}: internal error" in logged[0].getMessage()
    assert (execution.state, execution.verdict, execution.message) == ("error", "fail", "internal error: ZeroDivisionError: a bug")
    assert [(r.state, r.message) for r in rows] == [("error", "internal error: ZeroDivisionError: a bug"), ("skipped", "")]
    assert execution.ended_at is not None and execution.current is None
    assert state.worker.commands == ["abort"]  # the armed bench is unloaded
    assert state.lease.describe() is None and executor.describe() is None


class VanishingWorker(FakeWorker):
    """Idle when the execution starts (its one read of the state), offline from then on: the
    worker went away before the first step, however soon the execution's thread gets there."""

    @property
    def status(self) -> WorkerStatus:
        self.reads += 1
        return WorkerStatus(state="idle") if self.reads == 1 else WorkerStatus.offline("worker not answering")

    @status.setter
    def status(self, _value) -> None:
        self.reads = 0


def test_a_bench_that_never_gets_ready_ends_the_execution_in_error(setup, monkeypatch):
    monkeypatch.setattr(executor_module, "BENCH_READY_S", 0.3)
    executor, state, execution_id = start(setup, "idle", VanishingWorker)
    assert executor.describe()["id"] == execution_id
    execution, rows = ended(setup, executor, execution_id)
    assert (execution.state, execution.verdict) == ("error", "fail")
    assert execution.message == "the bench was offline for 0.3 s, not ready for the next step"
    assert [r.state for r in rows] == ["skipped", "skipped"]  # neither run started
    assert state.worker.commands == [] and state.lease.describe() is None


def test_a_second_execution_or_a_busy_bench_is_refused_with_nothing_written(setup, monkeypatch):
    monkeypatch.setattr(executor_module, "POLL_S", 0.05)
    state = SimpleNamespace(sessions=setup, lease=Lease(30.0), worker=FakeWorker("running"))
    executor = Executor(state)
    with setup() as session:
        user = session.scalars(select(User)).one()
        version = session.scalars(select(PlanVersion)).one()
        with pytest.raises(Conflict, match="^the bench is running$"):
            executor.start(session, version, PlanBody.model_validate(version.body), user)
        session.rollback()
        assert session.scalars(select(Execution)).all() == [] and state.lease.describe() is None


def test_executions_a_dead_server_left_are_marked_interrupted(setup):
    with setup() as session:
        version = session.scalars(select(PlanVersion)).one()
        live = Execution(plan_version_id=version.id, plan_name="battery", state="paused", current=0)
        done = Execution(plan_version_id=version.id, plan_name="battery", state="passed", verdict="pass")
        session.add_all([live, done])
        session.flush()
        session.add_all(
            [
                ExecutionStep(execution_id=live.id, index=0, step_index=0, repeat_index=0, name="sweep", state="paused"),
                ExecutionStep(execution_id=live.id, index=1, step_index=0, repeat_index=1, name="sweep", state="pending"),
            ]
        )
        session.commit()
        ids = (live.id, done.id)
    assert interrupt_orphans(setup) == [ids[0]]
    with setup() as session:
        live, done = (session.get(Execution, i) for i in ids)
        assert (live.state, live.verdict, live.current, live.message) == (
            "interrupted",
            None,
            None,
            "the server stopped during the execution",
        )
        assert (done.state, done.verdict) == ("passed", "pass")
        rows = session.scalars(select(ExecutionStep).order_by(ExecutionStep.index)).all()
        assert [(r.state, r.message) for r in rows] == [("aborted", "the server stopped"), ("skipped", "")]
