"""Shared helpers of the API's requests and responses."""

from __future__ import annotations

from typing import Annotated, Any

import orjson
from fastapi import HTTPException, Path, Response
from pydantic import BaseModel, Field

from loadsim.physics.bench import ControllerDefaults, Interlocks
from loadsim.runtime.states import BenchState
from loadsim.runtime.status import RunProgress, Timing, Trip

__all__ = ["RowId", "BenchOut", "BenchStateOut", "LeaseOut", "SaturationCurves", "arrays_response", "model_response", "unprocessable"]

#: A database row's id in a path: what an INTEGER column holds on every back end.
RowId = Annotated[int, Path(ge=1, le=2**31 - 1)]


class BenchStateOut(BaseModel):
    """The bench's state once the worker has taken a command."""

    state: BenchState = Field(description="offline, idle, armed, running, unloading or tripped")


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


class SaturationCurves(BaseModel):
    """The valve's speed limits over the actuator's static force range (friction and inertia not included)."""

    force_n: list[float] = Field(description="actuator force")
    extension_speed_mm_s: list[float] = Field(description="the highest extension speed at that force")
    retraction_speed_mm_s: list[float] = Field(description="the highest retraction speed at that force (negative)")


def arrays_response(content: dict) -> Response:
    """A JSON response of numbers and numpy arrays, encoded by orjson (NaN and infinities as
    null): some 50x faster than FastAPI's encoder for the thousands of floats of a plot."""
    return Response(orjson.dumps(content, option=orjson.OPT_SERIALIZE_NUMPY), media_type="application/json")


def model_response(model: BaseModel) -> Response:
    """A response model encoded once by pydantic's own serializer: FastAPI would validate the
    model again against the route's ``response_model`` before encoding it (which stays for the schema)."""
    return Response(model.model_dump_json(), media_type="application/json")


def unprocessable(loc: list, message: str) -> HTTPException:
    """A 422 naming the field (``loc``, as FastAPI's own errors do) and the reason."""
    return HTTPException(422, [{"loc": loc, "msg": message, "type": "value_error"}])
