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

__all__ = [
    "COMPILED_MODELS",
    "LOAD_MODELS",
    "MAX_LOAD_TABLE_CELLS",
    "FmuLoad",
    "FmuInputs",
    "FmuOutputs",
    "HingeTable",
    "MotionEnvelope",
    "SpringDamperMass",
    "StreamLoad",
    "VirtualLoad",
]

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
        return _table_rows(rows, info)

    @field_validator("schedule_time_s")
    @classmethod
    def _schedule(cls, times: list[float], info: ValidationInfo) -> list[float]:
        rows = len(info.data.get("force_n", times))
        if len(times) != rows and not (rows == 1 and not times):
            raise ValueError(f"has {len(times)} times for {rows} rows of force_n")
        return _increasing(times)


def _table_rows(rows: list[list[float]], info: ValidationInfo) -> list[list[float]]:
    """A table's force rows, each as long as its ``position_mm``, their cells bounded."""
    columns = len(info.data.get("position_mm", rows[0] if rows else ()))
    for index, row in enumerate(rows):
        if len(row) != columns:
            raise ValueError(f"row {index} has {len(row)} values; position_mm has {columns}")
    if len(rows) * columns > MAX_LOAD_TABLE_CELLS:
        raise ValueError(f"{len(rows)} x {columns} values exceed the {MAX_LOAD_TABLE_CELLS} limit")
    return rows


def _increasing(axis: list[float]) -> list[float]:
    for index in range(1, len(axis)):
        if axis[index] <= axis[index - 1]:
            raise ValueError(f"must be strictly increasing: point {index} ({axis[index]:g}) is not above {axis[index - 1]:g}")
    return axis


_VARIABLE = Field(min_length=1, max_length=200, pattern=r"^[^\x00-\x1f]+$")


class FmuInputs(BaseModel):
    """The FMU's input variables each motion quantity is written to (their names in its model
    description); position is required, the others optional."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    position_mm: Annotated[str, _VARIABLE] = Field(description="Input taking x in mm.")
    velocity_mm_s: Annotated[str, _VARIABLE] | None = Field(None, description="Input taking v in mm/s.")
    acceleration_mm_s2: Annotated[str, _VARIABLE] | None = Field(None, description="Input taking a in mm/s^2.")
    time_s: Annotated[str, _VARIABLE] | None = Field(None, description="Input taking the run time in s.")


class FmuOutputs(BaseModel):
    """The FMU's output variable of the force (its name in its model description)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    force_n: Annotated[str, _VARIABLE] = Field(description="Output giving the load's force in N.")


class FmuLoad(_Load):
    """``F = FMU(x, v, a, t)``: a Functional Mock-up Unit (FMI 2.0 or 3.0 co-simulation), its
    inputs set from the motion and stepped one period every tick, its ``outputs.force_n`` the
    force, clamped to ``+-max_force_n``. Not compiled: the worker and prediction call it each
    tick (loadsim.runtime.external_load), which checks the file and its variables at load time."""

    model: Literal["fmu"] = "fmu"
    path: str = Field(min_length=1, max_length=1000, description="The .fmu file: absolute, or relative to the profile library.")
    inputs: FmuInputs = Field(description="Input variable names of the motion.")
    outputs: FmuOutputs = Field(description="Output variable name of the force.")
    sha256: str | None = Field(
        None,
        pattern=r"^[0-9a-f]{64}$",
        description="The file's SHA-256 (hex): given, a file that differs is refused; a run's record pins the one it ran.",
    )
    parameters: dict[Annotated[str, _VARIABLE], float] = Field(
        default_factory=dict, max_length=200, description="Values set before the FMU initialises, by variable name."
    )

    @field_validator("parameters")
    @classmethod
    def _finite(cls, values: dict[str, float]) -> dict[str, float]:
        for name, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f"{name}: must be finite, not {value}")
        return values


class StreamLoad(_Load):
    """A load streamed over UDP from outside (a flight simulator), one frame per tick or so
    (the frame: docs/virtual-loads.md). With ``carries: force_n`` each frame's value is the
    load's force in N; with ``carries: condition`` it is a flight condition (dynamic pressure,
    Mach) that schedules a hinge table: ``force_n`` rows against ``position_mm``, one row per
    ``condition`` value, bilinear and flat beyond the ends as :class:`HingeTable`, plus
    ``rate_n_s_per_mm`` v. The worker reads the newest frame each tick; no frame for
    ``stale_after_s`` (or none by then) unloads the run with the cause. Not compiled for the
    socket: the worker reads it and prediction replays the values a run received."""

    model: Literal["stream"] = "stream"
    port: int = Field(ge=1024, le=65535, description="Local UDP port the frames arrive on (bound on 127.0.0.1).")
    stale_after_s: float = Field(0.05, gt=0, le=5, description="A stream silent this long (or silent from the start) unloads the run.")
    carries: Literal["force_n", "condition"] = Field("force_n", description="What a frame's value is: the force, or a flight condition.")
    position_mm: list[float] = Field(
        default_factory=list, max_length=MAX_LOAD_TABLE_CELLS, description="A condition table's position axis in mm."
    )
    force_n: list[list[float]] = Field(
        default_factory=list, max_length=MAX_LOAD_TABLE_CELLS, description="A condition table's force rows in N, one per condition."
    )
    condition: list[float] = Field(
        default_factory=list,
        max_length=MAX_LOAD_TABLE_CELLS,
        validate_default=True,
        description="The condition of each row, strictly increasing.",
    )
    rate_n_s_per_mm: float = Field(0.0, ge=0, description="A condition table's rate term in N s/mm on v.")

    @field_validator("position_mm")
    @classmethod
    def _positions(cls, axis: list[float]) -> list[float]:
        return _increasing(axis)

    @field_validator("force_n")
    @classmethod
    def _rows(cls, rows: list[list[float]], info: ValidationInfo) -> list[list[float]]:
        return _table_rows(rows, info)

    @field_validator("condition")
    @classmethod
    def _condition(cls, axis: list[float], info: ValidationInfo) -> list[float]:
        rows, positions = info.data.get("force_n", []), info.data.get("position_mm", [])
        if info.data.get("carries") == "force_n" and (axis or rows or positions):
            raise ValueError("a stream that carries the force has no table (position_mm, force_n, condition)")
        if info.data.get("carries") == "condition":
            if len(positions) < 2:
                raise ValueError("a stream that carries a condition needs a table: position_mm of at least 2 points")
            if len(axis) != len(rows) or not rows:
                raise ValueError(f"has {len(axis)} values for {len(rows)} rows of force_n (one each, at least one)")
        return _increasing(axis)


#: A profile's virtual load, told apart by ``model``.
VirtualLoad = Annotated[SpringDamperMass | HingeTable | FmuLoad | StreamLoad, Field(discriminator="model")]
LOAD_MODELS = frozenset(model.model_fields["model"].default for model in (SpringDamperMass, HingeTable, FmuLoad, StreamLoad))
#: The models the compiled tick evaluates itself; any other is evaluated in Python each tick.
COMPILED_MODELS = frozenset(model.model_fields["model"].default for model in (SpringDamperMass, HingeTable))
