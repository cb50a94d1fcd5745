"""The nonlinear plant: valve, chambers, piston, spring pack and test article, compiled.

One pure derivative function over a frozen parameter tuple, and a fixed-step RK4 integrator
that advances it by one control period in sub-steps. A first-order spool lag under the
held command is integrated exactly; a second-order spool (``valve.order`` 2) by RK4 beside
the rest, with omega_n h <= 1. The sub-step is sized by the hydraulic mode alone
(:mod:`loadsim.physics.numerics`); where the piston meets an end stop or a wide-open valve
feeds a small chamber (a stiff real pole), a sub-step splits itself into as many equal RK4
micro-steps as that needs. The offline simulator and the real-time worker both call :func:`step`; it is compiled with numba
and one 1 ms step costs well under a microsecond.

State vector (working units mm, N, MPa, s, t), indices as module constants:
``X_V`` spool [V], ``P_A``/``P_B`` chamber pressures [MPa], ``X_P``/``V_P`` piston position and
speed [mm, mm/s] (x_p = 0 at mid-stroke), ``X_D``/``V_D`` test-article position and speed,
``V_V`` the spool's speed [V/s] (0 for a first-order spool).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from loadsim.compiled import njit
from loadsim.errors import ConfigError
from loadsim.physics.article import ACTIVE, COMPLIANT, MODELS, RIGID, active_speed_mm_s
from loadsim.physics.bench import BenchConfig
from loadsim.physics.numerics import (
    COULOMB_SPEED_MM_S,
    END_STOP_STIFFNESS_N_PER_MM,
    MAX_MODE_OMEGA_H,
    end_stop_rad_s,
    fewest_substeps,
    hydraulic_mode_rad_s,
)

__all__ = [
    "PlantParams",
    "plant_params",
    "laminar_drop_mpa",
    "STATE_SIZE",
    "X_V",
    "P_A",
    "P_B",
    "X_P",
    "V_P",
    "X_D",
    "V_D",
    "V_V",
    "derivative",
    "step",
    "new_workspace",
    "initial_state",
    "spring_force_n",
    "simulate_open_loop",
]

X_V, P_A, P_B, X_P, V_P, X_D, V_D, V_V = range(8)
STATE_SIZE = 8

#: Damping ratio of the end-stop contact (its stiffness: numerics.END_STOP_STIFFNESS_N_PER_MM).
END_STOP_DAMPING_RATIO = 0.7
#: Chamber volumes never shrink below this fraction of their mid-stroke value (numerics).
MIN_VOLUME_FRACTION = 0.01
#: Largest |lambda h| of a micro-step for the stiffest chamber (RK4 is stable to 2.78 on the real axis).
STIFF_CHAMBER_LAMBDA_H = 2.0
#: The default laminar band puts the stiffest chamber pole (fully open, dead volume) at this rate:
#: a 50 us time constant, far above the loop's dynamics.
STIFFEST_CHAMBER_1_S = 2.0e4
#: The laminar band is never narrower than this.
MIN_LAMINAR_DROP_MPA = 0.05
#: How far the piston's speed may move within a sub-step, in multiples of (the largest
#: acceleration seen at its start and over the sub-step before) x (the sub-step): the Coulomb
#: friction's pole is bounded at the least speed within that reach.
FRICTION_REACH_FACTOR = 2.0
#: Beyond this many v_s from standstill the friction's pole, sech^2 of it, is nil (< 1e-16).
_FRICTION_FLAT_SPEEDS = 20.0


class PlantParams(NamedTuple):
    """Everything the derivative needs, in working units; build it with :func:`plant_params`."""

    area_a_mm2: float
    area_b_mm2: float
    volume_a0_mm3: float
    volume_b0_mm3: float
    flow_gain: float  # K_v [mm^3/(s V sqrt(MPa))]
    flow_ratio_extension: float  # K_v's factor with the spool at or above null
    flow_ratio_retraction: float  # ... and below null
    spool_time_constant_s: float
    spool_order: int  # 1 first-order lag, 2 second-order mode
    spool_omega_rad_s: float  # w_n of a second-order spool
    spool_damping_ratio: float
    max_command_v: float
    supply_mpa: float
    tank_mpa: float
    laminar_drop_mpa: float
    bulk_modulus_mpa: float
    inverse_mass_1_t: float
    friction_n_s_per_mm: float
    coulomb_friction_n: float
    leakage_mm3_s_per_mpa: float  # across the piston
    spring_n_per_mm: float  # 0 for a free piston
    half_stroke_mm: float
    stop_stiffness_n_per_mm: float
    stop_damping_n_s_per_mm: float
    stop_rate_rad_s: float  # the moving mass on the end-stop contact
    article: int  # the test article's model: article.RIGID, COMPLIANT or ACTIVE
    article_stiffness_n_per_mm: float
    article_damping_n_s_per_mm: float
    inverse_article_mass_1_t: float
    article_gain_1_s: float  # an active article's position gain, feedforward, rate limit and compliance
    article_feedforward: float
    article_rate_limit_mm_s: float
    article_compliance_mm_per_n: float
    chamber_rate_mm3_per_s_v: float  # beta K_v r_max / sqrt(dp_l): a chamber pole's bound is this |x_v| / V ...
    leakage_rate_mm3_per_s: float  # ... plus beta C / V
    friction_pole_1_s: float  # F_c / (v_s m): the Coulomb friction's stiffest pole, at standstill


def _smallest_chamber_mm3(bench: BenchConfig) -> float:
    return max(
        min(bench.area_a_mm2, bench.area_b_mm2) * bench.cylinder.dead_length_mm,
        MIN_VOLUME_FRACTION * min(bench.volume_a0_mm3, bench.volume_b0_mm3),
    )


def _widest_ratio(bench: BenchConfig) -> float:
    """The larger of the valve's two flow ratios: the direction of the stiffest chamber pole."""
    return max(bench.valve.flow_ratio_extension, bench.valve.flow_ratio_retraction)


