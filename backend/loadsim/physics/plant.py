"""The nonlinear plant: valve, chambers, piston, spring pack and test article, compiled.

One pure derivative function over a frozen parameter tuple, and a fixed-step RK4 integrator
that advances it by one control period in sub-steps. The offline simulator and the real-time
worker both call :func:`step`; both are compiled with numba so one step costs microseconds.

State vector (working units mm, N, MPa, s, t), indices as module constants:
``X_V`` spool [V], ``P_A``/``P_B`` chamber pressures [MPa], ``X_P``/``V_P`` piston position and
speed [mm, mm/s] (x_p = 0 at mid-stroke), ``X_D``/``V_D`` test-article position and speed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from loadsim.compiled import njit
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig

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
    "derivative",
    "step",
    "new_workspace",
    "initial_state",
    "spring_force_n",
    "simulate_open_loop",
]

X_V, P_A, P_B, X_P, V_P, X_D, V_D = range(7)
STATE_SIZE = 7

#: End stops are a stiff, well-damped contact beyond the stroke (penalty method).
END_STOP_STIFFNESS_N_PER_MM = 1e5
END_STOP_DAMPING_RATIO = 0.7
#: Chamber volumes never shrink below this fraction of their mid-stroke value (numerics).
MIN_VOLUME_FRACTION = 0.01
#: Largest |lambda h| allowed for the stiffest chamber (RK4 is stable up to 2.78 on the real axis).
STIFF_CHAMBER_LAMBDA_H = 2.0
#: The laminar band is never narrower than this.
MIN_LAMINAR_DROP_MPA = 0.05
#: Largest omega h allowed for the fastest oscillation (hydraulic mode, end-stop contact).
MAX_MODE_OMEGA_H = 1.0


class PlantParams(NamedTuple):
    """Everything the derivative needs, in working units; build it with :func:`plant_params`."""

    area_a_mm2: float
    area_b_mm2: float
    volume_a0_mm3: float
    volume_b0_mm3: float
    flow_gain: float  # K_v [mm^3/(s V sqrt(MPa))]
    spool_time_constant_s: float
    max_command_v: float
    supply_mpa: float
    tank_mpa: float
    laminar_drop_mpa: float
    bulk_modulus_mpa: float
    mass_t: float
    friction_n_s_per_mm: float
    spring_n_per_mm: float  # 0 for a free piston
    half_stroke_mm: float
    stop_stiffness_n_per_mm: float
    stop_damping_n_s_per_mm: float
    compliant: float  # 1.0 compliant test article, 0.0 rigid
    article_stiffness_n_per_mm: float
    article_damping_n_s_per_mm: float
    article_mass_t: float


def _smallest_chamber_mm3(bench: BenchConfig) -> float:
    return max(
        min(bench.area_a_mm2, bench.area_b_mm2) * bench.cylinder.dead_length_mm,
        MIN_VOLUME_FRACTION * min(bench.volume_a0_mm3, bench.volume_b0_mm3),
    )


def laminar_drop_mpa(bench: BenchConfig) -> float:
    """The orifice's laminar band: as configured, or the narrowest the bench's sub-step allows.

    Inside the band a fully open orifice acts as the conductance g/sqrt(dp_l); feeding the
    smallest chamber (its dead volume, at the end of the stroke) it is a real pole at
    -beta g / (V sqrt(dp_l)) that RK4 must keep inside its stability region.
    """
    if bench.valve.laminar_drop_mpa is not None:
        return bench.valve.laminar_drop_mpa
    h = bench.controller.period_s / bench.simulation.substeps_per_period
    rate = bench.fluid.bulk_modulus_mpa * bench.full_open_conductance_mm3_s_sqrt_mpa / _smallest_chamber_mm3(bench)
    return max(MIN_LAMINAR_DROP_MPA, (rate * h / STIFF_CHAMBER_LAMBDA_H) ** 2)


def _check_substeps(bench: BenchConfig, substeps: int) -> None:
    """Refuse sub-steps too long for the bench's fastest dynamics: the fastest oscillation
    (hydraulic mode or end-stop contact) needs omega h <= 1 and the stiffest chamber pole
    must stay inside RK4's stability region."""
    ap = bench.area_a_mm2
    a = bench.area_ratio
    c = bench.volume_a0_mm3 / bench.fluid.bulk_modulus_mpa
    area = (1 + a**2 * bench.volume_a0_mm3 / bench.volume_b0_mm3) * ap
    mode_rad_s = math.sqrt((area * ap + c * bench.spring_stiffness_n_per_mm) / (c * bench.moving_mass_t))
    stop_rad_s = math.sqrt(END_STOP_STIFFNESS_N_PER_MM / bench.moving_mass_t)
    chamber_1_s = (
        bench.fluid.bulk_modulus_mpa
        * bench.full_open_conductance_mm3_s_sqrt_mpa
        / (_smallest_chamber_mm3(bench) * math.sqrt(laminar_drop_mpa(bench)))
    )
    needed = max(
        max(mode_rad_s, stop_rad_s) * bench.controller.period_s / MAX_MODE_OMEGA_H,
        chamber_1_s * bench.controller.period_s / STIFF_CHAMBER_LAMBDA_H,
    )
    if substeps < needed * (1 - 1e-9):
        raise ConfigError(
            f"simulation.substeps_per_period: {substeps} sub-steps per period cannot resolve this bench's "
            f"fastest dynamics (hydraulic mode {mode_rad_s / (2 * math.pi):.0f} Hz, stiffest chamber "
            f"{chamber_1_s:.0f} 1/s); use at least {math.ceil(needed * (1 - 1e-9))}"
        )


