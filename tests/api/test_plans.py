"""Test plans and unattended executions on a real server: the thesis loading battery to a
verdict, refusals (422, 403, 409), abort mid-run, pause and continue, the stream's field.

Runs are paced in real time, so each test runs as few and as short runs as it can.
"""

from __future__ import annotations

import html
import json
import time

from websockets.sync.client import connect

from loadsim.plans import load_plan
from loadsim.profiles import profiles_dir
from tests.api.live import CHIRP_5S, bearer, short_profile, unique, wait_run_final, wait_until

SHIPPED_PLAN = profiles_dir() / "plans" / "thesis-loading.yaml"


def shipped_plan(name: str) -> dict:
    return load_plan(SHIPPED_PLAN).model_dump(mode="json") | {"name": name}


def short_plan(name: str, duration_s: float = 1.0, **step) -> dict:
    criteria = [{"metric": "rms_error_n", "upper": 500}, {"metric": "saturated_fraction", "equals": 0}]
    return {"name": name, "steps": [{"name": "short sine", "profile": short_profile(duration_s), "criteria": criteria, **step}]}


def wait_execution(http, execution_id: int, predicate, timeout_s: float, what: str) -> dict:
    def check():
        body = http.get(f"/executions/{execution_id}").json()
        return body if predicate(body) else None

    return wait_until(check, timeout_s, interval_s=0.2, what=what)


def wait_ended(http, execution_id: int, timeout_s: float = 120.0) -> dict:
    return wait_execution(
        http, execution_id, lambda e: e["state"] not in ("running", "paused"), timeout_s, f"execution {execution_id} to end"
    )


def frame_with_execution(ws, predicate, timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        frame = json.loads(ws.recv(timeout=5))
        if frame["execution"] is not None and predicate(frame["execution"]):
            return frame
    raise AssertionError(f"no frame with such an execution field within {timeout_s:g} s")


def test_the_thesis_loading_battery_runs_unattended_to_a_verdict(server, make_user, idle_bench):
    """Three 10 s thesis profiles over REST: 3 kN passes; 7.5 kN and 10 kN saturate the valve
    (run with allow_saturation) and fail on saturated_fraction, with value and limit recorded.
    Meanwhile the lease is the execution's and manual control is refused, naming it."""
    name = unique("thesis battery")
    operator, _, http = make_user("operator")
    _, _, other = make_user("operator")
    plan = http.post("/plans", json=shipped_plan(name))
    assert plan.status_code == 201, plan.text
    assert plan.json()["version"] == 1 and plan.json()["versions"] == [1]
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10) as ws:
        frame = json.loads(ws.recv(timeout=5))
        assert frame["execution"] is None  # nothing going on yet
        started = http.post(f"/plans/{plan.json()['id']}/executions", json={"version": None})
        assert started.status_code == 201, started.text
        execution = started.json()
        eid = execution["id"]
        assert (execution["state"], execution["verdict"], execution["operator"], execution["plan_version"]) == (
            "running",
            None,
            operator,
            1,
        )
        assert [(s["index"], s["step_index"], s["repeat_index"]) for s in execution["steps"]] == [(0, 0, 0), (1, 1, 0), (2, 2, 0)]

        frame = frame_with_execution(ws, lambda e: e["id"] == eid and e["current"] is not None)
        assert frame["execution"] | {"current": 0, "step_name": "Loading 3 kN at 5 Hz", "message": ""} == frame["execution"]
        assert (frame["execution"]["plan_name"], frame["execution"]["state"], frame["execution"]["total"]) == (name, "running", 3)
        assert frame["execution"]["repeat_index"] == 0
        assert frame["bench"]["lease"]["purpose"] == f"plan {name}"

    # The execution holds the lease; its operator's own controls are refused, naming it.
    renewed = http.post("/bench/lease")
    assert renewed.status_code == 200 and renewed.json()["purpose"] == f"plan {name}"
    for response in (http.delete("/bench/lease"), http.post("/runs", json={"profile": short_profile()})):
        assert response.status_code == 409 and f"execution {eid}" in response.json()["detail"], response.text
    assert http.post(f"/plans/{plan.json()['id']}/executions").status_code == 409  # a second execution
    assert other.post(f"/plans/{plan.json()['id']}/executions").status_code == 409  # another user
    assert http.post(f"/executions/{eid}/continue").status_code == 409  # not paused

    ended = wait_ended(http, eid, timeout_s=150)
    assert (ended["state"], ended["verdict"], ended["current"]) == ("failed", "fail", None), ended
    assert ended["ended_at"] is not None and ended["ended_at"].endswith("Z")
    states = [(s["state"], s["run_state"]) for s in ended["steps"]]
    assert states == [("passed", "done"), ("failed", "done"), ("failed", "done")], ended["steps"]
    first, second, third = ended["steps"]
    assert all(m["passed"] for m in first["measurements"]) and len(first["measurements"]) == 3
    for step, amplitude in ((second, 7500), (third, 10000)):
        saturation = next(m for m in step["measurements"] if m["metric"] == "saturated_fraction")
        assert saturation["value"] > 0.01 and saturation["upper"] == 0.01 and saturation["unit"] == "" and saturation["passed"] is False
        assert saturation["text"].startswith("saturated_fraction = ") and saturation["text"].endswith("limit <= 0.01: FAIL")
        assert step["message"].endswith("criteria failed")
        run = http.get(f"/runs/{step['run_id']}").json()
        assert run["allow_saturation"] is True and run["metrics"]["saturated_fraction"] == saturation["value"]
        peak = next(m for m in step["measurements"] if m["metric"] == "peak_force_n")
        assert peak["lower"] == 0.9 * amplitude and peak["value"] == run["metrics"]["peak_force_n"]
    assert http.get("/bench").json()["lease"] is None  # released at the end
    report = http.get(f"/executions/{eid}/report", params={"max_points": 300})
    assert report.status_code == 200 and report.headers["content-type"].startswith("text/html")
    page = report.text
    assert f"Test plan {name}: failed" in page and page.count('data-figure-for="') >= 3 * 6
    for step in ended["steps"]:
        assert f"{step['name']} (repeat 1): {step['state']}" in page and f'id="{step["run_id"]}-force"' in page
        assert all(html.escape(m["text"]) in page for m in step["measurements"])
    listed = http.get("/executions", params={"limit": 5}).json()
    assert listed[0]["id"] == eid


