"""Runs: start (feasibility first), stop, abort, history, full-rate data, events, frequency response."""

from __future__ import annotations

import threading
import uuid
from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request, status
from pydantic import BaseModel, Field, field_validator, model_validator
from sqlalchemy import select

from loadsim import __version__
from loadsim.analysis.frf import GAIN_TOLERANCE_DB, PHASE_TOLERANCE_DEG, estimate_frf
from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, audit
from loadsim.api.downloads import export_response
from loadsim.api.routes.bench import require_lease, worker_call
from loadsim.api.routes.profiles import load_version
from loadsim.api.schemas import arrays_response, unprocessable
from loadsim.channels import CHANNELS, SIGNALS
from loadsim.physics.saturation import check_profile
from loadsim.plans.criteria import MAX_AT_HZ, MAX_RESPONSE_FREQUENCIES
from loadsim.profiles import Profile as ProfileBody
from loadsim.runtime.interlocks import LimitError, tightened
from loadsim.runtime.runspec import controller_settings
from loadsim.storage.models import Run, RunEvent
from loadsim.storage.traces import load_samples, read_decimated

router = APIRouter(prefix="/runs", tags=["runs"])
#: Held from the check of the bench's state to the worker's start, so concurrent starts queue.
_STARTING = threading.Lock()

ResponseHz = Annotated[float, Field(gt=0, lt=MAX_AT_HZ, allow_inf_nan=False)]
RESPONSE_AT_HZ = (
    f"the frequencies (Hz, above 0 and below {MAX_AT_HZ:g}, the 1 kHz loop's Nyquist frequency) at which a swept "
    "(chirp or multisine) run's tracking response is reported as gain_db_at_hz / phase_deg_at_hz in its metrics; "
    "sorted, each once (no response for a run that does not sweep, nor at any of them if one lies outside the band it estimates)"
)


class RunIn(BaseModel):
    profile_id: int | None = Field(None, ge=1, le=2**31 - 1, description="a stored profile (its latest version)")
    profile: ProfileBody | None = Field(None, description="or an inline profile")
    controller: dict[str, Any] = Field(default_factory=dict, description="overrides of the bench's controller section")
    limits: dict[str, float] = Field(default_factory=dict, description="interlock limits that only tighten the bench's")
    allow_saturation: bool = Field(False, description="run even though the feasibility check flags saturation (audited)")
    response_at_hz: list[ResponseHz] = Field(default_factory=list, max_length=MAX_RESPONSE_FREQUENCIES, description=RESPONSE_AT_HZ)

    @field_validator("response_at_hz")
    @classmethod
    def _sorted_once(cls, freqs_hz: list[float]) -> list[float]:
        return sorted(set(freqs_hz))

    @model_validator(mode="after")
    def _one_profile(self):
        if (self.profile_id is None) == (self.profile is None):
            raise ValueError("give exactly one of profile_id and profile")
        return self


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
    response_at_hz: list[float] = Field(description=RESPONSE_AT_HZ)
    settings_history: list[dict] = Field(
        description="controller changes made during the run, in order: time_s into the run, user, and the change (controller overrides)"
    )


def _out(run: Run) -> RunOut:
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
    )


def run_or_404(session, run_id: str) -> Run:
    run = session.get(Run, run_id)
    if run is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no run {run_id}")
    return run