def laminar_drop_mpa(bench: BenchConfig) -> float:
    """The orifice's laminar band: as configured, or the one that puts the stiffest chamber
    pole at :data:`STIFFEST_CHAMBER_1_S` (never below :data:`MIN_LAMINAR_DROP_MPA`).

    Inside the band a fully open orifice acts as the conductance g/sqrt(dp_l); feeding the
    smallest chamber (its dead volume, at the end of the stroke) it is a real pole at
    -beta g / (V sqrt(dp_l)). It is a property of the model, not of the integrator: the
    sub-step splits itself where that pole needs it (:func:`step`).
    """
    if bench.valve.laminar_drop_mpa is not None:
        return bench.valve.laminar_drop_mpa
    rate = bench.fluid.bulk_modulus_mpa * bench.full_open_conductance_mm3_s_sqrt_mpa * _widest_ratio(bench) / _smallest_chamber_mm3(bench)
    return max(MIN_LAMINAR_DROP_MPA, (rate / STIFFEST_CHAMBER_1_S) ** 2)


def _check_substeps(bench: BenchConfig, substeps: int) -> None:
    """Refuse sub-steps too long for the bench's hydraulic mode, which needs omega h <= 1 (the
    end-stop contact and stiff chambers split a sub-step themselves where they act)."""
    needed = fewest_substeps(bench)
    if substeps < needed:
        raise ConfigError(
            f"simulation.substeps_per_period: {substeps} sub-steps per period cannot resolve this bench's "
            f"hydraulic mode ({hydraulic_mode_rad_s(bench) / (2 * math.pi):.0f} Hz); use at least {needed}"
        )


