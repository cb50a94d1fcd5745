"""Runs: start (feasibility first), stop, abort, history, full-rate data, events, frequency response."""

from __future__ import annotations

from datetime import datetime

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field

from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, client_address
from loadsim.api.downloads import export_response, file_responses
from loadsim.api.schemas import BenchStateOut, arrays_response
from loadsim.server import runs

router = APIRouter(prefix="/runs", tags=["runs"])


class RunOut(BaseModel):
    id: str
    state: str
    profile_name: str
    operator_id: int | None
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    duration_s: float = Field(description="recorded duration, unload included")
    samples: int
    period_s: float
    metrics: dict | None
    timing: dict | None
    trip_cause: dict | None
    allow_saturation: bool
    controller: dict
    limits: dict
    profile: dict
    bench_config_version_id: int
    software_version: str | None = Field(description="the loadsim version that ran it (null for runs stored before it was recorded)")
    response_at_hz: list[float] = Field(description=runs.RESPONSE_AT_HZ)
    settings_history: list[dict] = Field(
        description="controller changes made during the run, in order: time_s into the run, user, and the change (controller overrides)"
    )
    compensator: dict | None = Field(
        description="the compensator that ran (null for runs stored before it was recorded): method (none, apc, pvc or drive; "
        "an online one is the last switched on during the run), settings (its controller section, null for none and drive), "
        "drive_id and drive_iteration (the repeat kept) of a played drive, drive_saturation (the drive's own saturation check), "
        "and final: its state when the profile ended or was ended (apc: gain, phase_deg; pvc: amplitude_correction, "
        "mean_correction_n, peak_error_n, valley_error_n; each with status, held, cycles; empty for none and drive; "
        "null until the run ends)"
    )


class RunDataOut(BaseModel):
    time_s: list[float] = Field(description="the times kept, shared by every channel")
    channels: dict[str, list[float | None]] = Field(description="each channel asked for, its true sample at every time (null: NaN)")
    samples: int = Field(description="how many samples the range held")
    decimated: bool = Field(description="whether fewer times than samples are given")


class RunEventOut(BaseModel):
    """One event of a run, with the fields of its kind (from, to, event for a state change; cause,
    action, message, values for an interlock; settings for a controller change)."""

    model_config = ConfigDict(extra="allow")
    kind: str = Field(description="state, interlock, controller, ...")
    tick: int | None = Field(description="the run's tick")
    time_s: float | None = Field(description="the run's time")


class FrfOut(BaseModel):
    input: str
    output: str
    freq_hz: list[float]
    gain_db: list[float]
    phase_deg: list[float]
    coherence: list[float]
    dual_ten_magnitude_hz: float = Field(description="the first frequency where |gain| exceeds gain_tolerance_db")
    dual_ten_phase_hz: float = Field(description="the first frequency where |phase| exceeds phase_tolerance_deg")
    gain_tolerance_db: float
    phase_tolerance_deg: float


def _out(run) -> RunOut:
    return RunOut(
        id=run.id,
        state=run.state,
        profile_name=run.profile_name,
        operator_id=run.operator_id,
        created_at=run.created_at,
        started_at=run.started_at,
        ended_at=run.ended_at,
        duration_s=run.duration_s,
        samples=run.samples,
        period_s=run.period_s,
        metrics=run.metrics,
        timing=run.timing,
        trip_cause=run.trip_cause,
        allow_saturation=run.allow_saturation,
        controller=run.controller,
        limits=run.limits,
        profile=run.profile_snapshot,
        bench_config_version_id=run.bench_config_version_id,
        software_version=run.software_version,
        response_at_hz=run.response_at_hz,
        settings_history=run.settings_history,
        compensator=run.compensator,
    )


@router.post("", response_model=RunOut, status_code=201, summary="start a run (lease holder; from idle it arms first)")
def start(body: runs.RunIn, request: Request, state: StateDep, session: SessionDep, user: Operator):
    state.executor.refuse_manual_control()
    return _out(runs.start_run(state, session, user, body, client_address(request)))


@router.get("", response_model=list[RunOut])
def list_runs(
    session: SessionDep,
    _user: CurrentUser,
    state: str | None = Query(None, max_length=16),
    profile_name: str | None = Query(None, max_length=200),
    limit: int = Query(50, ge=1, le=500),
    offset: int = Query(0, ge=0, le=2**31 - 1),
):
    return [_out(r) for r in runs.list_runs(session, state, profile_name, limit, offset)]


@router.get("/{run_id}", response_model=RunOut)
def one_run(run_id: str, session: SessionDep, _user: CurrentUser):
    return _out(runs.get_run(session, run_id))


@router.post("/{run_id}/stop", response_model=BenchStateOut, summary="controlled unload (any operator: safety first)")
def stop(run_id: str, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return runs.end_run(state, session, user, run_id, "stop", client_address(request))


@router.post("/{run_id}/abort", response_model=BenchStateOut, summary="immediate controlled unload (any operator)")
def abort(run_id: str, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return runs.end_run(state, session, user, run_id, "abort", client_address(request))


DATA_DESCRIPTION = (
    "The stored signals of a run within [start_s, end_s] (default: all of it), min/max decimated per channel: the range's "
    "samples are cut into buckets = max_points // (2 x channels asked for) buckets, the same for every channel, and the "
    "response holds the union, in time order, of the samples that are some channel's minimum or maximum in their bucket "
    "(one shared time_s; every channel's value is its true sample at those times, so each channel keeps exactly every "
    "bucket's minimum and maximum). At most max_points times; every sample when the range holds no more than max_points. "
    "max_points must be at least 2 x the channels asked for."
)


@router.get(
    "/{run_id}/data",
    responses={200: {"model": RunDataOut}},
    summary="stored channels, each min/max decimated (its peaks kept)",
    description=DATA_DESCRIPTION,
)
def data(
    run_id: str,
    session: SessionDep,
    _user: CurrentUser,
    channels: str | None = Query(None, description="comma-separated channel names (default: all)"),
    start_s: float | None = Query(None, ge=0, allow_inf_nan=False),
    end_s: float | None = Query(None, ge=0, allow_inf_nan=False),
    max_points: int = Query(2000, ge=2, le=200_000, description="at most this many times (at least 2 per channel asked for)"),
):
    names = list(dict.fromkeys(c.strip() for c in channels.split(","))) if channels else None
    shown = runs.run_data(session, run_id, names, max_points, start_s, end_s)
    return arrays_response({"time_s": shown.time_s, "channels": shown.channels, "samples": shown.samples, "decimated": shown.decimated})


@router.get(
    "/{run_id}/data.csv",
    response_class=StreamingResponse,
    responses=file_responses("csv"),
    summary="every stored sample, full rate, streamed",
)
def data_csv(run_id: str, session: SessionDep, _user: CurrentUser):
    return export_response(session, runs.get_run(session, run_id), "csv")


@router.get("/{run_id}/events", response_model=list[RunEventOut], summary="state changes, interlock events and operator actions")
def events(run_id: str, session: SessionDep, _user: CurrentUser):
    return runs.run_events(session, run_id)


@router.get("/{run_id}/frf", response_model=FrfOut, summary="measured frequency response of a stored run")
def frf(run_id: str, session: SessionDep, _user: CurrentUser, input: str = Query("force_ref_n"), output: str = Query("force_n")):
    return runs.run_frf(session, run_id, input, output)
