"""Amplitude-phase control on a real server: switched on mid-run through PUT /bench/controller (the
feedforward switches' path), the run records a drive that differs from the target and ends with a
first-harmonic error of at most 1 %; its settings and the change are stored; bad settings are 422
naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from loadsim.analysis.harmonics import harmonic_error_pct
from tests.api.live import unique, wait_run_final, wait_until

FREQ_HZ = 10.0
SINE_10HZ = {
    "name": "api apc 10 Hz",
    "fade_in_s": 0.2,
    "reference": [{"type": "sine", "duration_s": 4.0, "amplitude": 1500.0, "freq_hz": FREQ_HZ}],
}


def test_a_run_switched_to_apc_follows_its_target_to_1_percent(lease_holder):
    started = lease_holder.post("/runs", json={"profile": SINE_10HZ, "controller": {"amplitude_phase_control": {"max_gain": 1.5}}})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    wait_until(lambda: ((lease_holder.get("/bench").json()["run"] or {}).get("rows") or 0) >= 1000, 15, what="a second of the run")
    change = {"amplitude_phase_control": {"enabled": True, "max_gain": 1.5}}
    changed = lease_holder.put("/bench/controller", json={"controller": change})
    assert changed.status_code == 200, changed.text
    assert changed.json()["controller"]["amplitude_phase_control"]["enabled"] is True
    run = wait_run_final(lease_holder, run_id, 60)
    assert run["state"] == "done"
    stored = run["controller"]["amplitude_phase_control"]  # the settings the run started with
    assert stored["enabled"] is False and stored["max_gain"] == 1.5 and stored["max_phase_deg"] == 45.0
    (entry,) = run["settings_history"]
    assert entry["change"] == change and 1.0 <= entry["time_s"] < 2.0, entry
    data = lease_holder.get(f"/runs/{run_id}/data", params={"channels": "force_ref_n,force_n,drive_n", "max_points": 200_000}).json()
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
        ({"cancel_harmonics": [4]}, ("cancel_harmonics", "0"), "input should be 2 or 3"),
        ({"cancel_harmonics": [3, 3]}, "cancel_harmonics", "each harmonic at most once"),
        ({"cancel_harmonics": 2}, "cancel_harmonics", "valid tuple"),
        ({"max_harmonic_pct": 0}, "max_harmonic_pct", "greater than 0"),
    ],
)
def test_bad_apc_settings_are_422_naming_the_field(lease_holder, settings, field, reason):
    body = {"controller": {"amplitude_phase_control": settings}}
    for response in (lease_holder.put("/bench/controller", json=body), lease_holder.post("/runs", json={"profile": SINE_10HZ, **body})):
        assert response.status_code == 422, response.text
        detail = response.json()["detail"]
        loc = ["body", "controller", "amplitude_phase_control", *((field,) if isinstance(field, str) else field)]
        assert any(e["loc"] == loc and reason in e["msg"].lower() for e in detail), detail


def test_a_held_gain_is_a_run_event(lease_holder):
    """A gain bounded away from convergence (max_gain 1.02, 2 deg) is held after max_cycles: the
    stored run's events carry the warning once."""
    settings = {"amplitude_phase_control": {"enabled": True, "max_gain": 1.02, "max_phase_deg": 2.0, "max_cycles": 8}}
    profile = {**SINE_10HZ, "reference": [{**SINE_10HZ["reference"][0], "duration_s": 2.0}]}
    started = lease_holder.post("/runs", json={"profile": profile, "controller": settings})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    assert wait_run_final(lease_holder, run_id, 60)["state"] == "done"
    events = lease_holder.get(f"/runs/{run_id}/events").json()
    (held,) = [e for e in events if e["kind"] == "compensator"]
    assert held["compensator"] == "amplitude_phase" and "did not converge within 8 cycles: it holds its gain" in held["message"]


OPEN_LOOP = {
    "name": "api open loop",
    "mode": "open_loop",
    "reference": [{"type": "sine", "duration_s": 3.0, "amplitude": 0.5, "freq_hz": 1.0}],
}
HELD_ONLY = {"name": "api hold", "reference": [{"type": "hold", "duration_s": 1.0, "value": 500.0}]}
SPRING = {
    "name": "api spring",
    "reference": [{"type": "hold", "duration_s": 2.0, "value": 0.0}],
    "test_article": [{"type": "sine", "duration_s": 2.0, "amplitude": 1.0, "freq_hz": 1.0}],
    "virtual_load": {"model": "spring_damper_mass", "stiffness_n_per_mm": 100.0, "max_force_n": 2000.0},
}


