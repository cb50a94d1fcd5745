"""Valve saturation limits, load loci and the feasibility check of a profile (thesis chapter 2).

At full opening the valve bounds the piston speed as a function of the actuator force
``F_a = A_A p_A - A_B p_B``. From the steady orifice equations (equal flow ratios on the two
open edges; derived here, with the erratum of eqs. 2.2-2.3 corrected and the tank kept):

    extension:  v <= g / (A_A sqrt(1 + a^3)) * sqrt(p_s - a p_t - F_a / A_A)
    retraction: |v| <= g / (A_A sqrt(1 + a^3)) * sqrt(a p_s - p_t + F_a / A_A)

with ``g = K_v * max command`` (times the valve's flow ratio of the direction) and
``a = A_B / A_A``. The check includes friction and inertia: the actuator must deliver
``F_a = F + b_p v_p + F_c tanh(v_p / v_s) + m_p a_p`` where F is the spring force the profile
asks for and ``v_p = dF/dt / k_s + v_d`` (eqs. 2.4-2.7, with the plant's Coulomb friction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.numerics import COULOMB_SPEED_MM_S
from loadsim.profiles import Profile, sample_profile

__all__ = [
    "FRICTION_AND_INERTIA_INCLUDED",
    "speed_limits_mm_s",
    "saturation_curves",
    "Violation",
    "Feasibility",
    "check_load_clamp",
    "check_locus",
    "check_piston_locus",
    "check_profile",
    "LOCUS_SECTIONS",
    "loaded_test_velocity_mm_s",
    "loading_limits",
    "profile_locus",
]

#: The check counts the force that friction and the piston's inertia take from the actuator.
FRICTION_AND_INERTIA_INCLUDED = True
#: Margins are reported as a fraction of the limit speed, floored here: -1 means the profile
#: asks for twice the available speed, or for a force the actuator cannot hold at all.
MIN_REPORTED_MARGIN = -1.0


def _speed_scale_mm_s(bench: BenchConfig) -> float:
    a = bench.area_ratio
    return bench.full_open_conductance_mm3_s_sqrt_mpa / (bench.area_a_mm2 * math.sqrt(1 + a**3))


def speed_limits_mm_s(bench: BenchConfig, actuator_force_n) -> tuple[np.ndarray, np.ndarray]:
    """Highest extension and retraction speeds (both >= 0) at the given actuator forces."""
    a = bench.area_ratio
    ps, pt = bench.supply.pressure_mpa, bench.supply.tank_pressure_mpa
    load_mpa = np.asarray(actuator_force_n, dtype=float) / bench.area_a_mm2
    scale = _speed_scale_mm_s(bench)
    extension = scale * bench.valve.flow_ratio_extension * np.sqrt(np.clip(ps - a * pt - load_mpa, 0.0, None))
    retraction = scale * bench.valve.flow_ratio_retraction * np.sqrt(np.clip(a * ps - pt + load_mpa, 0.0, None))
    return extension, retraction


def saturation_curves(bench: BenchConfig, points: int = 201) -> dict[str, list[float]]:
    """Both saturation curves over the actuator's whole static force range, for plotting."""
    a = bench.area_ratio
    ps, pt = bench.supply.pressure_mpa, bench.supply.tank_pressure_mpa
    force = np.linspace(-(a * ps - pt) * bench.area_a_mm2, (ps - a * pt) * bench.area_a_mm2, points)
    extension, retraction = speed_limits_mm_s(bench, force)
    return {
        "force_n": force.tolist(),
        "extension_speed_mm_s": extension.tolist(),
        "retraction_speed_mm_s": (-retraction).tolist(),
    }


@dataclass(frozen=True)
class Violation:
    """One interval where the profile asks for more speed than the valve gives."""

    start_s: float
    end_s: float
    worst_force_n: float
    required_speed_mm_s: float
    limit_speed_mm_s: float  # signed like the required speed
    direction: str

    def as_dict(self) -> dict[str, float | str]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Feasibility:
    """Result of a feasibility check; the arrays are the load locus sample by sample."""

    feasible: bool
    min_margin: float
    margin_fraction: float
    violations: list[Violation]
    time_s: np.ndarray = field(repr=False)
    force_n: np.ndarray = field(repr=False)
    speed_mm_s: np.ndarray = field(repr=False)
    margin: np.ndarray = field(repr=False)

    def summary(self) -> dict:
        """The JSON contract of ``loadsim check``."""
        return {
            "feasible": self.feasible,
            "min_margin": self.min_margin,
            "margin_fraction": self.margin_fraction,
            "friction_and_inertia_included": FRICTION_AND_INERTIA_INCLUDED,
            "violations": [v.as_dict() for v in self.violations],
        }