def test_plans_are_validated_versioned_and_guarded_by_roles(server, make_user, idle_bench):
    _, _, http = make_user("operator")
    _, _, viewer = make_user("viewer")
    name = unique("validated")

    def refused(body: dict) -> list[dict]:
        response = http.post("/plans", json=body)
        assert response.status_code == 422, response.text
        return response.json()["detail"]

    good = short_plan(name)
    bad_metric = good | {"steps": [good["steps"][0] | {"criteria": [{"metric": "rms_error", "upper": 1}]}]}
    (error,) = refused(bad_metric)
    assert error["loc"] == ["body", "steps", 0, "criteria", 0, "metric"] and "unknown metric 'rms_error'" in error["msg"]
    above_nyquist = [{"metric": "gain_db_at_hz[5]", "lower": -1}, {"metric": "gain_db_at_hz[600]", "lower": -1}]
    (error,) = refused(good | {"steps": [good["steps"][0] | {"criteria": above_nyquist}]})
    assert error["loc"] == ["body", "steps", 0, "criteria", 1, "metric"]
    assert error["msg"] == "600 Hz is not below 500 Hz, the Nyquist frequency of the 1000 Hz loop's record"
    (error,) = refused(good | {"steps": [good["steps"][0] | {"criteria": [{"metric": "rms_error_n"}]}]})
    assert error["loc"] == ["body", "steps", 0, "criteria", 0] and "at least one of" in error["msg"]
    (error,) = refused(good | {"steps": []})
    assert error["loc"] == ["body", "steps"]
    two = good | {"steps": [good["steps"][0], {"name": "x", "profile_key": "thesis/no-such-profile"}]}
    (error,) = refused(two)
    assert error["loc"] == ["body", "steps", 1, "profile_key"] and "no-such-profile" in error["msg"]
    (error,) = refused(good | {"steps": [{"name": "x", "profile_id": 2**31 - 1}]})
    assert error["loc"] == ["body", "steps", 0, "profile_id"]
    (error,) = refused(good | {"steps": [good["steps"][0] | {"limits": {"force_limit_n": 1e9}}]})
    assert error["loc"] == ["body", "steps", 0, "limits"]

    assert viewer.post("/plans", json=good).status_code == 403
    created = http.post("/plans", json=good)
    assert created.status_code == 201, created.text
    plan_id = created.json()["id"]
    changed = good | {"description": "second"}
    updated = http.put(f"/plans/{plan_id}", json=changed)
    assert updated.status_code == 200 and (updated.json()["version"], updated.json()["versions"]) == (2, [1, 2])
    assert viewer.get(f"/plans/{plan_id}").json()["body"]["description"] == "second"
    assert viewer.get(f"/plans/{plan_id}", params={"version": 1}).json()["body"]["description"] == ""
    assert viewer.get(f"/plans/{plan_id}", params={"version": 3}).status_code == 404
    assert any(p["id"] == plan_id and p["version"] == 2 for p in viewer.get("/plans").json())
    assert viewer.put(f"/plans/{plan_id}", json=changed).status_code == 403
    assert viewer.post(f"/plans/{plan_id}/executions").status_code == 403
    assert http.post(f"/plans/{plan_id}/executions", json={"version": 9}).status_code == 404
    assert http.post(f"/plans/{plan_id}/executions", json={"version": 1, "extra": 1}).status_code == 422
    assert http.get("/executions/2147483647").status_code == 404

    # Someone else holds the lease: the execution is refused and nothing is written.
    before = len(viewer.get("/executions", params={"limit": 500}).json())
    assert viewer.post("/bench/lease").status_code == 403
    _, _, holder = make_user("operator")
    assert holder.post("/bench/lease").status_code == 200
    refused_start = http.post(f"/plans/{plan_id}/executions")
    assert refused_start.status_code == 409 and "controlled by" in refused_start.json()["detail"]
    assert len(viewer.get("/executions", params={"limit": 500}).json()) == before
    assert holder.delete("/bench/lease").status_code == 204


