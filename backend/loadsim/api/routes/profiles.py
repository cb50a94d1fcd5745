"""Profiles: the shipped library (read-only) and the users' own, versioned; sampling, feasibility and prediction."""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, HTTPException, Path, Query, Request, status
from pydantic import BaseModel, Field
from sqlalchemy import select

from loadsim.analysis.metrics import excitation_band_hz, run_metrics
from loadsim.analysis.predict import predict
from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, audit
from loadsim.api.schemas import SaturationCurves, arrays_response
from loadsim.physics.saturation import FRICTION_AND_INERTIA_INCLUDED, check_profile, saturation_curves
from loadsim.profiles import Profile as ProfileBody
from loadsim.profiles import sample_profile
from loadsim.server import versions
from loadsim.server.heavy import heavy
from loadsim.server.profiles import load_version
from loadsim.storage.models import Profile, ProfileVersion
from loadsim.storage.traces import minmax_indices

router = APIRouter(prefix="/profiles", tags=["profiles"])

PLOT_POINTS = 2000
#: Database ids are 32-bit on every backend.
ProfileId = Annotated[int, Path(ge=1, le=2**31 - 1)]


class ProfileOut(BaseModel):
    id: int
    name: str
    source: str = Field(description="library (shipped, read-only) or user")
    library_key: str | None
    version: int
    versions: list[int]
    body: dict


class CheckIn(BaseModel):
    profile: ProfileBody
    margin_fraction: float = Field(0.0, ge=0, lt=1, description="headroom to keep, as a fraction of the limit speed")


class MarginIn(BaseModel):
    margin_fraction: float = Field(0.0, ge=0, lt=1)


class SampledOut(BaseModel):
    duration_s: float
    reference_unit: str = Field(description="N for a force profile, V for an open-loop command")
    samples: int = Field(description="samples of the whole profile, one per control period")
    time_s: list[float]
    reference: list[float]
    test_position_mm: list[float] = Field(description="the test article's set-point")


class ViolationOut(BaseModel):
    """One interval where the profile asks for more speed than the valve gives."""

    start_s: float
    end_s: float
    worst_force_n: float
    required_speed_mm_s: float
    limit_speed_mm_s: float = Field(description="signed like the required speed")
    direction: str = Field(description="extension or retraction")


class LocusOut(BaseModel):
    """The load locus, min/max decimated per series."""

    time_s: list[float]
    force_n: list[float]
    speed_mm_s: list[float]
    margin: list[float] = Field(description="1 - |speed| / limit speed (below 0: beyond the valve)")


class FeasibilityOut(BaseModel):
    feasible: bool
    min_margin: float = Field(description="the smallest margin over the profile")
    margin_fraction: float = Field(description="the headroom asked for")
    friction_and_inertia_included: bool
    violations: list[ViolationOut]
    locus: LocusOut
    saturation_curves: SaturationCurves


class PredictedTrace(BaseModel):
    """The predicted run, min/max decimated per series."""

    time_s: list[float]
    force_ref_n: list[float]
    force_n: list[float]
    command_v: list[float]
    spool_v: list[float]
    test_position_mm: list[float]


class PredictionOut(BaseModel):
    metrics: dict[str, Any] = Field(description="the metrics a run of it would be graded by, as GET /runs/{id} gives")
    trace: PredictedTrace


def _out(session, row: Profile, version: ProfileVersion | None = None) -> ProfileOut:
    version = version or load_version(session, row.id)[1]
    numbers = versions.version_numbers(session, ProfileVersion.profile_id, row.id)
    return ProfileOut(
        id=row.id,
        name=row.name,
        source=row.source,
        library_key=row.library_key,
        version=version.version,
        versions=numbers,
        body=version.body,
    )


def feasibility(state, profile: ProfileBody, margin_fraction: float) -> dict:
    """Violations, the load locus and both saturation curves; the locus min/max decimated per series for plotting."""
    result = check_profile(state.bench, profile, margin_fraction)
    index = minmax_indices(np.column_stack([result.force_n, result.speed_mm_s, result.margin]), PLOT_POINTS)
    return {
        **result.summary(),
        "locus": {
            "time_s": result.time_s[index].tolist(),
            "force_n": result.force_n[index].tolist(),
            "speed_mm_s": result.speed_mm_s[index].tolist(),
            "margin": result.margin[index].tolist(),
        },
        "saturation_curves": saturation_curves(state.bench),
        "friction_and_inertia_included": FRICTION_AND_INERTIA_INCLUDED,
    }


