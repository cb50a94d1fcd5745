"""Shared helpers of the API's requests and responses."""

from __future__ import annotations

from typing import Annotated

import orjson
from fastapi import HTTPException, Path, Response
from pydantic import BaseModel, Field

from loadsim.runtime.states import BenchState

__all__ = ["RowId", "BenchStateOut", "SaturationCurves", "arrays_response", "unprocessable"]

#: A database row's id in a path: what an INTEGER column holds on every back end.
RowId = Annotated[int, Path(ge=1, le=2**31 - 1)]


class BenchStateOut(BaseModel):
    """The bench's state once the worker has taken a command."""

    state: BenchState = Field(description="offline, idle, armed, running, unloading or tripped")


class SaturationCurves(BaseModel):
    """The valve's speed limits over the actuator's static force range (friction and inertia not included)."""

    force_n: list[float] = Field(description="actuator force")
    extension_speed_mm_s: list[float] = Field(description="the highest extension speed at that force")
    retraction_speed_mm_s: list[float] = Field(description="the highest retraction speed at that force (negative)")


def arrays_response(content: dict) -> Response:
    """A JSON response of numbers and numpy arrays, encoded by orjson (NaN and infinities as
    null): some 50x faster than FastAPI's encoder for the thousands of floats of a plot."""
    return Response(orjson.dumps(content, option=orjson.OPT_SERIALIZE_NUMPY), media_type="application/json")


def unprocessable(loc: list, message: str) -> HTTPException:
    """A 422 naming the field (``loc``, as FastAPI's own errors do) and the reason."""
    return HTTPException(422, [{"loc": loc, "msg": message, "type": "value_error"}])
