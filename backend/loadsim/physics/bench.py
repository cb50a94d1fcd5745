"""Bench configuration: the validated YAML description of one load simulator, with units.

Every figure the console computes follows from this object; nothing about a bench is a
constant in code. Working units are the consistent set mm, N, MPa, s and tonne (N s^2/mm).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics.numerics import fewest_substeps
from loadsim.profiles.schema import MAX_LOOP_RATE_HZ

__all__ = [
    "BenchConfig",
    "Cylinder",
    "Valve",
    "Supply",
    "Fluid",
    "Spring",
    "ControllerDefaults",
    "ReferenceFeedforward",
    "DisturbanceFeedforward",
    "Kalman",
    "AmplitudePhaseControl",
    "Sensors",
    "Interlocks",
    "Calibration",
    "TestArticle",
    "Simulation",
    "Io",
    "MAX_IO_DELAY_TICKS",
    "default_bench_path",
    "load_bench",
    "parse_overrides",
    "merge",
]

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
_Positive = Field(gt=0)
_DEFAULT_PERIOD_S = 0.001


class Cylinder(BaseModel):
    """The differential load cylinder and what moves with its piston."""

    model_config = _STRICT
    piston_diameter_mm: float = _Positive
    rod_diameter_mm: float = _Positive
    stroke_mm: float = _Positive
    dead_length_mm: float = Field(ge=0, description="dead volume of each chamber as a length of its area")
    moving_mass_kg: float = _Positive
    viscous_friction_n_s_per_mm: float = Field(ge=0)
    coulomb_friction_n: float = Field(0.0, ge=0, description="F_c of the friction F_c tanh(v / v_s), v_s the plant's COULOMB_SPEED_MM_S")
    leakage_mm3_s_per_mpa: float = Field(0.0, ge=0, description="internal leakage across the piston, q = C (p_A - p_B)")

    @model_validator(mode="after")
    def _rod_inside_piston(self) -> Cylinder:
        if self.rod_diameter_mm >= self.piston_diameter_mm:
            raise ValueError(
                f"rod_diameter_mm ({self.rod_diameter_mm:g}) must be smaller than piston_diameter_mm ({self.piston_diameter_mm:g})"
            )
        return self


class Valve(BaseModel):
    """A zero-lapped 4-way proportional valve, rated per metering edge."""

    model_config = _STRICT
    rated_flow_l_min: float = _Positive
    rated_drop_mpa: float = Field(gt=0, description="pressure drop per metering edge at rated flow")
    max_command_v: float = _Positive
    bandwidth_hz: float = Field(gt=0, description="-3 dB frequency of a first-order spool, the natural frequency of a second-order one")
    order: Literal[1, 2] = Field(1, description="the spool's dynamics: a first-order lag or a second-order mode")
    damping_ratio: float = Field(0.7, gt=0, le=5, description="damping ratio of a second-order spool")
    laminar_drop_mpa: float | None = Field(
        None,
        gt=0,
        description="drop below which the orifice law turns smoothly linear, a regularisation of the "
        "root law near zero drop; default: the band that puts the stiffest chamber pole (valve fully open "
        "into the dead volume) at 20 000 1/s",
    )
    flow_ratio_extension: float = Field(1.0, gt=0, description="flow gain with the spool at or above null, a ratio to the rated flow")
    flow_ratio_retraction: float = Field(1.0, gt=0, description="flow gain with the spool below null, a ratio to the rated flow")

    def flow_ratio(self, extending: bool) -> float:
        """The flow gain of one spool direction as a ratio to the rated flow."""
        return self.flow_ratio_extension if extending else self.flow_ratio_retraction


class Supply(BaseModel):
    """Constant-pressure supply and tank."""

    model_config = _STRICT
    pressure_mpa: float = _Positive
    tank_pressure_mpa: float = Field(0.0, ge=0)

    @model_validator(mode="after")
    def _tank_below_supply(self) -> Supply:
        if self.tank_pressure_mpa >= self.pressure_mpa:
            raise ValueError("tank_pressure_mpa must be below pressure_mpa")
        return self


class Fluid(BaseModel):
    """Hydraulic fluid."""

    model_config = _STRICT
    bulk_modulus_mpa: float = _Positive


class Spring(BaseModel):
    """The spring pack between load cylinder and test article; uncoupled means a free piston."""

    model_config = _STRICT
    stiffness_n_per_mm: float | None = Field(None, gt=0)
    coupled: bool = True

    @model_validator(mode="after")
    def _stiffness_when_coupled(self) -> Spring:
        if self.coupled and self.stiffness_n_per_mm is None:
            raise ValueError("stiffness_n_per_mm is required when the spring is coupled")
        return self


class ReferenceFeedforward(BaseModel):
    """F_u = K* gain s / (T_LP s + 1) on the force reference (thesis eq. 4.50)."""

    model_config = _STRICT
    enabled: bool = True
    scale_extension: float = Field(0.75, ge=0, le=2, description="K* while the spool is at or above null")
    scale_retraction: float = Field(0.78, ge=0, le=2, description="K* while the spool is below null")
    filter_time_s: float = Field(0.001, gt=0, le=1, description="T_LP of the realising low-pass")
    gain_extension_v_s_per_n: float | None = Field(None, ge=0, description="default: designed from the bench")
    gain_retraction_v_s_per_n: float | None = Field(None, ge=0, description="default: designed from the bench")


class DisturbanceFeedforward(BaseModel):
    """F_d = gain * estimated test-article speed (velocity term of thesis eq. 4.43)."""

    model_config = _STRICT
    enabled: bool = True
    gain_extension_v_per_mm_s: float | None = Field(None, ge=0, description="default: designed from the bench")
    gain_retraction_v_per_mm_s: float | None = Field(None, ge=0, description="default: designed from the bench")


class AmplitudePhaseControl(BaseModel):
    """Amplitude-phase control of sines and sweeps: the drive's first harmonic is corrected by a
    complex gain, seeded from the linear model, until the force's matches the target's."""

    model_config = _STRICT
    enabled: bool = False
    max_gain: float = Field(2.0, gt=1, le=5, description="bound of the drive's amplitude gain over the target (and 1/max_gain below)")
    max_phase_deg: float = Field(45.0, gt=0, le=90, description="bound of the drive's phase shift from the target")
    adaptation_cycles: float = Field(
        3.0, ge=2, le=100, description="time constant of the gain's adaptation, in cycles of the commanded frequency"
    )
    tolerance_pct: float = Field(0.5, gt=0, le=20, description="converged once the first-harmonic error estimate is within this")
    max_cycles: float = Field(50.0, gt=0, le=100_000, description="cycles to converge within; beyond, it warns and holds its gain")
    cancel_harmonics: tuple[Literal[2, 3], ...] = Field(
        (), max_length=2, description="harmonics of the commanded frequency whose error the drive also cancels (2, 3 or both)"
    )
    max_harmonic_pct: float = Field(
        10.0, gt=0, le=50, description="bound of each cancelled harmonic's correction, in % of the target's first harmonic"
    )

    @field_validator("cancel_harmonics")
    @classmethod
    def _distinct(cls, harmonics: tuple[int, ...]) -> tuple[int, ...]:
        if len(set(harmonics)) != len(harmonics):
            raise ValueError("each harmonic at most once")
        return tuple(sorted(harmonics))


class PeakValleyControl(BaseModel):
    """Peak-valley control of cyclic force profiles: the drive's amplitude and mean are corrected
    per cycle until the force's peaks and valleys match the target's (docs/peak-valley-control.md)."""

    model_config = _STRICT
    enabled: bool = False
    max_amplitude_gain: float = Field(0.5, gt=0, le=1, description="bound of |d_amp|, the drive's amplitude correction as a fraction")
    max_mean_shift_n: float = Field(1000.0, gt=0, le=20_000, description="bound of |d_mean|, the drive's mean shift")
    rate_per_cycle: float = Field(0.02, gt=0, le=0.5, description="bound of each correction's step per cycle, a fraction of the amplitude")
    tolerance_pct: float = Field(0.5, gt=0, le=20, description="converged once peak and valley are within this % of the amplitude")
    max_cycles: float = Field(50.0, gt=0, le=100_000, description="cycles to converge within; beyond, it warns and holds its corrections")


class Kalman(BaseModel):
    """Kinematic Kalman filter of the test-article motion (thesis 4.54-4.72)."""

    model_config = _STRICT
    process_intensity_mm2_per_s5: float = Field(1e7, gt=0, description="q~ of the Wiener-process acceleration model")
    measurement_variance_mm2: float | None = Field(None, gt=0, description="R; default: encoder resolution squared")
    process_covariance: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]] | None = Field(
        None,
        description="Q given as a matrix over (mm, mm/s, mm/s^2) instead of from q~ (e.g. thesis eq. 4.72)",
    )


class ControllerDefaults(BaseModel):
    """The bench's controller defaults (gains left out are designed from the bench)."""

    model_config = _STRICT
    period_s: float = Field(
        _DEFAULT_PERIOD_S, ge=1 / MAX_LOOP_RATE_HZ, le=0.01, description="control period: 1 ms (1 kHz) down to 0.25 ms (4 kHz)"
    )
    kp_v_per_n: float = Field(gt=0, le=1, description="proportional force feedback gain")
    reference_ff: ReferenceFeedforward = ReferenceFeedforward()
    disturbance_ff: DisturbanceFeedforward = DisturbanceFeedforward()
    kalman: Kalman = Kalman()
    amplitude_phase_control: AmplitudePhaseControl = AmplitudePhaseControl()
    peak_valley_control: PeakValleyControl = PeakValleyControl()
    blend_time_s: float = Field(0.05, gt=0, le=10, description="time constant with which a changed gain or switched path takes effect")

    @field_validator("peak_valley_control")
    @classmethod
    def _one_compensator(cls, pvc: PeakValleyControl, info: ValidationInfo) -> PeakValleyControl:
        apc = info.data.get("amplitude_phase_control")
        if pvc.enabled and apc is not None and apc.enabled:
            raise ValueError("peak-valley and amplitude-phase control are exclusive: enable one of them")
        return pvc


