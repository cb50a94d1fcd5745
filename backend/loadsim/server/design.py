"""The bench in force as its design figures: linear analysis, loading limits, Bode plots, saturation curves."""

from __future__ import annotations

import math

import numpy as np

from loadsim.jsonsafe import finite_or_none
from loadsim.physics.bench import BenchConfig
from loadsim.physics.figures import bench_figures
from loadsim.physics.linear import DIRECTIONS, closed_response, linearise, loop_response
from loadsim.physics.saturation import FRICTION_AND_INERTIA_INCLUDED, loading_limits, saturation_curves

__all__ = ["BODE_MAX_HZ", "BODE_MIN_HZ", "bode", "linear_figures", "loading_limit_table", "speed_limits"]

BODE_MIN_HZ = 0.1
BODE_MAX_HZ = 500.0


def linear_figures(bench: BenchConfig) -> dict:
    """What ``loadsim analyze --json`` prints (infinities as None)."""
    return finite_or_none(bench_figures(bench))


def loading_limit_table(bench: BenchConfig, amplitudes_n: list[float], test_speed_mm_s: float) -> dict:
    """The highest sine frequency the valve follows at each force amplitude."""
    return {
        "test_speed_mm_s": test_speed_mm_s,
        "friction_and_inertia_included": FRICTION_AND_INERTIA_INCLUDED,
        "limits": loading_limits(bench, amplitudes_n, test_speed_mm_s),
    }


def bode(bench: BenchConfig, points: int) -> dict:
    """Open- and closed-loop (proportional feedback) frequency responses of both directions, the I/O
    delay included, at ``points`` log-spaced frequencies from BODE_MIN_HZ to BODE_MAX_HZ."""
    freq_hz = np.logspace(math.log10(BODE_MIN_HZ), math.log10(BODE_MAX_HZ), points)
    w = 2 * np.pi * freq_hz
    kp = bench.controller.kp_v_per_n
    out = {"freq_hz": freq_hz.tolist(), "kp_v_per_n": kp, "io_delay_s": bench.io_delay_s}
    for direction in DIRECTIONS:
        loop = loop_response(linearise(bench, direction), kp, w, bench.io_delay_s)
        for name, response in (("open_loop", loop), ("closed_loop", closed_response(loop))):
            out[f"{direction}_{name}"] = {
                "gain_db": (20 * np.log10(np.abs(response))).tolist(),
                "phase_deg": np.degrees(np.unwrap(np.angle(response))).tolist(),
            }
    return out


def speed_limits(bench: BenchConfig) -> dict:
    """The valve's speed limits over the actuator's force range."""
    return {**saturation_curves(bench), "friction_and_inertia_included": FRICTION_AND_INERTIA_INCLUDED}