def test_a_step_whose_compensator_cannot_apply_is_refused_when_the_plan_is_saved(server, make_user):
    """POST and PUT /plans refuse a run step switching on a compensator its profile (inline,
    stored or shipped) would pass through, naming the step's field, as a run would be refused."""
    _, _, http = make_user("operator")
    open_loop = {
        "name": unique("open loop"),
        "mode": "open_loop",
        "reference": [{"type": "sine", "duration_s": 1.0, "amplitude": 0.5, "freq_hz": 1.0}],
    }
    held = http.post("/profiles", json={"name": unique("hold only"), "reference": [{"type": "hold", "duration_s": 1.0, "value": 500.0}]})
    assert held.status_code == 201, held.text
    apc, pvc = ({key: {"enabled": True}} for key in ("amplitude_phase_control", "peak_valley_control"))
    good = short_plan(unique("compensated"), controller=apc)  # a sine: APC applies
    created = http.post("/plans", json=good)
    assert created.status_code == 201, created.text
    plan_id = created.json()["id"]
    for step, key, reason in (
        ({"name": "open loop", "profile": open_loop, "controller": apc}, "amplitude_phase_control", "an open-loop profile"),
        ({"name": "hold", "profile_id": held.json()["id"], "controller": pvc}, "peak_valley_control", "no sine or sweep segment"),
        ({"name": "spring", "profile_key": "hil/spring-300n-per-mm-2hz", "controller": pvc}, "peak_valley_control", "a virtual load"),
    ):
        body = good | {"steps": [good["steps"][0], step]}
        for response in (http.post("/plans", json=body), http.put(f"/plans/{plan_id}", json=body)):
            assert response.status_code == 422, response.text
            (error,) = response.json()["detail"]
            assert error["loc"] == ["body", "steps", 1, "controller", key, "enabled"] and reason in error["msg"], error
    assert http.get(f"/plans/{plan_id}").json()["version"] == 1  # nothing half-written


def test_an_abort_unloads_the_run_skips_the_rest_and_frees_the_lease(server, make_user, idle_bench):
    _, _, http = make_user("operator")
    _, _, other = make_user("operator")
    body = short_plan(unique("aborted"), duration_s=20.0, repeat=2)
    plan_id = http.post("/plans", json=body).json()["id"]
    eid = http.post(f"/plans/{plan_id}/executions").json()["id"]
    running = wait_execution(http, eid, lambda e: e["steps"][0]["run_state"] == "running", 30, "the first run to go")
    run_id = running["steps"][0]["run_id"]
    aborted = other.post(f"/executions/{eid}/abort")  # any operator may abort
    assert aborted.status_code == 200, aborted.text
    result = aborted.json()
    assert (result["state"], result["verdict"]) == ("aborted", None), result
    assert [s["state"] for s in result["steps"]] == ["aborted", "skipped"]
    assert wait_run_final(http, run_id)["state"] == "aborted"
    assert http.get("/bench").json()["lease"] is None
    assert http.post(f"/executions/{eid}/abort").status_code == 409  # it has ended
    assert result["message"].startswith("aborted by ")


