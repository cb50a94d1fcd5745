"""Model validation: records a fit did not use, replayed through a bench model, their residuals
held against a band per channel, and their frequency responses set beside the model's.

A record is replayed through a noise-free copy of the bench (its measured test-article motion
and its reference, closed loop, or its valve command, open loop; see
:func:`loadsim.analysis.predict.replay`), so a residual is the bench's own sensor noise plus
whatever the model gets wrong. The default bands are the thesis's open-loop ones (section 3.2:
piston position within 1 mm, spool within 0.14 V, load pressure within 0.015 MPa rms) and, in
closed loop, the force and the piston position each within a tenth of its recorded swing (rms,
the force's swing read on its reference); each is widened where the bench's own noise alone would exceed it, so that a
perfect model passes with the sensors the bench has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from loadsim.analysis.frf import FrequencyResponse, estimate_frf
from loadsim.analysis.predict import replay
from loadsim.analysis.records import Record
from loadsim.analysis.tracking import linear_tracking
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.sensors import sensor_params

__all__ = [
    "LOAD_PRESSURE",
    "NOISE_PEAK_FACTOR",
    "NOISE_RMS_FACTOR",
    "Band",
    "Check",
    "Validation",
    "default_bands",
    "load_pressure_mpa",
    "validate",
]

Mode = Literal["closed", "open"]
Statistic = Literal["rms", "max_abs"]

#: The load pressure p_A - (A_B / A_A) p_B, a derived channel the open-loop bands judge.
LOAD_PRESSURE = "load_pressure_mpa"
#: A band is at least this many standard deviations of the residual the sensor noise alone
#: leaves: for an rms band, and for a peak band (about one sample in 10^9 beyond 6 sigma).
NOISE_RMS_FACTOR = 1.5
NOISE_PEAK_FACTOR = 6.0
#: A closed-loop band as a fraction of the channel's recorded rms swing about its mean.
SWING_FRACTION = 0.1

_UNITS = {"force_n": "N", "spool_v": "V", "load_position_mm": "mm", LOAD_PRESSURE: "MPa", "pressure_a_mpa": "MPa", "pressure_b_mpa": "MPa"}


@dataclass(frozen=True)
class Band:
    """A limit on one residual statistic of one channel, and where the limit comes from."""

    channel: str
    statistic: Statistic
    limit: float
    source: str

    @property
    def unit(self) -> str:
        return _UNITS.get(self.channel, "")


@dataclass(frozen=True)
class Check:
    """A band held against a record's residual."""

    band: Band
    value: float

    @property
    def passed(self) -> bool:
        return bool(self.value <= self.band.limit)

    def as_dict(self) -> dict:
        b = self.band
        return {
            "channel": b.channel,
            "statistic": b.statistic,
            "value": self.value,
            "limit": b.limit,
            "unit": b.unit,
            "source": b.source,
            "passed": self.passed,
        }


@dataclass(frozen=True)
class Validation:
    """One record's validation: its checks, the model's replay and the frequency responses of
    ``frf_channels`` (measured, the nonlinear model's, and the linear model's for force
    tracking; None where the record does not excite a band to estimate)."""

    name: str
    mode: Mode
    checks: tuple[Check, ...]
    record: Record
    model: Record
    frf_channels: tuple[str, str]  # (input, output)
    measured_frf: FrequencyResponse | None
    model_frf: FrequencyResponse | None
    linear_frf: FrequencyResponse | None

    @property
    def passed(self) -> bool:
        return all(check.passed for check in self.checks)

    @property
    def failed_channels(self) -> list[str]:
        return [check.band.channel for check in self.checks if not check.passed]

    def as_dict(self) -> dict:
        return {"record": self.name, "mode": self.mode, "passed": self.passed, "checks": [c.as_dict() for c in self.checks]}


def load_pressure_mpa(record: Record, bench: BenchConfig) -> np.ndarray:
    """p_A - (A_B / A_A) p_B of a record, MPa."""
    return record.channel("pressure_a_mpa") - bench.area_ratio * record.channel("pressure_b_mpa")


def _noise_std(bench: BenchConfig, channel: str) -> float:
    """Standard deviation of the residual a channel's measurement alone leaves on this bench:
    the record's noise and the quantisation of the record and of the (noise-free) model."""
    if channel == LOAD_PRESSURE:
        return math.hypot(_noise_std(bench, "pressure_a_mpa"), bench.area_ratio * _noise_std(bench, "pressure_b_mpa"))
    sp = sensor_params(bench)
    noise, lsb = {
        "force_n": (sp.force_noise_std_n, sp.force_lsb_n),
        "spool_v": (sp.spool_noise_std_v, sp.spool_lsb_v),
        "load_position_mm": (0.0, sp.load_lsb_mm),
        "pressure_a_mpa": (sp.pressure_noise_std_mpa, sp.pressure_lsb_mpa),
        "pressure_b_mpa": (sp.pressure_noise_std_mpa, sp.pressure_lsb_mpa),
    }[channel]
    return math.hypot(noise, lsb / math.sqrt(6.0))  # two roundings, each lsb / sqrt(12)


