"""Test plans (versioned documents) and their executions: create, read, start, abort, continue.

The executor (:mod:`loadsim.server.executor`) runs an execution; this module is what a user asks of it.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from loadsim.controller import compensator
from loadsim.errors import ConfigError
from loadsim.plans import PlanBody, Step, parse_metric
from loadsim.plans.criteria import nyquist_problem
from loadsim.profiles import Profile as ProfileBody
from loadsim.runtime.interlocks import LimitError, tightened
from loadsim.runtime.runspec import controller_settings
from loadsim.server import audit, versions
from loadsim.server.bench import require_lease
from loadsim.server.errors import Conflict, Invalid, NotFound
from loadsim.server.profiles import library_profile, load_version
from loadsim.storage.models import LIVE_EXECUTION_STATES, Execution, ExecutionStep, Plan, PlanVersion, Profile, Run, User

__all__ = [
    "abort_execution",
    "continue_execution",
    "create_plan",
    "execution_summary",
    "get_execution",
    "list_executions",
    "list_plans",
    "load_plan",
    "plan_versions",
    "start_execution",
    "update_plan",
]


def _step_profile(session: Session, step: Step) -> ProfileBody:
    """The profile a step runs as it stands now: inline, or a stored one's latest version (both checked to exist)."""
    if step.profile is not None:
        return step.profile
    profile_id = library_profile(session, step.profile_key).id if step.profile_key is not None else step.profile_id
    return ProfileBody.model_validate(load_version(session, profile_id)[1].body)


def _validate_steps(state, session: Session, body: PlanBody) -> None:
    """What the schema alone cannot know: the profiles exist, limits only tighten, the controller
    overrides apply, and a run step's online compensator can apply to its profile (as a run checks)."""
    for i, step in enumerate(body.steps):
        if step.profile_key is not None and library_profile(session, step.profile_key) is None:
            raise Invalid(["body", "steps", i, "profile_key"], f"no library profile {step.profile_key!r}")
        if step.profile_id is not None and session.get(Profile, step.profile_id) is None:
            raise Invalid(["body", "steps", i, "profile_id"], f"no profile {step.profile_id}")
        try:
            tightened(state.bench.interlocks, step.limits)
        except LimitError as exc:
            raise Invalid(["body", "steps", i, "limits"], str(exc)) from None
        try:
            settings = controller_settings(state.bench, step.controller)
        except ConfigError as exc:
            raise Invalid(["body", "steps", i, "controller"], str(exc)) from None
        runs_compensated = step.iterate is None and compensator.method(settings) != "none"
        if runs_compensated and (problem := compensator.inapplicable(_step_profile(session, step), settings)) is not None:
            raise Invalid(["body", "steps", i, *problem[0].split(".")], ": ".join(problem))
        period_s = settings.period_s
        for j, criterion in enumerate(step.criteria):
            freq_hz = parse_metric(criterion.metric).freq_hz
            if freq_hz is not None and (problem := nyquist_problem(freq_hz, period_s)):
                raise Invalid(["body", "steps", i, "criteria", j, "metric"], problem)


# --- plans -----------------------------------------------------------------------------


def load_plan(session: Session, plan_id: int, version: int | None = None) -> tuple[Plan, PlanVersion]:
    """A plan and one of its versions (default the latest); NotFound naming what is missing."""
    return versions.load_version(session, Plan, PlanVersion.plan_id, plan_id, version, "plan")


def plan_versions(session: Session, plan_id: int) -> list[int]:
    return versions.version_numbers(session, PlanVersion.plan_id, [plan_id])[plan_id]


def list_plans(session: Session) -> list[tuple[Plan, PlanVersion, list[int]]]:
    """Every plan with its latest version and its version numbers, by name."""
    return versions.latest_versions(session, Plan, PlanVersion.plan_id, Plan.name, Plan.id)


def create_plan(state, session: Session, user: User, body: PlanBody, remote_addr: str) -> tuple[Plan, PlanVersion]:
    _validate_steps(state, session, body)
    plan = Plan(name=body.name, owner_id=user.id)
    version = versions.create(session, plan, PlanVersion.plan_id, body.model_dump(mode="json"), user.id)
    audit.record(session, user, "plan_created", str(plan.id), remote_addr, name=body.name)
    session.commit()
    return plan, version