class Sensors(BaseModel):
    """How the bench measures: what the simulated bench imitates, and the Kalman filter's R."""

    model_config = _STRICT
    force_noise_std_n: float = Field(33.0, ge=0, description="transducer noise, 1 sigma (about +-100 N peak)")
    force_range_n: float = Field(20_000.0, gt=0)
    adc_bits: int = Field(16, ge=8, le=24, description="resolution of the analog inputs over +-range")
    test_encoder_resolution_mm: float = Field(0.005, gt=0)
    load_encoder_resolution_mm: float = Field(0.001, gt=0)
    pressure_noise_std_mpa: float = Field(0.02, ge=0)
    pressure_range_mpa: float = Field(25.0, gt=0)
    spool_noise_std_v: float = Field(0.005, ge=0)


class TestArticle(BaseModel):
    """The actuator under test: rigid (follows its set-point), compliant (a spring-damper-mass
    about its set-point) or active (a position loop with a rate limit, :mod:`loadsim.physics.article`)."""

    __test__ = False  # not a pytest test class
    model_config = _STRICT
    model: Literal["rigid", "compliant", "active"] = "rigid"
    stiffness_n_per_mm: float = Field(170.0, gt=0, description="compliant: servo stiffness about its set-point")
    damping_n_s_per_mm: float = Field(29.0, ge=0, description="compliant: servo damping about its set-point")
    mass_kg: float = Field(20.0, gt=0, description="compliant: moving mass")
    position_gain_1_s: float = Field(100.0, gt=0, le=5000, description="active: position-loop gain K, speed per mm of error")
    velocity_feedforward: float = Field(1.0, ge=0, le=2, description="active: share f of the set-point's speed fed forward")
    rate_limit_mm_s: float = Field(250.0, gt=0, description="active: the speed its saturated valve gives")
    compliance_mm_per_kn: float = Field(0.5, ge=0, le=100, description="active: yield C per kN of load force held")


