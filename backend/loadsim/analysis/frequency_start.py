"""The estimator's frequency-domain start (issue 14): the linear model's responses fitted to the records'.

Each record's excitation (its force reference, which an open-loop record's valve command equals,
and its test-article set-point, each scaled to unit spread, summed over those that move) is the
instrument z of every response: a response y/x is measured as S_zy / S_zx, the ratio of two
:func:`~loadsim.analysis.frf.estimate_frf` estimates from z. The force noise a closed loop feeds
back moves the spool and the piston, so the plain H1 of the force against the motion it causes
is biased; z is independent of that noise. A bin counts where both coherences with z reach
:data:`MIN_COHERENCE`, weighted by sqrt(γ² / (1 - γ²)). The responses, each the linear model's
(thesis chapter 4) of one part of the bench:

- ``spool_v / command_v`` = exp(-s T/2) / S(s): the valve's dynamics (bandwidth, damping ratio),
  behind the half period T/2 by which a command held over the period lags its sample;
- ``force_n / spring deflection`` (``load_position_mm - test_position_mm``) = k_s: the spring;
- ``net piston force / piston speed`` = b + m s, the net force A_A p_A - A_B p_B - F: the viscous friction;
- ``valve flow / spool_v`` = K_q: both chambers' continuity, (A_A + A_B) v + (V_A dp_A/dt -
  V_B dp_B/dt) / β + 2 C_l (p_A - p_B) at the bench's bulk modulus and leakage, against the
  orifices' flow gain at the record's chamber-pressure levels averaged over both spool
  directions. The one-direction linear model, at the extension-steady pressures, has chamber A's
  drop at 0.70 p_S where the retraction's is 0.53 p_S, and biased an earlier start by about 10 %.

The flow gain and the supply appear in K_q only as one product (rated flow / sqrt(rated drop)
x sqrt(drop)), so the supply comes from the chamber-pressure levels: a spool dithering about null
balances each chamber's inflow and outflow, which puts p_A + p_B at p_S + p_T (the record's
second half, once the levels have settled). The log-magnitude and wrapped-phase residuals are
fitted by :func:`scipy.optimize.least_squares`, in log-ratios to the bench's values, over the
keys in :data:`FREQUENCY_KEYS`; every other key (Coulomb friction, the per-direction ratios,
bulk modulus, ...) keeps the bench's value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from loadsim.analysis.frf import FrequencyResponse, estimate_frf
from loadsim.analysis.records import Record
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig

__all__ = ["FREQUENCY_KEYS", "MIN_BINS", "MIN_COHERENCE", "RESPONSES", "SUPPLY_KEY", "FrequencyStart", "bench_value", "frequency_start"]

#: The measured responses, each with the channels it needs.
RESPONSES: dict[str, tuple[str, ...]] = {
    "spool_v / command_v": ("command_v", "spool_v"),
    "force_n / spring deflection": ("force_n", "load_position_mm", "test_position_mm"),
    "net piston force / piston speed": ("force_n", "load_position_mm", "pressure_a_mpa", "pressure_b_mpa"),
    "valve flow / spool_v": ("spool_v", "load_position_mm", "pressure_a_mpa", "pressure_b_mpa"),
}
#: The keys the linear model's responses hold, each with the response that informs it.
FREQUENCY_KEYS: dict[str, str] = {
    "valve.bandwidth_hz": "spool_v / command_v",
    "valve.damping_ratio": "spool_v / command_v",
    "spring.stiffness_n_per_mm": "force_n / spring deflection",
    "cylinder.viscous_friction_n_s_per_mm": "net piston force / piston speed",
    "valve.rated_flow_l_min": "valve flow / spool_v",
    "valve.rated_drop_mpa": "valve flow / spool_v",
}
#: Taken from the chamber-pressure levels, not from a response.
SUPPLY_KEY = "supply.pressure_mpa"
SUPPLY_CHANNELS = ("pressure_a_mpa", "pressure_b_mpa")
#: The excitations that serve as the instrument, in a record that moves them.
EXCITATIONS = ("force_ref_n", "test_setpoint_mm")
#: Welch segment (1 Hz bins) and the band searched for coherent bins, up to this share of Nyquist.
SEGMENT_S = 1.0
LOW_HZ = 1.0
TOP_OF_NYQUIST = 0.8
MIN_COHERENCE = 0.9
#: Fewest coherent bins, over all records, for a key's value to be taken from its response.
MIN_BINS = 3
#: Weight cap: a bin at coherence 0.9999 counts as much as one at 1.
MAX_WEIGHT = 100.0


@dataclass(frozen=True)
class FrequencyStart:
    """The start's values (for the keys the records inform) and a warning per key they do not."""

    values: dict[str, float]
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class _Measured:
    response: str
    w_rad_s: np.ndarray
    value: np.ndarray  # complex
    weight: np.ndarray
    levels_mpa: tuple[float, float]  # the record's chamber-pressure levels (p_A, p_B), for the flow


