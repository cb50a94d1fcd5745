"""Test plans (versioned) and their executions: start, follow, continue after a pause, abort."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import HTMLResponse
from pydantic import BaseModel, ConfigDict, Field

from loadsim.api.context import REPORT_CSP
from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, client_address
from loadsim.plans import PlanBody
from loadsim.server import plans, reports
from loadsim.server.reports import DEFAULT_MAX_POINTS, MIN_MAX_POINTS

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


def _plan_out(plan, version, numbers: list[int]) -> PlanOut:
    return PlanOut(id=plan.id, name=plan.name, version=version.version, versions=numbers, body=version.body, created_at=version.created_at)


def _one_plan(session, plan, version) -> PlanOut:
    return _plan_out(plan, version, plans.plan_versions(session, plan.id))


def _execution_out(session, execution) -> ExecutionOut:
    return ExecutionOut.model_validate(plans.execution_summary(session, execution))


# --- plans -----------------------------------------------------------------------------


@router.post("/plans", response_model=PlanOut, status_code=201, summary="a new test plan (operator)")
def create_plan(body: PlanBody, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _one_plan(session, *plans.create_plan(state, session, user, body, client_address(request)))


@router.get("/plans", response_model=list[PlanOut], summary="every plan, latest versions")
def list_plans(session: SessionDep, _user: CurrentUser):
    return [_plan_out(*found) for found in plans.list_plans(session)]


@router.get("/plans/{plan_id}", response_model=PlanOut)
def get_plan(plan_id: Id, session: SessionDep, _user: CurrentUser, version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None):
    return _one_plan(session, *plans.load_plan(session, plan_id, version))


@router.put("/plans/{plan_id}", response_model=PlanOut, summary="a new version of a plan (versions are never changed)")
def update_plan(plan_id: Id, body: PlanBody, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _one_plan(session, *plans.update_plan(state, session, user, plan_id, body, client_address(request)))


# --- executions ------------------------------------------------------------------------


@router.post(
    "/plans/{plan_id}/executions", response_model=ExecutionOut, status_code=201, summary="run a plan unattended (operator; takes the lease)"
)
def start_execution(plan_id: Id, request: Request, state: StateDep, session: SessionDep, user: Operator, body: ExecutionIn | None = None):
    version = (body or ExecutionIn()).version
    return _execution_out(session, plans.start_execution(state, session, user, plan_id, version, client_address(request)))


@router.get("/executions", response_model=list[ExecutionOut], summary="executions, newest first")
def list_executions(
    session: SessionDep, _user: CurrentUser, limit: int = Query(50, ge=1, le=500), offset: int = Query(0, ge=0, le=2**31 - 1)
):
    return [_execution_out(session, e) for e in plans.list_executions(session, limit, offset)]


@router.get("/executions/{execution_id}", response_model=ExecutionOut)
def get_execution(execution_id: Id, session: SessionDep, _user: CurrentUser):
    return _execution_out(session, plans.get_execution(session, execution_id))


@router.get(
    "/executions/{execution_id}/report", response_class=HTMLResponse, summary="self-contained HTML report of an execution (opens offline)"
)
def execution_report(
    execution_id: Id, session: SessionDep, _user: CurrentUser, max_points: int = Query(DEFAULT_MAX_POINTS, ge=MIN_MAX_POINTS, le=200_000)
):
    filename, page = reports.execution_report(session, execution_id, max_points)
    return HTMLResponse(page, headers={"Content-Security-Policy": REPORT_CSP, "Content-Disposition": f'inline; filename="{filename}"'})


@router.post(
    "/executions/{execution_id}/abort", response_model=ExecutionOut, summary="abort (any operator): the run unloads, the rest is skipped"
)
def abort_execution(execution_id: Id, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _execution_out(session, plans.abort_execution(state, session, user, execution_id, client_address(request)))


@router.post("/executions/{execution_id}/continue", response_model=ExecutionOut, summary="resume a paused execution (the lease holder)")
def continue_execution(execution_id: Id, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _execution_out(session, plans.continue_execution(state, session, user, execution_id, client_address(request)))
