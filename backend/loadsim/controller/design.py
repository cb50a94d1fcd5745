"""Controller parameters designed from the bench: every gain the configuration leaves out
follows from the linear model at the critical point (thesis 4.2)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from loadsim.controller.kalman import initial_covariance, process_covariance, transition_matrix
from loadsim.physics.bench import BenchConfig, ControllerDefaults
from loadsim.physics.linear import linearise

__all__ = ["ControllerParams", "closed_loop_response", "design_controller", "designed_gains"]

#: The amplitude-phase seed table spans 0 Hz to this fraction of the loop rate, in SEED_POINTS.
SEED_TOP_FRACTION = 0.125
SEED_POINTS = 501


class ControllerParams(NamedTuple):
    """What one controller step needs, in working units (a path switched off has zero gains)."""

    open_loop: float  # 1.0: the reference is the valve command in V
    kp_v_per_n: float
    max_command_v: float
    reference_gain_extension_v_s_per_n: float  # K* times the designed gain
    reference_gain_retraction_v_s_per_n: float
    reference_filter_pole: float  # Tustin discretisation of s / (T_LP s + 1)
    reference_filter_gain_1_s: float
    disturbance_gain_extension_v_per_mm_s: float
    disturbance_gain_retraction_v_per_mm_s: float
    blend: float  # per-tick fraction by which effective gains approach their targets
    kalman_phi: np.ndarray
    kalman_q: np.ndarray
    kalman_r_mm2: float
    kalman_p0: np.ndarray
    apc_on: float  # 1.0: amplitude-phase control is switched on (its contribution blends in)
    apc_max_gain: float
    apc_max_phase_rad: float
    apc_rate_per_cycle: float  # the gain's adaptation: 1 / its time constant in cycles
    apc_tolerance: float  # a fraction of the target's first harmonic
    apc_max_cycles: float
    apc_seed: np.ndarray  # (3, SEED_POINTS): a uniform frequency grid in Hz, Re and Im of 1/T there


def designed_gains(bench: BenchConfig) -> dict[str, float]:
    """The feedforward gains the linear model gives, before any scale K* (eqs. 4.46-4.53)."""
    if not bench.spring.coupled:
        return {
            "reference_extension_v_s_per_n": 0.0,
            "reference_retraction_v_s_per_n": 0.0,
            "disturbance_extension_v_per_mm_s": 0.0,
            "disturbance_retraction_v_per_mm_s": 0.0,
        }
    ext, ret = linearise(bench, "extension"), linearise(bench, "retraction")
    return {
        "reference_extension_v_s_per_n": ext.reference_ff_gain_v_s_per_n,
        "reference_retraction_v_s_per_n": ret.reference_ff_gain_v_s_per_n,
        "disturbance_extension_v_per_mm_s": ext.disturbance_ff_gain_v_per_mm_s,
        "disturbance_retraction_v_per_mm_s": ret.disturbance_ff_gain_v_per_mm_s,
    }


def _response(
    bench: BenchConfig, kp_v_per_n: float, reference_gain_v_s_per_n: float, filter_time_s: float, freq_hz: np.ndarray
) -> np.ndarray:
    """T(j 2 pi f), force over reference of the linearised loop (extension side), 1 at 0 Hz."""
    s = 2j * np.pi * np.where(freq_hz == 0.0, 1.0, freq_hz)
    plant = linearise(bench, "extension").g_fu_at(s) * np.exp(-s * bench.io_delay_s)
    feedforward = reference_gain_v_s_per_n * s / (filter_time_s * s + 1.0)
    return np.where(freq_hz == 0.0, 1.0, (kp_v_per_n + feedforward) * plant / (1.0 + kp_v_per_n * plant))


def closed_loop_response(bench: BenchConfig, freq_hz: np.ndarray, settings: ControllerDefaults | None = None) -> np.ndarray:
    """T(j 2 pi f) of the loop with the bench's (or the given) controller settings (coupled spring)."""
    c = settings or bench.controller
    params = design_controller(bench, False, c)
    freq_hz = np.asarray(freq_hz, dtype=np.float64)
    return _response(bench, params.kp_v_per_n, params.reference_gain_extension_v_s_per_n, c.reference_ff.filter_time_s, freq_hz)


