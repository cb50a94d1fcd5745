"""Pydantic models of a test profile: a force or valve-command reference plus test-article motion."""

import math
from collections.abc import Sequence
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints, ValidationError, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from loadsim.profiles.limits import MAX_FORCE_N, MAX_FREQ_HZ, MAX_POSITION_MM
from loadsim.profiles.virtual_load import LOAD_MODELS, VirtualLoad

__all__ = [
    "DURATION_TOLERANCE_S",
    "MAX_COMMAND_V",
    "MAX_DURATION_S",
    "MAX_FORCE_N",
    "MAX_FREQ_HZ",
    "MAX_LOOP_RATE_HZ",
    "MAX_MULTISINE_COMPONENTS",
    "MAX_DESCRIPTION_CHARS",
    "MAX_POSITION_MM",
    "MAX_PROFILE_COMPONENTS",
    "MAX_SEGMENTS",
    "MAX_TABLE_POINTS",
    "ChirpSegment",
    "HoldSegment",
    "MultisineSegment",
    "Profile",
    "RampSegment",
    "Segment",
    "SineComponent",
    "SineSegment",
    "RandomSegment",
    "StepSegment",
    "StoredText",
    "TableSegment",
    "segment_end_values",
]

MAX_DURATION_S = 3600.0
MAX_COMMAND_V = 10.0
#: The fastest control loop a bench runs (period 0.25 ms): tables recorded at the loop rate scale with it.
MAX_LOOP_RATE_HZ = 4000
#: Bounds on a profile's size: far above what a test programme needs (a block programme has
#: tens of segments, a multisine tens of components, a measured drive file of 60 s at the
#: fastest loop rate fits the table), low enough that validating, sampling or predicting one
#: stays a bounded job. The profile's length is bounded in seconds (MAX_DURATION_S) at any rate.
MAX_SEGMENTS = 1000  # per channel
MAX_TABLE_DRIVE_S = 60
MAX_TABLE_POINTS = MAX_TABLE_DRIVE_S * MAX_LOOP_RATE_HZ + 1  # per table and over the whole profile
MAX_MULTISINE_COMPONENTS = 200  # per multisine segment
MAX_PROFILE_COMPONENTS = 1000  # multisine and random components over the whole profile
MAX_RANDOM_COMPONENTS = 1000  # per random segment (its band's resolution)
_RANDOM_BLOCK = 1024  # samples per block of a random segment's evaluation
MAX_DESCRIPTION_CHARS = 2000
MAX_INFORMED_KEYS = 20
DURATION_TOLERANCE_S = 1e-3


def _no_nul(text: str) -> str:
    if "\x00" in text:
        raise ValueError("must not contain a NUL character (databases and HDF5 files cannot store it)")
    return text


#: Text the console stores and exports: no NUL character.
StoredText = Annotated[str, AfterValidator(_no_nul)]

#: A bench parameter as ``--set`` names it: ``section.key`` (or deeper), lower case.
BenchKey = Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_]*(\.[a-z][a-z0-9_]*)+$", max_length=100)]

_UNIT_HELP = "in the channel unit (N for a force reference, V for a valve command, mm for test-article motion)"


def _error(kind: str, loc: tuple[str | int, ...], message: str, value: Any) -> InitErrorDetails:
    return InitErrorDetails(type=PydanticCustomError(kind, "{message}", {"message": message}), loc=loc, input=value)


def _raise(title: str, errors: list[InitErrorDetails]) -> None:
    if errors:
        raise ValidationError.from_exception_data(title, errors)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _Segment(_Model):
    duration_s: float = Field(gt=0, le=MAX_DURATION_S, description="Segment length in seconds.")

    def end_value(self, start_level: float) -> float:
        """Value at the end of the segment, given the previous segment's end value."""
        raise NotImplementedError

    def _peaks(self, start_level: float) -> list[tuple[tuple[str | int, ...], float, tuple[str, ...]]]:
        """Bounds on |value| as (field location, bound, terms summed into the bound)."""
        raise NotImplementedError


