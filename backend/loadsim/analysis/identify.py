"""Bench parameters identified from records: the load piston's viscous friction (thesis section 3.2)."""

from __future__ import annotations

import numpy as np
from scipy import signal

from loadsim.analysis.records import Record
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig

__all__ = [
    "DERIVATIVE_WINDOW_S",
    "DERIVATIVE_POLYORDER",
    "END_STOP_MARGIN_MM",
    "MIN_SAMPLES",
    "MIN_RMS_SPEED_MM_S",
    "identify_friction",
]

#: The piston acceleration is a Savitzky-Golay derivative of its speed over this span (21 samples at 1 kHz).
DERIVATIVE_WINDOW_S = 0.02
DERIVATIVE_POLYORDER = 2
#: Samples closer than this to an end stop are left out (contact forces are not friction).
END_STOP_MARGIN_MM = 2.0
#: Fewest usable samples, and least RMS piston speed, a fit is made from.
MIN_SAMPLES = 200
MIN_RMS_SPEED_MM_S = 1.0


def _acceleration_mm_s2(speed_mm_s: np.ndarray, period_s: float) -> np.ndarray:
    """Smoothed derivative of the speed; NaN within half a window of the ends or of a NaN sample."""
    window = max(5, 2 * int(round(DERIVATIVE_WINDOW_S / period_s / 2)) + 1)
    coeffs = signal.savgol_coeffs(window, DERIVATIVE_POLYORDER, deriv=1, delta=period_s, use="conv")
    accel = np.full_like(speed_mm_s, np.nan)
    half = window // 2
    if speed_mm_s.size >= window:
        accel[half:-half] = np.convolve(speed_mm_s, coeffs, mode="valid")
    return accel


def identify_friction(record: Record, bench: BenchConfig) -> dict[str, float | int]:
    """Viscous friction of the load piston from an open-loop record, by least squares through the origin.

    The friction force ``F_f = A_A p_A - A_B p_B - F - m_p a_p`` (F the ``force_n`` channel,
    taken as 0 when a free-piston record lacks it; ``a_p`` a Savitzky-Golay derivative of
    ``load_velocity_mm_s`` over 20 ms, quadratic) is fitted as ``F_f = b v_p``. Rows with a
    NaN, or within 2 mm of an end stop, are left out.

    Returns
    -------
    dict
        ``viscous_friction_n_s_per_mm`` (b), ``viscous_friction_std_error_n_s_per_mm``,
        ``rms_residual_n``, ``r_squared`` (uncentred, as for a fit through the origin),
        ``rms_speed_mm_s`` and ``samples`` (rows used).

    Raises
    ------
    ConfigError
        A pressure, position or velocity channel is all NaN (or the force, on a coupled bench);
        fewer than 200 usable rows; an RMS piston speed below 1 mm/s.
    """
    channels = {name: record.channel(name) for name in ("pressure_a_mpa", "pressure_b_mpa", "load_position_mm", "load_velocity_mm_s")}
    for name, values in channels.items():
        if np.all(np.isnan(values)):
            raise ConfigError(
                f"the record has no {name}: friction identification needs both chamber pressures "
                "and the load piston's position and velocity"
            )
    force_n = record.channel("force_n")
    if np.all(np.isnan(force_n)):
        if bench.spring.coupled:
            raise ConfigError("the record has no force_n: a bench with a coupled spring needs the spring force")
        force_n = np.zeros_like(force_n)
    speed_mm_s = channels["load_velocity_mm_s"]
    accel_mm_s2 = _acceleration_mm_s2(speed_mm_s, record.period_s)
    friction_n = (
        bench.area_a_mm2 * channels["pressure_a_mpa"]
        - bench.area_b_mm2 * channels["pressure_b_mpa"]
        - force_n
        - bench.moving_mass_t * accel_mm_s2
    )
    usable = np.isfinite(friction_n) & (np.abs(channels["load_position_mm"]) <= bench.half_stroke_mm - END_STOP_MARGIN_MM)
    samples = int(np.count_nonzero(usable))
    if samples < MIN_SAMPLES:
        raise ConfigError(
            f"{samples} usable samples (complete rows more than {END_STOP_MARGIN_MM:g} mm from the end stops): "
            f"friction identification needs at least {MIN_SAMPLES}"
        )
    friction_n = friction_n[usable]
    speed_mm_s = speed_mm_s[usable]
    speed_sq = float(np.dot(speed_mm_s, speed_mm_s))
    rms_speed_mm_s = float(np.sqrt(speed_sq / samples))
    if rms_speed_mm_s < MIN_RMS_SPEED_MM_S:
        raise ConfigError(
            f"the piston barely moves (RMS speed {rms_speed_mm_s:.3g} mm/s): friction identification "
            f"needs at least {MIN_RMS_SPEED_MM_S:g} mm/s"
        )
    friction_n_s_per_mm = float(np.dot(friction_n, speed_mm_s)) / speed_sq
    residual_n = friction_n - friction_n_s_per_mm * speed_mm_s
    residual_sq = float(np.dot(residual_n, residual_n))
    return {
        "viscous_friction_n_s_per_mm": friction_n_s_per_mm,
        "viscous_friction_std_error_n_s_per_mm": float(np.sqrt(residual_sq / (samples - 1) / speed_sq)),
        "rms_residual_n": float(np.sqrt(residual_sq / samples)),
        "r_squared": 1.0 - residual_sq / float(np.dot(friction_n, friction_n)),
        "rms_speed_mm_s": rms_speed_mm_s,
        "samples": samples,
    }
