"""The bench: state, exclusive control, arming and disarming, abort, controller settings, configuration versions."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from loadsim.api.deps import Admin, CurrentUser, Operator, SessionDep, StateDep, client_address
from loadsim.api.schemas import BenchOut, BenchStateOut, LeaseOut, model_response
from loadsim.physics.bench import ControllerDefaults
from loadsim.profiles import StoredText
from loadsim.server import bench, bench_versions

router = APIRouter(prefix="/bench", tags=["bench"])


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
    provenance: dict | None = Field(description="where it came from when not written by hand (an accepted identification)")


class ControllerIn(BaseModel):
    """Overrides of the bench's controller section, e.g. ``{"reference_ff": {"enabled": false}}``."""

    model_config = {"extra": "forbid"}
    controller: dict[str, Any]


class BenchConfigIn(BaseModel):
    config: dict[str, Any] = Field(description="a whole bench configuration, as the YAML file holds")
    comment: StoredText = Field("", max_length=2000)


@router.get("", response_model=BenchOut)
async def get_bench(state: StateDep, _user: CurrentUser):
    s = state.worker.status  # the last heartbeat's: no I/O, so on the event loop
    return model_response(
        BenchOut(
            state=s.state,
            valve_enabled=s.valve_enabled,
            trip=s.trip,
            run=s.run,
            lease=state.lease.describe(),
            controller=s.controller,
            limits=s.limits,
            timing=s.timing,
            events=s.events,
            configuration=state.bench_json,
            config_version_id=state.config_version_id,
        )
    )


@router.post("/lease", response_model=LeaseOut, summary="take or renew exclusive control (expires unless renewed)")
def take_lease(request: Request, state: StateDep, session: SessionDep, user: Operator):
    return bench.take_lease(state, session, user, client_address(request))


@router.post("/lease/renew", response_model=LeaseOut, summary="renew the exclusive control you hold (never takes it)")
def renew_lease(state: StateDep, user: Operator):
    return bench.renew_lease(state, user)


@router.delete("/lease", status_code=204, summary="release exclusive control (an armed bench is disarmed; not during a run)")
def release_lease(request: Request, state: StateDep, session: SessionDep, user: Operator):
    bench.release_lease(state, session, user, client_address(request))


@router.post("/arm", response_model=BenchStateOut, summary="enable the valve and hold zero force (lease holder)")
def arm(request: Request, state: StateDep, session: SessionDep, user: Operator):
    return bench.command(state, session, user, "arm", client_address(request))


@router.post(
    "/disarm", response_model=BenchStateOut, summary="close the valve of an armed bench, unloading a held force first (any operator)"
)
def disarm(request: Request, state: StateDep, session: SessionDep, user: Operator):
    return bench.command(state, session, user, "disarm", client_address(request), lease_holder=False)


@router.post(
    "/abort",
    response_model=BenchStateOut,
    summary="controlled unload of whatever is running or armed; a plan's execution is aborted too (any operator)",
)
def abort(request: Request, state: StateDep, session: SessionDep, user: Operator):
    return bench.abort(state, session, user, client_address(request))


@router.post(
    "/valve-off",
    response_model=BenchStateOut,
    summary="close the valve at once: a run is aborted, an unload (one following the test article too) ends there (any operator)",
)
def valve_off(request: Request, state: StateDep, session: SessionDep, user: Operator):
    return bench.abort(state, session, user, client_address(request), "valve_off")


@router.post("/reset", response_model=BenchStateOut, summary="clear a latched trip once its unload has finished (lease holder)")
def reset(request: Request, state: StateDep, session: SessionDep, user: Operator):
    return bench.command(state, session, user, "reset", client_address(request))


@router.put(
    "/controller",
    response_model=ControllerChangeOut,
    summary="switch feedforward paths and change gains, bumplessly (lease holder; recorded in a running run's settings history)",
)
def set_controller(body: ControllerIn, request: Request, state: StateDep, session: SessionDep, user: Operator):
    return bench.change_controller(state, session, user, body.controller, client_address(request))


@router.get("/config/versions", response_model=list[ConfigVersionOut], summary="every configuration version of this bench")
def config_versions(state: StateDep, session: SessionDep, _user: CurrentUser):
    rows = bench_versions.config_versions(session, state.bench_id)
    return [
        {"id": r.id, "version": r.version, "comment": r.comment, "created_at": r.created_at, "config": r.config, "provenance": r.provenance}
        for r in rows
    ]


@router.post(
    "/config", response_model=ConfigVersionRef, status_code=201, summary="a new configuration version (admin; in force from the next start)"
)
def new_config(body: BenchConfigIn, request: Request, state: StateDep, session: SessionDep, user: Admin):
    row = bench_versions.new_version(session, state.bench_id, user, body.config, body.comment, client_address(request))
    return {"id": row.id, "version": row.version}