def plant_params(bench: BenchConfig, substeps: int | None = None) -> PlantParams:
    """The plant parameters of a bench, for ``substeps`` RK4 sub-steps per control period.

    Raises ConfigError when the sub-steps cannot resolve the bench's fastest mode.
    """
    _check_substeps(bench, substeps or bench.simulation.substeps_per_period)
    mass_t = bench.moving_mass_t
    article = bench.test_article
    valve, cylinder = bench.valve, bench.cylinder
    beta = bench.fluid.bulk_modulus_mpa
    laminar = laminar_drop_mpa(bench)
    return PlantParams(
        area_a_mm2=bench.area_a_mm2,
        area_b_mm2=bench.area_b_mm2,
        volume_a0_mm3=bench.volume_a0_mm3,
        volume_b0_mm3=bench.volume_b0_mm3,
        flow_gain=bench.flow_gain_mm3_s_v_sqrt_mpa,
        flow_ratio_extension=valve.flow_ratio_extension,
        flow_ratio_retraction=valve.flow_ratio_retraction,
        spool_time_constant_s=bench.spool_time_constant_s,
        spool_order=valve.order,
        spool_omega_rad_s=2 * math.pi * valve.bandwidth_hz,
        spool_damping_ratio=valve.damping_ratio,
        max_command_v=bench.valve.max_command_v,
        supply_mpa=bench.supply.pressure_mpa,
        tank_mpa=bench.supply.tank_pressure_mpa,
        laminar_drop_mpa=laminar,
        bulk_modulus_mpa=bench.fluid.bulk_modulus_mpa,
        inverse_mass_1_t=1 / mass_t,
        friction_n_s_per_mm=cylinder.viscous_friction_n_s_per_mm,
        coulomb_friction_n=cylinder.coulomb_friction_n,
        leakage_mm3_s_per_mpa=cylinder.leakage_mm3_s_per_mpa,
        spring_n_per_mm=bench.spring_stiffness_n_per_mm,
        half_stroke_mm=bench.half_stroke_mm,
        stop_stiffness_n_per_mm=END_STOP_STIFFNESS_N_PER_MM,
        stop_damping_n_s_per_mm=2 * END_STOP_DAMPING_RATIO * math.sqrt(END_STOP_STIFFNESS_N_PER_MM * mass_t),
        stop_rate_rad_s=end_stop_rad_s(bench),
        article=MODELS[article.model],
        article_stiffness_n_per_mm=article.stiffness_n_per_mm,
        article_damping_n_s_per_mm=article.damping_n_s_per_mm,
        inverse_article_mass_1_t=1 / (article.mass_kg * 1e-3),
        article_gain_1_s=article.position_gain_1_s,
        article_feedforward=article.velocity_feedforward,
        article_rate_limit_mm_s=article.rate_limit_mm_s,
        article_compliance_mm_per_n=article.compliance_mm_per_kn * 1e-3,
        chamber_rate_mm3_per_s_v=beta * bench.flow_gain_mm3_s_v_sqrt_mpa * _widest_ratio(bench) / math.sqrt(laminar),
        leakage_rate_mm3_per_s=beta * cylinder.leakage_mm3_s_per_mpa,
        friction_pole_1_s=cylinder.coulomb_friction_n / (COULOMB_SPEED_MM_S * mass_t),
    )


