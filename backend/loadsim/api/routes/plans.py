"""Test plans (versioned) and their executions: start, follow, continue after a pause, abort."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Request, status
from fastapi.responses import HTMLResponse
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select

from loadsim.api.context import REPORT_CSP
from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, audit
from loadsim.api.schemas import unprocessable
from loadsim.errors import ConfigError
from loadsim.plans import PlanBody
from loadsim.reports import execution_sections, render_page
from loadsim.reports.run import DEFAULT_MAX_POINTS, MIN_MAX_POINTS
from loadsim.runtime.interlocks import LimitError, tightened
from loadsim.runtime.runspec import controller_settings
from loadsim.server.bench import require_lease
from loadsim.server.profiles import library_profile
from loadsim.server.versions import add_version, load_version, version_numbers
from loadsim.storage.models import LIVE_EXECUTION_STATES, Execution, ExecutionStep, Plan, PlanVersion, Profile, Run

router = APIRouter(tags=["plans"])

Id = Annotated[int, Path(ge=1, le=2**31 - 1)]


class PlanOut(BaseModel):
    id: int
    name: str
    version: int
    versions: list[int]
    body: dict
    created_at: datetime


class ExecutionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    version: int | None = Field(None, ge=1, le=2**31 - 1, description="the plan version to run (default: the latest)")


class Measurement(BaseModel):
    metric: str
    value: float | None
    unit: str
    lower: float | None
    upper: float | None
    equals: float | None
    passed: bool
    text: str


class ExecutionStepOut(BaseModel):
    index: int
    step_index: int
    repeat_index: int
    name: str
    state: str = Field(description="pending, running, paused, passed, failed, error, skipped or aborted")
    run_id: str | None
    run_state: str | None
    message: str
    measurements: list[Measurement]


class ExecutionOut(BaseModel):
    id: int
    plan_id: int
    plan_version: int
    plan_name: str
    operator: str
    state: str = Field(description="running, paused, passed, failed, aborted, error or interrupted")
    verdict: str | None = Field(description="pass or fail once ended; null while it goes on, and for aborted or interrupted")
    message: str
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    current: int | None = Field(description="index into steps of the one running or paused")
    steps: list[ExecutionStepOut]


def _validate_steps(state, session, body: PlanBody) -> None:
    """What the schema alone cannot know: the profiles exist, limits only tighten, the controller overrides apply."""
    for i, step in enumerate(body.steps):
        if step.profile_key is not None and library_profile(session, step.profile_key) is None:
            raise unprocessable(["body", "steps", i, "profile_key"], f"no library profile {step.profile_key!r}")
        if step.profile_id is not None and session.get(Profile, step.profile_id) is None:
            raise unprocessable(["body", "steps", i, "profile_id"], f"no profile {step.profile_id}")
        try:
            tightened(state.bench.interlocks, step.limits)
        except LimitError as exc:
            raise unprocessable(["body", "steps", i, "limits"], str(exc)) from None
        try:
            controller_settings(state.bench, step.controller)
        except ConfigError as exc:
            raise unprocessable(["body", "steps", i, "controller"], str(exc)) from None


def _load(session, plan_id: int, version: int | None = None) -> tuple[Plan, PlanVersion]:
    return load_version(session, Plan, PlanVersion.plan_id, plan_id, version, "plan")


def _plan_out(session, plan: Plan, version: PlanVersion) -> PlanOut:
    return PlanOut(
        id=plan.id,
        name=plan.name,
        version=version.version,
        versions=version_numbers(session, PlanVersion.plan_id, plan.id),
        body=version.body,
        created_at=version.created_at,
    )


def execution_out(session, execution: Execution) -> ExecutionOut:
    rows = session.scalars(select(ExecutionStep).where(ExecutionStep.execution_id == execution.id).order_by(ExecutionStep.index)).all()
    run_ids = [r.run_id for r in rows if r.run_id]
    run_states = dict(session.execute(select(Run.id, Run.state).where(Run.id.in_(run_ids))).all()) if run_ids else {}
    steps = [
        ExecutionStepOut(
            index=r.index,
            step_index=r.step_index,
            repeat_index=r.repeat_index,
            name=r.name,
            state=r.state,
            run_id=r.run_id,
            run_state=run_states.get(r.run_id),
            message=r.message,
            measurements=r.measurements,
        )
        for r in rows
    ]
    version = execution.plan_version
    return ExecutionOut(
        id=execution.id, plan_id=version.plan_id, plan_version=version.version, plan_name=execution.plan_name, operator=execution.operator,
        state=execution.state, verdict=execution.verdict, message=execution.message, created_at=execution.created_at,
        started_at=execution.started_at, ended_at=execution.ended_at, current=execution.current, steps=steps,
    )  # fmt: skip


def _execution(session, execution_id: int) -> Execution:
    execution = session.get(Execution, execution_id)
    if execution is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no execution {execution_id}")
    return execution


# --- plans -----------------------------------------------------------------------------


@router.post("/plans", response_model=PlanOut, status_code=201, summary="a new test plan (operator)")
def create_plan(body: PlanBody, request: Request, state: StateDep, session: SessionDep, user: Operator):
    _validate_steps(state, session, body)
    plan = Plan(name=body.name, owner_id=user.id, latest_version=1)
    session.add(plan)
    session.flush()
    version = PlanVersion(plan_id=plan.id, version=1, body=body.model_dump(mode="json"), created_by=user.id)
    session.add(version)
    audit(session, request, user, "plan_created", str(plan.id), name=body.name)
    session.commit()
    return _plan_out(session, plan, version)


@router.get("/plans", response_model=list[PlanOut], summary="every plan, latest versions")
def list_plans(session: SessionDep, _user: CurrentUser):
    return [_plan_out(session, *_load(session, plan.id)) for plan in session.scalars(select(Plan).order_by(Plan.name, Plan.id))]


@router.get("/plans/{plan_id}", response_model=PlanOut)
def get_plan(plan_id: Id, session: SessionDep, _user: CurrentUser, version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None):
    return _plan_out(session, *_load(session, plan_id, version))


@router.put("/plans/{plan_id}", response_model=PlanOut, summary="a new version of a plan (versions are never changed)")
def update_plan(plan_id: Id, body: PlanBody, request: Request, state: StateDep, session: SessionDep, user: Operator):
    plan, _ = _load(session, plan_id)
    _validate_steps(state, session, body)
    version = add_version(session, plan, PlanVersion.plan_id, body.name, body.model_dump(mode="json"), user.id)
    audit(session, request, user, "plan_version", str(plan.id), version=plan.latest_version)
    session.commit()
    return _plan_out(session, plan, version)


# --- executions ------------------------------------------------------------------------


@router.post(
    "/plans/{plan_id}/executions", response_model=ExecutionOut, status_code=201, summary="run a plan unattended (operator; takes the lease)"
)
def start_execution(plan_id: Id, request: Request, state: StateDep, session: SessionDep, user: Operator, body: ExecutionIn | None = None):
    plan, version = _load(session, plan_id, (body or ExecutionIn()).version)
    document = PlanBody.model_validate(version.body)
    execution = state.executor.start(session, version, document, user)
    audit(session, request, user, "execution_started", str(execution.id), plan_id=plan.id, plan=document.name, version=version.version)
    session.commit()
    return execution_out(session, execution)


@router.get("/executions", response_model=list[ExecutionOut], summary="executions, newest first")
def list_executions(
    session: SessionDep, _user: CurrentUser, limit: int = Query(50, ge=1, le=500), offset: int = Query(0, ge=0, le=2**31 - 1)
):
    query = select(Execution).order_by(Execution.created_at.desc(), Execution.id.desc()).limit(limit).offset(offset)
    return [execution_out(session, e) for e in session.scalars(query)]


@router.get("/executions/{execution_id}", response_model=ExecutionOut)
def get_execution(execution_id: Id, session: SessionDep, _user: CurrentUser):
    return execution_out(session, _execution(session, execution_id))


@router.get(
    "/executions/{execution_id}/report", response_class=HTMLResponse, summary="self-contained HTML report of an execution (opens offline)"
)
def execution_report(
    execution_id: Id, session: SessionDep, _user: CurrentUser, max_points: int = Query(DEFAULT_MAX_POINTS, ge=MIN_MAX_POINTS, le=200_000)
):
    execution = _execution(session, execution_id)
    summary = execution_out(session, execution).model_dump(mode="json")
    page = render_page(
        f"Test plan {execution.plan_name}: {execution.state}", execution_sections(session, summary, execution.plan_version.body, max_points)
    )
    return HTMLResponse(
        page,
        headers={"Content-Security-Policy": REPORT_CSP, "Content-Disposition": f'inline; filename="execution-{execution.id}-report.html"'},
    )


@router.post(
    "/executions/{execution_id}/abort", response_model=ExecutionOut, summary="abort (any operator): the run unloads, the rest is skipped"
)
def abort_execution(execution_id: Id, request: Request, state: StateDep, session: SessionDep, user: Operator):
    execution = _execution(session, execution_id)
    if execution.state not in LIVE_EXECUTION_STATES:
        raise HTTPException(status.HTTP_409_CONFLICT, f"execution {execution_id} has ended ({execution.state})")
    audit(session, request, user, "execution_aborted", str(execution_id))
    session.commit()
    if not state.executor.abort(execution_id, f"aborted by {user.username}"):
        raise HTTPException(status.HTTP_409_CONFLICT, f"execution {execution_id} is not running on this server")
    session.expire_all()
    return execution_out(session, _execution(session, execution_id))


@router.post("/executions/{execution_id}/continue", response_model=ExecutionOut, summary="resume a paused execution (the lease holder)")
def continue_execution(execution_id: Id, request: Request, state: StateDep, session: SessionDep, user: Operator):
    execution = _execution(session, execution_id)
    require_lease(state, user)
    if execution.state != "paused" or not state.executor.proceed(execution_id):
        raise HTTPException(status.HTTP_409_CONFLICT, f"execution {execution_id} is not paused ({execution.state})")
    audit(session, request, user, "execution_continued", str(execution_id))
    session.commit()
    session.expire_all()
    return execution_out(session, _execution(session, execution_id))