def _margins(bench: BenchConfig, speed_mm_s: np.ndarray, actuator_force_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Margin 1 - |v|/v_limit per sample (floored), and the signed limit speed."""
    extension, retraction = speed_limits_mm_s(bench, actuator_force_n)
    limit = np.where(speed_mm_s >= 0, extension, -retraction)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = np.where(limit != 0, 1.0 - np.abs(speed_mm_s) / np.abs(limit), MIN_REPORTED_MARGIN)
    return np.maximum(margin, MIN_REPORTED_MARGIN), limit


def _friction_n(bench: BenchConfig, speed_mm_s: np.ndarray) -> np.ndarray:
    """The piston's friction at ``speed_mm_s``, viscous and Coulomb, as the plant has it."""
    c = bench.cylinder
    friction = c.viscous_friction_n_s_per_mm * speed_mm_s
    if c.coulomb_friction_n > 0:
        friction = friction + c.coulomb_friction_n * np.tanh(speed_mm_s / COULOMB_SPEED_MM_S)
    return friction


def _actuator_force_n(bench: BenchConfig, force_n: np.ndarray, speed_mm_s: np.ndarray, period_s: float) -> np.ndarray:
    accel = np.gradient(speed_mm_s, period_s) if speed_mm_s.size > 1 else np.zeros_like(speed_mm_s)
    return force_n + _friction_n(bench, speed_mm_s) + bench.moving_mass_t * accel


def check_locus(
    bench: BenchConfig,
    time_s: np.ndarray,
    force_n: np.ndarray,
    test_velocity_mm_s: np.ndarray,
    margin_fraction: float = 0.0,
) -> Feasibility:
    """Check a sampled load locus: spring force F(t) and test-article speed v_d(t)."""
    period_s = _period_s(bench, time_s)
    force_rate = np.gradient(force_n, period_s) if force_n.size > 1 else np.zeros_like(force_n)
    return check_piston_locus(bench, time_s, force_n, force_rate / bench.spring_stiffness_n_per_mm + test_velocity_mm_s, margin_fraction)


def _period_s(bench: BenchConfig, time_s: np.ndarray) -> float:
    return float(time_s[1] - time_s[0]) if time_s.size > 1 else bench.controller.period_s


def check_piston_locus(
    bench: BenchConfig, time_s: np.ndarray, force_n: np.ndarray, piston_speed_mm_s: np.ndarray, margin_fraction: float = 0.0
) -> Feasibility:
    """Check a sampled load locus given as the spring force F(t) and the load piston's speed v_p(t)."""
    speed = piston_speed_mm_s
    if not bench.spring.coupled:
        raise ConfigError("spring.coupled is false: a free piston applies no force to check")
    if not 0.0 <= margin_fraction < 1.0:
        raise ConfigError(f"margin fraction {margin_fraction} must be in [0, 1)")
    period_s = _period_s(bench, time_s)
    margin, limit = _margins(bench, speed, _actuator_force_n(bench, force_n, speed, period_s))
    bad = margin < margin_fraction
    violations = []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.astype(np.int8), [0]))))
    for start, stop in zip(edges[::2], edges[1::2]):
        worst = start + int(np.argmin(margin[start:stop]))
        violations.append(
            Violation(
                start_s=float(time_s[start]),
                end_s=float(time_s[stop - 1]),
                worst_force_n=float(force_n[worst]),
                required_speed_mm_s=float(speed[worst]),
                limit_speed_mm_s=float(limit[worst]),
                direction="extension" if speed[worst] >= 0 else "retraction",
            )
        )
    return Feasibility(
        feasible=not violations,
        min_margin=float(margin.min()),
        margin_fraction=margin_fraction,
        violations=violations,
        time_s=time_s,
        force_n=force_n,
        speed_mm_s=speed,
        margin=margin,
    )


def loaded_test_velocity_mm_s(bench: BenchConfig, force_n: np.ndarray, setpoint_mm: np.ndarray, period_s: float) -> np.ndarray:
    """Test-article speed under load: its set-point motion plus the yield the force causes.

    A compliant article is the servo ``m x'' = k (x_sp - x) + c (x_sp' - x') + F``; its linear
    response is computed from rest by a bilinear discretisation. An active article's speed
    is its law's, rate limit included (:func:`loadsim.physics.article.loaded_speed_mm_s`). A
    rigid article follows its set-point.
    """
    if bench.test_article.model == "rigid" or not bench.spring.coupled:
        return np.gradient(setpoint_mm, period_s) if setpoint_mm.size > 1 else np.zeros_like(setpoint_mm)
    if bench.test_article.model == "active":
        from loadsim.physics.article import loaded_speed_mm_s  # compiled: loaded only for an active article

        return loaded_speed_mm_s(bench, force_n, setpoint_mm, period_s)
    art = bench.test_article
    m, c, k = art.mass_kg * 1e-3, art.damping_n_s_per_mm, art.stiffness_n_per_mm
    den = [m, c, k]
    from scipy import signal  # here, not at the top: checking a profile is on the prediction path

    speed = np.zeros_like(force_n)
    for num, drive in (([c, k, 0.0], setpoint_mm), ([1.0, 0.0], force_n)):
        b, a, _ = signal.cont2discrete((num, den), period_s, method="bilinear")
        speed += signal.lfilter(np.ravel(b), np.ravel(a), drive - drive[0])
    return speed