class HoldSegment(_Segment):
    """Hold a constant level."""

    type: Literal["hold"] = "hold"
    value: float | None = Field(None, description=f"Level {_UNIT_HELP}; None holds the previous end value.")

    def end_value(self, start_level: float) -> float:
        return start_level if self.value is None else self.value

    def _peaks(self, start_level):
        return [] if self.value is None else [(("value",), abs(self.value), ("|value|",))]


class RampSegment(_Segment):
    """Linear ramp to a level."""

    type: Literal["ramp"] = "ramp"
    to: float = Field(description=f"End level {_UNIT_HELP}.")
    start: float | None = Field(None, description=f"Start level {_UNIT_HELP}; None starts from the previous end value.")

    def end_value(self, start_level: float) -> float:
        return self.to

    def _peaks(self, start_level):
        peaks = [(("to",), abs(self.to), ("|to|",))]
        if self.start is not None:
            peaks.append((("start",), abs(self.start), ("|start|",)))
        return peaks


class StepSegment(_Segment):
    """Jump to a level and hold it."""

    type: Literal["step"] = "step"
    value: float = Field(description=f"Level {_UNIT_HELP}.")

    def end_value(self, start_level: float) -> float:
        return self.value

    def _peaks(self, start_level):
        return [(("value",), abs(self.value), ("|value|",))]


class _OscillationSegment(_Segment):
    offset: float | None = Field(None, description=f"Mean level {_UNIT_HELP}; None starts from the previous end value.")

    def resolved_offset(self, start_level: float) -> float:
        """The offset, or the previous segment's end value when it is None."""
        return start_level if self.offset is None else self.offset

    def _amplitude_bound(self) -> tuple[str, float, str]:
        """(field, bound on the oscillating part, term) for the limit check."""
        return "amplitude", abs(self.amplitude), "|amplitude|"

    def _peaks(self, start_level):
        offset = self.resolved_offset(start_level)
        field, bound, term = self._amplitude_bound()
        terms = ("|offset|", term) if offset else (term,)
        return [((field,), abs(offset) + bound, terms)]


class SineSegment(_OscillationSegment):
    """Sine ``offset + amplitude * sin(2 pi freq_hz t + phase)``, t from the segment start."""

    type: Literal["sine"] = "sine"
    amplitude: float = Field(description=f"Amplitude {_UNIT_HELP}.")
    freq_hz: float = Field(gt=0, le=MAX_FREQ_HZ, description="Frequency in Hz.")
    phase_deg: float = Field(0.0, description="Phase at the segment start in degrees.")

    def end_value(self, start_level: float) -> float:
        phase_rad = 2 * math.pi * self.freq_hz * self.duration_s + math.radians(self.phase_deg)
        return self.resolved_offset(start_level) + self.amplitude * math.sin(phase_rad)


class ChirpSegment(_OscillationSegment):
    """Swept sine from ``start_hz`` to ``end_hz``, starting at phase 0."""

    type: Literal["chirp"] = "chirp"
    amplitude: float = Field(description=f"Amplitude {_UNIT_HELP}.")
    start_hz: float = Field(gt=0, le=MAX_FREQ_HZ, description="Frequency at the segment start in Hz.")
    end_hz: float = Field(gt=0, le=MAX_FREQ_HZ, description="Frequency at the segment end in Hz.")
    sweep: Literal["linear", "logarithmic"] = Field("linear", description="Linear or logarithmic (exponential) frequency sweep.")

    def cycles(self, tau_s: float | np.ndarray) -> float | np.ndarray:
        """Phase in cycles at time ``tau_s`` from the segment start (integral of the frequency)."""
        if self.sweep == "linear":
            return tau_s * (self.start_hz + (self.end_hz - self.start_hz) * tau_s / (2 * self.duration_s))
        log_ratio = math.log(self.end_hz / self.start_hz)
        if log_ratio == 0:
            return self.start_hz * tau_s
        return self.start_hz * self.duration_s / log_ratio * np.expm1(log_ratio * tau_s / self.duration_s)

    def frequency_hz(self, tau_s: float | np.ndarray) -> float | np.ndarray:
        """Instantaneous frequency in Hz at time ``tau_s`` from the segment start (the derivative of :meth:`cycles`)."""
        if self.sweep == "linear":
            return self.start_hz + (self.end_hz - self.start_hz) * tau_s / self.duration_s
        return self.start_hz * (self.end_hz / self.start_hz) ** (tau_s / self.duration_s)

    def end_value(self, start_level: float) -> float:
        cycles = float(self.cycles(self.duration_s))
        return self.resolved_offset(start_level) + self.amplitude * math.sin(2 * math.pi * cycles)


