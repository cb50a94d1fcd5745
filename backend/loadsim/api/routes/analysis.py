"""The current bench's design figures: linear analysis, loading limits, Bode plots, saturation curves."""

from __future__ import annotations

import math

from fastapi import APIRouter, Query
from pydantic import BaseModel, Field

from loadsim.api.deps import CurrentUser, StateDep
from loadsim.api.schemas import SaturationCurves, unprocessable
from loadsim.server import design

router = APIRouter(prefix="/analysis", tags=["analysis"])


class ClosedLoopFigures(BaseModel):
    """Thesis Table 4-2 for proportional feedback (reference feedforward off), the bench's I/O
    delay in the loop; null where infinite."""

    bandwidth_hz: float | None = Field(description="-3 dB bandwidth of the closed loop")
    phase_margin_deg: float | None
    gain_margin_db: float | None
    gain_crossover_hz: float | None = Field(description="where the open loop's gain falls through 0 dB")
    dual_ten_magnitude_hz: float | None
    dual_ten_phase_hz: float | None
    velocity_error_constant_1_s: float | None


class DirectionFigures(BaseModel):
    """The linear model of one direction of motion (thesis eqs. 4.38-4.53, Table 4-1)."""

    dc_gain_n_per_v_s: float | None
    flow_gain_mm3_s_v: float | None
    poles_rad_s: list[list[float | None]] = Field(description="[real, imaginary] pairs")
    disturbance_zeros_rad_s: list[list[float | None]] = Field(description="[real, imaginary] pairs")
    disturbance_ff_gain_v_per_mm_s: float | None
    reference_ff_gain_v_s_per_n: float | None
    closed_loop: ClosedLoopFigures


class MaxSpeeds(BaseModel):
    """No-load maximum speeds (actuator force zero)."""

    extension: float
    retraction: float


class BenchFiguresOut(BaseModel):
    bench: str = Field(description="the bench's name")
    kp_v_per_n: float
    io_delay_s: float = Field(description="the I/O path's delay in the loop, (command + measurement delay ticks) x period")
    extension: DirectionFigures
    retraction: DirectionFigures
    max_speed_mm_s: MaxSpeeds


class LoadingLimit(BaseModel):
    amplitude_n: float
    max_frequency_hz: float = Field(description="the highest sine frequency the valve follows; 0: not even a slow sine")


class LoadingLimitsOut(BaseModel):
    test_speed_mm_s: float
    friction_and_inertia_included: bool
    limits: list[LoadingLimit]


class GainPhase(BaseModel):
    gain_db: list[float | None]
    phase_deg: list[float | None]


class BodeOut(BaseModel):
    freq_hz: list[float]
    kp_v_per_n: float
    io_delay_s: float = Field(description="the I/O path's delay, in both loops as e^(-sT)")
    extension_open_loop: GainPhase
    extension_closed_loop: GainPhase
    retraction_open_loop: GainPhase
    retraction_closed_loop: GainPhase


class SaturationCurvesOut(SaturationCurves):
    friction_and_inertia_included: bool


@router.get("/linear", response_model=BenchFiguresOut, summary="what `loadsim analyze --json` prints, for the current bench")
def linear_figures(state: StateDep, _user: CurrentUser):
    return design.linear_figures(state.bench)


@router.get("/limits", response_model=LoadingLimitsOut, summary="loading-limit table: highest sine frequency per force amplitude")
def limits(
    state: StateDep,
    _user: CurrentUser,
    amplitudes_n: str = Query("1000,3000,5000,7500,10000,15000", description="comma-separated force amplitudes in N"),
    test_speed_mm_s: float = Query(0.0, ge=0, le=1000),
):
    try:
        amplitudes = [float(a) for a in amplitudes_n.split(",") if a.strip()]
    except ValueError:
        amplitudes = []
    if not amplitudes or len(amplitudes) > 50 or not all(math.isfinite(a) and 0 < a <= 1e6 for a in amplitudes):
        raise unprocessable(["query", "amplitudes_n"], "1 to 50 positive amplitudes in N, comma separated")
    return design.loading_limit_table(state.bench, amplitudes, test_speed_mm_s)


@router.get("/bode", response_model=BodeOut, summary="open- and closed-loop frequency responses, extension and retraction")
def bode(state: StateDep, _user: CurrentUser, points: int = Query(300, ge=10, le=2000)):
    return design.bode(state.bench, points)


@router.get("/saturation-curves", response_model=SaturationCurvesOut, summary="the valve's speed limits over the actuator's force range")
def curves(state: StateDep, _user: CurrentUser):
    return design.speed_limits(state.bench)