def check_profile(bench: BenchConfig, profile: Profile, margin_fraction: float = 0.0) -> Feasibility:
    """Feasibility of a force profile on this bench, with the test article's own motion.

    A profile with a virtual load is checked along the motion the load makes
    (:func:`loadsim.analysis.load_check.check_with_load`), not here: ValueError.
    """
    return check_locus(bench, *profile_locus(bench, profile), margin_fraction)


#: The bench keys a profile's locus (:func:`profile_locus`) depends on: those in these sections, and ``spring.coupled``.
LOCUS_SECTIONS = ("controller", "interlocks", "test_article")


def profile_locus(bench: BenchConfig, profile: Profile) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The load locus :func:`check_profile` checks: time, force reference and the test article's
    loaded speed. It depends on the bench only through
    the keys of :data:`LOCUS_SECTIONS` and ``spring.coupled``."""
    if profile.mode != "force":
        raise ConfigError("an open_loop profile commands the valve directly: there is no force locus to check")
    if profile.virtual_load is not None:
        raise ValueError("a virtual-load profile is checked along its loaded motion: loadsim.analysis.load_check.check_with_load")
    period_s = bench.controller.period_s
    samples = sample_profile(profile, period_s)
    return samples.time_s, samples.reference, loaded_test_velocity_mm_s(bench, samples.reference, samples.test_position_mm, period_s)


def check_load_clamp(profile: Profile, force_limit_n: float) -> None:
    """ConfigError naming ``profile.virtual_load.max_force_n`` unless the clamp lies below ``force_limit_n``."""
    load = profile.virtual_load
    if load is not None and load.max_force_n >= force_limit_n:
        raise ConfigError(
            f"profile.virtual_load.max_force_n: {load.max_force_n:g} N must be below the force interlock limit {force_limit_n:g} N"
        )


def _sine_min_margin(bench: BenchConfig, amplitude_n: float, freq_hz: float, test_speed_mm_s: float) -> float:
    """Worst margin over one period of a force sine, the test article at +V and at -V."""
    theta = np.linspace(0.0, 2 * math.pi, 721)
    w = 2 * math.pi * freq_hz
    ks = bench.spring_stiffness_n_per_mm
    force = amplitude_n * np.sin(theta)
    accel = -amplitude_n * w * w * np.sin(theta) / ks
    worst = math.inf
    for v_d in (test_speed_mm_s, -test_speed_mm_s):
        speed = amplitude_n * w * np.cos(theta) / ks + v_d
        actuator = force + _friction_n(bench, speed) + bench.moving_mass_t * accel
        worst = min(worst, float(_margins(bench, speed, actuator)[0].min()))
    return worst


def loading_limits(bench: BenchConfig, amplitudes_n: list[float], test_speed_mm_s: float = 0.0) -> list[dict[str, float]]:
    """Highest sine frequency per force amplitude with the test article at a constant +-V.

    The worse direction of the test article's motion counts (thesis tables 2-2 and 2-3,
    computed from the model rather than read off a plot). 0 Hz means not even a slow sine
    fits: the amplitude or the test speed is beyond the bench.
    """
    if not bench.spring.coupled:
        raise ConfigError("spring.coupled is false: a free piston has no loading limits")
    from scipy.optimize import brentq

    limits = []
    for amplitude in amplitudes_n:
        if not (math.isfinite(amplitude) and amplitude > 0):
            raise ConfigError(f"amplitude {amplitude} N must be a positive number")
        low = 1e-6
        if _sine_min_margin(bench, amplitude, low, test_speed_mm_s) < 0:
            limits.append({"amplitude_n": amplitude, "max_frequency_hz": 0.0})
            continue
        high = 1.0
        while _sine_min_margin(bench, amplitude, high, test_speed_mm_s) >= 0:
            high *= 2
        freq = brentq(lambda f, a=amplitude: _sine_min_margin(bench, a, f, test_speed_mm_s), low, high, xtol=1e-6)
        limits.append({"amplitude_n": amplitude, "max_frequency_hz": freq})
    return limits