def plant_params(bench: BenchConfig, substeps: int | None = None) -> PlantParams:
    """The plant parameters of a bench, for ``substeps`` RK4 sub-steps per control period.

    Raises ConfigError when the sub-steps cannot resolve the bench's fastest mode.
    """
    _check_substeps(bench, substeps or bench.simulation.substeps_per_period)
    mass_t = bench.moving_mass_t
    article = bench.test_article
    return PlantParams(
        area_a_mm2=bench.area_a_mm2,
        area_b_mm2=bench.area_b_mm2,
        volume_a0_mm3=bench.volume_a0_mm3,
        volume_b0_mm3=bench.volume_b0_mm3,
        flow_gain=bench.flow_gain_mm3_s_v_sqrt_mpa,
        spool_time_constant_s=bench.spool_time_constant_s,
        max_command_v=bench.valve.max_command_v,
        supply_mpa=bench.supply.pressure_mpa,
        tank_mpa=bench.supply.tank_pressure_mpa,
        laminar_drop_mpa=laminar_drop_mpa(bench),
        bulk_modulus_mpa=bench.fluid.bulk_modulus_mpa,
        mass_t=mass_t,
        friction_n_s_per_mm=bench.cylinder.viscous_friction_n_s_per_mm,
        spring_n_per_mm=bench.spring_stiffness_n_per_mm,
        half_stroke_mm=bench.half_stroke_mm,
        stop_stiffness_n_per_mm=END_STOP_STIFFNESS_N_PER_MM,
        stop_damping_n_s_per_mm=2 * END_STOP_DAMPING_RATIO * math.sqrt(END_STOP_STIFFNESS_N_PER_MM * mass_t),
        compliant=1.0 if article.model == "compliant" else 0.0,
        article_stiffness_n_per_mm=article.stiffness_n_per_mm,
        article_damping_n_s_per_mm=article.damping_n_s_per_mm,
        article_mass_t=article.mass_kg * 1e-3,
    )


@njit(cache=True, inline="always")
def _root(drop_mpa, laminar_mpa):
    """Signed square root of a pressure drop, smoothly linear within the laminar band."""
    return drop_mpa / math.sqrt(math.sqrt(drop_mpa * drop_mpa + laminar_mpa * laminar_mpa))


