"""The plant integrator's sub-step rule, without numba: the bench's fastest oscillations and
the fewest RK4 sub-steps per control period that resolve the hydraulic mode (omega h <= 1).

The end-stop contact and stiff chambers act only in some states; there the plant splits a
sub-step into micro-steps itself (:func:`loadsim.physics.plant.step`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from loadsim.physics.bench import BenchConfig

__all__ = [
    "COULOMB_SPEED_MM_S",
    "END_STOP_STIFFNESS_N_PER_MM",
    "MAX_MODE_OMEGA_H",
    "hydraulic_mode_rad_s",
    "active_article_pole_1_s",
    "end_stop_rad_s",
    "fewest_substeps",
]

#: End stops are a stiff, well-damped contact beyond the stroke (penalty method).
END_STOP_STIFFNESS_N_PER_MM = 1e5
#: v_s of the Coulomb friction F_c tanh(v / v_s), a regularisation of its sign: 1 mm/s is one
#: micrometre load-encoder count per 1 ms tick, the slowest motion the bench can tell from
#: standstill, so the smoothing hides nothing a record shows, while the friction pole
#: F_c / (v_s m) stays finite (the plant splits a sub-step for it).
COULOMB_SPEED_MM_S = 1.0
#: Largest omega h of a sub-step on the hydraulic mode, and of a micro-step on the end-stop contact.
MAX_MODE_OMEGA_H = 1.0


def hydraulic_mode_rad_s(bench: BenchConfig) -> float:
    """The oil columns on the moving mass (with the spring), at mid-stroke."""
    ap = bench.area_a_mm2
    a = bench.area_ratio
    c = bench.volume_a0_mm3 / bench.fluid.bulk_modulus_mpa
    area = (1 + a**2 * bench.volume_a0_mm3 / bench.volume_b0_mm3) * ap
    return math.sqrt((area * ap + c * bench.spring_stiffness_n_per_mm) / (c * bench.moving_mass_t))


def end_stop_rad_s(bench: BenchConfig) -> float:
    """The moving mass on the end-stop contact."""
    return math.sqrt(END_STOP_STIFFNESS_N_PER_MM / bench.moving_mass_t)


def active_article_pole_1_s(bench: BenchConfig) -> float:
    """An active test article's real pole on the spring pack, K (1 + C k_s); 0 for the other models."""
    art = bench.test_article
    if art.model != "active":
        return 0.0
    return art.position_gain_1_s * (1 + art.compliance_mm_per_kn * 1e-3 * bench.spring_stiffness_n_per_mm)


def fewest_substeps(bench: BenchConfig) -> int:
    """The fewest sub-steps per control period with omega h <= 1 on the hydraulic mode (and on an
    active test article's pole)."""
    fastest = max(hydraulic_mode_rad_s(bench), active_article_pole_1_s(bench))
    needed = fastest * bench.controller.period_s / MAX_MODE_OMEGA_H
    return max(1, math.ceil(needed * (1 - 1e-9)))
