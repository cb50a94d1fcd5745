"""Profiles: the shipped library (read-only) and the users' own, versioned; sampling, feasibility and prediction."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request
from pydantic import BaseModel, Field

from loadsim.api.deps import CurrentUser, Operator, SessionDep, StateDep, client_address
from loadsim.api.schemas import SaturationCurves, arrays_response
from loadsim.profiles import Profile as ProfileBody
from loadsim.server import campaigns, profiles
from loadsim.server.campaigns import Tolerances
from loadsim.server.profiles import PLOT_POINTS

router = APIRouter(prefix="/profiles", tags=["profiles"])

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
    tolerances: Tolerances | None = Field(
        None, description="check it on plausible benches too: a shipped campaign's parameter distributions (campaign) or inline ones"
    )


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
    virtual_load: dict | None = Field(
        None,
        description="a virtual load's analysis: margins (gain_margin_db, phase_margin_deg, stable, accepted, reason, shortfalls) "
        "of the loop it closes with the bench, its rendered_dual_ten_hz (gain_hz, phase_hz, combined_hz), and its bode: "
        "the rendered and the commanded impedance (freq_hz, rendered_gain_db, rendered_phase_deg, commanded_gain_db, "
        "commanded_phase_deg; dB of N/mm) of its stiffest linear law (stiffness_n_per_mm, damping_n_s_per_mm, mass_kg; a hinge "
        "table at its stiffest slope), null for a zero load; a run refuses a load that is not accepted",
    )
    tolerance: ToleranceOut | None = Field(None, description="with tolerances: feasible on what fraction of plausible benches")


class ToleranceOut(BaseModel):
    """The profile's feasibility on benches drawn from the tolerances (the saturation check alone)."""

    source: str = Field(description="inline, or campaign NAME")
    parameters: list[str] = Field(description="the bench keys drawn")
    seed: int
    samples: int = Field(description="benches drawn")
    valid: int = Field(description="of them, those that make a bench")
    feasible: int = Field(description="of the valid ones, those on which the profile is feasible")
    feasible_fraction: float | None
    feasible_fraction_ci95: list[float | None] = Field(description="95 % Wilson interval")
    min_margin: dict[str, float | None] = Field(description="p5, p50, p95 of the check's minimum margin")
    sensitivity: dict[str, float | None] = Field(description="rank correlation of the minimum margin with each parameter")
    sensitivity_index: dict[str, float | None] = Field(description="first-order variance-based index of the minimum margin (0 .. 1)")
    most_important: str | None = Field(description="the parameter that matters most (largest first-order index)")
    wall_s: float


class PredictedTrace(BaseModel):
    """The predicted run, min/max decimated per series."""

    time_s: list[float]
    force_ref_n: list[float]
    force_n: list[float]
    command_v: list[float]
    spool_v: list[float]
    test_position_mm: list[float]


class PredictIn(BaseModel):
    controller: dict[str, Any] = Field(
        default_factory=dict, description="overrides of the bench's controller section, as POST /runs takes them"
    )


class PredictionOut(BaseModel):
    metrics: dict[str, Any] = Field(description="the metrics a run of it would be graded by, as GET /runs/{id} gives")
    trace: PredictedTrace
    compensator: dict[str, Any] | None = Field(
        description="amplitude-phase control's report (null with it off): method apc, held, held_at_cycle, gain, phase_deg"
    )


def _out(row, version, numbers: list[int]) -> ProfileOut:
    return ProfileOut(
        id=row.id,
        name=row.name,
        source=row.source,
        library_key=row.library_key,
        version=version.version,
        versions=numbers,
        body=version.body,
    )


def _one(session, row, version) -> ProfileOut:
    return _out(row, version, profiles.profile_versions(session, row.id))


@router.get("", response_model=list[ProfileOut])
def list_all(session: SessionDep, _user: CurrentUser):
    return [_out(*found) for found in profiles.list_profiles(session)]


@router.post("", response_model=ProfileOut, status_code=201)
def create(body: ProfileBody, request: Request, session: SessionDep, user: Operator):
    return _one(session, *profiles.create_profile(session, user, body, client_address(request)))


@router.get("/{profile_id}", response_model=ProfileOut)
def get_one(
    profile_id: ProfileId, session: SessionDep, _user: CurrentUser, version: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None
):
    return _one(session, *profiles.load_version(session, profile_id, version))


@router.put("/{profile_id}", response_model=ProfileOut, summary="a new version (versions are never changed)")
def update(profile_id: ProfileId, body: ProfileBody, request: Request, session: SessionDep, user: Operator):
    return _one(session, *profiles.update_profile(session, user, profile_id, body, client_address(request)))


@router.post(
    "/sample",
    responses={200: {"model": SampledOut}},
    summary="a profile sampled at the control period: reference and test-article motion, decimated",
    description=f"At most {PLOT_POINTS} samples, min/max decimated per series as GET /runs/{{id}}/data is: reference and "
    "test_position_mm each keep their own minimum and maximum of every bucket.",
)
def sample(body: ProfileBody, state: StateDep, _user: CurrentUser):
    return arrays_response(profiles.sampled(state.bench, body))


@router.post(
    "/check",
    response_model=FeasibilityOut,
    summary="feasibility of a profile against the valve's saturation limits (with tolerances: on what fraction of plausible benches)",
    description=f"With tolerances of at most {campaigns.SYNC_TOLERANCE_SAMPLES} benches the answer comes within the request "
    "(a few seconds); more are a 422 at tolerances.samples pointing to POST /profiles/check/tolerances, which runs them as a "
    "background job. A profile with a virtual load is judged along the motion the test article will have under the load (its "
    "noise-free prediction: measured force and load-piston speed), or along its load's motion_envelope when the motion "
    "comes from outside; the violations give the instants.",
)
def check_inline(body: CheckIn, state: StateDep, _user: CurrentUser):
    checked = profiles.feasibility(state.bench, body.profile, body.margin_fraction)
    if body.tolerances is None:
        return checked
    return {**checked, "tolerance": campaigns.tolerance_check(state.bench, body.profile, body.tolerances, body.margin_fraction)}


@router.post("/{profile_id}/check", response_model=FeasibilityOut, summary="feasibility of a stored profile")
def check_stored(profile_id: ProfileId, state: StateDep, session: SessionDep, _user: CurrentUser, body: MarginIn | None = None):
    _, found = profiles.load_version(session, profile_id)
    return profiles.feasibility(state.bench, ProfileBody.model_validate(found.body), (body or MarginIn()).margin_fraction)


@router.post(
    "/{profile_id}/predict",
    response_model=PredictionOut,
    summary="offline prediction (with controller overrides, as a run takes them): metrics, a decimated predicted trace and the online compensator's report",
)
def predict_stored(profile_id: ProfileId, state: StateDep, session: SessionDep, _user: CurrentUser, body: PredictIn | None = None):
    _, found = profiles.load_version(session, profile_id)
    return profiles.prediction(state.bench, ProfileBody.model_validate(found.body), (body or PredictIn()).controller)
