"""Background jobs: list, follow, cancel; and the jobs a user can start (identification from runs, a tolerance check of a profile)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse
from pydantic import BaseModel, Field

from loadsim.analysis.estimate import FIT_KEYS
from loadsim.api.context import REPORT_CSP
from loadsim.api.deps import Admin, CurrentUser, Operator, SessionDep, StateDep, client_address
from loadsim.profiles import Profile as ProfileBody
from loadsim.profiles import StoredText
from loadsim.server import audit, campaigns
from loadsim.server.campaigns import Tolerances
from loadsim.server.identification import accept_fit, fit_work, friction_work, validation_report
from loadsim.server.jobs import Job

router = APIRouter(tags=["jobs"])


class JobOut(BaseModel):
    id: str
    kind: str = Field(description="what the job does, e.g. identify_friction")
    title: str
    owner: str
    state: str = Field(description="queued, running, cancelling, done, failed or cancelled")
    progress: float = Field(description="0 to 1")
    message: str = Field(description="what it is doing now")
    heavy: bool = Field(description="needs both cores: refused while the bench is armed or running")
    result: dict | None = Field(description="the job's result once done")
    error: str | None = Field(description="why it failed")
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None


class ToleranceCheckIn(BaseModel):
    profile: ProfileBody
    margin_fraction: float = Field(0.0, ge=0, lt=1, description="headroom to keep, as a fraction of the limit speed")
    tolerances: Tolerances = Field(description="a shipped campaign's parameter distributions (campaign) or inline ones")


class IdentifyIn(BaseModel):
    model_config = {"extra": "forbid"}
    run_ids: list[str] = Field(min_length=1, max_length=20, description="ended runs to fit; the first one's bench is the start")
    fit: list[str] = Field(min_length=1, max_length=len(FIT_KEYS), description=f"bench keys to fit, of {', '.join(FIT_KEYS)}")
    rest_run_id: str | None = Field(None, description="an ended run at rest whose spread gives each channel's noise level")
    max_iterations: int = Field(40, ge=1, le=200, description="iterations of the fit at most")


class AcceptIn(BaseModel):
    model_config = {"extra": "forbid"}
    comment: StoredText = Field("", max_length=2000, description="the version's comment (default: which job identified it)")


class AcceptedOut(BaseModel):
    id: int
    version: int = Field(description="the bench's new configuration version, in force from the next start")
    provenance: dict = Field(
        description="job_id, run_ids, rest_run_id, from_version, diff (key: before, after, ci95), correlations, residual_rms, warnings"
    )
    figures_before: dict = Field(description="the linear design figures of the version it came from")
    figures_after: dict = Field(description="the same of the identified bench")


def _out(job: Job) -> JobOut:
    return JobOut(
        id=job.id, kind=job.kind, title=job.title, owner=job.owner, state=job.state, progress=job.progress, message=job.message,
        heavy=job.heavy, result=job.result, error=job.error, created_at=job.created_at, started_at=job.started_at, ended_at=job.ended_at,
    )  # fmt: skip


def start_job(state, session, user, request: Request, kind: str, title: str, work, heavy: bool = False, **details) -> JobOut:
    """Submit ``work`` as the user's job and audit its start with ``details``."""
    job = state.jobs.submit(kind, title, work, user.id, user.username, heavy=heavy)
    audit.log(session, user, "job_started", job.id, client_address(request), kind=job.kind, **details)
    return _out(job)


@router.get("/jobs", response_model=list[JobOut], summary="background jobs, newest first (the server keeps the latest 200 ended ones)")
def list_jobs(state: StateDep, _user: CurrentUser):
    return [_out(job) for job in state.jobs.list()]


@router.get("/jobs/{job_id}", response_model=JobOut)
def get_job(job_id: str, state: StateDep, _user: CurrentUser):
    return _out(state.jobs.get(job_id))


