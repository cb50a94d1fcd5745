"""Campaigns: start (operators), follow, read their samples and summary, export, report, cancel."""

from __future__ import annotations

from datetime import datetime

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse, StreamingResponse
from pydantic import BaseModel, Field

from loadsim.api.context import REPORT_CSP
from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, client_address
from loadsim.api.schemas import RowId
from loadsim.server import campaigns
from loadsim.server.reports import campaign_report

router = APIRouter(prefix="/campaigns", tags=["campaigns"])

#: Samples one page may hold at most.
MAX_PAGE = 1000
PARQUET = "application/vnd.apache.parquet"


class CampaignOut(BaseModel):
    id: int
    name: str
    kind: str = Field(description="monte_carlo or sizing")
    state: str = Field(description="queued, running, done, cancelled, failed or interrupted (the server stopped under it)")
    samples_total: int = Field(description="the samples asked for")
    samples_done: int = Field(description="the samples finished and stored")
    progress: float = Field(description="samples_done / samples_total")
    message: str = Field(description="what it is doing now, while it runs (e.g. held to one process while the bench is armed)")
    job_id: str = Field(description="its background job (GET /jobs/{id})")
    created_by: str
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    error: str = Field(description="why it failed")
    spec: dict = Field(description="the specification it was started with")
    summary: dict | None = Field(
        description="once ended: samples, valid, passed, pass_probability, pass_probability_ci95, metrics (p5, p50, p95), "
        "sensitivity (rank correlation of each metric with each parameter), sensitivity_index (first-order "
        "variance-based index, 0 .. 1: the share of each metric's variance each parameter explains alone), sensitivity_total (the "
        "total index: that share with its interactions), wall_s, profiles (each one's pass), "
        "stopped (done, cancelled or budget), workers, batch_size, timings_s"
    )


class SampleOut(BaseModel):
    index: int
    seed: int | None = Field(description="the sample's own seed, derived from the campaign's seed and the index (null in a sizing study)")
    design: str = Field(description="a sizing study's combination, named ('' in a Monte Carlo study)")
    cost: float | None = Field(description="a sizing study's cost proxy of the design")
    parameters: dict[str, float] = Field(description="each parameter's value, by its bench key")
    verdict: str = Field(description="pass, fail, invalid (the values make no bench) or error (its task failed)")
    reason: str = Field(description="why it is invalid or an error")
    metrics: dict[str, float | None] = Field(description="PROFILE:METRIC -> value (null: not finite)")
    profile_passed: dict[str, bool] = Field(description="whether it passed every criterion on each profile")


class SamplePage(BaseModel):
    total: int = Field(description="samples stored")
    offset: int
    samples: list[SampleOut]


def _out(state, row) -> CampaignOut:
    job = campaigns.job_of(state.jobs, row)
    live = row.state in ("queued", "running")
    return CampaignOut(
        id=row.id, name=row.name, kind=row.kind, state=row.state, samples_total=row.samples_total, samples_done=row.samples_done,
        progress=row.samples_done / row.samples_total, message=job.message if live and job is not None else "", job_id=row.job_id,
        created_by=row.created_by_name, created_at=row.created_at, started_at=row.started_at, ended_at=row.ended_at, error=row.error,
        spec=row.spec, summary=row.summary,
    )  # fmt: skip


