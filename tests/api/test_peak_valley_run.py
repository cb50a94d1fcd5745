"""Peak-valley control on a real server: a run started with it through POST /runs records a
drive that differs from the target and ends with peaks and valleys within 1 % of the amplitude
on the noise-free force; its settings are stored; bad settings, and both online compensators
on, are 422 naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from tests.api.live import wait_run_final

AMPLITUDE_N = 3000.0
CYCLIC_2HZ = {
    "name": "api pvc 2 Hz",
    "reference": [
        {"type": "ramp", "duration_s": 0.5, "to": 1000.0},
        {"type": "sine", "duration_s": 6.0, "amplitude": AMPLITUDE_N, "freq_hz": 2.0, "offset": 1000.0},
    ],
}


def test_a_run_with_pvc_reaches_its_peaks_and_valleys(lease_holder):
    started = lease_holder.post("/runs", json={"profile": CYCLIC_2HZ, "controller": {"peak_valley_control": {"enabled": True}}})
    assert started.status_code == 201, started.text
    run = wait_run_final(lease_holder, started.json()["id"], 60)
    assert run["state"] == "done"
    assert run["controller"]["peak_valley_control"] == {
        "enabled": True,
        "max_amplitude_gain": 0.5,
        "max_mean_shift_n": 1000.0,
        "rate_per_cycle": 0.02,
        "tolerance_pct": 0.5,
        "max_cycles": 50.0,
    }
    params = {"channels": "force_ref_n,force_true_n,drive_n", "max_points": 200_000}
    data = lease_holder.get(f"/runs/{run['id']}/data", params=params).json()
    assert not data["decimated"]
    ref, force, drive = (np.asarray(data["channels"][name])[:6500] for name in ("force_ref_n", "force_true_n", "drive_n"))
    assert np.max(np.abs(drive - ref)) > 0.005 * AMPLITUDE_N
    last = slice(6000, 6500)  # the last cycle
    assert abs(ref[last].max() - force[last].max()) <= 0.01 * AMPLITUDE_N
    assert abs(ref[last].min() - force[last].min()) <= 0.01 * AMPLITUDE_N


@pytest.mark.parametrize(
    ("settings", "loc", "reason"),
    [
        ({"peak_valley_control": {"max_amplitude_gain": 2}}, ["peak_valley_control", "max_amplitude_gain"], "less than or equal to 1"),
        ({"peak_valley_control": {"rate_per_cycle": 0}}, ["peak_valley_control", "rate_per_cycle"], "greater than 0"),
        ({"peak_valley_control": {"max_cycles": -1}}, ["peak_valley_control", "max_cycles"], "greater than 0"),
        (
            {"peak_valley_control": {"enabled": True}, "amplitude_phase_control": {"enabled": True}},
            ["peak_valley_control"],
            "exclusive",
        ),
    ],
)
def test_bad_pvc_settings_are_422_naming_the_field(lease_holder, settings, loc, reason):
    body = {"controller": settings}
    for response in (lease_holder.put("/bench/controller", json=body), lease_holder.post("/runs", json={"profile": CYCLIC_2HZ, **body})):
        assert response.status_code == 422, response.text
        detail = response.json()["detail"]
        assert any(e["loc"] == ["body", "controller", *loc] and reason in e["msg"].lower() for e in detail), detail
