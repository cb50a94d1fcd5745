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


def closed_loop_response(bench: BenchConfig, freq_hz: np.ndarray, settings: ControllerDefaults | None = None) -> np.ndarray:
    """T(j 2 pi f), force over reference of the linearised loop (extension side, coupled spring)
    with the bench's (or the given) controller settings; 1 at 0 Hz."""
    c = settings or bench.controller
    params = design_controller(bench, False, c)
    freq_hz = np.asarray(freq_hz, dtype=np.float64)
    s = 2j * np.pi * np.where(freq_hz == 0.0, 1.0, freq_hz)
    plant = linearise(bench, "extension").g_fu_at(s) * np.exp(-s * bench.io_delay_s)
    feedforward = params.reference_gain_extension_v_s_per_n * s / (c.reference_ff.filter_time_s * s + 1.0)
    return np.where(freq_hz == 0.0, 1.0, (params.kp_v_per_n + feedforward) * plant / (1.0 + params.kp_v_per_n * plant))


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
    return ControllerParams(
        open_loop=1.0 if open_loop else 0.0,
        kp_v_per_n=0.0 if open_loop else c.kp_v_per_n,
        max_command_v=bench.valve.max_command_v,
        reference_gain_extension_v_s_per_n=ref_on
        * ref.scale_extension
        * _given_or(ref.gain_extension_v_s_per_n, designed["reference_extension_v_s_per_n"]),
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
    )