InterlockAction = Literal["warn", "unload", "valve_off"]


class Interlocks(BaseModel):
    """Limits the worker checks every tick, each with the action a violation takes.

    ``unload`` ramps the force to zero under control, then nulls and disables the valve (a
    virtual-load run's unload goes on controlling zero force while something else moves the
    test article, until it stops: the ``unload_follow_*`` keys, docs/virtual-loads.md);
    ``valve_off`` nulls and disables the valve at once; ``warn`` only records the event.
    A time of 0 s trips on the first violating tick. Every time is in seconds and becomes a
    count of ticks of the run's control period once, when a run's checks are built.
    """

    model_config = _STRICT
    force_limit_n: float = Field(17_000.0, gt=0, description="|measured force| above this trips")
    force_action: InterlockAction = "unload"
    soft_stroke_mm: float = Field(95.0, gt=0, description="|load piston position| above this trips")
    stroke_action: InterlockAction = "unload"
    pressure_margin_mpa: float = Field(1.0, ge=0, description="a chamber above supply plus this trips")
    pressure_action: InterlockAction = "unload"
    sensor_stuck_s: float = Field(0.25, ge=0, description="a noisy analog input unchanged this long is stuck; 0: off")
    sensor_action: InterlockAction = "valve_off"
    saturation_time_s: float = Field(1.0, gt=0, description="valve command at its limit this long")
    saturation_action: InterlockAction = "warn"
    tracking_error_n: float = Field(4000.0, gt=0, description="|force reference - force| above this ...")
    tracking_time_s: float = Field(0.5, ge=0, description="... for this long trips")
    tracking_action: InterlockAction = "unload"
    heartbeat_timeout_s: float = Field(1.0, gt=0, description="no supervisor heartbeat this long")
    heartbeat_action: InterlockAction = "unload"
    late_time_s: float = Field(
        0.02, gt=0, le=10, description="ticks late by more than late_tick_s in a row for this long trip (at least one)"
    )
    late_tick_s: float = Field(0.0005, gt=0, description="a tick woken this much after its deadline is late, at any rate")
    late_action: InterlockAction = "unload"
    inputs_action: InterlockAction = "valve_off"  # the emergency-stop chain opened
    io_stale_s: float = Field(
        0.005, gt=0, le=1, description="reads without a new frame from the I/O target for this long (at least one) (sensor_action)"
    )
    unload_rate_n_per_s: float = Field(20_000.0, gt=0, description="force ramp rate of a controlled unload")
    unload_follow_stop_mm_s: float = Field(
        1.0,
        gt=0,
        le=100,
        description="a virtual-load run's unload holds zero force until the test article's mean speed stays below this ...",
    )
    unload_follow_hold_s: float = Field(0.2, gt=0, le=10, description="... over this long (the article has stopped) ...")
    unload_follow_max_s: float = Field(
        10.0, ge=0, le=600, description="... or nulls the valve this long after its ramp, the article still moving (0: at once)"
    )


