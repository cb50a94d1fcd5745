"""Drive iteration on a real server: started as a heavy background job for a stored profile version,
its progress per repeat on the stream, its history, final figures, samples and report read back by
viewers; one at a time; a cancel keeps the repeats done; refused while the bench is armed; 422
naming the field; a plan's iterate steps run unattended."""

from __future__ import annotations

import json

import httpx
import pytest
from websockets.sync.client import connect

from tests.api.live import audit_entries, bearer, short_profile, unique, wait_until

ENDED = ("done", "cancelled", "failed", "interrupted")


def chirp(name: str, duration_s: float = 4.0, amplitude: float = 1500.0) -> dict:
    return {
        "name": name,
        "fade_in_s": 0.5,
        "fade_out_s": 0.5,
        "reference": [
            {"type": "chirp", "duration_s": duration_s, "amplitude": amplitude, "start_hz": 0.5, "end_hz": 10, "sweep": "linear"}
        ],
    }


def stored_profile(http: httpx.Client, body: dict) -> int:
    made = http.post("/profiles", json=body)
    assert made.status_code == 201, made.text
    return made.json()["id"]


def wait_drive(http: httpx.Client, drive_id: int, predicate, timeout_s: float = 180.0, what: str = "") -> dict:
    return wait_until(
        lambda: (body := http.get(f"/drives/{drive_id}").json()) and predicate(body) and body,
        timeout_s,
        interval_s=0.2,
        what=what or f"drive {drive_id}",
    )


def test_a_drive_is_learnt_for_a_profile_version_and_read_back(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    profile_id = stored_profile(http, chirp("drive chirp"))
    assert http.put(f"/profiles/{profile_id}", json=chirp("drive chirp", amplitude=1200)).status_code == 200  # version 2

    started = http.post("/drives", json={"profile_id": profile_id, "version": 1, "iterations": 3, "model_only": True})
    assert started.status_code == 202, started.text
    body = started.json()
    assert body["state"] in ("queued", "running") and (body["profile_version"], body["method"], body["max_iterations"]) == (1, "drive", 3)
    drive_id, job_id = body["id"], body["job_id"]
    job = http.get(f"/jobs/{job_id}").json()
    assert job["kind"] == "drive_iteration" and job["heavy"] is True
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10) as ws:  # progress over the stream
        streamed = wait_until(
            lambda: next((j for j in json.loads(ws.recv(timeout=5))["jobs"] if j["id"] == job_id and j["progress"] > 0), None),
            60,
            what="the iteration's progress in a frame",
        )
    assert streamed["message"].startswith("repeat "), streamed

    done = wait_drive(http, drive_id, lambda d: d["state"] in ENDED, what="the drive to end")
    assert done["state"] == "done", done
    history, final = done["history"], done["final"]
    assert [h["index"] for h in history] == [0, 1, 2, 3] and history[0]["frf"] is None and history[0]["accepted"]
    assert all(len(h["frf"]["freq_hz"]) == len(h["frf"]["magnitude"]) == len(h["frf"]["coherence"]) > 20 for h in history[1:])
    kept = [h for h in history if h["accepted"]]
    assert final["rms_error_n"] == kept[-1]["rms_error_n"] and final["initial_rms_error_n"] == history[0]["rms_error_n"]
    assert final["reduction"] >= 10 and final["noise_floor_n"] == 0.0 and final["stopped"] == "done"
    assert final["drive_saturation"]["feasible"] is True and 0 < final["drive_saturation"]["min_margin"] < 1
    assert done["bench_config_version_id"] >= 1 and done["controller"]["period_s"] == 0.001
    assert http.get(f"/jobs/{job_id}").json()["result"]["drive_id"] == drive_id

    # Viewers read it all; only operators start and cancel.
    _, _, viewer = make_user("viewer")
    assert viewer.get(f"/drives/{drive_id}").json()["history"] == history
    assert viewer.get("/drives", params={"profile_id": profile_id}).json()[0]["id"] == drive_id
    samples = viewer.get(f"/drives/{drive_id}/samples", params={"max_points": 600}).json()
    assert samples["period_s"] == 0.001 and samples["samples"] == 4001
    assert 100 < len(samples["time_s"]) <= 600 and max(samples["target_n"]) == pytest.approx(1500, rel=0.01)  # version 1's amplitude
    whole = viewer.get(f"/drives/{drive_id}/samples", params={"max_points": 200_000}).json()  # every sample
    assert len(whole["time_s"]) == 4001 and max(whole["target_n"]) == max(samples["target_n"])  # the decimation kept the peak
    error = max(abs(t - f) for t, f in zip(whole["target_n"], whole["force_n"], strict=True))
    assert error == pytest.approx(final["max_abs_error_n"], abs=0.01)  # the force of the kept repeat
    correction = max(abs(d - t) for d, t in zip(whole["drive_n"], whole["target_n"], strict=True))
    assert correction > final["initial_rms_error_n"]  # the drive is not the target: it corrects the error the loop alone leaves
    report = viewer.get(f"/drives/{drive_id}/report")
    assert report.status_code == 200 and f'filename="drive-{drive_id}-report.html"' in report.headers["content-disposition"]
    for text in ("Iteration history", "Responses learnt through", "Target, force and drive", "drive&#x27;s own saturation margin"):
        assert text in report.text, text
    assert viewer.post("/drives", json={"profile_id": profile_id}).status_code == 403
    assert viewer.post(f"/drives/{drive_id}/cancel").status_code == 403
    refused = http.post(f"/drives/{drive_id}/cancel")
    assert refused.status_code == 409 and "only a queued or running" in refused.json()["detail"]

    # A drive is not a version of the profile.
    assert http.get(f"/profiles/{profile_id}").json()["versions"] == [1, 2]
    (entry,) = audit_entries(server.server, "drive_started", str(drive_id))
    assert entry.details["job_id"] == job_id and entry.details["version"] == 1