def _band(bench: BenchConfig, channel: str, statistic: Statistic, limit: float, source: str) -> Band:
    """The band, widened to what the bench's noise alone would leave."""
    floor = (NOISE_RMS_FACTOR if statistic == "rms" else NOISE_PEAK_FACTOR) * _noise_std(bench, channel)
    if floor > limit:
        return Band(channel, statistic, floor, f"{source}, widened to the bench's sensor noise ({floor:.3g})")
    return Band(channel, statistic, limit, source)


def default_bands(bench: BenchConfig, record: Record, mode: Mode) -> list[Band]:
    """The bands a record is judged by unless others are given (see the module's docstring)."""
    if mode == "open":
        thesis = "thesis 3.2 open-loop validation"
        return [
            _band(bench, "load_position_mm", "max_abs", 1.0, thesis),
            _band(bench, "spool_v", "max_abs", 0.14, thesis),
            _band(bench, LOAD_PRESSURE, "rms", 0.015, thesis),
        ]
    swing = f"{SWING_FRACTION:g} of the recorded swing (rms about the mean)"
    return [
        _band(bench, "force_n", "rms", SWING_FRACTION * _swing(record.channel("force_ref_n")), swing),
        _band(bench, "load_position_mm", "rms", SWING_FRACTION * _swing(record.channel("load_position_mm")), swing),
    ]


def _swing(values: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean((values - np.nanmean(values)) ** 2)))


def _channel(record: Record, bench: BenchConfig, name: str) -> np.ndarray:
    return load_pressure_mpa(record, bench) if name == LOAD_PRESSURE else record.channel(name)


def _statistic(error: np.ndarray, statistic: Statistic) -> float:
    if np.isnan(error).all():
        return math.nan
    return float(np.sqrt(np.nanmean(error**2)) if statistic == "rms" else np.nanmax(np.abs(error)))


def _frf_channels(record: Record, mode: Mode) -> tuple[str, str]:
    """What the frequency response is of: piston speed over valve command (open loop); force over
    its reference, or over the test article's motion where the reference does not move (closed)."""
    if mode == "open":
        return "command_v", "load_velocity_mm_s"
    reference = record.channel("force_ref_n")
    return ("force_ref_n" if np.nanmax(reference) > np.nanmin(reference) else "test_position_mm"), "force_n"


def _frf(record: Record, channels: tuple[str, str]) -> FrequencyResponse | None:
    try:
        return estimate_frf(record.channel(channels[0]), record.channel(channels[1]), record.period_s)
    except ConfigError:
        return None  # nothing excited: no band to estimate


def validate(bench: BenchConfig, record: Record, name: str, mode: Mode = "closed", bands: list[Band] | None = None) -> Validation:
    """Replay ``record`` through ``bench`` (noise-free) and hold its residuals against ``bands``
    (default: :func:`default_bands`). Raises ConfigError for a record of another period, or one
    that lacks a channel a band or the replay needs."""
    if not math.isclose(record.period_s, bench.controller.period_s, rel_tol=1e-6):
        raise ConfigError(
            f"{name}: recorded every {record.period_s * 1e3:g} ms, the bench runs every {bench.controller.period_s * 1e3:g} ms"
        )
    bands = default_bands(bench, record, mode) if bands is None else bands
    model, _ = replay(bench.without_sensor_noise(), record, open_loop=mode == "open")
    checks = []
    for band in bands:
        value = _statistic(_channel(record, bench, band.channel) - _channel(model, bench, band.channel), band.statistic)
        if math.isnan(value):
            raise ConfigError(f"{name}: the record has no {band.channel} samples for its band")
        checks.append(Check(band, value))
    channels = _frf_channels(record, mode)
    measured = _frf(record, channels)
    linear = None
    if measured is not None and channels[0] == "force_ref_n" and bench.spring.coupled:
        linear = FrequencyResponse(measured.freq_hz, linear_tracking(bench, measured.freq_hz), np.ones_like(measured.freq_hz))
    return Validation(name, mode, tuple(checks), record, model, channels, measured, _frf(model, channels), linear)