class Calibration(BaseModel):
    """How the I/O target's raw channels convert to working units (and back, for an emulator).

    Analog inputs are volts, encoders are counts. Gain/offset channels read
    ``working = gain * (volts - offset_v)``. A pressure channel with a table (pairs of
    [volts, MPa] from a dead-weight calibration, thesis Appendix B.1) is interpolated
    linearly between its points and extrapolated along its end segments, so an
    over-pressure beyond the table still reads high. Encoders read
    ``mm = sign * mm_per_count * (counts - zero_counts)``: ``zero_counts`` is the count at
    position 0, and ``sign`` -1 turns round an encoder that counts the other way. The
    conversion itself is compiled, with the frames (:mod:`loadsim.bench.frame_codec`).
    """

    model_config = _STRICT
    force_n_per_v: float = Field(2000.0, description="force transducer chain gain (+-10 V over +-20 kN); != 0")
    force_offset_v: float = Field(0.0, description="force input at zero force")
    spool_v_per_v: float = Field(1.0, description="spool LVDT gain, volts of spool per volt of input; != 0")
    spool_offset_v: float = Field(0.0, description="LVDT input at spool null")
    pressure_mpa_per_v: float = Field(2.5, description="pressure transducer gain (0-10 V over 0-25 MPa); != 0")
    pressure_a_offset_v: float = Field(0.0, description="piston-side input at zero pressure")
    pressure_b_offset_v: float = Field(0.0, description="rod-side input at zero pressure")
    pressure_a_table: tuple[tuple[float, float], ...] | None = Field(
        None, description="piston-side [volts, MPa] pairs, both strictly increasing; replaces gain/offset"
    )
    pressure_b_table: tuple[tuple[float, float], ...] | None = Field(
        None, description="rod-side [volts, MPa] pairs, both strictly increasing; replaces gain/offset"
    )
    load_encoder_mm_per_count: float = Field(0.001, gt=0)
    load_encoder_zero_counts: int = Field(0, ge=-(2**31), lt=2**31, description="load encoder count at x_p = 0")
    load_encoder_sign: Literal[1, -1] = 1
    test_encoder_mm_per_count: float = Field(0.005, gt=0)
    test_encoder_zero_counts: int = Field(0, ge=-(2**31), lt=2**31, description="test encoder count at x_d = 0")
    test_encoder_sign: Literal[1, -1] = Field(1, description="-1 when the test article's encoder counts toward -x")

    @model_validator(mode="after")
    def _usable(self) -> Calibration:
        for key in ("force_n_per_v", "spool_v_per_v", "pressure_mpa_per_v"):
            if getattr(self, key) == 0:
                raise ValueError(f"{key} must not be zero")
        for key in ("pressure_a_table", "pressure_b_table"):
            table = getattr(self, key)
            if table is None:
                continue
            offset = key.replace("_table", "_offset_v")
            if getattr(self, offset) != 0:
                raise ValueError(f"{offset} has no effect with {key} (put the offset into the table)")
            if len(table) < 2:
                raise ValueError(f"{key} needs at least two [volts, MPa] pairs")
            for row in range(1, len(table)):
                (v0, p0), (v1, p1) = table[row - 1], table[row]
                if v1 <= v0:
                    raise ValueError(f"{key}: volts must be strictly increasing ({v1:g} V after {v0:g} V at row {row})")
                if p1 <= p0:
                    raise ValueError(f"{key}: MPa must be strictly increasing ({p1:g} after {p0:g} at row {row})")
        return self