def test_cancel_keeps_the_repeats_done(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    # Noise-free, the error falls repeat after repeat, so the iteration is still going when the cancel comes
    # (with sensor noise it ends by itself within a few repeats once the gain has been halved to its least).
    profile_id = stored_profile(http, chirp("drive chirp, cancelled", duration_s=30))
    started = http.post("/drives", json={"profile_id": profile_id, "iterations": 50, "model_only": True})
    assert started.status_code == 202, started.text
    drive_id = started.json()["id"]
    second = http.post("/drives", json={"profile_id": profile_id})
    assert (
        second.status_code == 409 and f"drive {drive_id} is" in second.json()["detail"] and "one drive iteration at a time" in second.text
    )
    wait_drive(http, drive_id, lambda d: len(d["history"]) >= 2 or d["state"] in ENDED, what="two repeats")
    cancelled = http.post(f"/drives/{drive_id}/cancel")
    assert cancelled.status_code == 200, cancelled.text
    ended = wait_drive(http, drive_id, lambda d: d["state"] in ENDED, what="the drive to stop")
    assert ended["state"] == "cancelled", ended
    assert 2 <= len(ended["history"]) < 51 and ended["final"]["stopped"] == "cancelled"
    assert ended["final"]["noise_floor_n"] == 0 and ended["final"]["iterations_run"] == len(ended["history"]) - 1
    assert ended["final"]["rms_error_n"] < ended["history"][0]["rms_error_n"]  # the best drive so far is kept
    assert http.get(f"/drives/{drive_id}/samples").status_code == 200
    assert http.get(f"/jobs/{ended['job_id']}").json()["state"] == "cancelled"
    assert len(audit_entries(server.server, "drive_cancelled", str(drive_id))) == 1


def test_refused_while_the_bench_is_armed(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    profile_id = stored_profile(http, chirp("drive chirp, armed"))
    assert http.post("/bench/lease").status_code == 200
    try:
        assert http.post("/bench/arm").status_code == 200
        refused = http.post("/drives", json={"profile_id": profile_id})
        assert refused.status_code == 409 and "needs both cores" in refused.json()["detail"], refused.text
    finally:
        http.delete("/bench/lease")  # disarms
    assert not any(d["profile_id"] == profile_id for d in http.get("/drives").json())  # nothing half-written


def test_bad_input_is_a_422_naming_the_field(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    profile_id = stored_profile(http, chirp("drive chirp, bad input"))
    open_loop = stored_profile(
        http, {"name": "valve sine", "mode": "open_loop", "reference": [{"type": "sine", "duration_s": 2, "amplitude": 1, "freq_hz": 1}]}
    )
    saturating = stored_profile(http, chirp("too much", amplitude=9000))

    def refused(body: dict, loc: list, text: str) -> dict:
        answer = http.post("/drives", json=body)
        assert answer.status_code == 422, answer.text
        (error,) = [e for e in answer.json()["detail"] if e["loc"] == loc]
        assert text in error["msg"], error
        return error

    refused({"profile_id": profile_id, "iterations": 0}, ["body", "iterations"], "greater than or equal to 1")
    refused({"profile_id": profile_id, "iterations": 51}, ["body", "iterations"], "less than or equal to 50")
    refused({"profile_id": profile_id, "target_rms_n": -1}, ["body", "target_rms_n"], "greater than or equal to 0")
    refused({"profile_id": profile_id, "samples": 3}, ["body", "samples"], "Extra inputs")
    refused({"profile_id": 2**31 - 1}, ["body", "profile_id"], f"no profile {2**31 - 1}")
    refused({"profile_id": profile_id, "version": 9}, ["body", "version"], "has no version 9")
    refused({"profile_id": open_loop}, ["body", "profile_id"], "open_loop")
    error = refused({"profile_id": saturating}, ["body", "profile_id"], "saturates the valve")
    assert error["type"] == "value_error.saturation" and error["feasible"] is False and error["violations"]
    refused({"profile_id": profile_id, "controller": {"period_s": 0.002}}, ["body", "controller"], "period_s")
    assert http.get("/drives/999999").status_code == 404


def test_a_plan_iterates_a_drive_unattended_and_grades_its_final_error(idle_bench, make_user, server):
    """Over REST: a plan's iterate steps learn drives for a stored profile as jobs (the armed bench
    disarmed first) and are graded by their final rms error (one reaches it, one cannot in a single
    repeat); a run step follows on the bench."""
    _, _, http = make_user("operator")
    profile_id = stored_profile(http, chirp("drive chirp, plan"))
    steps = [
        {"name": "compensate", "profile_id": profile_id, "iterate": {"max_repeats": 3, "until_rms_error_n": 20}},
        {"name": "too strict", "profile_id": profile_id, "iterate": {"max_repeats": 1, "until_rms_error_n": 0.01, "model_only": True}},
        {"name": "then a run", "profile": short_profile(1.0), "criteria": [{"metric": "saturated_fraction", "equals": 0}]},
    ]
    plan = http.post("/plans", json={"name": unique("iterate plan"), "on_failure": "continue", "steps": steps})
    assert plan.status_code == 201, plan.text
    assert http.post("/bench/lease").status_code == 200
    armed = http.post("/bench/arm")
    assert armed.status_code == 200, armed.text  # the iterate step disarms it
    started = http.post(f"/plans/{plan.json()['id']}/executions")
    assert started.status_code == 201, started.text
    eid = started.json()["id"]
    ended = wait_until(
        lambda: (body := http.get(f"/executions/{eid}").json()) and body["state"] not in ("running", "paused") and body,
        240,
        interval_s=0.3,
        what="the execution to end",
    )
    assert ended["verdict"] == "fail", ended
    compensate, strict, run = ended["steps"]
    assert (compensate["state"], strict["state"], run["state"]) == ("passed", "failed", "passed"), [s["message"] for s in ended["steps"]]
    assert compensate["run_id"] is None and run["run_id"] is not None
    ((measurement,),) = [compensate["measurements"]]
    assert measurement["metric"] == "rms_error_n" and measurement["upper"] == 20 and measurement["value"] <= 20
    ((strict_measurement,),) = [strict["measurements"]]
    assert strict_measurement["passed"] is False and strict_measurement["text"].endswith("limit <= 0.01 N: FAIL")
    drive_id = int(compensate["message"].split()[1].rstrip(":"))
    drive = http.get(f"/drives/{drive_id}").json()
    assert drive["state"] == "done" and drive["final"]["rms_error_n"] == measurement["value"] and drive["target_rms_n"] == 20
    assert drive["final"]["stopped"] == "done" and len(drive["history"]) <= 4
    (entry,) = audit_entries(server.server, "drive_started", str(drive_id))
    assert entry.details["execution"] == eid

    inline = {"name": "inline", "profile": short_profile(1.0), "iterate": {"until_rms_error_n": 5}}
    refused = http.post("/plans", json={"name": unique("bad iterate"), "steps": [inline]})
    assert refused.status_code == 422 and "give profile_key or profile_id" in refused.text, refused.text
    graded = {
        "name": "graded",
        "profile_id": profile_id,
        "iterate": {"until_rms_error_n": 5},
        "criteria": [{"metric": "rms_error_n", "upper": 1}],
    }
    refused = http.post("/plans", json={"name": unique("bad iterate"), "steps": [graded]})
    assert refused.status_code == 422 and "leave out criteria" in refused.text, refused.text
