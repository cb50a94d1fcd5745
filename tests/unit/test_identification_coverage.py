"""Issue 14's done-when: over 20 noise seeds the reported 95 % intervals cover the truth at least
15 times for each parameter, and each estimate lies within 3 % of it (the fits and the benches
in :mod:`tests.unit.identification_coverage`, whose table docs/identification.md shows)."""

from __future__ import annotations

import pytest

from tests.unit.identification_coverage import SEEDS, fit_seeds, summary

#: The done-when's parameters: flow gain (rated flow, and per direction), valve bandwidth, supply
#: pressure, spring stiffness, viscous and Coulomb friction.
KEYS = {
    "valve.rated_flow_l_min", "valve.flow_ratio_extension", "valve.flow_ratio_retraction", "valve.bandwidth_hz",
    "supply.pressure_mpa", "spring.stiffness_n_per_mm", "cylinder.viscous_friction_n_s_per_mm", "cylinder.coulomb_friction_n",
}  # fmt: skip


@pytest.mark.slow
def test_the_intervals_cover_the_truth_over_20_noise_seeds():
    rows = summary(fit_seeds(SEEDS))
    assert set(rows) == KEYS
    for key, row in rows.items():
        assert row["covered"] >= 15, (key, row)
        assert row["largest_error"] < 0.03, (key, row)
