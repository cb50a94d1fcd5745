"""The bench: state, exclusive control, arming and disarming, abort, controller settings, configuration versions."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter, HTTPException, Request, status
from pydantic import BaseModel, Field, ValidationError
from sqlalchemy import select

from loadsim.api.deps import Admin, CurrentUser, Operator, SessionDep, StateDep, audit
from loadsim.api.schemas import BenchStateOut, unprocessable
from loadsim.errors import describe_validation_error
from loadsim.physics.bench import BenchConfig, ControllerDefaults, Interlocks
from loadsim.profiles import StoredText
from loadsim.runtime.channel import ChannelError
from loadsim.runtime.states import BenchState
from loadsim.runtime.status import RunProgress, Timing, Trip
from loadsim.server.bench import require_lease, worker_call
from loadsim.storage.models import BenchConfigVersion, Run

router = APIRouter(prefix="/bench", tags=["bench"])


class LeaseOut(BaseModel):
    """Who holds the bench's exclusive control, what for, and for how long more."""

    username: str
    purpose: str = Field(description="operator, or the plan whose execution holds it")
    expires_in_s: float = Field(description="time left unless renewed")


class BenchOut(BaseModel):
    state: BenchState = Field(description="offline, idle, armed, running, unloading or tripped")
    valve_enabled: bool
    trip: Trip | None = Field(description="the latched interlock: cause, action, tick, values")
    run: RunProgress | None
    lease: LeaseOut | None
    controller: ControllerDefaults | None = Field(description="the controller settings in force (gains in V/N, V s/N, V/(mm/s))")
    limits: Interlocks | None = Field(description="interlock limits in force")
    timing: Timing | None = Field(description="period jitter and tick cost (us) of the current run")
    events: list[dict[str, Any]] = Field(description="the newest events (state changes, interlocks, controller changes)")
    configuration: dict[str, Any] = Field(description="the bench configuration, units in key names")
    config_version_id: int


class ControllerChangeOut(BaseModel):
    controller: ControllerDefaults = Field(description="the controller settings now in force")
    run_id: str | None = Field(description="the run it changed, if one is running")
    time_s: float | None = Field(description="when, in the run's time")


class ConfigVersionRef(BaseModel):
    id: int
    version: int


class ConfigVersionOut(ConfigVersionRef):
    comment: str
    created_at: datetime
    config: dict[str, Any] = Field(description="the bench configuration, units in key names")


class ControllerIn(BaseModel):
    """Overrides of the bench's controller section, e.g. ``{"reference_ff": {"enabled": false}}``."""

    model_config = {"extra": "forbid"}
    controller: dict[str, Any]


class BenchConfigIn(BaseModel):
    config: dict[str, Any] = Field(description="a whole bench configuration, as the YAML file holds")
    comment: StoredText = Field("", max_length=2000)


@router.get("", response_model=BenchOut)
def get_bench(state: StateDep, _user: CurrentUser):
    s = state.worker.status
    return BenchOut(
        state=s.state,
        valve_enabled=s.valve_enabled,
        trip=s.trip,
        run=s.run,
        lease=state.lease.describe(),
        controller=s.controller,
        limits=s.limits,
        timing=s.timing,
        events=s.events,
        configuration=state.bench.model_dump(mode="json"),
        config_version_id=state.config_version_id,
    )


@router.post("/lease", response_model=LeaseOut, summary="take or renew exclusive control (expires unless renewed)")
def take_lease(request: Request, state: StateDep, session: SessionDep, user: Operator):
    holder = state.lease.holder()
    renewing = holder is not None and holder.user_id == user.id
    # A renewal keeps the purpose: an execution's lease stays the execution's.
    if state.lease.take(user.id, user.username, holder.purpose if renewing else "operator") is None:
        using = state.lease.in_use()
        during = f" ({using} is in progress under its lease)" if using else ""
        raise HTTPException(status.HTTP_409_CONFLICT, f"the bench is controlled by {state.lease.describe()['username']}{during}")
    if not renewing:
        audit(session, request, user, "lease_taken")
        session.commit()
    return state.lease.describe()


@router.delete("/lease", status_code=204, summary="release exclusive control (an armed bench is disarmed; not during a run)")
def release_lease(request: Request, state: StateDep, session: SessionDep, user: Operator):
    state.executor.refuse_manual_control()
    using = state.lease.in_use()
    if using and state.lease.held_by(user.id):
        raise HTTPException(status.HTTP_409_CONFLICT, f"{using} is in progress: the lease stays with it until it ends")
    if not state.lease.release(user.id):
        raise HTTPException(status.HTTP_409_CONFLICT, "you do not hold the lease")
    audit(session, request, user, "lease_released")
    session.commit()