def start_run(state, session, user, body: RunIn, request: Request | None = None, **audit_details) -> Run:
    """Start a run as ``user`` (who must hold the lease): feasibility, limits, audit, worker.

    The one way a run starts, for an operator's request and for a plan's step alike; refusals
    are HTTPExceptions (409 lease or bench, 404 profile, 422 limits, controller or saturation).
    """
    require_lease(state, user)
    version_id = None
    if body.profile_id is not None:
        _, version = load_version(session, body.profile_id)
        profile, version_id = ProfileBody.model_validate(version.body), version.id
    else:
        profile = body.profile
    try:
        tightened(state.bench.interlocks, body.limits)
    except LimitError as exc:
        raise unprocessable(["body", "limits"], str(exc)) from None
    settings = controller_settings(state.bench, body.controller)
    if profile.mode == "force":
        check = check_profile(state.bench, profile)
        if not check.feasible and not body.allow_saturation:
            summary = check.summary()
            raise HTTPException(
                422,
                [
                    {
                        "loc": ["body", "profile"],
                        "msg": "the profile saturates the valve; fix it or set allow_saturation",
                        "type": "value_error.saturation",
                        **summary,
                    }
                ],
            )
    with _STARTING:  # the bench's state, read from the worker, holds until its start: no phantom runs
        busy = worker_call(state, "status").get("state")
        if busy not in ("idle", "armed"):
            raise HTTPException(status.HTTP_409_CONFLICT, f"the bench is {busy}")
        run_id = uuid.uuid4().hex
        run = Run(
            id=run_id,
            bench_id=state.bench_id,
            bench_config_version_id=state.config_version_id,
            profile_version_id=version_id,
            operator_id=user.id,
            state="pending",
            profile_name=profile.name,
            bench_snapshot=state.bench.model_dump(mode="json"),
            controller=settings.model_dump(mode="json"),
            profile_snapshot=profile.model_dump(mode="json"),
            limits=body.limits,
            allow_saturation=body.allow_saturation,
            period_s=state.bench.controller.period_s,
            channels=list(CHANNELS),
            journal_path=str(state.settings.journal_dir / f"{run_id}.journal"),
            software_version=__version__,
            response_at_hz=body.response_at_hz,
        )
        session.add(run)
        session.commit()
        spec = {"run_id": run.id, "profile": run.profile_snapshot, "controller": body.controller, "limits": body.limits}
        try:
            worker_call(state, "start", run=spec)
        except HTTPException:
            session.delete(run)  # the worker refused it: no run took place
            session.commit()
            raise
        state.recorder.begin(run.id)
        run.state = "running"
        run.started_at = datetime.now(UTC)
        audit(session, request, user, "run_started", run.id, allow_saturation=body.allow_saturation, profile=profile.name, **audit_details)
        session.commit()
    return run


@router.post("", response_model=RunOut, status_code=201, summary="start a run (lease holder; from idle it arms first)")
def start(body: RunIn, request: Request, state: StateDep, session: SessionDep, user: Operator):
    state.executor.refuse_manual_control()
    return _out(start_run(state, session, user, body, request))


@router.get("", response_model=list[RunOut])
def list_runs(
    session: SessionDep,
    _user: CurrentUser,
    state: str | None = Query(None, max_length=16),
    profile_name: str | None = Query(None, max_length=200),
    limit: int = Query(50, ge=1, le=500),
    offset: int = Query(0, ge=0, le=2**31 - 1),
):
    query = select(Run).order_by(Run.created_at.desc())
    if state:
        query = query.where(Run.state == state)
    if profile_name:
        query = query.where(Run.profile_name.contains(profile_name))
    return [_out(r) for r in session.scalars(query.limit(limit).offset(offset))]


@router.get("/{run_id}", response_model=RunOut)
def get_run(run_id: str, session: SessionDep, _user: CurrentUser):
    return _out(run_or_404(session, run_id))


def _end(run_id: str, command: str, request: Request, state, session, user) -> dict:
    """Stop or abort a stored running run; the worker decides whether it is still its run
    (the server's view of the worker lags by up to a heartbeat period)."""
    run = run_or_404(session, run_id)
    if run.state != "running":
        raise HTTPException(status.HTTP_409_CONFLICT, f"run {run_id} is not running")
    result = worker_call(state, command, run_id=run_id)
    audit(session, request, user, f"run_{command}", run_id)
    session.commit()
    return result


