"""What the console can record, measure and fit: the record channels and the run metrics, with units; the bench keys a fit can move."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from loadsim.analysis.estimate import FIT_KEYS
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


class FitKeyOut(BaseModel):
    key: str
    channels: list[str]


@router.get(
    "/fit-keys",
    response_model=list[FitKeyOut],
    summary="the bench keys a fit can move, each with the channels that inform it most directly",
)
def fit_keys(_user: CurrentUser) -> list[FitKeyOut]:
    return [FitKeyOut(key=key, channels=list(channels)) for key, channels in FIT_KEYS.items()]