def _instrument(record: Record) -> np.ndarray | None:
    """The record's excitations, each scaled to unit spread, summed; None when none moves."""
    moving = [values / np.std(values) for values in map(record.channel, EXCITATIONS) if np.isfinite(values).all() and np.ptp(values) > 0]
    return np.sum(moving, axis=0) if moving else None


def _levels_mpa(record: Record) -> tuple[float, float]:
    half = len(record) // 2
    return tuple(float(np.mean(record.channel(name)[half:])) for name in SUPPLY_CHANNELS)


def _measure(bench: BenchConfig, record: Record, z: np.ndarray, response: str) -> _Measured:
    """One response of one record as S_zy / S_zx, its coherence the lower of the two; ConfigError
    when the record is too short or lacks a channel."""
    period_s = record.period_s
    band = (LOW_HZ, TOP_OF_NYQUIST * 0.5 / period_s)

    def frf(values: np.ndarray) -> FrequencyResponse:
        return estimate_frf(z, values, period_s, band_hz=band, segment_s=SEGMENT_S)

    for name in RESPONSES[response]:
        if not np.isfinite(record.channel(name)).all():
            raise ConfigError(f"no complete {name}")
    c = record.channel
    levels = (math.nan, math.nan)
    if response == "spool_v / command_v":
        x, y = frf(c("command_v")), frf(c("spool_v"))
        value = y.response / x.response
    elif response == "force_n / spring deflection":
        x, y = frf(c("load_position_mm") - c("test_position_mm")), frf(c("force_n"))
        value = y.response / x.response
    elif response == "net piston force / piston speed":
        x, y = (
            frf(c("load_position_mm")),
            frf(bench.area_a_mm2 * c("pressure_a_mpa") - bench.area_b_mm2 * c("pressure_b_mpa") - c("force_n")),
        )
        value = y.response / (2j * np.pi * x.freq_hz * x.response)
    else:
        x, y, p_a, p_b = frf(c("spool_v")), frf(c("load_position_mm")), frf(c("pressure_a_mpa")), frf(c("pressure_b_mpa"))
        s = 2j * np.pi * x.freq_hz
        flow = (
            (bench.area_a_mm2 + bench.area_b_mm2) * s * y.response
            + s * (bench.volume_a0_mm3 * p_a.response - bench.volume_b0_mm3 * p_b.response) / bench.fluid.bulk_modulus_mpa
            + 2 * bench.cylinder.leakage_mm3_s_per_mpa * (p_a.response - p_b.response)
        )
        value, levels = flow / x.response, _levels_mpa(record)
    coherence = np.minimum(x.coherence, y.coherence)
    keep = coherence >= MIN_COHERENCE
    weight = np.minimum(np.sqrt(coherence[keep] / np.maximum(1 - coherence[keep], 1e-12)), MAX_WEIGHT)
    return _Measured(response, 2 * np.pi * x.freq_hz[keep], value[keep], weight, levels)


def _model(bench: BenchConfig, m: _Measured) -> np.ndarray:
    """The linear model's value of ``m``'s response at its bins."""
    s = 1j * m.w_rad_s
    if m.response == "spool_v / command_v":
        return np.exp(-s * bench.controller.period_s / 2) / np.polyval(bench.spool_den, s)
    if m.response == "force_n / spring deflection":
        return np.full_like(s, bench.spring_stiffness_n_per_mm)
    if m.response == "net piston force / piston speed":
        return bench.cylinder.viscous_friction_n_s_per_mm + bench.moving_mass_t * s
    return np.full_like(s, _flow_gain_mm3_s_v(bench, *m.levels_mpa))


def _flow_gain_mm3_s_v(bench: BenchConfig, p_a: float, p_b: float) -> float:
    """Both metering edges' flow per volt of spool at chamber pressures (p_A, p_B), the mean of
    extension (supply to A, B to tank) and retraction: a zero-mean spool's first harmonic."""
    ps, pt, v = bench.supply.pressure_mpa, bench.supply.tank_pressure_mpa, bench.valve

    def root(drop_mpa: float) -> float:
        return math.sqrt(max(drop_mpa, 0.0))

    extension = v.flow_ratio_extension * (root(ps - p_a) + root(p_b - pt))
    retraction = v.flow_ratio_retraction * (root(p_a - pt) + root(ps - p_b))
    return bench.flow_gain_mm3_s_v_sqrt_mpa * (extension + retraction) / 2