@njit(cache=True, inline="always")
def _rates(x_v, p_a, p_b, x_p, v_p, x_d, v_d, x_sp_mm, v_sp_mm_s, p):
    """d/dt of (p_A, p_B, x_p, v_p, x_d, v_d) at spool position ``x_v``: the plant's physics.

    Written for the divider: the two orifices share one division, the two chambers another.
    """
    lam2 = p.laminar_drop_mpa * p.laminar_drop_mpa
    if x_v >= 0.0:
        drop_a = p.supply_mpa - p_a
        drop_b = p_b - p.tank_mpa
        ratio = p.flow_ratio_extension
    else:
        drop_a = p_a - p.tank_mpa
        drop_b = p.supply_mpa - p_b
        ratio = p.flow_ratio_retraction
    # q = K_v x_v drop / (drop^2 + dp_l^2)^(1/4): the signed root law, linear within the laminar band
    root4_a = math.sqrt(math.sqrt(drop_a * drop_a + lam2))
    root4_b = math.sqrt(math.sqrt(drop_b * drop_b + lam2))
    gain = p.flow_gain * ratio * x_v / (root4_a * root4_b)
    q_a = gain * drop_a * root4_b
    q_b = gain * drop_b * root4_a
    leak = p.leakage_mm3_s_per_mpa * (p_a - p_b)  # across the piston, A to B

    v_a = max(p.volume_a0_mm3 + p.area_a_mm2 * x_p, MIN_VOLUME_FRACTION * p.volume_a0_mm3)
    v_b = max(p.volume_b0_mm3 - p.area_b_mm2 * x_p, MIN_VOLUME_FRACTION * p.volume_b0_mm3)
    stiffness = p.bulk_modulus_mpa / (v_a * v_b)
    dp_a = stiffness * v_b * (q_a - leak - p.area_a_mm2 * v_p)
    dp_b = stiffness * v_a * (p.area_b_mm2 * v_p - (q_b - leak))
    # A chamber at zero pressure cavitates rather than going into tension.
    if p_a <= 0.0 and dp_a < 0.0:
        dp_a = 0.0
    if p_b <= 0.0 and dp_b < 0.0:
        dp_b = 0.0

    spring_n = p.spring_n_per_mm * (x_p - x_d)
    overtravel = abs(x_p) - p.half_stroke_mm
    stop_n = 0.0
    if overtravel > 0.0:
        stop_n = -math.copysign(p.stop_stiffness_n_per_mm * overtravel, x_p) - p.stop_damping_n_s_per_mm * v_p
    friction_n = p.friction_n_s_per_mm * v_p
    if p.coulomb_friction_n > 0.0:
        friction_n += p.coulomb_friction_n * math.tanh(v_p / COULOMB_SPEED_MM_S)
    a_p = (p.area_a_mm2 * p_a - p.area_b_mm2 * p_b - friction_n - spring_n + stop_n) * p.inverse_mass_1_t
    if p.article == COMPLIANT:
        a_d = (
            p.article_stiffness_n_per_mm * (x_sp_mm - x_d) + p.article_damping_n_s_per_mm * (v_sp_mm_s - v_d) + spring_n
        ) * p.inverse_article_mass_1_t
        return dp_a, dp_b, v_p, a_p, v_d, a_d
    if p.article == ACTIVE:
        return dp_a, dp_b, v_p, a_p, _active_speed(x_d, x_sp_mm, v_sp_mm_s, spring_n, p), 0.0
    return dp_a, dp_b, v_p, a_p, v_sp_mm_s, 0.0


@njit(cache=True, inline="always")
def _active_speed(x_d, x_sp_mm, v_sp_mm_s, spring_n, p):
    return active_speed_mm_s(
        x_d,
        x_sp_mm,
        v_sp_mm_s,
        spring_n,
        p.article_gain_1_s,
        p.article_feedforward,
        p.article_rate_limit_mm_s,
        p.article_compliance_mm_per_n,
    )


@njit(cache=True, inline="always")
def _spool_acceleration(offset_v, speed_v_s, p):
    """A second-order spool's acceleration at ``offset_v`` from the held command."""
    w = p.spool_omega_rad_s
    return -w * w * offset_v - 2.0 * p.spool_damping_ratio * w * speed_v_s


@njit(cache=True)
def derivative(x, u_v, x_sp_mm, v_sp_mm_s, p, out):
    """Write dx/dt into ``out`` for state ``x``, valve command ``u_v`` and test-article set-point."""
    u = min(max(u_v, -p.max_command_v), p.max_command_v)
    if p.spool_order == 2:
        out[X_V] = x[V_V]
        out[V_V] = _spool_acceleration(x[X_V] - u, x[V_V], p)
    else:
        out[X_V] = (u - x[X_V]) / p.spool_time_constant_s
        out[V_V] = 0.0
    out[P_A], out[P_B], out[X_P], out[V_P], out[X_D], out[V_D] = _rates(
        x[X_V], x[P_A], x[P_B], x[X_P], x[V_P], x[X_D], x[V_D], x_sp_mm, v_sp_mm_s, p
    )


def new_workspace() -> np.ndarray:
    """What :func:`step` reports into: ``[0]`` the most micro-steps a sub-step of the last call took."""
    return np.zeros(1)


