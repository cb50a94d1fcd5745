"""The virtual load of a profile: a model whose force answers the test article's measured motion.

The reference of a virtual-load run is ``F_ref = F_profile(t) + F_load(x, v, a, t)``. Every
model measures the motion as the test article's displacement *toward the load actuator*
(the direction that compresses the load path, so that a positive stiffness resists it):
``x = x_start - test_position_mm``, with ``x_start`` the test article's measured position at
the run's first tick, and ``v``, ``a`` its speed and acceleration in that direction (the
Kalman estimates, negated). ``t`` is the run time in s. The model's output is clamped to
``+-max_force_n``, which must lie below the bench's force interlock limit.

With ``load_aware_ff`` the controller's reference feedforward differentiates only the profile's
part of the reference and takes the load's rate from the model and the estimated motion
(dF/dx v + c a, and a table's schedule rate; the mass's jerk left out) instead of
differentiating the noisy measured position through the load (docs/virtual-loads.md).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from loadsim.profiles.limits import MAX_FORCE_N, MAX_FREQ_HZ, MAX_POSITION_MM

__all__ = ["LOAD_MODELS", "MAX_LOAD_TABLE_CELLS", "HingeTable", "MotionEnvelope", "SpringDamperMass", "VirtualLoad"]

#: Bound on a hinge table's size (positions times schedule rows): far above a real hinge-moment
#: table, low enough that the compiled tick's interpolation stays a bounded lookup.
MAX_LOAD_TABLE_CELLS = 10_000
#: Bound on the bench inertia a law may cancel: far above the shipped bench's residual (about 20 kg).
MAX_INERTIA_COMPENSATION_KG = 200.0


class MotionEnvelope(BaseModel):
    """The test article's motion when it comes from outside (a flight computer moves the article):
    a sine of ``amplitude_mm`` at ``freq_hz``, or the sine whose peak speed and acceleration are
    ``peak_speed_mm_s`` and ``peak_accel_mm_s2`` (A = V^2 / a, f = a / (2 pi V)). The feasibility
    check judges the load's needs along this sine in place of the planned set-point."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    amplitude_mm: float | None = Field(None, gt=0, le=MAX_POSITION_MM, description="Amplitude of the article's sine in mm.")
    freq_hz: float | None = Field(None, gt=0, le=MAX_FREQ_HZ, description="Frequency of the article's sine in Hz.")
    peak_speed_mm_s: float | None = Field(None, gt=0, description="Or the article's peak speed in mm/s ...")
    peak_accel_mm_s2: float | None = Field(None, gt=0, description="... with its peak acceleration in mm/s^2.")

    @model_validator(mode="after")
    def _one_pair(self) -> MotionEnvelope:
        sine = (self.amplitude_mm, self.freq_hz)
        peaks = (self.peak_speed_mm_s, self.peak_accel_mm_s2)
        if not ((None not in sine and peaks == (None, None)) or (None not in peaks and sine == (None, None))):
            raise ValueError("give amplitude_mm and freq_hz, or peak_speed_mm_s and peak_accel_mm_s2")
        amplitude_mm, freq_hz = self.sine()
        if amplitude_mm > MAX_POSITION_MM or freq_hz > MAX_FREQ_HZ:
            raise ValueError(
                f"the peaks make a sine of {amplitude_mm:.4g} mm at {freq_hz:.4g} Hz, beyond {MAX_POSITION_MM:g} mm or {MAX_FREQ_HZ:g} Hz"
            )
        return self

    def sine(self) -> tuple[float, float]:
        """(amplitude mm, frequency Hz) of the envelope's sine."""
        if self.amplitude_mm is not None:
            return self.amplitude_mm, self.freq_hz
        return self.peak_speed_mm_s**2 / self.peak_accel_mm_s2, self.peak_accel_mm_s2 / (2 * math.pi * self.peak_speed_mm_s)