@njit(cache=True)
def derivative(x, u_v, x_sp_mm, v_sp_mm_s, p, out):
    """Write dx/dt into ``out`` for state ``x``, valve command ``u_v`` and test-article set-point."""
    u = min(max(u_v, -p.max_command_v), p.max_command_v)
    x_v = x[X_V]
    p_a = x[P_A]
    p_b = x[P_B]
    x_p = x[X_P]
    v_p = x[V_P]
    x_d = x[X_D]
    v_d = x[V_D]

    gain = p.flow_gain * x_v
    lam = p.laminar_drop_mpa
    if x_v >= 0.0:
        q_a = gain * _root(p.supply_mpa - p_a, lam)
        q_b = gain * _root(p_b - p.tank_mpa, lam)
    else:
        q_a = gain * _root(p_a - p.tank_mpa, lam)
        q_b = gain * _root(p.supply_mpa - p_b, lam)

    v_a = max(p.volume_a0_mm3 + p.area_a_mm2 * x_p, MIN_VOLUME_FRACTION * p.volume_a0_mm3)
    v_b = max(p.volume_b0_mm3 - p.area_b_mm2 * x_p, MIN_VOLUME_FRACTION * p.volume_b0_mm3)
    dp_a = p.bulk_modulus_mpa / v_a * (q_a - p.area_a_mm2 * v_p)
    dp_b = p.bulk_modulus_mpa / v_b * (p.area_b_mm2 * v_p - q_b)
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

    out[X_V] = (u - x_v) / p.spool_time_constant_s
    out[P_A] = dp_a
    out[P_B] = dp_b
    out[X_P] = v_p
    out[V_P] = (p.area_a_mm2 * p_a - p.area_b_mm2 * p_b - p.friction_n_s_per_mm * v_p - spring_n + stop_n) / p.mass_t
    if p.compliant > 0.0:
        out[X_D] = v_d
        out[V_D] = (
            p.article_stiffness_n_per_mm * (x_sp_mm - x_d) + p.article_damping_n_s_per_mm * (v_sp_mm_s - v_d) + spring_n
        ) / p.article_mass_t
    else:
        out[X_D] = v_sp_mm_s
        out[V_D] = 0.0


def new_workspace() -> np.ndarray:
    """Scratch memory for :func:`step`, allocated once per simulation."""
    return np.empty((5, STATE_SIZE))


@njit(cache=True)
def step(x, u_v, x_sp_mm, v_sp_mm_s, p, period_s, substeps, work):
    """Advance state ``x`` in place by one period with ``substeps`` RK4 sub-steps.

    The command is held over the period (zero-order hold); the test-article set-point moves
    from ``x_sp_mm`` at ``v_sp_mm_s``. A rigid test article is put on its set-point.
    """
    if p.compliant == 0.0:
        x[X_D] = x_sp_mm
        x[V_D] = v_sp_mm_s
    h = period_s / substeps
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    n = x.shape[0]
    for i in range(substeps):
        t = i * h
        derivative(x, u_v, x_sp_mm + v_sp_mm_s * t, v_sp_mm_s, p, k1)
        for j in range(n):
            tmp[j] = x[j] + 0.5 * h * k1[j]
        derivative(tmp, u_v, x_sp_mm + v_sp_mm_s * (t + 0.5 * h), v_sp_mm_s, p, k2)
        for j in range(n):
            tmp[j] = x[j] + 0.5 * h * k2[j]
        derivative(tmp, u_v, x_sp_mm + v_sp_mm_s * (t + 0.5 * h), v_sp_mm_s, p, k3)
        for j in range(n):
            tmp[j] = x[j] + h * k3[j]
        derivative(tmp, u_v, x_sp_mm + v_sp_mm_s * (t + h), v_sp_mm_s, p, k4)
        for j in range(n):
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        x[P_A] = max(x[P_A], 0.0)
        x[P_B] = max(x[P_B], 0.0)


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
    p_L = F/A_A, and the spring is compressed by F/k_s (a compliant article yields F/k).
    """
    x = np.zeros(STATE_SIZE)
    coupled = bench.spring.coupled
    load_n = force_n if coupled else 0.0
    x[P_A], x[P_B] = steady_pressures_mpa(bench, load_n / bench.area_a_mm2)
    x_d = test_position_mm
    if bench.test_article.model == "compliant" and coupled:
        x_d += load_n / bench.test_article.stiffness_n_per_mm
    x[X_D] = x_d
    x[X_P] = x_d + load_n / bench.spring_stiffness_n_per_mm if coupled else 0.0
    return x


def spring_force_n(states: np.ndarray, bench: BenchConfig) -> np.ndarray:
    """F = k_s (x_p - x_d), positive in compression of the test article, for states (..., 7)."""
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
    still) is the test-article set-point at the period boundaries. Returns ``(n + 1, 7)``.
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