@pytest.mark.parametrize(
    ("profile", "key", "reason"),
    [
        (OPEN_LOOP, "amplitude_phase_control", "an open-loop profile has no force loop"),
        (HELD_ONLY, "amplitude_phase_control", "no sine or sweep segment"),
        (HELD_ONLY, "peak_valley_control", "no sine or sweep segment"),
        (SPRING, "peak_valley_control", "virtual load"),
    ],
)
def test_a_compensator_on_a_profile_it_cannot_apply_to_is_422(lease_holder, profile, key, reason):
    """POST /runs refuses a compensator switched on for a profile whose target it would pass
    through, naming controller.<compensator>.enabled; nothing starts."""
    response = lease_holder.post("/runs", json={"profile": profile, "controller": {key: {"enabled": True}}})
    assert response.status_code == 422, response.text
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "controller", key, "enabled"] and reason in error["msg"], error
    assert lease_holder.get("/bench").json()["state"] in ("idle", "armed")


def test_switching_apc_on_during_an_open_loop_run_is_422(lease_holder):
    """PUT /bench/controller during an open-loop run refuses APC switched on, naming the field;
    the run goes on and ends as it would."""
    started = lease_holder.post("/runs", json={"profile": OPEN_LOOP})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    wait_until(lambda: ((lease_holder.get("/bench").json()["run"] or {}).get("rows") or 0) >= 500, 15, what="half a second of the run")
    response = lease_holder.put("/bench/controller", json={"controller": {"amplitude_phase_control": {"enabled": True}}})
    assert response.status_code == 422, response.text
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "controller", "amplitude_phase_control", "enabled"] and "open-loop" in error["msg"]
    run = wait_run_final(lease_holder, run_id, 60)
    assert run["state"] == "done" and run["settings_history"] == []


def test_the_prediction_returns_the_compensators_report(lease_holder):
    """POST /profiles/{id}/predict with the controller overrides a run takes: APC's held gain (at
    the cycle past max_cycles) in ``compensator``, as the prediction's meta and the CLI have it;
    APC off, it is null; bad settings and a compensator that cannot apply are 422 naming the
    field, as for a run."""
    sine = {**SINE_10HZ, "name": unique("api predict apc 10 Hz"), "reference": [{**SINE_10HZ["reference"][0], "duration_s": 2.0}]}
    stored = lease_holder.post("/profiles", json=sine)
    assert stored.status_code == 201, stored.text
    predict = f"/profiles/{stored.json()['id']}/predict"
    plain = lease_holder.post(predict)
    assert plain.status_code == 200, plain.text
    assert plain.json()["compensator"] is None
    held_settings = {"enabled": True, "max_gain": 1.02, "max_phase_deg": 2.0, "max_cycles": 8}
    held = lease_holder.post(predict, json={"controller": {"amplitude_phase_control": held_settings}})
    assert held.status_code == 200, held.text
    report = held.json()["compensator"]
    assert report["method"] == "apc" and report["held"] is True and 8.0 < report["held_at_cycle"] <= 8.011, report
    assert 1 / 1.02 - 1e-9 <= report["gain"] <= 1.02 + 1e-9 and report["phase_deg"] == pytest.approx(2.0, abs=1e-6)
    assert held.json()["metrics"] != plain.json()["metrics"]  # the prediction ran with the overrides

    for body, loc, reason in (
        ({"amplitude_phase_control": {"max_gain": 0.5}}, ["amplitude_phase_control", "max_gain"], "greater than 1"),
        ({"amplitude_phase_control": {"enabled": True}, "peak_valley_control": {"enabled": True}}, None, "exclusive"),
    ):
        refused = lease_holder.post(predict, json={"controller": body})
        assert refused.status_code == 422, refused.text
        (error,) = refused.json()["detail"]
        assert (loc is None or error["loc"] == ["body", "controller", *loc]) and reason in error["msg"], error
    open_loop = lease_holder.post("/profiles", json={**OPEN_LOOP, "name": unique("api predict open loop")}).json()
    refused = lease_holder.post(f"/profiles/{open_loop['id']}/predict", json={"controller": {"amplitude_phase_control": {"enabled": True}}})
    assert refused.status_code == 422, refused.text
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "controller", "amplitude_phase_control", "enabled"] and "open-loop" in error["msg"], error
