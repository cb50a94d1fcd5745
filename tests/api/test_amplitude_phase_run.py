"""Amplitude-phase control on a real server: switched on mid-run through PUT /bench/controller (the
feedforward switches' path), the run records a drive that differs from the target and ends with a
first-harmonic error of at most 1 %; its settings and the change are stored; bad settings are 422
naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from loadsim.analysis.harmonics import harmonic_error_pct
from tests.api.live import wait_run_final, wait_until

FREQ_HZ = 10.0
SINE_10HZ = {
    "name": "api apc 10 Hz",
    "fade_in_s": 0.2,
    "reference": [{"type": "sine", "duration_s": 4.0, "amplitude": 1500.0, "freq_hz": FREQ_HZ}],
}


@pytest.fixture
def operator(idle_bench, make_user):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    yield http
    http.delete("/bench/lease")


def test_a_run_switched_to_apc_follows_its_target_to_1_percent(operator):
    started = operator.post("/runs", json={"profile": SINE_10HZ, "controller": {"amplitude_phase_control": {"max_gain": 1.5}}})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    wait_until(lambda: ((operator.get("/bench").json()["run"] or {}).get("rows") or 0) >= 1000, 15, what="a second of the run")
    change = {"amplitude_phase_control": {"enabled": True, "max_gain": 1.5}}
    changed = operator.put("/bench/controller", json={"controller": change})
    assert changed.status_code == 200, changed.text
    assert changed.json()["controller"]["amplitude_phase_control"]["enabled"] is True
    run = wait_run_final(operator, run_id, 60)
    assert run["state"] == "done"
    stored = run["controller"]["amplitude_phase_control"]  # the settings the run started with
    assert stored["enabled"] is False and stored["max_gain"] == 1.5 and stored["max_phase_deg"] == 45.0
    (entry,) = run["settings_history"]
    assert entry["change"] == change and 1.0 <= entry["time_s"] < 2.0, entry
    data = operator.get(f"/runs/{run_id}/data", params={"channels": "force_ref_n,force_n,drive_n", "max_points": 200_000}).json()
    assert not data["decimated"]
    channels = {name: np.asarray(values)[:4001] for name, values in data["channels"].items()}
    ref, force, drive = channels["force_ref_n"], channels["force_n"], channels["drive_n"]
    switched = int(round(entry["time_s"] / 0.001))
    np.testing.assert_array_equal(drive[: switched - 1], ref[: switched - 1])  # off: the drive is the target
    assert np.max(np.abs(drive[switched + 500 :] - ref[switched + 500 :])) > 150.0
    before = slice(switched - 300, switched)
    assert harmonic_error_pct(ref[before], force[before], 0.001, FREQ_HZ) > 10.0
    last = slice(3700, 4000)  # the last 3 cycles, 1.7 s and more after the switch
    assert harmonic_error_pct(ref[last], force[last], 0.001, FREQ_HZ) <= 1.0


@pytest.mark.parametrize(
    ("settings", "field", "reason"),
    [
        ({"max_gain": 0.5}, "max_gain", "greater than 1"),
        ({"max_phase_deg": 120}, "max_phase_deg", "less than or equal to 90"),
        ({"adaptation_cycles": 1}, "adaptation_cycles", "greater than or equal to 2"),
        ({"enabled": "sometimes"}, "enabled", "boolean"),
    ],
)
def test_bad_apc_settings_are_422_naming_the_field(operator, settings, field, reason):
    body = {"controller": {"amplitude_phase_control": settings}}
    for response in (operator.put("/bench/controller", json=body), operator.post("/runs", json={"profile": SINE_10HZ, **body})):
        assert response.status_code == 422, response.text
        detail = response.json()["detail"]
        loc = ["body", "controller", "amplitude_phase_control", field]
        assert any(e["loc"] == loc and reason in e["msg"].lower() for e in detail), detail