def _apc_seed(bench: BenchConfig, on: bool, kp_v_per_n: float, reference_gain_v_s_per_n: float, filter_time_s: float) -> np.ndarray:
    """The seed table of amplitude-phase control, 1/T on a uniform grid (a single point, 1, when off
    or without a force loop: the gain then starts at 1)."""
    if not (on and bench.spring.coupled):
        return np.array([[0.0], [1.0], [0.0]])
    freq_hz = np.linspace(0.0, SEED_TOP_FRACTION / bench.controller.period_s, SEED_POINTS)
    inverse = 1.0 / _response(bench, kp_v_per_n, reference_gain_v_s_per_n, filter_time_s, freq_hz)
    return np.array([freq_hz, inverse.real, inverse.imag])


def _given_or(value: float | None, designed: float) -> float:
    return designed if value is None else value


def design_controller(bench: BenchConfig, open_loop: bool = False, settings: ControllerDefaults | None = None) -> ControllerParams:
    """Parameters for ``controller.step`` from the bench and its (or the given) controller settings."""
    c = settings or bench.controller
    designed = designed_gains(bench)
    ref, dist, kalman = c.reference_ff, c.disturbance_ff, c.kalman
    ref_on = 1.0 if ref.enabled and not open_loop else 0.0
    dist_on = 1.0 if dist.enabled and not open_loop else 0.0
    period_s = c.period_s
    t_lp = ref.filter_time_s
    q = (
        np.array(kalman.process_covariance, dtype=float)
        if kalman.process_covariance is not None
        else process_covariance(period_s, kalman.process_intensity_mm2_per_s5)
    )
    r = _given_or(kalman.measurement_variance_mm2, bench.sensors.test_encoder_resolution_mm**2)
    kp = 0.0 if open_loop else c.kp_v_per_n
    ref_gain_ext = ref_on * ref.scale_extension * _given_or(ref.gain_extension_v_s_per_n, designed["reference_extension_v_s_per_n"])
    apc = c.amplitude_phase_control
    apc_on = apc.enabled and not open_loop
    return ControllerParams(
        open_loop=1.0 if open_loop else 0.0,
        kp_v_per_n=kp,
        max_command_v=bench.valve.max_command_v,
        reference_gain_extension_v_s_per_n=ref_gain_ext,
        reference_gain_retraction_v_s_per_n=ref_on
        * ref.scale_retraction
        * _given_or(ref.gain_retraction_v_s_per_n, designed["reference_retraction_v_s_per_n"]),
        reference_filter_pole=(2 * t_lp - period_s) / (2 * t_lp + period_s),
        reference_filter_gain_1_s=2 / (2 * t_lp + period_s),
        disturbance_gain_extension_v_per_mm_s=dist_on
        * _given_or(dist.gain_extension_v_per_mm_s, designed["disturbance_extension_v_per_mm_s"]),
        disturbance_gain_retraction_v_per_mm_s=dist_on
        * _given_or(dist.gain_retraction_v_per_mm_s, designed["disturbance_retraction_v_per_mm_s"]),
        blend=1.0 - math.exp(-period_s / c.blend_time_s),
        kalman_phi=transition_matrix(period_s),
        kalman_q=q,
        kalman_r_mm2=r,
        kalman_p0=initial_covariance(r),
        apc_on=1.0 if apc_on else 0.0,
        apc_max_gain=apc.max_gain,
        apc_max_phase_rad=math.radians(apc.max_phase_deg),
        apc_rate_per_cycle=1.0 / apc.adaptation_cycles,
        apc_tolerance=apc.tolerance_pct / 100.0,
        apc_max_cycles=apc.max_cycles,
        apc_seed=_apc_seed(bench, apc_on, kp, ref_gain_ext, t_lp),
    )