def _candidate(bench: BenchConfig, values: dict[str, float]) -> BenchConfig:
    """``bench`` with the dotted keys set (unvalidated: the model's arithmetic only reads them)."""
    sections: dict[str, dict[str, float]] = {}
    for key, value in values.items():
        section, name = key.split(".")
        sections.setdefault(section, {})[name] = value
    return bench.model_copy(update={section: getattr(bench, section).model_copy(update=u) for section, u in sections.items()})


def frequency_start(bench: BenchConfig, records: Sequence[Record], keys: Sequence[str]) -> FrequencyStart:
    """Values of those ``keys`` that the linear model holds, fitted to the records' measured
    responses, and a warning for each such key the records do not inform (too short, no
    excitation, too few coherent bins)."""
    wanted = [key for key in keys if key in FREQUENCY_KEYS]
    warnings: list[str] = []
    if "valve.rated_flow_l_min" in wanted and "valve.rated_drop_mpa" in wanted:
        wanted.remove("valve.rated_drop_mpa")
        warnings.append(
            "valve.rated_drop_mpa keeps the bench's value in the frequency-domain start: the flow response holds rated flow / sqrt(rated drop) only"
        )
    values: dict[str, float] = {}
    if SUPPLY_KEY in keys:
        levels = [sum(_levels_mpa(r)) for r in records if all(np.isfinite(r.channel(name)).all() for name in SUPPLY_CHANNELS)]
        supply_mpa = float(np.median(levels)) - bench.supply.tank_pressure_mpa if levels else math.nan
        if supply_mpa > 0:
            values[SUPPLY_KEY] = supply_mpa
        else:
            reason = (
                "no record has both chamber pressures"
                if not levels
                else f"the chamber-pressure levels sum to {supply_mpa:.3g} MPa above the tank"
            )
            warnings.append(f"{SUPPLY_KEY} keeps the bench's value in the frequency-domain start: {reason}")
    if not wanted:
        return FrequencyStart(values, warnings)
    measured: list[_Measured] = []
    why: dict[str, list[str]] = {}
    responses = list(dict.fromkeys(FREQUENCY_KEYS[key] for key in wanted))  # in order: the fit is the same in every process
    for i, record in enumerate(records):
        z = _instrument(record)
        if z is None:
            for response in responses:
                why.setdefault(response, []).append(f"record {i + 1} has no excitation ({' and '.join(EXCITATIONS)} constant)")
            continue
        for response in responses:
            try:
                measured.append(_measure(bench, record, z, response))
            except ConfigError as exc:
                why.setdefault(response, []).append(f"record {i + 1}: {exc}")
    bins = {response: sum(m.w_rad_s.size for m in measured if m.response == response) for response in RESPONSES}
    fitted = [key for key in wanted if bins[FREQUENCY_KEYS[key]] >= MIN_BINS]
    unfitted = []
    for key in wanted:
        if key not in fitted:
            response = FREQUENCY_KEYS[key]
            reasons = why.get(response, []) + [f"{bins[response]} bins at coherence >= {MIN_COHERENCE:g} in all, {MIN_BINS} needed"]
            unfitted.append(f"{key} ({response}: {'; '.join(reasons)})")
    if not fitted and not values:
        return FrequencyStart(
            {}, [*warnings, f"the frequency-domain start was not used, the fit starts from the bench: {', '.join(unfitted)}"]
        )
    warnings += [f"{what} keeps the bench's value in the frequency-domain start" for what in unfitted]
    if not fitted:
        return FrequencyStart(values, warnings)
    used = [m for m in measured if any(FREQUENCY_KEYS[key] == m.response for key in fitted)]
    initial = np.array([bench_value(bench, key) for key in fitted])
    fixed = dict(values)

    def residuals(theta: np.ndarray) -> np.ndarray:
        candidate = _candidate(bench, {**fixed, **dict(zip(fitted, initial * np.exp(theta)))})
        out = []
        for m in used:
            ratio = _model(candidate, m) / m.value
            out += [m.weight * np.log(np.abs(ratio)), m.weight * np.angle(ratio)]
        return np.concatenate(out)

    fit = least_squares(residuals, np.zeros(len(fitted)), x_scale=1.0)
    values.update({key: float(value) for key, value in zip(fitted, initial * np.exp(fit.x))})
    return FrequencyStart(values, warnings)


def bench_value(bench: BenchConfig, key: str) -> float:
    """The bench's value of dotted ``key`` (``section.name``, as ``--set`` takes it)."""
    section, name = key.split(".")
    return getattr(getattr(bench, section), name)