def update_plan(state, session: Session, user: User, plan_id: int, body: PlanBody, remote_addr: str) -> tuple[Plan, PlanVersion]:
    """A new version of a plan (versions are never changed)."""
    plan, _ = load_plan(session, plan_id)
    _validate_steps(state, session, body)
    version = versions.add_version(session, plan, PlanVersion.plan_id, body.name, body.model_dump(mode="json"), user.id)
    audit.record(session, user, "plan_version", str(plan.id), remote_addr, version=plan.latest_version)
    session.commit()
    return plan, version


# --- executions ------------------------------------------------------------------------


def get_execution(session: Session, execution_id: int) -> Execution:
    execution = session.get(Execution, execution_id)
    if execution is None:
        raise NotFound(f"no execution {execution_id}")
    return execution


def list_executions(session: Session, limit: int, offset: int) -> list[Execution]:
    """Executions, newest first."""
    query = select(Execution).order_by(Execution.created_at.desc(), Execution.id.desc()).limit(limit).offset(offset)
    return list(session.scalars(query))


def execution_summary(session: Session, execution: Execution) -> dict:
    """An execution as plain data (the fields of ``GET /executions/{id}``), its step runs in order
    with the state of each one's run."""
    rows = session.scalars(select(ExecutionStep).where(ExecutionStep.execution_id == execution.id).order_by(ExecutionStep.index)).all()
    run_ids = [r.run_id for r in rows if r.run_id]
    run_states = dict(session.execute(select(Run.id, Run.state).where(Run.id.in_(run_ids))).all()) if run_ids else {}
    steps = [
        {
            "index": r.index, "step_index": r.step_index, "repeat_index": r.repeat_index, "name": r.name, "state": r.state,
            "run_id": r.run_id, "run_state": run_states.get(r.run_id), "message": r.message, "measurements": r.measurements,
        }
        for r in rows
    ]  # fmt: skip
    version = execution.plan_version
    return {
        "id": execution.id, "plan_id": version.plan_id, "plan_version": version.version, "plan_name": execution.plan_name,
        "operator": execution.operator, "state": execution.state, "verdict": execution.verdict, "message": execution.message,
        "created_at": execution.created_at, "started_at": execution.started_at, "ended_at": execution.ended_at,
        "current": execution.current, "steps": steps,
    }  # fmt: skip


def start_execution(state, session: Session, user: User, plan_id: int, version: int | None, remote_addr: str) -> Execution:
    """Run a plan version (default the latest) unattended; the executor takes the lease."""
    plan, found = load_plan(session, plan_id, version)
    document = PlanBody.model_validate(found.body)
    execution = state.executor.start(session, found, document, user)
    audit.record(
        session, user, "execution_started", str(execution.id), remote_addr, plan_id=plan.id, plan=document.name, version=found.version
    )
    session.commit()
    return execution


def abort_execution(state, session: Session, user: User, execution_id: int, remote_addr: str) -> Execution:
    """Abort a live execution (any operator): its run unloads, the rest is skipped; the execution as it ended."""
    execution = get_execution(session, execution_id)
    if execution.state not in LIVE_EXECUTION_STATES:
        raise Conflict(f"execution {execution_id} has ended ({execution.state})")
    audit.log(session, user, "execution_aborted", str(execution_id), remote_addr)
    if not state.executor.abort(execution_id, f"aborted by {user.username}"):
        raise Conflict(f"execution {execution_id} is not running on this server")
    session.expire_all()
    return get_execution(session, execution_id)


def continue_execution(state, session: Session, user: User, execution_id: int, remote_addr: str) -> Execution:
    """Resume a paused execution (the lease holder); the execution once it goes on."""
    execution = get_execution(session, execution_id)
    require_lease(state, user)
    if execution.state != "paused" or not state.executor.proceed(execution_id):
        raise Conflict(f"execution {execution_id} is not paused ({execution.state})")
    audit.log(session, user, "execution_continued", str(execution_id), remote_addr)
    session.expire_all()
    return get_execution(session, execution_id)