@router.post("/{run_id}/stop", summary="controlled unload (any operator: safety first)")
def stop(run_id: str, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _end(run_id, "stop", request, state, session, user)


@router.post("/{run_id}/abort", summary="immediate controlled unload (any operator)")
def abort(run_id: str, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return _end(run_id, "abort", request, state, session, user)


DATA_DESCRIPTION = (
    "The stored signals of a run within [start_s, end_s] (default: all of it), min/max decimated per channel: the range's "
    "samples are cut into buckets = max_points // (2 x channels asked for) buckets, the same for every channel, and the "
    "response holds the union, in time order, of the samples that are some channel's minimum or maximum in their bucket "
    "(one shared time_s; every channel's value is its true sample at those times, so each channel keeps exactly every "
    "bucket's minimum and maximum). At most max_points times; every sample when the range holds no more than max_points. "
    "max_points must be at least 2 x the channels asked for."
)


@router.get("/{run_id}/data", summary="stored channels, each min/max decimated (its peaks kept)", description=DATA_DESCRIPTION)
def data(
    run_id: str,
    session: SessionDep,
    _user: CurrentUser,
    channels: str | None = Query(None, description="comma-separated channel names (default: all)"),
    start_s: float | None = Query(None, ge=0, allow_inf_nan=False),
    end_s: float | None = Query(None, ge=0, allow_inf_nan=False),
    max_points: int = Query(2000, ge=2, le=200_000, description="at most this many times (at least 2 per channel asked for)"),
):
    run = run_or_404(session, run_id)
    names = list(dict.fromkeys(c.strip() for c in channels.split(","))) if channels else list(SIGNALS)
    unknown = [n for n in names if n not in SIGNALS]
    if unknown:
        raise unprocessable(["query", "channels"], f"unknown channels {unknown}; channels are {list(SIGNALS)}")
    if max_points < 2 * len(names):
        raise unprocessable(["query", "max_points"], f"at least 2 per channel asked for: {2 * len(names)} for {len(names)} channels")
    if start_s is not None and end_s is not None and end_s < start_s:
        raise unprocessable(["query", "end_s"], f"end_s {end_s:g} is before start_s {start_s:g}")
    shown = read_decimated(session.get_bind(), run.id, run.period_s, names, max_points, start_s, end_s)
    return arrays_response({"time_s": shown.time_s, "channels": shown.channels, "samples": shown.samples, "decimated": shown.decimated})


@router.get("/{run_id}/data.csv", summary="every stored sample, full rate, streamed")
def data_csv(run_id: str, session: SessionDep, _user: CurrentUser):
    return export_response(session, run_or_404(session, run_id), "csv")


@router.get("/{run_id}/events", summary="state changes, interlock events and operator actions")
def events(run_id: str, session: SessionDep, _user: CurrentUser):
    run = run_or_404(session, run_id)
    rows = session.scalars(select(RunEvent).where(RunEvent.run_id == run.id).order_by(RunEvent.id))
    return [{**e.body, "tick": e.tick, "time_s": None if e.tick is None else e.tick * run.period_s, "kind": e.kind} for e in rows]


@router.get("/{run_id}/frf", summary="measured frequency response of a stored run")
def frf(run_id: str, session: SessionDep, _user: CurrentUser, input: str = Query("force_ref_n"), output: str = Query("force_n")):
    run = run_or_404(session, run_id)
    for where, name in (("input", input), ("output", output)):
        if name not in SIGNALS:
            raise unprocessable(["query", where], f"unknown channel {name!r}")
    _, rows = load_samples(session.get_bind(), run.id)
    response = estimate_frf(rows[:, SIGNALS.index(input)], rows[:, SIGNALS.index(output)], run.period_s)
    dual = response.dual_ten_hz()
    return {
        "input": input, "output": output, **response.as_dict(),
        "dual_ten_magnitude_hz": dual.magnitude_hz, "dual_ten_phase_hz": dual.phase_hz,
        "gain_tolerance_db": GAIN_TOLERANCE_DB, "phase_tolerance_deg": PHASE_TOLERANCE_DEG,
    }  # fmt: skip