class Simulation(BaseModel):
    """Numerics of the simulated plant."""

    model_config = _STRICT
    substeps_per_period: int | None = Field(
        None,
        ge=1,
        le=1000,
        description="fixed RK4 sub-steps per control period; default: the fewest that resolve the bench's "
        "fastest oscillation (hydraulic mode or end-stop contact, omega h <= 1)",
    )
    seed: int = Field(1, ge=0, lt=2**32, description="seed of the simulated sensor noise")


#: The longest I/O delay a bench may declare, per direction: 50 periods is 50 ms at 1 kHz,
#: far beyond any usable force loop.
MAX_IO_DELAY_TICKS = 50


class Io(BaseModel):
    """How many whole control periods the I/O path delays the loop (ticks of the bench's
    ``controller.period_s``: the same count is a shorter time at a faster rate).

    The valve command the controller computes at tick k reaches the plant at tick
    k + ``command_delay_ticks``; the controller at tick k sees the readings taken at tick
    k - ``measurement_delay_ticks``. Prediction, the simulated bench, the linear analysis
    (as e^(-sT), T = their sum times the period) and the I/O target emulator all apply them.
    ``loadsim probe-target`` measures what a target needs.
    """

    model_config = _STRICT
    command_delay_ticks: int = Field(0, ge=0, le=MAX_IO_DELAY_TICKS, description="periods from the controller's command to the valve")
    measurement_delay_ticks: int = Field(0, ge=0, le=MAX_IO_DELAY_TICKS, description="periods from sampling to the controller")


