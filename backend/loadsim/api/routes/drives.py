"""Drives: start a drive iteration (operators), follow it, read its history, samples and report, cancel it."""

from __future__ import annotations

from datetime import datetime

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse
from pydantic import BaseModel, Field

from loadsim.api.context import REPORT_CSP
from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, client_address
from loadsim.api.schemas import RowId, arrays_response
from loadsim.server import drives
from loadsim.server.reports import drive_report

router = APIRouter(prefix="/drives", tags=["drives"])


class DriveOut(BaseModel):
    id: int
    profile_id: int
    profile_version: int = Field(description="the profile version it compensates")
    profile_name: str
    bench_config_version_id: int = Field(description="the bench configuration version it was learnt on")
    controller: dict = Field(description="the controller settings it was learnt with")
    method: str = Field(description="drive: the whole drive iterated between repeats")
    model_only: bool = Field(description="learnt on the noise-free model alone (else the simulated bench with sensor noise)")
    max_iterations: int
    target_rms_n: float
    state: str = Field(description="queued, running, done, cancelled (the repeats done kept), failed or interrupted")
    progress: float = Field(description="repeats done over the repeats asked for (1 once ended)")
    message: str = Field(description="what it is doing now, while it runs")
    job_id: str = Field(description="its background job (GET /jobs/{id})")
    created_by: str
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    error: str = Field(description="why it failed")
    history: list[dict] = Field(
        description="per repeat: index, rms_error_n (on the measured force, what the iteration judges by), rms_error_true_n (on the "
        "noise-free force; null without it), max_abs_error_n, gain, accepted, reason and frf (the response it was learnt "
        "through: freq_hz, magnitude, phase_deg, coherence; null for the first, uncompensated repeat)"
    )
    final: dict | None = Field(
        description="once ended: rms_error_n, max_abs_error_n, initial_rms_error_n, rms_error_true_n and initial_rms_error_true_n "
        "(on the noise-free force; null without it), reduction, kept_index, iterations_run, "
        "iterations_kept, noise_floor_n, saturated, drive_saturation (the drive's own check: feasible, min_margin, violations), stopped"
    )


class DriveSamplesOut(BaseModel):
    time_s: list[float]
    target_n: list[float] = Field(description="the profile's reference: what the force must follow")
    drive_n: list[float] = Field(description="the reference the loop is given to get there")
    force_n: list[float] = Field(description="the force of the last kept repeat")
    period_s: float
    samples: int = Field(description="samples stored (at period_s)")


def _out(state, row) -> DriveOut:
    job = drives.job_of(state.jobs, row)
    live = row.state in ("queued", "running")
    progress = (job.progress if job is not None else 0.0) if live else 1.0
    return DriveOut(
        id=row.id, profile_id=row.profile_id, profile_version=row.profile_version, profile_name=row.profile_name,
        bench_config_version_id=row.bench_config_version_id, controller=row.controller, method=row.method, model_only=row.model_only,
        max_iterations=row.max_iterations, target_rms_n=row.target_rms_n, state=row.state, progress=progress,
        message=job.message if live and job is not None else "", job_id=row.job_id, created_by=row.created_by_name,
        created_at=row.created_at, started_at=row.started_at, ended_at=row.ended_at, error=row.error, history=row.history, final=row.final,
    )  # fmt: skip


@router.post(
    "",
    response_model=DriveOut,
    status_code=202,
    summary="start a drive iteration of a stored force profile version on the console's bench (a heavy background job: "
    "refused while the bench is armed or running; a profile the saturation check rejects is refused)",
    description="Follow it with GET /drives/{id} or the stream's `jobs`.",
)
def start(body: drives.DriveIn, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _out(state, drives.start_drive(state, session, user, body, client_address(request)))


@router.get("", response_model=list[DriveOut], summary="drives, newest first")
def list_drives(
    state: StateDep,
    session: SessionDep,
    _user: CurrentUser,
    profile_id: int | None = Query(None, ge=1, le=2**31 - 1, description="only the drives of this profile"),
    limit: int = Query(50, ge=1, le=500),
    offset: int = Query(0, ge=0, le=2**31 - 1),
):
    return [_out(state, row) for row in drives.list_all(session, limit, offset, profile_id)]


@router.get(
    "/{drive_id}", response_model=DriveOut, summary="a drive: state, progress, its iteration history and, once ended, its final figures"
)
def get_drive(drive_id: RowId, state: StateDep, session: SessionDep, _user: CurrentUser):
    return _out(state, drives.get_drive(session, drive_id))


@router.get(
    "/{drive_id}/samples",
    responses={200: {"model": DriveSamplesOut}},
    summary="the ended drive's target (the profile's reference), drive and the force of its last kept repeat, min/max decimated "
    "(each series keeps its extremes) for plotting: time_s, target_n, drive_n, force_n, period_s, samples",
)
def samples(
    drive_id: RowId,
    session: SessionDep,
    _user: CurrentUser,
    max_points: int = Query(2000, ge=6, le=200_000, description="at most this many times (at least 2 per series)"),
):
    row, stored = drives.drive_samples(session, drive_id)
    return arrays_response({**drives.plot_samples(stored, max_points), "period_s": row.period_s, "samples": int(stored.target_n.size)})


@router.get(
    "/{drive_id}/report",
    response_class=HTMLResponse,
    summary="self-contained HTML report (opens offline): what the drive compensates, its final figures, the iteration history, "
    "the responses it was learnt through, the target against the force and the drive against the target",
)
def report(drive_id: RowId, session: SessionDep, _user: CurrentUser):
    filename, page = drive_report(session, drive_id)
    return HTMLResponse(page, headers={"Content-Security-Policy": REPORT_CSP, "Content-Disposition": f'inline; filename="{filename}"'})


@router.post(
    "/{drive_id}/cancel",
    response_model=DriveOut,
    summary="stop a drive iteration before its next repeat (its starter or an admin): the repeats done and the best drive so far are kept",
)
def cancel(drive_id: RowId, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _out(state, drives.cancel_drive(state, session, user, drive_id, client_address(request)))