@router.post("/arm", response_model=BenchStateOut, summary="enable the valve and hold zero force (lease holder)")
def arm(request: Request, state: StateDep, session: SessionDep, user: Operator):
    state.executor.refuse_manual_control()
    require_lease(state, user)
    result = worker_call(state, "arm")
    audit(session, request, user, "arm")
    session.commit()
    return result


@router.post(
    "/disarm", response_model=BenchStateOut, summary="close the valve of an armed bench, unloading a held force first (any operator)"
)
def disarm(request: Request, state: StateDep, session: SessionDep, user: Operator):
    result = worker_call(state, "disarm")
    audit(session, request, user, "disarm")
    session.commit()
    return result


@router.post(
    "/abort",
    response_model=BenchStateOut,
    summary="controlled unload of whatever is running or armed; a plan's execution is aborted too (any operator)",
)
def abort(request: Request, state: StateDep, session: SessionDep, user: Operator):
    execution_id = state.executor.active_id()
    if execution_id is not None:
        state.executor.abort(execution_id, f"aborted by {user.username}", wait_s=0.0)  # its thread ends the execution
    try:
        result = state.worker.request("abort")
    except ChannelError as exc:
        if execution_id is None:
            raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
        result = {"state": state.worker.status.state}  # between steps: nothing was moving
    audit(session, request, user, "bench_abort", "" if execution_id is None else f"execution {execution_id}")
    session.commit()
    return result


@router.post("/reset", response_model=BenchStateOut, summary="clear a latched trip once its unload has finished (lease holder)")
def reset(request: Request, state: StateDep, session: SessionDep, user: Operator):
    state.executor.refuse_manual_control()
    require_lease(state, user)
    result = worker_call(state, "reset")
    audit(session, request, user, "reset")
    session.commit()
    return result


@router.put(
    "/controller",
    response_model=ControllerChangeOut,
    summary="switch feedforward paths and change gains, bumplessly (lease holder; recorded in a running run's settings history)",
)
def set_controller(body: ControllerIn, request: Request, state: StateDep, session: SessionDep, user: Operator):
    state.executor.refuse_manual_control()
    require_lease(state, user)
    from loadsim.runtime.runspec import controller_settings

    controller_settings(state.bench, body.controller)  # 422 with the field before the worker sees it
    result = worker_call(state, "set_controller", controller=body.controller)
    run = session.get(Run, result["run_id"]) if result.get("run_id") else None
    if run is not None:
        change = {"time_s": round(result["time_s"], 3), "user": user.username, "change": body.controller}
        run.settings_history = [*run.settings_history, change]
    audit(session, request, user, "controller_changed", run.id if run else "", details_controller=body.controller)
    session.commit()
    return result


@router.get("/config/versions", response_model=list[ConfigVersionOut], summary="every configuration version of this bench")
def config_versions(state: StateDep, session: SessionDep, _user: CurrentUser):
    rows = session.scalars(
        select(BenchConfigVersion).where(BenchConfigVersion.bench_id == state.bench_id).order_by(BenchConfigVersion.version)
    )
    return [{"id": r.id, "version": r.version, "comment": r.comment, "created_at": r.created_at, "config": r.config} for r in rows]


@router.post(
    "/config", response_model=ConfigVersionRef, status_code=201, summary="a new configuration version (admin; in force from the next start)"
)
def new_config(body: BenchConfigIn, request: Request, state: StateDep, session: SessionDep, user: Admin):
    try:
        config = BenchConfig.model_validate(body.config)
    except ValidationError as exc:
        raise unprocessable(["body", "config"], describe_validation_error(exc)) from None
    latest = session.scalars(
        select(BenchConfigVersion).where(BenchConfigVersion.bench_id == state.bench_id).order_by(BenchConfigVersion.version.desc())
    ).first()
    row = BenchConfigVersion(
        bench_id=state.bench_id,
        version=(latest.version + 1) if latest else 1,
        config=config.model_dump(mode="json"),
        comment=body.comment,
        created_by=user.id,
    )
    session.add(row)
    audit(session, request, user, "bench_config_version", str(row.version), comment=body.comment)
    session.commit()
    return {"id": row.id, "version": row.version}