@njit(cache=True, inline="always")
def _friction_pole_1_s(v_p, reach_mm_s, p):
    """The Coulomb friction's stiffest pole over speeds within ``reach_mm_s`` of ``v_p``:
    F_c sech^2(v / v_s) / (v_s m) at the least |v| there (F_c / (v_s m) if it may stop)."""
    least = (abs(v_p) - reach_mm_s) / COULOMB_SPEED_MM_S
    if least <= 0.0:
        return p.friction_pole_1_s
    if least >= _FRICTION_FLAT_SPEEDS:
        return 0.0
    c = math.cosh(least)
    return p.friction_pole_1_s / (c * c)


@njit(cache=True, inline="always")
def _micro_steps(x_v, u, x_p, v_p, speed_reach_mm_s, p, h):
    """RK4 micro-steps a sub-step of ``h`` needs: the stiffest real pole within
    :data:`STIFF_CHAMBER_LAMBDA_H`, a chamber's (at most beta (r K_v |x_v| / sqrt(dp_l) + C) / V,
    the spool moving monotonically toward the held command ``u``) or the Coulomb friction's
    (F_c / (v_s m) at standstill, vanishing as sech^2 away from it: bounded at the least speed
    within ``speed_reach_mm_s``), and omega h <= 1 on the end-stop contact if the piston may
    reach it within the sub-step; omega_n h <= 1 on a second-order spool."""
    v_a = max(p.volume_a0_mm3 + p.area_a_mm2 * x_p, MIN_VOLUME_FRACTION * p.volume_a0_mm3)
    v_b = max(p.volume_b0_mm3 - p.area_b_mm2 * x_p, MIN_VOLUME_FRACTION * p.volume_b0_mm3)
    pole_1_s = (p.chamber_rate_mm3_per_s_v * max(abs(x_v), abs(u)) + p.leakage_rate_mm3_per_s) / min(v_a, v_b)
    if p.friction_pole_1_s > 0.0:
        pole_1_s = max(pole_1_s, _friction_pole_1_s(v_p, speed_reach_mm_s, p))
    rate = pole_1_s / STIFF_CHAMBER_LAMBDA_H
    if p.spool_order == 2:
        rate = max(rate, p.spool_omega_rad_s / MAX_MODE_OMEGA_H)
    if abs(x_p) + abs(v_p) * h > p.half_stroke_mm:
        rate = max(rate, p.stop_rate_rad_s / MAX_MODE_OMEGA_H)
    return max(1, math.ceil(rate * h))