class SineComponent(_Model):
    """One component of a multisine."""

    amplitude: float = Field(description=f"Amplitude {_UNIT_HELP}.")
    freq_hz: float = Field(gt=0, le=MAX_FREQ_HZ, description="Frequency in Hz.")
    phase_deg: float = Field(0.0, description="Phase at the segment start in degrees.")


class MultisineSegment(_OscillationSegment):
    """Sum of sines on an offset."""

    type: Literal["multisine"] = "multisine"
    components: list[SineComponent] = Field(
        min_length=1, max_length=MAX_MULTISINE_COMPONENTS, description=f"At most {MAX_MULTISINE_COMPONENTS} components per segment."
    )

    def end_value(self, start_level: float) -> float:
        return self.resolved_offset(start_level) + math.fsum(
            c.amplitude * math.sin(2 * math.pi * c.freq_hz * self.duration_s + math.radians(c.phase_deg)) for c in self.components
        )

    def _amplitude_bound(self) -> tuple[str, float, str]:
        return "components", math.fsum(abs(c.amplitude) for c in self.components), "sum of |amplitude|"


class RandomSegment(_OscillationSegment):
    """Band-limited Gaussian noise on an offset: a random-phase multisine of equal components
    spaced ``max(1 / duration_s, (high_hz - low_hz) / MAX_RANDOM_COMPONENTS)`` apart over the
    band, phases drawn from ``seed``, scaled to ``rms``; it repeats every 1 / spacing seconds."""

    type: Literal["random"] = "random"
    rms: float = Field(gt=0, description=f"RMS level {_UNIT_HELP}.")
    low_hz: float = Field(gt=0, le=MAX_FREQ_HZ, description="Lowest frequency of the band in Hz.")
    high_hz: float = Field(gt=0, le=MAX_FREQ_HZ, description="Highest frequency of the band in Hz.")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="Seed of the phases: the same seed gives the same signal.")

    @model_validator(mode="after")
    def _band(self) -> "RandomSegment":
        if self.low_hz >= self.high_hz:
            _raise("RandomSegment", [_error("empty_band", ("high_hz",), f"must be above low_hz ({self.low_hz:g} Hz)", self.high_hz)])
        return self

    def components(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Frequencies (Hz), phases (rad) and the common amplitude of the components."""
        spacing_hz = max(1.0 / self.duration_s, (self.high_hz - self.low_hz) / MAX_RANDOM_COMPONENTS)
        freq_hz = np.arange(math.ceil(self.low_hz / spacing_hz), math.floor(self.high_hz / spacing_hz) + 1) * spacing_hz
        if freq_hz.size == 0:
            freq_hz = np.array([0.5 * (self.low_hz + self.high_hz)])  # a band narrower than the spacing: its centre
        phase_rad = np.random.default_rng(self.seed).uniform(0.0, 2 * np.pi, freq_hz.size)
        return freq_hz, phase_rad, self.rms * math.sqrt(2.0 / freq_hz.size)

    def values(self, tau_s: np.ndarray) -> np.ndarray:
        """The noise (offset excluded) at times ``tau_s`` from the segment start. Times on a uniform
        grid (all but the last, as sampling gives them) are evaluated in blocks as one complex matrix
        product, sin(w (t_b + j h) + phi) = Im(e^{i (w t_b + phi)} e^{i w j h}); any others directly."""
        freq_hz, phase_rad, amplitude = self.components()
        omega = 2 * np.pi * freq_hz
        tau = np.asarray(tau_s, dtype=np.float64)
        out = np.empty(tau.size)
        steps = np.diff(tau)
        uneven = np.flatnonzero(np.abs(steps - steps[0]) > 1e-6 * abs(steps[0])) if tau.size > 2 else np.array([0])
        n = tau.size if uneven.size == 0 else int(uneven[0]) + 1 if tau.size > 2 else 0
        if n > 2:
            h, block = steps[0], min(_RANDOM_BLOCK, n)
            within = np.empty((omega.size, block), dtype=np.complex128)  # e^{i w j h}, as powers of e^{i w h}
            within[:, 0] = 1.0
            within[:, 1:] = np.exp(1j * omega * h)[:, None]
            np.cumprod(within, axis=1, out=within)
            starts = np.exp(1j * (np.outer(tau[0] + np.arange(0, n, block) * h, omega) + phase_rad))
            out[:n] = amplitude * (starts @ within).imag.ravel()[:n]
        else:
            n = 0
        out[n:] = amplitude * np.sin(np.outer(tau[n:], omega) + phase_rad).sum(axis=1)
        return out

    def end_value(self, start_level: float) -> float:
        return self.resolved_offset(start_level) + float(self.values(np.array([self.duration_s]))[0])

    def _amplitude_bound(self) -> tuple[str, float, str]:
        """The largest |value| over one repetition on a grid of 1 / (20 high_hz), plus 2 % for the grid."""
        freq_hz, _, _ = self.components()
        repeat_s = min(self.duration_s, 1.0 / freq_hz[0] if freq_hz.size == 1 else 1.0 / (freq_hz[1] - freq_hz[0]))
        grid_s = np.arange(0.0, repeat_s, 1.0 / (20 * self.high_hz))
        return "rms", 1.02 * float(np.max(np.abs(self.values(grid_s)))), "peak of the noise"


class TableSegment(_Segment):
    """Linear interpolation between (time_s, value) points; the last value is held after the last point."""

    type: Literal["table"] = "table"
    duration_s: float = Field(gt=0, le=MAX_DURATION_S, description="Segment length in seconds; defaults to the last point's time.")
    points: list[tuple[float, float]] = Field(
        min_length=2,
        max_length=MAX_TABLE_POINTS,
        description=f"(time_s from the segment start, value {_UNIT_HELP}); strictly increasing times from 0; "
        f"at most {MAX_TABLE_POINTS} points over all the profile's tables.",
    )

    @model_validator(mode="before")
    @classmethod
    def _default_duration(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("duration_s") is None:
            points = data.get("points")
            if isinstance(points, (list, tuple)) and points and isinstance(points[-1], (list, tuple)) and points[-1]:
                return {**data, "duration_s": points[-1][0]}
        return data

    @field_validator("points")
    @classmethod
    def _check_times(cls, points: list[tuple[float, float]]) -> list[tuple[float, float]]:
        if points[0][0] != 0:
            raise ValueError(f"the first point must be at 0 s, not {points[0][0]:g} s")
        for index in range(1, len(points)):
            if points[index][0] <= points[index - 1][0]:
                raise ValueError(
                    f"times must be strictly increasing: point {index} at {points[index][0]:g} s is not after {points[index - 1][0]:g} s"
                )
        return points

    @model_validator(mode="after")
    def _check_duration(self) -> "TableSegment":
        last_time_s = self.points[-1][0]
        if self.duration_s < last_time_s:
            message = f"{self.duration_s:g} s is shorter than the last point's time {last_time_s:g} s"
            _raise("TableSegment", [_error("table_too_long", ("duration_s",), message, self.duration_s)])
        return self

    def end_value(self, start_level: float) -> float:
        return self.points[-1][1]

    def _peaks(self, start_level):
        index = max(range(len(self.points)), key=lambda i: abs(self.points[i][1]))
        return [(("points", index), abs(self.points[index][1]), ("|value|",))]


Segment = Annotated[
    HoldSegment | RampSegment | StepSegment | SineSegment | ChirpSegment | MultisineSegment | RandomSegment | TableSegment,
    Field(discriminator="type"),
]
_SEGMENT_TYPES = frozenset(
    model.model_fields["type"].default
    for model in (HoldSegment, RampSegment, StepSegment, SineSegment, ChirpSegment, MultisineSegment, RandomSegment, TableSegment)
)


def segment_end_values(segments: Sequence[Segment]) -> list[float]:
    """End value of each segment, chaining start levels from 0.

    Parameters
    ----------
    segments : sequence of Segment
        One channel's segments in order.

    Returns
    -------
    list of float
        ``result[i]`` is segment i's end value and segment i+1's default start level.
    """
    end_values, level = [], 0.0
    for segment in segments:
        level = segment.end_value(level)
        end_values.append(level)
    return end_values


def _start_levels(segments: Sequence[Segment]) -> list[float]:
    return [0.0, *segment_end_values(segments)[:-1]]


def _without_union_tag(error: Any) -> InitErrorDetails:
    loc = error["loc"]
    if len(loc) > 1 and loc[1] in _SEGMENT_TYPES:
        loc = (loc[0], *loc[2:])  # a segment's: (index, type, ...)
    elif loc and loc[0] in LOAD_MODELS:
        loc = loc[1:]  # the virtual load's: (model, ...)
    return _error(error["type"], loc, error["msg"], error["input"])


class Profile(_Model):
    """A programmed test: a reference and an optional set-point motion of the test article."""

    name: StoredText = Field(min_length=1, max_length=200)
    description: StoredText = Field(
        "", max_length=MAX_DESCRIPTION_CHARS, description=f"Free text, at most {MAX_DESCRIPTION_CHARS} characters."
    )
    mode: Literal["force", "open_loop"] = Field(
        "force", description="force: reference in N, closed loop; open_loop: reference is a valve command in V."
    )
    bench: StoredText | None = Field(
        None,
        min_length=1,
        max_length=200,
        description="The name of the bench configuration the profile is meant for; simulate, check and run warn on another.",
    )
    informs: list[BenchKey] = Field(
        default_factory=list,
        max_length=MAX_INFORMED_KEYS,
        description="The bench parameters an identification experiment informs, as dotted keys (e.g. valve.bandwidth_hz).",
    )
    preload_n: float = Field(
        0.0,
        ge=-MAX_FORCE_N,
        le=MAX_FORCE_N,
        description="Force in N the profile starts from, holds under the dynamic part and ends at (force mode only).",
    )
    fade_in_s: float = Field(0.0, ge=0, description="Raised-cosine fade-in of the segment signals in seconds.")
    fade_out_s: float = Field(0.0, ge=0, description="Raised-cosine fade-out of the segment signals in seconds.")
    reference: list[Segment] = Field(
        min_length=1, max_length=MAX_SEGMENTS, description=f"Force (N) or valve command (V) segments, at most {MAX_SEGMENTS}."
    )
    test_article: list[Segment] = Field(
        default_factory=list,
        max_length=MAX_SEGMENTS,
        description=f"Set-point motion of the test article in mm, at most {MAX_SEGMENTS} segments; empty holds it still at 0.",
    )
    virtual_load: VirtualLoad | None = Field(
        None, description="A load model whose force is added to the reference every tick (force mode only)."
    )

    @property
    def duration_s(self) -> float:
        """Total duration in seconds (sum of the reference segment durations)."""
        return math.fsum(segment.duration_s for segment in self.reference)

    def bench_warnings(self, bench_name: str) -> list[str]:
        """What to tell a user who runs the profile on bench ``bench_name``: that it names another."""
        if self.bench is None or self.bench == bench_name:
            return []
        return [f"“{self.name}” is meant for the bench “{self.bench}”, not “{bench_name}”"]

    @property
    def reference_unit(self) -> str:
        """Unit of the reference channel: ``"N"`` or ``"V"``."""
        return "N" if self.mode == "force" else "V"

    @field_validator("reference", "test_article", "virtual_load", mode="wrap")
    @classmethod
    def _name_fields_without_tag(cls, value: Any, handler: Any) -> Any:
        """Report ``reference.0.freq_hz`` rather than pydantic's ``reference.0.sine.freq_hz`` (and
        ``virtual_load.mass_kg`` rather than ``virtual_load.spring_damper_mass.mass_kg``)."""
        try:
            return handler(value)
        except ValidationError as exc:
            errors = [_without_union_tag(error) for error in exc.errors()]
            raise ValidationError.from_exception_data(exc.title, errors) from None

    @model_validator(mode="after")
    def _check_profile(self) -> "Profile":
        duration_s = self.duration_s
        errors = []
        if self.mode == "open_loop" and self.preload_n != 0:
            message = f"must be 0 in open_loop mode, not {self.preload_n:g} N"
            errors.append(_error("preload_in_open_loop", ("preload_n",), message, self.preload_n))
        if self.mode == "open_loop" and self.virtual_load is not None:
            message = "a virtual load needs force mode: an open_loop reference is a valve command"
            errors.append(_error("load_in_open_loop", ("virtual_load",), message, self.virtual_load.model))
        if duration_s > MAX_DURATION_S:
            message = f"total duration {duration_s:g} s exceeds the {MAX_DURATION_S:g} s limit"
            errors.append(_error("duration_exceeded", ("reference",), message, duration_s))
        if self.fade_in_s + self.fade_out_s > duration_s:
            message = f"fade_in_s + fade_out_s = {self.fade_in_s + self.fade_out_s:g} s exceeds the profile duration {duration_s:g} s"
            errors.append(_error("fade_too_long", ("fade_out_s",), message, self.fade_out_s))
        if self.test_article:
            motion_s = math.fsum(segment.duration_s for segment in self.test_article)
            if abs(motion_s - duration_s) > DURATION_TOLERANCE_S:
                message = f"duration {motion_s:g} s differs from the reference duration {duration_s:g} s"
                errors.append(_error("duration_mismatch", ("test_article",), message, motion_s))
        errors += _size_errors(self)
        if self.mode == "force":
            errors += _limit_errors("reference", self.reference, MAX_FORCE_N, "N", self.preload_n)
        else:
            errors += _limit_errors("reference", self.reference, MAX_COMMAND_V, "V", 0.0)
        errors += _limit_errors("test_article", self.test_article, MAX_POSITION_MM, "mm", 0.0)
        _raise("Profile", errors)
        return self


def _size_errors(profile: Profile) -> list[InitErrorDetails]:
    """The whole profile's table points and multisine components within their bounds."""
    segments = [*profile.reference, *profile.test_article]
    errors = []
    points = sum(len(s.points) for s in segments if isinstance(s, TableSegment))
    if points > MAX_TABLE_POINTS:
        message = f"{points} table points in all exceed the {MAX_TABLE_POINTS} limit"
        errors.append(_error("too_many_points", ("reference",), message, points))
    components = sum(len(s.components) for s in segments if isinstance(s, MultisineSegment))
    components += sum(s.components()[0].size for s in segments if isinstance(s, RandomSegment))
    if components > MAX_PROFILE_COMPONENTS:
        message = f"{components} multisine and random components in all exceed the {MAX_PROFILE_COMPONENTS} limit"
        errors.append(_error("too_many_components", ("reference",), message, components))
    return errors


def _limit_errors(channel: str, segments: Sequence[Segment], limit: float, unit: str, preload: float) -> list[InitErrorDetails]:
    errors = []
    for index, (segment, start_level) in enumerate(zip(segments, _start_levels(segments))):
        for loc, bound, terms in segment._peaks(start_level):
            if preload:
                bound, terms = bound + abs(preload), (*terms, "|preload_n|")
            if bound > limit:
                detail = f" ({' + '.join(terms)})" if len(terms) > 1 else ""
                message = f"{bound:g} {unit}{detail} exceeds the {limit:g} {unit} limit"
                errors.append(_error("limit_exceeded", (channel, index, *loc), message, bound))
    return errors
