"""What the console can record and measure: the record channels and the run metrics, with units."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from loadsim.analysis.metric_registry import METRICS, Metric
from loadsim.api.deps import CurrentUser
from loadsim.channels import REGISTRY

router = APIRouter(tags=["catalog"])


class ChannelOut(BaseModel):
    name: str
    unit: str
    description: str


@router.get("/metrics", response_model=list[Metric], summary="every metric a run can have: name, unit, description, use in criteria")
def metrics(_user: CurrentUser) -> tuple[Metric, ...]:
    return METRICS


@router.get("/channels", response_model=list[ChannelOut], summary="every recorded channel: name, unit, description")
def channels(_user: CurrentUser) -> list[ChannelOut]:
    return [ChannelOut(name=c.name, unit=c.unit, description=c.description) for c in REGISTRY]
