"""A controller change with several bad settings on a real server: every problem is its own 422
entry naming its field (the console marks each field), not one entry at the first."""

from __future__ import annotations


def test_every_bad_setting_of_a_change_is_its_own_problem_naming_its_field(lease_holder):
    body = {
        "controller": {"amplitude_phase_control": {"max_gain": 0.5, "max_phase_deg": None}, "peak_valley_control": {"rate_per_cycle": 0}}
    }
    response = lease_holder.put("/bench/controller", json=body)
    assert response.status_code == 422, response.text
    problems = {tuple(e["loc"]): e["msg"] for e in response.json()["detail"]}
    apc, pvc = ("body", "controller", "amplitude_phase_control"), ("body", "controller", "peak_valley_control")
    assert set(problems) == {(*apc, "max_gain"), (*apc, "max_phase_deg"), (*pvc, "rate_per_cycle")}, problems
    assert "greater than 1" in problems[(*apc, "max_gain")] and "valid number" in problems[(*apc, "max_phase_deg")]
    assert "greater than 0" in problems[(*pvc, "rate_per_cycle")]