@njit(cache=True)
def step(x, u_v, x_sp_mm, v_sp_mm_s, p, period_s, substeps, work):
    """Advance state ``x`` in place by one period in ``substeps`` RK4 sub-steps.

    The command is held over the period (zero-order hold), so a first-order spool follows its
    lag exactly (a second-order one is integrated by RK4, apart from the hydraulics it drives); a sub-step on the end stop or with a stiff chamber is split into equal
    micro-steps (their largest count goes to ``work[0]``). The test-article set-point moves from
    ``x_sp_mm`` at ``v_sp_mm_s``; a rigid test article is put on its set-point, an active one's
    speed is set from its law at the period's end.
    """
    if p.article == RIGID:
        x[X_D] = x_sp_mm
        x[V_D] = v_sp_mm_s
    u = min(max(u_v, -p.max_command_v), p.max_command_v)
    x_v, p_a, p_b, x_p, v_p, x_d, v_d, v_v = x[X_V], x[P_A], x[P_B], x[X_P], x[V_P], x[X_D], x[V_D], x[V_V]
    second = p.spool_order == 2
    h_sub = period_s / substeps
    m_sub = 1
    half_decay = math.exp(-0.5 * h_sub / p.spool_time_constant_s)  # spool lag over half a micro-step
    most = 1
    t = 0.0
    seen_accel = 0.0  # the largest |piston acceleration| of the sub-step before (in this period)
    for _ in range(substeps):
        # Stage 1 of the first micro-step is at the sub-step's start, whatever their count.
        s1 = x_sp_mm + v_sp_mm_s * t
        a1, b1, c1, d1, e1, f1 = _rates(x_v, p_a, p_b, x_p, v_p, x_d, v_d, s1, v_sp_mm_s, p)
        reach = FRICTION_REACH_FACTOR * max(abs(d1), seen_accel) * h_sub
        m = _micro_steps(x_v, u, x_p, v_p, reach, p, h_sub)
        if m != m_sub:
            m_sub = m
            half_decay = math.exp(-0.5 * h_sub / m / p.spool_time_constant_s)
            most = max(most, m)
        h = h_sub / m
        hh = 0.5 * h
        seen_accel = 0.0
        for i in range(m):
            if second:
                # the spool's own RK4 stages (its motion does not depend on the hydraulics)
                o1 = x_v - u
                g1 = _spool_acceleration(o1, v_v, p)
                o2, vv2 = o1 + hh * v_v, v_v + hh * g1
                g2 = _spool_acceleration(o2, vv2, p)
                o3, vv3 = o1 + hh * vv2, v_v + hh * g2
                g3 = _spool_acceleration(o3, vv3, p)
                o4, vv4 = o1 + h * vv3, v_v + h * g3
                g4 = _spool_acceleration(o4, vv4, p)
                x_v2, x_v3, x_v4 = u + o2, u + o3, u + o4
                x_v_next = x_v + h / 6.0 * (v_v + 2.0 * (vv2 + vv3) + vv4)
                v_v += h / 6.0 * (g1 + 2.0 * (g2 + g3) + g4)
            else:
                x_v2 = u + (x_v - u) * half_decay
                x_v3 = x_v2
                x_v4 = u + (x_v2 - u) * half_decay
                x_v_next = x_v4
            if i > 0:
                s1 = x_sp_mm + v_sp_mm_s * t
                a1, b1, c1, d1, e1, f1 = _rates(x_v, p_a, p_b, x_p, v_p, x_d, v_d, s1, v_sp_mm_s, p)
            s2 = s1 + v_sp_mm_s * hh
            a2, b2, c2, d2, e2, f2 = _rates(
                x_v2, p_a + hh * a1, p_b + hh * b1, x_p + hh * c1, v_p + hh * d1, x_d + hh * e1, v_d + hh * f1, s2, v_sp_mm_s, p
            )
            a3, b3, c3, d3, e3, f3 = _rates(
                x_v3, p_a + hh * a2, p_b + hh * b2, x_p + hh * c2, v_p + hh * d2, x_d + hh * e2, v_d + hh * f2, s2, v_sp_mm_s, p
            )
            a4, b4, c4, d4, e4, f4 = _rates(
                x_v4, p_a + h * a3, p_b + h * b3, x_p + h * c3, v_p + h * d3, x_d + h * e3, v_d + h * f3, s1 + v_sp_mm_s * h, v_sp_mm_s, p
            )
            seen_accel = max(seen_accel, abs(d1), abs(d2), abs(d3), abs(d4))
            w = h / 6.0
            p_a = max(p_a + w * (a1 + 2.0 * (a2 + a3) + a4), 0.0)
            p_b = max(p_b + w * (b1 + 2.0 * (b2 + b3) + b4), 0.0)
            x_p += w * (c1 + 2.0 * (c2 + c3) + c4)
            v_p += w * (d1 + 2.0 * (d2 + d3) + d4)
            x_d += w * (e1 + 2.0 * (e2 + e3) + e4)
            v_d += w * (f1 + 2.0 * (f2 + f3) + f4)
            x_v = x_v_next
            t += h
    if p.article == ACTIVE:  # its speed is its law's at the period's end (the state holds no speed of its own)
        v_d = _active_speed(x_d, x_sp_mm + v_sp_mm_s * period_s, v_sp_mm_s, p.spring_n_per_mm * (x_p - x_d), p)
    x[X_V], x[P_A], x[P_B], x[X_P], x[V_P], x[X_D], x[V_D], x[V_V] = x_v, p_a, p_b, x_p, v_p, x_d, v_d, v_v
    work[0] = most