@router.get("", response_model=list[ProfileOut])
def list_all(session: SessionDep, _user: CurrentUser):
    return [_out(session, row) for row in session.scalars(select(Profile).order_by(Profile.source, Profile.name))]


@router.post("", response_model=ProfileOut, status_code=201)
def create(body: ProfileBody, request: Request, session: SessionDep, user: Operator):
    row = Profile(name=body.name, source="user", owner_id=user.id, latest_version=1)
    session.add(row)
    session.flush()
    version = ProfileVersion(profile_id=row.id, version=1, body=body.model_dump(mode="json"), created_by=user.id)
    session.add(version)
    audit(session, request, user, "profile_created", str(row.id))
    session.commit()
    return _out(session, row, version)


@router.get("/{profile_id}", response_model=ProfileOut)
def get_one(
    profile_id: ProfileId, session: SessionDep, _user: CurrentUser, version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None
):
    row, found = load_version(session, profile_id, version)
    return _out(session, row, found)


@router.put("/{profile_id}", response_model=ProfileOut, summary="a new version (versions are never changed)")
def update(profile_id: ProfileId, body: ProfileBody, request: Request, session: SessionDep, user: Operator):
    row, _ = load_version(session, profile_id)
    if row.source == "library":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "shipped profiles are read-only; create your own copy")
    version = versions.add_version(session, row, ProfileVersion.profile_id, body.name, body.model_dump(mode="json"), user.id)
    audit(session, request, user, "profile_version", str(row.id), version=row.latest_version)
    session.commit()
    return _out(session, row, version)


@router.post(
    "/sample",
    responses={200: {"model": SampledOut}},
    summary="a profile sampled at the control period: reference and test-article motion, decimated",
    description=f"At most {PLOT_POINTS} samples, min/max decimated per series as GET /runs/{{id}}/data is: reference and "
    "test_position_mm each keep their own minimum and maximum of every bucket.",
)
def sample(body: ProfileBody, state: StateDep, _user: CurrentUser):
    samples = heavy(sample_profile, body, state.bench.controller.period_s)
    index = heavy(lambda: minmax_indices(np.column_stack([samples.reference, samples.test_position_mm]), PLOT_POINTS))
    return arrays_response({
        "duration_s": body.duration_s,
        "reference_unit": body.reference_unit,
        "samples": int(samples.time_s.size),
        "time_s": samples.time_s[index],
        "reference": samples.reference[index],
        "test_position_mm": samples.test_position_mm[index],
    })  # fmt: skip


@router.post("/check", response_model=FeasibilityOut, summary="feasibility of a profile against the valve's saturation limits")
def check_inline(body: CheckIn, state: StateDep, _user: CurrentUser):
    return feasibility(state, body.profile, body.margin_fraction)


@router.post("/{profile_id}/check", response_model=FeasibilityOut, summary="feasibility of a stored profile")
def check_stored(profile_id: ProfileId, state: StateDep, session: SessionDep, _user: CurrentUser, body: MarginIn | None = None):
    _, found = load_version(session, profile_id)
    return feasibility(state, ProfileBody.model_validate(found.body), (body or MarginIn()).margin_fraction)


@router.post("/{profile_id}/predict", response_model=PredictionOut, summary="offline prediction: metrics and a decimated predicted trace")
def predict_stored(profile_id: ProfileId, state: StateDep, session: SessionDep, _user: CurrentUser):
    _, found = load_version(session, profile_id)
    profile = ProfileBody.model_validate(found.body)
    record = heavy(predict, state.bench, profile)
    metrics = heavy(run_metrics, record, state.bench.valve.max_command_v, profile.mode == "open_loop", excitation_band_hz(profile))
    signals = ("force_ref_n", "force_n", "command_v", "spool_v", "test_position_mm")
    index = heavy(lambda: minmax_indices(np.column_stack([record.channel(name) for name in signals]), PLOT_POINTS))
    trace = {name: record.channel(name)[index].tolist() for name in ("time_s", *signals)}
    return {"metrics": metrics, "trace": trace}
