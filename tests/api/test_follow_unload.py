"""On a real server: a 300 N/mm spring run aborted mid-sine unloads following the test article
(the recorded force stays small after the ramp while the article moves on, and the run's events
say how the unload ended); the operator's valve-off closes the valve of that unload at once;
bad follow settings and an FMU path outside the allowed directories get 422 naming the field."""

from __future__ import annotations

import time

import numpy as np

from tests.api.live import wait_bench_state, wait_run_final, wait_until

RATE_N_PER_S = 20_000.0  # the shipped bench's interlocks.unload_rate_n_per_s


def _spring(duration_s: float) -> dict:
    """The shipped 300 N/mm spring against a 5 mm, 2 Hz sine, ``duration_s`` long."""
    return {
        "name": f"Follow-unload spring {duration_s:g} s",
        "mode": "force",
        "fade_in_s": 0.5,
        "fade_out_s": 0.5,
        "reference": [{"type": "hold", "duration_s": duration_s, "value": 0}],
        "test_article": [{"type": "sine", "duration_s": duration_s, "amplitude": 5, "freq_hz": 2}],
        "virtual_load": {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "max_force_n": 5000},
    }


def _abort_mid_sine(http, duration_s: float, after_rows: int = 1625) -> str:
    started = http.post("/runs", json={"profile": _spring(duration_s)})
    assert started.status_code == 201, (started.text, http.get("/bench").json()["trip"])
    wait_until(lambda: (http.get("/bench").json().get("run") or {}).get("rows", 0) >= after_rows, 30, what="the run under way")
    assert http.post("/bench/abort").status_code == 200
    return started.json()["id"]


def _unload_events(http, run_id: str) -> list[dict]:
    return [e for e in http.get(f"/runs/{run_id}/events").json() if e["kind"] == "unload"]


def test_an_aborted_spring_run_follows_the_article_to_a_stop_with_the_force_small(idle_bench, make_user):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    run_id = _abort_mid_sine(http, 4.0)
    run = wait_run_final(http, run_id, 60)
    assert run["state"] == "aborted"
    wanted = "force_n,force_ref_n,test_setpoint_mm,virtual_load_n"
    data = http.get(f"/runs/{run_id}/data", params={"channels": wanted, "max_points": 20_000}).json()
    force, reference = np.asarray(data["channels"]["force_n"]), np.asarray(data["channels"]["force_ref_n"])
    setpoint, time_s = np.asarray(data["channels"]["test_setpoint_mm"]), np.asarray(data["time_s"])
    zero = np.flatnonzero(np.asarray(data["channels"]["virtual_load_n"]) != 0)[-1] + 1  # the unload's first row
    ramp_end = zero + int(np.ceil(abs(reference[zero]) / RATE_N_PER_S / run["period_s"])) + 1
    assert np.abs(force[zero - 500 : zero]).max() > 800 and not reference[ramp_end:].any()  # the spring had pushed
    assert np.ptp(setpoint[ramp_end:]) > 5  # the article went on along its sine ...
    assert np.abs(force[ramp_end:]).max() < 300  # ... the force held near zero
    assert time_s[-1] > 3.9  # until the sine's end, where the article stopped
    (event,) = _unload_events(http, run_id)
    assert event["ended"] == "article_stopped" and "stopped" in event["message"]
    assert wait_bench_state(http, "idle", 10)["valve_enabled"] is False
    assert http.delete("/bench/lease").status_code == 204


def test_the_operator_valve_off_closes_a_following_unload_at_once(idle_bench, make_user):
    _, _, ann = make_user("operator", "ann")
    _, _, bob = make_user("operator", "bob")  # any operator may close the valve
    _, _, viewer = make_user("viewer")
    assert ann.post("/bench/lease").status_code == 200
    run_id = _abort_mid_sine(ann, 10.0)
    wait_bench_state(ann, "unloading", 5)  # 8 s of sine left to follow
    assert viewer.post("/bench/valve-off").status_code == 403
    asked = time.monotonic()
    closed = bob.post("/bench/valve-off")
    assert closed.status_code == 200 and closed.json()["state"] == "idle", closed.text
    assert time.monotonic() - asked < 2  # the worker's own answer: the valve is off
    assert wait_bench_state(bob, "idle", 2)["valve_enabled"] is False
    run = wait_run_final(ann, run_id, 30)
    assert run["state"] == "aborted" and run["duration_s"] < 4
    (event,) = _unload_events(ann, run_id)
    assert event["ended"] == "valve_closed" and event["message"] == "the operator closed the valve"
    refused = bob.post("/bench/valve-off")
    assert refused.status_code == 409 and "already closed" in refused.json()["detail"]
    assert ann.delete("/bench/lease").status_code == 204


def test_bad_follow_settings_and_an_fmu_outside_the_allowed_directories_get_422(idle_bench, admin, make_user):
    config = admin.get("/bench").json()["configuration"]
    config["interlocks"]["unload_follow_max_s"] = -1
    refused = admin.post("/bench/config", json={"config": config, "comment": "must be refused"})
    assert refused.status_code == 422, refused.text
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "config"]  # a bench configuration's errors name the key in the message
    assert "interlocks.unload_follow_max_s" in error["msg"] and "greater than or equal to 0" in error["msg"], error

    _, _, http = make_user("operator")
    body = _spring(2.0)
    body["virtual_load"] = {
        "model": "fmu",
        "path": "/bin/sh",
        "inputs": {"position_mm": "x_mm"},
        "outputs": {"force_n": "F_n"},
        "max_force_n": 5000,
    }
    refused = http.post("/profiles/check", json={"profile": body})
    assert refused.status_code == 422, refused.text
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "profile", "virtual_load", "path"]
    assert "outside the directories FMUs may be loaded from" in error["msg"] and "LOADSIM_FMU_DIRS" in error["msg"]
