"""The bench's design figures in one place: what ``loadsim analyze`` and the API report."""

from __future__ import annotations

from loadsim.physics.bench import BenchConfig
from loadsim.physics.linear import DIRECTIONS, closed_loop_figures, linearise
from loadsim.physics.saturation import speed_limits_mm_s

__all__ = ["bench_figures"]


def _pairs(values) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def bench_figures(bench: BenchConfig) -> dict:
    """Linear-model figures per direction (thesis eqs. 4.38-4.53, Table 4-1, Table 4-2, the
    closed loop with the bench's I/O delay) and the no-load maximum speeds (actuator force zero)."""
    kp = bench.controller.kp_v_per_n
    figures: dict = {"bench": bench.name, "kp_v_per_n": kp, "io_delay_s": bench.io_delay_s}
    for direction in DIRECTIONS:
        model = linearise(bench, direction)
        figures[direction] = {
            "dc_gain_n_per_v_s": model.dc_gain_n_per_v_s,
            "flow_gain_mm3_s_v": model.flow_gain_mm3_s_v,
            "poles_rad_s": _pairs(model.poles_rad_s),
            "disturbance_zeros_rad_s": _pairs(model.disturbance_zeros_rad_s),
            "disturbance_ff_gain_v_per_mm_s": model.disturbance_ff_gain_v_per_mm_s,
            "reference_ff_gain_v_s_per_n": model.reference_ff_gain_v_s_per_n,
            "closed_loop": closed_loop_figures(model, kp, bench.io_delay_s),
        }
    extension, retraction = speed_limits_mm_s(bench, 0.0)
    figures["max_speed_mm_s"] = {"extension": float(extension), "retraction": float(retraction)}
    return figures
