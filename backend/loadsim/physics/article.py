"""The active test article: a position servo with its own gain, velocity feedforward, a rate
limit (its valve saturating) and a compliance of its loop to the load force, compiled.

Its speed follows the set-point ``x_sp`` (moving at ``v_sp``) and yields to the spring force F
(positive in compression, which pushes the article toward +x):

    v_d = clip(K (x_sp - x_d) + f v_sp, -v_max, v_max) + K C F

so a held load F moves it by C F, and its dynamic stiffness as the load sees it is
(1 + s/K) / C (:func:`loadsim.physics.linear.article_compliance_mm_per_n`). The plant
integrates x_d with the rest of its state; the feasibility check runs :func:`loaded_speed_mm_s`
under the planned force.
"""

from __future__ import annotations

import numpy as np

from loadsim.compiled import njit
from loadsim.physics.bench import BenchConfig

__all__ = ["RIGID", "COMPLIANT", "ACTIVE", "MODELS", "active_speed_mm_s", "loaded_speed_mm_s"]

#: The test-article models as the compiled plant tells them apart.
RIGID, COMPLIANT, ACTIVE = 0, 1, 2
MODELS = {"rigid": RIGID, "compliant": COMPLIANT, "active": ACTIVE}


@njit(cache=True, inline="always")
def active_speed_mm_s(x_d, x_sp, v_sp, force_n, gain_1_s, feedforward, limit_mm_s, compliance_mm_per_n):
    """The active article's speed at position ``x_d`` under the load ``force_n`` (module docstring)."""
    servo = gain_1_s * (x_sp - x_d) + feedforward * v_sp
    return min(max(servo, -limit_mm_s), limit_mm_s) + gain_1_s * compliance_mm_per_n * force_n


@njit(cache=True)
def _loaded_speed(force_n, setpoint_mm, period_s, gain, feedforward, limit, compliance, out):
    """Midpoint steps over the period, force and set-point linear within it, from the static yield."""
    x = setpoint_mm[0] + compliance * force_n[0]
    n = force_n.shape[0]
    for k in range(n):
        following = k + 1 if k + 1 < n else k
        v_sp = (setpoint_mm[following] - setpoint_mm[k]) / period_s
        v = active_speed_mm_s(x, setpoint_mm[k], v_sp, force_n[k], gain, feedforward, limit, compliance)
        out[k] = v
        x_half = x + 0.5 * period_s * v
        mid_sp = 0.5 * (setpoint_mm[k] + setpoint_mm[following])
        mid_f = 0.5 * (force_n[k] + force_n[following])
        x += period_s * active_speed_mm_s(x_half, mid_sp, v_sp, mid_f, gain, feedforward, limit, compliance)


def loaded_speed_mm_s(bench: BenchConfig, force_n: np.ndarray, setpoint_mm: np.ndarray, period_s: float) -> np.ndarray:
    """The active article's speed along its set-point under the spring force ``force_n`` (same length)."""
    art = bench.test_article
    out = np.empty(force_n.shape[0])
    _loaded_speed(
        np.ascontiguousarray(force_n, dtype=np.float64),
        np.ascontiguousarray(setpoint_mm, dtype=np.float64),
        period_s,
        art.position_gain_1_s,
        art.velocity_feedforward,
        art.rate_limit_mm_s,
        art.compliance_mm_per_kn * 1e-3,
        out,
    )
    return out