def steady_pressures_mpa(bench: BenchConfig, load_pressure_mpa: float, extending: bool = True) -> tuple[float, float]:
    """Steady chamber pressures (p_A, p_B) at load pressure p_L = p_A - alpha p_B (thesis 4.7-4.12).

    From the orifice equations with equal flow ratios on both edges; the tank pressure is
    kept general (the thesis sets it to zero).
    """
    a = bench.area_ratio
    ps, pt = bench.supply.pressure_mpa, bench.supply.tank_pressure_mpa
    if extending:
        p_a = (load_pressure_mpa + a * pt + a**3 * ps) / (1 + a**3)
        p_b = pt + a**2 * (ps - p_a)
    else:
        p_a = (load_pressure_mpa + a * ps + a**3 * pt) / (1 + a**3)
        p_b = ps - a**2 * (p_a - pt)
    return p_a, p_b


def initial_state(bench: BenchConfig, force_n: float = 0.0, test_position_mm: float = 0.0) -> np.ndarray:
    """An equilibrium holding ``force_n`` on a test article whose set-point is ``test_position_mm``.

    The valve is at null, the chamber pressures are the extension-steady ones for
    p_L = F/A_A, and the spring is compressed by F/k_s (a compliant article yields F/k, an
    active one C F).
    """
    x = np.zeros(STATE_SIZE)
    coupled = bench.spring.coupled
    load_n = force_n if coupled else 0.0
    x[P_A], x[P_B] = steady_pressures_mpa(bench, load_n / bench.area_a_mm2)
    x_d = test_position_mm
    if bench.test_article.model == "compliant" and coupled:
        x_d += load_n / bench.test_article.stiffness_n_per_mm
    elif bench.test_article.model == "active" and coupled:
        x_d += load_n * bench.test_article.compliance_mm_per_kn * 1e-3
    x[X_D] = x_d
    x[X_P] = x_d + load_n / bench.spring_stiffness_n_per_mm if coupled else 0.0
    return x


def spring_force_n(states: np.ndarray, bench: BenchConfig) -> np.ndarray:
    """F = k_s (x_p - x_d), positive in compression of the test article, for states (..., STATE_SIZE)."""
    return bench.spring_stiffness_n_per_mm * (states[..., X_P] - states[..., X_D])


@njit(cache=True, nogil=True)
def _run(x0, command_v, set_mm, set_speed_mm_s, p, period_s, substeps, work):
    n = command_v.shape[0]
    states = np.empty((n + 1, x0.shape[0]))
    x = x0.copy()
    states[0] = x
    for k in range(n):
        step(x, command_v[k], set_mm[k], set_speed_mm_s[k], p, period_s, substeps, work)
        states[k + 1] = x
    return states


def simulate_open_loop(
    bench: BenchConfig,
    command_v: np.ndarray,
    test_position_mm: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    substeps: int | None = None,
) -> np.ndarray:
    """States at every control period for a valve command held over each period.

    ``command_v[k]`` acts over period k; ``test_position_mm`` (same length + 1, default
    still) is the test-article set-point at the period boundaries. Returns ``(n + 1, STATE_SIZE)``.
    """
    command_v = np.ascontiguousarray(command_v, dtype=np.float64)
    n = command_v.shape[0]
    period_s = bench.controller.period_s
    if test_position_mm is None:
        test_position_mm = np.zeros(n + 1)
    set_mm = np.ascontiguousarray(test_position_mm, dtype=np.float64)
    if set_mm.shape != (n + 1,):
        raise ValueError("test_position_mm needs one more sample than command_v")
    speed = np.diff(set_mm) / period_s
    if x0 is None:
        x0 = initial_state(bench, 0.0, float(set_mm[0]))
    subs = bench.simulation.substeps_per_period if substeps is None else substeps
    params = plant_params(bench, subs)
    return _run(np.asarray(x0, dtype=np.float64), command_v, set_mm[:-1].copy(), speed, params, period_s, subs, new_workspace())
