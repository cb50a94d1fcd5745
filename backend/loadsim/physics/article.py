"""The active test article: a position servo with its own gain, velocity feedforward, a rate
limit (its valve saturating) and a compliance of its loop to the load force, compiled.

Its speed follows the set-point ``x_sp`` (moving at ``v_sp``) and yields to the spring force F
(positive in compression, which pushes the article toward +x):

    v_d = clip(K (x_sp - x_d) + f v_sp, -v_max, v_max) + K C F

so a held load F moves it by C F, and its dynamic stiffness as the load sees it is
(1 + s/K) / C (:func:`loadsim.physics.linear.article_compliance_mm_per_n`). The plant
integrates x_d with the rest of its state; the feasibility check runs :func:`loaded_speed_mm_s`
under the planned force, and a fit of the article's keys :func:`track_mm` under the measured one.
"""

from __future__ import annotations

import numpy as np

from loadsim.compiled import njit
from loadsim.physics.bench import BenchConfig

__all__ = ["RIGID", "COMPLIANT", "ACTIVE", "MODELS", "active_speed_mm_s", "loaded_speed_mm_s", "track_mm"]

#: The test-article models as the compiled plant tells them apart.
RIGID, COMPLIANT, ACTIVE = 0, 1, 2
MODELS = {"rigid": RIGID, "compliant": COMPLIANT, "active": ACTIVE}


@njit(cache=True, inline="always")
def active_speed_mm_s(x_d, x_sp, v_sp, force_n, gain_1_s, feedforward, limit_mm_s, compliance_mm_per_n):
    """The active article's speed at position ``x_d`` under the load ``force_n`` (module docstring)."""
    servo = gain_1_s * (x_sp - x_d) + feedforward * v_sp
    return min(max(servo, -limit_mm_s), limit_mm_s) + gain_1_s * compliance_mm_per_n * force_n


@njit(cache=True)
def _track(force_n, setpoint_mm, period_s, x0_mm, gain, feedforward, limit, compliance, positions, speeds):
    """The article along its set-point under ``force_n`` from ``x0_mm``: its position and its law's
    speed at each sample. One RK4 step a period, as the plant's: the set-point moving at the next
    sample's pace (held after the last), the force linear between samples."""
    x = x0_mm
    n = force_n.shape[0]
    for k in range(n):
        following = k + 1 if k + 1 < n else k
        v_sp = (setpoint_mm[following] - setpoint_mm[k]) / period_s
        mid_sp = setpoint_mm[k] + 0.5 * period_s * v_sp
        mid_f = 0.5 * (force_n[k] + force_n[following])
        k1 = active_speed_mm_s(x, setpoint_mm[k], v_sp, force_n[k], gain, feedforward, limit, compliance)
        positions[k] = x
        speeds[k] = k1
        k2 = active_speed_mm_s(x + 0.5 * period_s * k1, mid_sp, v_sp, mid_f, gain, feedforward, limit, compliance)
        k3 = active_speed_mm_s(x + 0.5 * period_s * k2, mid_sp, v_sp, mid_f, gain, feedforward, limit, compliance)
        end_sp = setpoint_mm[k] + period_s * v_sp
        k4 = active_speed_mm_s(x + period_s * k3, end_sp, v_sp, force_n[following], gain, feedforward, limit, compliance)
        x += period_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def track_mm(
    bench: BenchConfig, force_n: np.ndarray, setpoint_mm: np.ndarray, period_s: float, x0_mm: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The active article's position and speed along its set-point under the spring force
    ``force_n`` (same length), from ``x0_mm`` (default: its static yield under the first force)."""
    art = bench.test_article
    force_n = np.ascontiguousarray(force_n, dtype=np.float64)
    setpoint_mm = np.ascontiguousarray(setpoint_mm, dtype=np.float64)
    compliance = art.compliance_mm_per_kn * 1e-3
    x0 = setpoint_mm[0] + compliance * force_n[0] if x0_mm is None else float(x0_mm)
    positions, speeds = np.empty(force_n.shape[0]), np.empty(force_n.shape[0])
    _track(
        force_n,
        setpoint_mm,
        period_s,
        x0,
        art.position_gain_1_s,
        art.velocity_feedforward,
        art.rate_limit_mm_s,
        compliance,
        positions,
        speeds,
    )
    return positions, speeds


def loaded_speed_mm_s(bench: BenchConfig, force_n: np.ndarray, setpoint_mm: np.ndarray, period_s: float) -> np.ndarray:
    """The active article's speed along its set-point under the spring force ``force_n`` (same length)."""
    return track_mm(bench, force_n, setpoint_mm, period_s)[1]