class _Load(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    max_force_n: float = Field(
        gt=0, le=MAX_FORCE_N, description="Clamp of the model's force in N; must be below the bench's force interlock limit."
    )
    load_aware_ff: bool = Field(
        False, description="Reference feedforward of the load's rate from the model and the estimated motion, not differentiated."
    )
    inertia_compensation_kg: float = Field(
        0.0,
        ge=0,
        le=MAX_INERTIA_COMPENSATION_KG,
        description="The bench's residual inertia in kg cancelled by the law (its mass times the estimated acceleration taken "
        "off the commanded force); not part of the load, whose impedance is judged without it.",
    )
    motion_envelope: MotionEnvelope | None = Field(
        None, description="The article's motion when it comes from outside: the check judges the load along it, not the set-point."
    )


class SpringDamperMass(_Load):
    """``F = preload_n + k x' + c v + m a``, clamped to ``+-max_force_n``.

    ``x'`` is the displacement after the dead band and then the backlash: the dead band (a
    band ``dead_band_mm`` wide centred on the start position) passes ``x`` less half its width
    outside the band and 0 inside it; the backlash is a play of ``backlash_mm``: the spring's
    end follows the dead-banded displacement only once it has moved ``backlash_mm / 2`` away
    from it, and holds its place (and the spring force) while the motion reverses within the
    play. It starts centred. Damping and mass act on ``v`` and ``a`` unchanged.
    """

    model: Literal["spring_damper_mass"] = "spring_damper_mass"
    stiffness_n_per_mm: float = Field(description="k in N/mm; a negative stiffness is accepted here and refused by the analysis.")
    damping_n_s_per_mm: float = Field(0.0, ge=0, description="c in N s/mm.")
    mass_kg: float = Field(0.0, ge=0, description="m in kg (m a in N with a in mm/s^2 times 1e-3).")
    preload_n: float = Field(0.0, ge=-MAX_FORCE_N, le=MAX_FORCE_N, description="Constant force in N.")
    dead_band_mm: float = Field(0.0, ge=0, description="Width in mm of the band about the start without spring force.")
    backlash_mm: float = Field(0.0, ge=0, description="Play in mm between the motion and the spring's end.")


class HingeTable(_Load):
    """``F = table(x, t) + rate_n_s_per_mm v``: a hinge-moment table of force against position,
    scheduled in time (one row per schedule point), interpolated bilinearly and clamped at the
    table's ends on both axes, plus a rate (damping) term; clamped to ``+-max_force_n``."""

    model: Literal["hinge_table"] = "hinge_table"
    position_mm: list[float] = Field(
        min_length=2, max_length=MAX_LOAD_TABLE_CELLS, description="Position axis in mm (x as above), strictly increasing."
    )
    force_n: list[list[float]] = Field(
        min_length=1, max_length=MAX_LOAD_TABLE_CELLS, description="Force in N: one row per schedule point, each as long as position_mm."
    )
    schedule_time_s: list[float] = Field(
        default_factory=list,
        max_length=MAX_LOAD_TABLE_CELLS,
        validate_default=True,
        description="Run time in s of each row, strictly increasing; none for a single row.",
    )
    rate_n_s_per_mm: float = Field(0.0, ge=0, description="Rate term in N s/mm on v.")

    @field_validator("position_mm")
    @classmethod
    def _positions(cls, axis: list[float]) -> list[float]:
        return _increasing(axis)

    @field_validator("force_n")
    @classmethod
    def _rows(cls, rows: list[list[float]], info: ValidationInfo) -> list[list[float]]:
        columns = len(info.data.get("position_mm", rows[0]))
        for index, row in enumerate(rows):
            if len(row) != columns:
                raise ValueError(f"row {index} has {len(row)} values; position_mm has {columns}")
        if len(rows) * columns > MAX_LOAD_TABLE_CELLS:
            raise ValueError(f"{len(rows)} x {columns} values exceed the {MAX_LOAD_TABLE_CELLS} limit")
        return rows

    @field_validator("schedule_time_s")
    @classmethod
    def _schedule(cls, times: list[float], info: ValidationInfo) -> list[float]:
        rows = len(info.data.get("force_n", times))
        if len(times) != rows and not (rows == 1 and not times):
            raise ValueError(f"has {len(times)} times for {rows} rows of force_n")
        return _increasing(times)


def _increasing(axis: list[float]) -> list[float]:
    for index in range(1, len(axis)):
        if axis[index] <= axis[index - 1]:
            raise ValueError(f"must be strictly increasing: point {index} ({axis[index]:g}) is not above {axis[index - 1]:g}")
    return axis


#: A profile's virtual load, told apart by ``model``.
VirtualLoad = Annotated[SpringDamperMass | HingeTable, Field(discriminator="model")]
LOAD_MODELS = frozenset(model.model_fields["model"].default for model in (SpringDamperMass, HingeTable))