def test_a_pause_waits_for_continue(server, make_user, idle_bench):
    _, _, http = make_user("operator")
    _, _, viewer = make_user("viewer")
    body = short_plan(unique("paused"), pause_before=True, pause_message="mount the 10 kN spring")
    plan_id = http.post("/plans", json=body).json()["id"]
    eid = http.post(f"/plans/{plan_id}/executions").json()["id"]
    paused = wait_execution(http, eid, lambda e: e["state"] == "paused", 30, "the pause")
    assert (paused["current"], paused["message"], paused["steps"][0]["state"], paused["steps"][0]["run_id"]) == (
        0,
        "mount the 10 kN spring",
        "paused",
        None,
    )
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10) as ws:
        frame = frame_with_execution(ws, lambda e: e["id"] == eid)
        assert (frame["execution"]["state"], frame["execution"]["message"]) == ("paused", "mount the 10 kN spring")
    time.sleep(1.0)  # it stays paused (the lease renewed meanwhile)
    assert http.get(f"/executions/{eid}").json()["state"] == "paused"
    assert viewer.post(f"/executions/{eid}/continue").status_code == 403
    _, _, other = make_user("operator")
    refused = other.post(f"/executions/{eid}/continue")  # the execution's lease is not theirs
    assert refused.status_code == 409 and "lease" in refused.json()["detail"], refused.text
    assert http.get(f"/executions/{eid}").json()["state"] == "paused"
    resumed = http.post(f"/executions/{eid}/continue")
    assert resumed.status_code == 200 and resumed.json()["state"] == "running", resumed.text
    ended = wait_ended(http, eid, timeout_s=60)
    assert (ended["state"], ended["verdict"], ended["steps"][0]["state"]) == ("passed", "pass", "passed"), ended
    assert ended["message"] == "1 of 1 step runs passed"
    assert http.post(f"/executions/{eid}/continue").status_code == 409


def test_a_criterion_the_run_cannot_measure_fails_as_not_measured(server, make_user, idle_bench):
    """A sine has no swept band, so no response at a frequency: the step fails, not errors."""
    _, _, http = make_user("operator")
    metric = "gain_db_at_hz[5]"
    body = short_plan(unique("unmeasured"))
    body["steps"][0]["criteria"] = [{"metric": metric, "lower": -1}]
    eid = http.post(f"/plans/{http.post('/plans', json=body).json()['id']}/executions").json()["id"]
    ended = wait_ended(http, eid, timeout_s=60)
    ((measurement,),) = [s["measurements"] for s in ended["steps"]]
    assert (ended["verdict"], measurement["value"], measurement["unit"], measurement["passed"]) == ("fail", None, "dB", False)
    assert measurement["text"] == f"{metric} not measured; limit >= -1 dB: FAIL"
    run = http.get(f"/runs/{ended['steps'][0]['run_id']}").json()
    assert run["response_at_hz"] == [5.0] and "gain_db_at_hz" not in run["metrics"]  # asked for, but nothing swept


def test_response_criteria_are_graded_on_the_response_the_run_reports(server, make_user, idle_bench):
    """The step's run reports the response at its criteria's frequencies (the recorder computes it once); the measurements are those values."""
    _, _, http = make_user("operator")
    criteria = [{"metric": "gain_db_at_hz[2.5]", "lower": -1, "upper": 1}, {"metric": "phase_deg_at_hz[5]", "upper": 180}]
    body = {"name": unique("response"), "steps": [{"name": "sweep", "profile": CHIRP_5S, "criteria": criteria}]}
    eid = http.post(f"/plans/{http.post('/plans', json=body).json()['id']}/executions").json()["id"]
    ended = wait_ended(http, eid, timeout_s=60)
    (step,) = ended["steps"]
    assert (ended["verdict"], step["state"]) == ("pass", "passed"), step
    run = http.get(f"/runs/{step['run_id']}").json()
    assert run["response_at_hz"] == [2.5, 5.0]
    gain, phase = step["measurements"]
    assert (gain["value"], phase["value"]) == (run["metrics"]["gain_db_at_hz"]["2.5"], run["metrics"]["phase_deg_at_hz"]["5"])


def test_a_tripped_step_is_an_error_with_its_cause_and_the_bench_is_reset_for_the_next(server, make_user, idle_bench):
    _, _, http = make_user("operator")
    body = short_plan(unique("tripping"))
    tripping = body["steps"][0] | {"name": "over the force limit", "limits": {"force_limit_n": 300}}
    body |= {"on_failure": "continue", "steps": [tripping, body["steps"][0]]}
    eid = http.post(f"/plans/{http.post('/plans', json=body).json()['id']}/executions").json()["id"]
    ended = wait_ended(http, eid, timeout_s=90)
    first, second = ended["steps"]
    assert (first["state"], first["run_state"], first["measurements"]) == ("error", "tripped", []), first
    assert first["message"].startswith("the run ended tripped: ") and "300" in first["message"]
    assert (second["state"], second["run_state"]) == ("passed", "done"), second  # the trip was reset
    assert (ended["state"], ended["verdict"], ended["message"]) == ("failed", "fail", "1 of 2 step runs passed")