@router.post(
    "",
    response_model=CampaignOut,
    status_code=202,
    summary="start a Monte Carlo campaign on the console's bench as a background job (on this machine: refused while the bench is armed or running)",
    description="The body is a campaign specification (as `loadsim campaign run` reads, profiles by library key). "
    "Follow it with GET /campaigns/{id} or the stream's `jobs`.",
)
def start(body: campaigns.CampaignSpec, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _out(state, campaigns.start_campaign(state, session, user, body, client_address(request)))


@router.get("", response_model=list[CampaignOut], summary="campaigns, newest first")
def list_campaigns(
    state: StateDep,
    session: SessionDep,
    _user: CurrentUser,
    limit: int = Query(50, ge=1, le=500),
    offset: int = Query(0, ge=0, le=2**31 - 1),
):
    return [_out(state, row) for row in campaigns.list_all(session, limit, offset)]


class ClusterOut(BaseModel):
    kind: str = Field(description="local (the console's own cluster, kept between jobs) or external (LOADSIM_DASK_SCHEDULER)")
    running: bool = Field(description="whether the local cluster is up")
    scheduler: str | None = Field(description="the scheduler's address")
    processes: int = Field(description="the local cluster's worker processes now (fewer while a bench holds it)")
    started_at: datetime | None
    start_s: float | None = Field(description="what starting it took (its workers warmed up)")
    jobs_served: int = Field(description="campaigns and tolerance checks it has run since it started")
    in_use: int = Field(description="jobs using it now")
    idle_s: float | None = Field(description="since the last job using it ended")
    idle_timeout_s: float = Field(description="it closes once idle this long (campaign_cluster_idle_s)")


@router.get("/cluster", response_model=ClusterOut, summary="the console's Dask cluster for campaigns and tolerance checks")
def cluster(state: StateDep, _user: CurrentUser):
    return state.dask.status()


@router.get("/{campaign_id}", response_model=CampaignOut, summary="a campaign: state, progress and, once ended, its summary")
def get_campaign(campaign_id: RowId, state: StateDep, session: SessionDep, _user: CurrentUser):
    return _out(state, campaigns.get_campaign(session, campaign_id))


@router.get("/{campaign_id}/samples", response_model=SamplePage, summary="a page of the campaign's stored samples, in index order")
def samples(
    campaign_id: RowId,
    session: SessionDep,
    _user: CurrentUser,
    offset: int = Query(0, ge=0, le=2**31 - 1),
    limit: int = Query(100, ge=1, le=MAX_PAGE),
):
    total, rows = campaigns.samples(session, campaign_id, offset, limit)
    return SamplePage(total=total, offset=offset, samples=[SampleOut.model_validate(row, from_attributes=True) for row in rows])


def _attachment(filename: str, blocks, media_type: str) -> StreamingResponse:
    return StreamingResponse(blocks, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get(
    "/{campaign_id}/samples.csv",
    response_class=StreamingResponse,
    responses={200: {"description": "the stored samples as CSV, as an attachment", "content": {"text/csv": {}}}},
    summary="the campaign's stored samples as CSV: index, seed, verdict, reason, parameters, metrics, passed:PROFILE (streamed)",
)
def samples_csv(campaign_id: RowId, session: SessionDep, _user: CurrentUser):
    return _attachment(*campaigns.samples_export(session, campaign_id, "csv"), "text/csv")


@router.get(
    "/{campaign_id}/samples.parquet",
    response_class=StreamingResponse,
    responses={200: {"description": "the stored samples as Parquet, as an attachment", "content": {PARQUET: {}}}},
    summary="the campaign's stored samples as Parquet: the CSV's columns, integers as int64, numbers as double, null where empty",
)
def samples_parquet(campaign_id: RowId, session: SessionDep, _user: CurrentUser):
    return _attachment(*campaigns.samples_export(session, campaign_id, "parquet"), PARQUET)


@router.get(
    "/{campaign_id}/report",
    response_class=HTMLResponse,
    summary="self-contained HTML report (opens offline): specification, summary tables, histograms, sensitivities, "
    "the scatter matrix and, for a sizing study, the designs and their Pareto front",
)
def report(campaign_id: RowId, session: SessionDep, _user: CurrentUser):
    filename, page = campaign_report(session, campaign_id)
    return HTMLResponse(page, headers={"Content-Security-Policy": REPORT_CSP, "Content-Disposition": f'inline; filename="{filename}"'})


@router.post(
    "/{campaign_id}/cancel",
    response_model=CampaignOut,
    summary="stop a campaign (its starter or an admin): the batches not finished are dropped, the finished samples and their summary kept",
)
def cancel(campaign_id: RowId, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _out(state, campaigns.cancel_campaign(state, session, user, campaign_id, client_address(request)))