#: Interlock keys that counted ticks (old bench files), and the keys in seconds that replace them.
_TICK_COUNT_KEYS = {"late_ticks": "late_time_s", "io_stale_reads": "io_stale_s"}


class BenchConfig(BaseModel):
    """One load simulator bench, validated; derived quantities are properties in working units."""

    model_config = _STRICT
    name: str = Field(min_length=1, max_length=200)
    cylinder: Cylinder
    valve: Valve
    supply: Supply
    fluid: Fluid
    spring: Spring
    controller: ControllerDefaults
    test_article: TestArticle = TestArticle()
    sensors: Sensors = Sensors()
    interlocks: Interlocks = Interlocks()
    calibration: Calibration = Calibration()
    simulation: Simulation = Simulation()
    io: Io = Io()

    @model_validator(mode="before")
    @classmethod
    def _times_from_tick_counts(cls, data: Any) -> Any:
        """Bench files written before the interlock times were in seconds counted some in
        ticks: convert them with the file's own control period (what they meant)."""
        if not isinstance(data, dict) or not isinstance(data.get("interlocks"), dict):
            return data
        interlocks = dict(data["interlocks"])
        controller = data.get("controller")
        period_s = controller.get("period_s", _DEFAULT_PERIOD_S) if isinstance(controller, dict) else _DEFAULT_PERIOD_S
        for old, new in _TICK_COUNT_KEYS.items():
            if old not in interlocks:
                continue
            if new in interlocks:
                raise ValueError(f"interlocks.{old} is the old form of interlocks.{new} (ticks, not seconds): give only {new}")
            ticks = interlocks.pop(old)
            if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
                raise ValueError(f"interlocks.{old}: a whole number of ticks >= 1 (better: interlocks.{new} in seconds)")
            if isinstance(period_s, (int, float)) and not isinstance(period_s, bool) and period_s > 0:
                interlocks[new] = ticks * period_s
        return {**data, "interlocks": interlocks}

    @model_validator(mode="after")
    def _default_substeps(self) -> BenchConfig:
        if self.simulation.substeps_per_period is None:
            simulation = self.simulation.model_copy(update={"substeps_per_period": fewest_substeps(self)})
            return self.model_copy(update={"simulation": simulation})
        return self

    @model_validator(mode="after")
    def _soft_stroke_inside_the_stroke(self) -> BenchConfig:
        if self.interlocks.soft_stroke_mm >= self.cylinder.stroke_mm / 2:
            raise ValueError(
                f"interlocks.soft_stroke_mm ({self.interlocks.soft_stroke_mm:g}) must lie inside the stroke "
                f"(below half of cylinder.stroke_mm, {self.cylinder.stroke_mm / 2:g})"
            )
        return self

    def ticks_in(self, time_s: float) -> int:
        """The whole control periods nearest ``time_s``, at least one: how a time counts on the tick."""
        return max(1, round(time_s / self.controller.period_s))

    @property
    def io_delay_s(self) -> float:
        """T: the I/O path's whole delay around the loop, command plus measurement."""
        return (self.io.command_delay_ticks + self.io.measurement_delay_ticks) * self.controller.period_s

    @property
    def area_a_mm2(self) -> float:
        """Piston-side area A_A."""
        return math.pi / 4 * self.cylinder.piston_diameter_mm**2

    @property
    def area_b_mm2(self) -> float:
        """Rod-side annulus area A_B."""
        c = self.cylinder
        return math.pi / 4 * (c.piston_diameter_mm**2 - c.rod_diameter_mm**2)

    @property
    def area_ratio(self) -> float:
        """alpha = A_B / A_A."""
        return self.area_b_mm2 / self.area_a_mm2

    @property
    def half_stroke_mm(self) -> float:
        """The piston travels +-half_stroke_mm about mid-stroke (x_p = 0)."""
        return self.cylinder.stroke_mm / 2

    @property
    def volume_a0_mm3(self) -> float:
        """Piston-side chamber volume at mid-stroke, dead volume included."""
        return self.area_a_mm2 * (self.cylinder.dead_length_mm + self.half_stroke_mm)

    @property
    def volume_b0_mm3(self) -> float:
        """Rod-side chamber volume at mid-stroke, dead volume included."""
        return self.area_b_mm2 * (self.cylinder.dead_length_mm + self.half_stroke_mm)

    @property
    def flow_gain_mm3_s_v_sqrt_mpa(self) -> float:
        """K_v: rated flow per volt of spool per square root of the drop per edge."""
        v = self.valve
        return v.rated_flow_l_min * 1e6 / 60 / v.max_command_v / math.sqrt(v.rated_drop_mpa)

    @property
    def full_open_conductance_mm3_s_sqrt_mpa(self) -> float:
        """g = K_v * max command: flow per square root of drop at full opening, per edge."""
        return self.flow_gain_mm3_s_v_sqrt_mpa * self.valve.max_command_v

    @property
    def spool_time_constant_s(self) -> float:
        """T_a of the first-order spool lag."""
        return 1 / (2 * math.pi * self.valve.bandwidth_hz)

    @property
    def spool_den(self) -> tuple[float, ...]:
        """Denominator of the spool's transfer function (numerator 1): T_a s + 1, or
        s^2 / w_n^2 + 2 zeta s / w_n + 1 for a second-order spool."""
        if self.valve.order == 1:
            return (self.spool_time_constant_s, 1.0)
        w_n = 2 * math.pi * self.valve.bandwidth_hz
        return (1 / w_n**2, 2 * self.valve.damping_ratio / w_n, 1.0)

    @property
    def moving_mass_t(self) -> float:
        """Piston mass in tonnes (N s^2/mm)."""
        return self.cylinder.moving_mass_kg * 1e-3

    @property
    def spring_stiffness_n_per_mm(self) -> float:
        """k_s acting between piston and test article; 0 for a free piston."""
        return self.spring.stiffness_n_per_mm if self.spring.coupled else 0.0

    def without_sensor_noise(self) -> BenchConfig:
        """The same bench with noise-free sensors (their resolution kept): the model's own view."""
        quiet = self.sensors.model_copy(update={"force_noise_std_n": 0.0, "pressure_noise_std_mpa": 0.0, "spool_noise_std_v": 0.0})
        return self.model_copy(update={"sensors": quiet})


