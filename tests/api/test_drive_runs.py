"""Runs that play a stored drive, on a real server: the loop follows the drive (``drive_n``) while
the target stays the profile's reference, so the noise-free error falls against the same profile
run without it; the run records the drive it played; a drive that does not fit the run is 422
naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from tests.api.live import unique, wait_run_final, wait_until
from tests.api.test_drives import chirp, stored_profile, wait_drive

PERIOD_S = 0.001


@pytest.fixture
def operator(idle_bench, make_user):
    _, _, http = make_user("operator")
    yield http
    http.delete("/bench/lease")


def learnt_drive(http, profile_id: int) -> dict:
    started = http.post("/drives", json={"profile_id": profile_id, "iterations": 3, "model_only": True})
    assert started.status_code == 202, started.text
    done = wait_drive(http, started.json()["id"], lambda d: d["state"] not in ("queued", "running"), what="the drive to end")
    assert done["state"] == "done", done
    return done


def finished_run(http, body: dict) -> dict:
    started = http.post("/runs", json=body)
    assert started.status_code == 201, started.text
    run = wait_run_final(http, started.json()["id"], 90)
    assert run["state"] == "done", run
    return run


def test_a_run_playing_a_drive_follows_its_target_better_and_records_the_drive(operator):
    profile_id = stored_profile(operator, chirp("played chirp"))
    drive = learnt_drive(operator, profile_id)
    assert operator.post("/bench/lease").status_code == 200

    plain = finished_run(operator, {"profile_id": profile_id})
    started = operator.post("/runs", json={"profile_id": profile_id, "drive_id": drive["id"]})
    assert started.status_code == 201, started.text
    wait_until(lambda: ((operator.get("/bench").json()["run"] or {}).get("rows") or 0) >= 500, 15, what="half a second of the run")
    joined = operator.put("/bench/controller", json={"controller": {"amplitude_phase_control": {"enabled": True}}})
    assert joined.status_code == 422, joined.text
    assert joined.json()["detail"][0]["loc"] == ["body", "controller", "amplitude_phase_control", "enabled"]
    played = wait_run_final(operator, started.json()["id"], 90)
    assert played["state"] == "done" and played["settings_history"] == [], played

    # Both judged on the noise-free force against the same target: the drive cuts the error.
    plain_n, played_n = plain["metrics"]["rms_error_true_n"], played["metrics"]["rms_error_true_n"]
    assert plain_n > 40.0, plain["metrics"]
    assert played_n < plain_n / 4, (plain_n, played_n)
    print(f"\nnoise-free rms error of the chirp: {plain_n:.1f} N alone, {played_n:.1f} N playing drive {drive['id']}")
    assert plain["compensator"] == {"method": "none", "settings": None, "drive_id": None, "drive_iteration": None, "final": {}}
    record = played["compensator"]
    assert (record["method"], record["drive_id"], record["drive_iteration"]) == ("drive", drive["id"], drive["final"]["kept_index"])
    assert record["settings"] is None and record["final"] == {}
    assert record["drive_saturation"]["feasible"] is True and 0 < record["drive_saturation"]["min_margin"] < 1

    # The loop followed the drive; the target recorded is the profile's reference.
    names = "force_ref_n,drive_n"
    runs = [operator.get(f"/runs/{r['id']}/data", params={"channels": names, "max_points": 200_000}).json() for r in (plain, played)]
    samples = operator.get(f"/drives/{drive['id']}/samples", params={"max_points": 200_000}).json()
    size = len(samples["drive_n"])
    target = np.asarray(runs[0]["channels"]["force_ref_n"][:size])
    np.testing.assert_array_equal(runs[0]["channels"]["drive_n"][:size], target)  # no drive: the loop follows the target
    np.testing.assert_array_equal(runs[1]["channels"]["force_ref_n"][:size], target)
    np.testing.assert_allclose(runs[1]["channels"]["drive_n"][:size], samples["drive_n"], atol=1e-3)
    assert np.max(np.abs(np.asarray(samples["drive_n"]) - target)) > 50.0


@pytest.mark.parametrize("case", ["unknown", "inline", "other_version", "other_controller", "with_apc"])
def test_a_drive_that_does_not_fit_the_run_is_refused_naming_the_field(operator, case):
    profile_id = stored_profile(operator, chirp(f"refused chirp {case}"))
    drive = learnt_drive(operator, profile_id) if case != "unknown" else {"id": 2**31 - 1}
    body = {"profile_id": profile_id, "drive_id": drive["id"]}
    field, reason = "drive_id", ""
    if case == "unknown":
        reason = f"no drive {drive['id']}"
    elif case == "inline":
        body = {"profile": chirp("inline"), "drive_id": drive["id"]}
        reason = "give profile_id"
    elif case == "other_version":
        assert operator.put(f"/profiles/{profile_id}", json=chirp("refused chirp", amplitude=1200)).status_code == 200
        reason = "learnt for version 1"
    elif case == "other_controller":
        body["controller"] = {"kp_v_per_n": 0.005}
        field, reason = "controller", "other controller settings (kp_v_per_n)"
    elif case == "with_apc":
        body["controller"] = {"amplitude_phase_control": {"enabled": True}}
        field, reason = "controller", "other controller settings (amplitude_phase_control)"
    assert operator.post("/bench/lease").status_code == 200
    refused = operator.post("/runs", json=body)
    assert refused.status_code == 422, refused.text
    (detail,) = refused.json()["detail"]
    assert detail["loc"] == ["body", field] and reason in detail["msg"], detail
    assert operator.get("/bench").json()["state"] == "idle"  # nothing armed


def test_a_plan_step_plays_the_drive_it_names_and_only_that_step(operator):
    profile_id = stored_profile(operator, chirp("plan played chirp", duration_s=2.0))
    drive = learnt_drive(operator, profile_id)
    steps = [
        {"name": "plain", "profile_id": profile_id},
        {"name": "played", "profile_id": profile_id, "drive_id": drive["id"], "criteria": [{"metric": "rms_error_true_n", "upper": 40}]},
    ]
    plan = operator.post("/plans", json={"name": unique("drive plan"), "steps": steps})
    assert plan.status_code == 201, plan.text
    assert operator.post("/bench/lease").status_code == 200
    started = operator.post(f"/plans/{plan.json()['id']}/executions")
    assert started.status_code == 201, started.text
    eid = started.json()["id"]
    ended = wait_until(
        lambda: (body := operator.get(f"/executions/{eid}").json()) and body["state"] not in ("running", "paused") and body,
        120,
        interval_s=0.3,
        what="the execution to end",
    )
    assert ended["verdict"] == "pass", [s["message"] for s in ended["steps"]]
    plain, played = (operator.get(f"/runs/{s['run_id']}").json() for s in ended["steps"])
    assert plain["compensator"]["method"] == "none" and plain["compensator"]["drive_id"] is None
    assert played["compensator"]["method"] == "drive" and played["compensator"]["drive_id"] == drive["id"]
    assert played["metrics"]["rms_error_true_n"] < plain["metrics"]["rms_error_true_n"] / 4

    inline = {"name": "inline", "profile": chirp("inline"), "drive_id": drive["id"]}
    refused = operator.post("/plans", json={"name": unique("bad drive plan"), "steps": [inline]})
    assert refused.status_code == 422 and "give profile_key or profile_id" in refused.text, refused.text