@router.post("/jobs/{job_id}/cancel", response_model=JobOut, summary="stop a job at its next progress report (its owner or an admin)")
def cancel_job(job_id: str, request: Request, state: StateDep, session: SessionDep, user: Operator):
    job = state.jobs.cancel(job_id, user.id, admin=user.role == "admin")
    audit.log(session, user, "job_cancelled", job_id, client_address(request))
    return _out(job)


@router.post(
    "/runs/{run_id}/identify/friction",
    response_model=JobOut,
    status_code=202,
    summary="fit the load piston's viscous friction to an ended run (thesis 3.2), as a background job",
)
def identify_friction(run_id: str, request: Request, state: StateDep, session: SessionDep, user: Operator):
    work = friction_work(state.sessions, run_id)
    return start_job(state, session, user, request, "identify_friction", f"viscous friction from run {run_id[:8]}", work, run_id=run_id)


@router.post(
    "/identify",
    response_model=JobOut,
    status_code=202,
    summary="fit bench parameters to ended runs by replaying them (a heavy background job: refused while the bench is armed or running)",
    description="The job's result: parameters (value, ci95, initial), correlations, residual_rms per channel and warnings.",
)
def identify(body: IdentifyIn, request: Request, state: StateDep, session: SessionDep, user: Operator):
    work = fit_work(state.sessions, body.run_ids, body.fit, body.rest_run_id, body.max_iterations)
    title = f"fit of {', '.join(body.fit)} to {len(body.run_ids)} run(s)"
    return start_job(state, session, user, request, "identify", title, work, heavy=True, run_ids=body.run_ids, fit=body.fit)


@router.post(
    "/jobs/{job_id}/accept",
    response_model=AcceptedOut,
    status_code=201,
    summary="accept a finished fit as the bench's next configuration version (admin), with its provenance and the design figures before and after",
)
def accept(job_id: str, body: AcceptIn, request: Request, state: StateDep, session: SessionDep, user: Admin):
    return accept_fit(session, state.jobs, state.bench_id, user, job_id, body.comment, client_address(request))


@router.get(
    "/jobs/{job_id}/validation",
    response_class=HTMLResponse,
    summary="model-validation report of a finished fit: runs it did not use replayed through the identified bench (opens offline)",
)
def validation(
    job_id: str,
    state: StateDep,
    session: SessionDep,
    _user: CurrentUser,
    run_id: Annotated[list[str], Query(max_length=20, description="an ended run the fit did not use; repeat for more")],
):
    filename, page, passed = validation_report(session, state.jobs, state.bench_id, job_id, run_id)
    headers = {
        "Content-Security-Policy": REPORT_CSP,
        "Content-Disposition": f'inline; filename="{filename}"',
        "X-Validation-Passed": str(passed).lower(),
    }
    return HTMLResponse(page, headers=headers)


@router.post(
    "/profiles/check/tolerances",
    response_model=JobOut,
    status_code=202,
    summary="feasibility of a profile on plausible benches, as a background job on the console's Dask cluster (operator; "
    "on a local cluster refused while the bench is armed or running, as a campaign is)",
    description=f"For checks of any size up to {campaigns.MAX_TOLERANCE_SAMPLES} benches (POST /profiles/check answers up to "
    f"{campaigns.SYNC_TOLERANCE_SAMPLES} within the request). The job's result, once done, is the `tolerance` object "
    "POST /profiles/check gives, with `cluster` (scheduler, reused, start_s); follow it with GET /jobs/{id}, cancel with "
    "POST /jobs/{id}/cancel.",
)
def check_tolerances_job(body: ToleranceCheckIn, request: Request, state: StateDep, session: SessionDep, user: Operator):
    work = campaigns.tolerance_work(state, body.profile, body.tolerances, body.margin_fraction)
    title = f"tolerance check of {body.profile.name} on {body.tolerances.samples} benches"
    return start_job(
        state, session, user, request, campaigns.TOLERANCE_JOB_KIND, title, work, heavy=state.dask.local, samples=body.tolerances.samples
    )