def default_bench_path() -> Path:
    """The shipped thesis bench, ``profiles/benches/metu-2014.yaml``."""
    from loadsim.profiles.library import profiles_dir

    return profiles_dir() / "benches" / "metu-2014.yaml"


def parse_overrides(assignments: list[str]) -> dict[str, Any]:
    """Turn ``["section.key=value", ...]`` into a nested dict; values are parsed as YAML scalars."""
    nested: dict[str, Any] = {}
    for text in assignments:
        key, sep, raw = text.partition("=")
        parts = key.strip().split(".")
        if not sep or not all(parts):
            raise ConfigError(f"--set {text!r}: expected section.key=value")
        try:
            value = yaml.safe_load(raw) if raw.strip() else None
        except yaml.YAMLError:
            raise ConfigError(f"--set {key}: {raw!r} is not a value") from None
        target = nested
        for part in parts[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ConfigError(f"--set {key}: {part} is a value, not a section")
        target[parts[-1]] = value
    return nested


def merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Nested dictionaries merged, ``overrides`` winning."""
    merged = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def load_bench(path: str | Path | None = None, overrides: list[str] | None = None) -> BenchConfig:
    """Read and validate a bench file (default: the shipped bench), applying ``--set`` overrides.

    Raises ConfigError with one line naming the file, the key and the reason.
    """
    path = Path(path) if path is not None else default_bench_path()
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read bench file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path.name}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path.name}: a bench file is a mapping of sections")
    data = merge(data, parse_overrides(overrides or []))
    try:
        return BenchConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path.name}: {describe_validation_error(exc)}") from None
