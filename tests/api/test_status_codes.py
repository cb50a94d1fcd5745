"""Status codes of the API: 401 without credentials, 403 by role, 404, 409 by bench state and
lease, 422 with the field and the reason for bad profiles and controller settings."""

from __future__ import annotations

import copy
import json
import threading
import time
import uuid

import httpx
import pytest
from sqlalchemy import select
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from loadsim.profiles import MAX_TABLE_POINTS
from loadsim.storage.db import make_engine, session_factory
from loadsim.storage.models import AuditEntry
from tests.api.live import API, PROFILE_10S, bearer, login, short_profile, wait_bench_state, wait_run_final, wait_until

CONTROLLER_OK = {"controller": {"reference_ff": {"enabled": True}}}
#: The shipped 10 kN, 1 Hz loading profile saturates the valve against the compliant test article.
INFEASIBLE = {
    "name": "api test 10 kN 1 Hz",
    "fade_in_s": 1,
    "fade_out_s": 1,
    "reference": [{"type": "sine", "duration_s": 10, "amplitude": 10000, "freq_hz": 1}],
}


def _operations(server) -> list[tuple[str, str]]:
    schema = httpx.get(f"{server.base_url}/openapi.json", timeout=30).json()
    found = []
    for path, operations in schema["paths"].items():
        for method in operations:
            concrete = path.replace("{profile_id}", "1").replace("{run_id}", "0" * 32)
            found.append((method.upper(), concrete))
    return found


def _audit(server, action: str, target: str) -> list[AuditEntry]:
    engine = make_engine(server.server.database_url)
    try:
        with session_factory(engine)() as session:
            return list(
                session.scalars(select(AuditEntry).where(AuditEntry.action == action, AuditEntry.target == target).order_by(AuditEntry.id))
            )
    finally:
        engine.dispose()


def _field_error(response: httpx.Response) -> list[dict]:
    assert response.status_code == 422, f"{response.status_code} {response.text[:500]}"
    detail = response.json()["detail"]
    assert isinstance(detail, list) and detail, detail
    for error in detail:
        assert isinstance(error["loc"], list) and error["msg"], error
    return detail


# --- 401 --------------------------------------------------------------------------------


def test_every_protected_endpoint_needs_credentials(server):
    operations = [op for op in _operations(server) if op != ("POST", f"{API}/auth/token")]
    assert len(operations) >= 30
    wrong = {}
    with httpx.Client(base_url=server.base_url, timeout=60) as anonymous:
        for method, path in operations:
            for headers in ({}, bearer("lsim_not-a-token"), {"Authorization": "Basic YWRtaW46YWRtaW4="}):
                response = anonymous.request(method, path, headers=headers)
                if response.status_code != 401:
                    wrong[(method, path, tuple(headers.values()))] = (response.status_code, response.text[:200])
                elif "Bearer" not in response.headers.get("www-authenticate", ""):
                    wrong[(method, path, "www-authenticate")] = response.headers.get("www-authenticate")
    assert not wrong, wrong


def test_the_schema_declares_both_ways_to_authenticate_and_every_operation_but_login_needs_one(server):
    schema = httpx.get(f"{server.base_url}/openapi.json", timeout=30).json()
    assert schema["components"]["securitySchemes"] == {
        "bearer": {"type": "http", "scheme": "bearer", "description": "an API token (POST /api/v1/auth/token) or a session's"},
        "session_cookie": {
            "type": "apiKey", "in": "cookie", "name": "loadsim_session", "description": "the browser's session, set by signing in",
        },
    }  # fmt: skip
    unsecured = {
        (method.upper(), path)
        for path, operations in schema["paths"].items()
        for method, operation in operations.items()
        if operation.get("security") != [{"bearer": []}, {"session_cookie": []}]
    }
    assert unsecured == {("POST", f"{API}/auth/token")}
    docs = httpx.get(f"{server.base_url}/docs", timeout=30)
    assert docs.status_code == 200 and "swagger-ui" in docs.text and "/openapi.json" in docs.text


def test_a_bearer_token_is_read_before_the_session_cookie(server):
    good, bad = server.admin_token, "lsim_not-a-token"
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as anonymous:
        for headers, expected in (
            ({"Cookie": f"loadsim_session={good}"}, 200),
            ({**bearer(good), "Cookie": f"loadsim_session={bad}"}, 200),
            ({**bearer(bad), "Cookie": f"loadsim_session={good}"}, 401),  # a bearer given is the one that counts
            ({"Authorization": "Basic YWRtaW46YWRtaW4=", "Cookie": f"loadsim_session={good}"}, 200),  # not a bearer: the cookie
        ):
            response = anonymous.get("/auth/me", headers=headers)
            assert response.status_code == expected, (headers, response.text)
            if expected == 401:
                assert response.headers["www-authenticate"] == "Bearer"
            else:
                assert response.json()["username"] == "admin"


def test_the_stream_refuses_a_client_without_credentials(server):
    for headers in ({}, bearer("lsim_not-a-token")):
        with pytest.raises(InvalidStatus) as refused, connect(server.server.ws_url, additional_headers=headers, open_timeout=10):
            pass
        # Closed before the handshake is accepted: Starlette answers 403 (not 401) for a WebSocket.
        assert refused.value.response.status_code in (401, 403)


def test_a_logged_out_session_token_is_refused(server, admin):
    username, password = f"logout_{server.backend}_{time.monotonic_ns()}", "logout-password"
    assert admin.post("/users", json={"username": username, "password": password, "role": "viewer"}).status_code == 201
    token = login(server.base_url, username, password)
    with server.client(token) as http:
        assert http.get("/auth/me").status_code == 200
        api_token = http.post("/auth/api-tokens", json={"name": "kept"}).json()["access_token"]
        assert http.post("/auth/logout").status_code == 204
        assert http.get("/auth/me").status_code == 401
    with server.client(api_token) as http:  # logging out ends the session, not the API tokens
        assert http.get("/auth/me").json()["username"] == username


def test_wrong_passwords_and_unknown_users_are_401(server):
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as http:
        for username, password in ((f"nobody_{server.backend}", "whatever-password"), (f"nobody_{server.backend}", "")):
            response = http.post("/auth/token", data={"username": username, "password": password})
            assert response.status_code in (401, 422), response.text  # an empty password is a form error
        assert http.post("/auth/token", data={"username": "admin"}).status_code == 422


# --- 403 --------------------------------------------------------------------------------

PROFILE_ID = 1  # a shipped library profile


def _control_calls(run_id: str = "0" * 32):
    return [
        ("POST", "/bench/lease", None),
        ("DELETE", "/bench/lease", None),
        ("POST", "/bench/arm", None),
        ("POST", "/bench/reset", None),
        ("PUT", "/bench/controller", CONTROLLER_OK),
        ("POST", "/runs", {"profile": short_profile()}),
        ("POST", f"/runs/{run_id}/stop", None),
        ("POST", f"/runs/{run_id}/abort", None),
        ("POST", "/profiles", short_profile()),
        ("PUT", f"/profiles/{PROFILE_ID}", short_profile()),
    ]


def _admin_calls(server, admin):
    config = admin.get("/bench").json()["configuration"]
    return [
        ("POST", "/bench/config", {"config": config, "comment": "must be refused"}),
        ("GET", "/users", None),
        ("POST", "/users", {"username": "never_made", "password": "never-made-password", "role": "admin"}),
    ]


def test_a_viewer_may_not_control_the_bench(server, admin, make_user):
    _, _, viewer = make_user("viewer")
    refused = {}
    for method, path, body in _control_calls() + _admin_calls(server, admin):
        response = viewer.request(method, path, json=body)
        if response.status_code != 403 or "role" not in response.json()["detail"]:
            refused[(method, path)] = (response.status_code, response.text[:200])
    assert not refused, refused
    assert "never_made" not in [u["username"] for u in admin.get("/users").json()]


def test_a_viewer_may_watch(server, make_user):
    _, _, viewer = make_user("viewer")
    for path in (
        "/auth/me",
        "/bench",
        "/bench/config/versions",
        "/profiles",
        f"/profiles/{PROFILE_ID}",
        "/runs",
        "/analysis/saturation-curves",
    ):
        assert viewer.get(path).status_code == 200, path
    assert viewer.post(f"/profiles/{PROFILE_ID}/check").status_code == 200
    token = viewer.headers["authorization"].split()[1]
    with connect(server.server.ws_url, additional_headers=bearer(token), open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "frame"


def test_an_operator_may_not_administer(server, admin, make_user):
    _, _, operator = make_user("operator")
    for method, path, body in _admin_calls(server, admin):
        response = operator.request(method, path, json=body)
        assert response.status_code == 403, (method, path, response.text)


def test_shipped_profiles_are_read_only(make_user):
    _, _, operator = make_user("operator")
    response = operator.put(f"/profiles/{PROFILE_ID}", json=short_profile())
    assert response.status_code == 403 and "read-only" in response.json()["detail"]


# --- 404 --------------------------------------------------------------------------------


def test_unknown_resources_are_404(admin):
    for path in ("/runs/" + "f" * 32, "/runs/nope/data", "/runs/nope/data.csv", "/runs/nope/events", "/runs/nope/frf", "/profiles/999999"):
        assert admin.get(path).status_code == 404, path
    assert admin.post("/profiles/999999/check").status_code == 404
    assert admin.post("/profiles/999999/predict").status_code == 404
    assert admin.get(f"/profiles/{PROFILE_ID}", params={"version": 99}).status_code == 404


# --- 409 --------------------------------------------------------------------------------


def test_control_without_the_lease_is_409(idle_bench, make_user):
    _, _, operator = make_user("operator")
    for method, path, body in (
        ("POST", "/bench/arm", None),
        ("POST", "/bench/reset", None),
        ("PUT", "/bench/controller", CONTROLLER_OK),
        ("POST", "/runs", {"profile": short_profile()}),
        ("DELETE", "/bench/lease", None),
    ):
        response = operator.request(method, path, json=body)
        assert response.status_code == 409, (method, path, response.text)
        assert "lease" in response.json()["detail"]


def test_a_second_start_while_running_is_409(idle_bench, make_user):
    _, _, operator = make_user("operator")
    assert operator.post("/bench/lease").status_code == 200
    first = operator.post("/runs", json={"profile": short_profile(3.0)})
    assert first.status_code == 201, first.text
    wait_bench_state(operator, "running", 10)  # the API's view of the bench has caught up
    before = len(operator.get("/runs", params={"limit": 500}).json())
    second = operator.post("/runs", json={"profile": short_profile(3.0)})
    assert second.status_code == 409 and "running" in second.json()["detail"]
    assert len(operator.get("/runs", params={"limit": 500}).json()) == before  # nothing was created
    assert wait_run_final(operator, first.json()["id"], 30)["state"] == "done"


def _start_twice_at_once(server, token: str, delay_s: float) -> tuple[httpx.Response, httpx.Response]:
    """Two starts, the second sent ``delay_s`` after the first: it passes the API's checks while
    the worker is still starting the first (the API's view of the bench then still says idle)."""
    results: dict[str, httpx.Response] = {}
    tag = uuid.uuid4().hex[:8]

    def post(key: str) -> None:
        with server.client(token) as http:
            results[key] = http.post("/runs", json={"profile": short_profile(1.0, name=f"api test race {tag} {key}")})

    first = threading.Thread(target=post, args=("first",))
    second = threading.Thread(target=post, args=("second",))
    first.start()
    time.sleep(delay_s)
    second.start()
    first.join(timeout=60)
    second.join(timeout=60)
    return results["first"], results["second"]


def test_a_refused_second_start_leaves_the_first_run_recorded(server, idle_bench, admin, make_user):
    """A start the worker refuses must not take the recorder from the run it is running
    (it used to: the running run stayed 'running' with no samples until a restart)."""
    _, _, operator = make_user("operator")
    token = operator.headers["authorization"].split()[1]
    assert operator.post("/bench/lease").status_code == 200
    for delay_s in (0.05, 0.02, 0.1, 0.03, 0.15, 0.07):
        a, b = _start_twice_at_once(server, token, delay_s)
        accepted = [r for r in (a, b) if r.status_code == 201]
        refused = [r for r in (a, b) if r.status_code == 409]
        assert len(accepted) == 1 and len(refused) == 1, (a.text, b.text)
        run_id = accepted[0].json()["id"]
        if "cannot start" in refused[0].json()["detail"]:  # refused by the worker, not by the API's check
            # The refused request made a run row too (left 'failed'); the bug needs it made second.
            race = accepted[0].json()["profile_name"].rsplit(" ", 1)[0]
            rows = {r["id"]: r for r in operator.get("/runs", params={"profile_name": race}).json()}
            failed = [r for r in rows.values() if r["id"] != run_id]
            if len(failed) == 1 and failed[0]["state"] == "failed" and failed[0]["created_at"] > rows[run_id]["created_at"]:
                break
        wait_run_final(operator, run_id, 30)
        wait_bench_state(operator, "idle", 30)
    else:
        pytest.skip("the API's status caught up each time: could not reach the worker's refusal")
    run = wait_run_final(operator, run_id, 30)
    assert run["state"] == "done" and run["samples"] > 1000, (run["state"], run["samples"])


def test_back_to_back_runs_are_all_recorded(idle_bench, admin, make_user):
    """A script that starts the next run the moment the bench is idle again loses no run
    (the start used to take the recorder before it had finished the previous run)."""
    _, _, operator = make_user("operator")
    assert operator.post("/bench/lease").status_code == 200
    first = operator.post("/runs", json={"profile": short_profile(1.0)})
    assert first.status_code == 201, first.text
    ids = [first.json()["id"]]
    for _ in range(3):
        wait_bench_state(operator, "running", 10)
        wait_until(lambda: operator.get("/bench").json()["state"] == "idle", 30, interval_s=0.002, what="idle")
        following = operator.post("/runs", json={"profile": short_profile(1.0)})
        assert following.status_code == 201, following.text
        ids.append(following.json()["id"])
    runs = [wait_run_final(operator, run_id, 30) for run_id in ids]
    assert [(r["state"], r["samples"] > 1000) for r in runs] == [("done", True)] * len(ids)


def test_stopping_a_run_that_is_not_running_is_409(idle_bench, admin, make_user):
    _, _, operator = make_user("operator")
    assert operator.post("/bench/lease").status_code == 200
    start = operator.post("/runs", json={"profile": short_profile(1.0)})
    run = wait_run_final(operator, start.json()["id"], 30)
    assert run["state"] == "done"
    for action in ("stop", "abort"):
        response = operator.post(f"/runs/{run['id']}/{action}")
        assert response.status_code == 409 and "not running" in response.json()["detail"]


def test_an_existing_username_is_409(admin, make_user):
    username, _, _ = make_user("viewer")
    response = admin.post("/users", json={"username": username, "password": "another-password", "role": "viewer"})
    assert response.status_code == 409


# --- 422 --------------------------------------------------------------------------------


def _profile(**changes) -> dict:
    body = copy.deepcopy(PROFILE_10S)
    body["reference"][0].update(changes)
    return body


BAD_PROFILES = {
    "nan amplitude (string)": (_profile(amplitude="nan"), ["body", "reference", 0, "amplitude"], "finite"),
    "NaN amplitude (string)": (_profile(amplitude="NaN"), ["body", "reference", 0, "amplitude"], "finite"),
    "infinite amplitude (string)": (_profile(amplitude="inf"), ["body", "reference", 0, "amplitude"], "finite"),
    "negative duration": (_profile(duration_s=-1), ["body", "reference", 0, "duration_s"], "greater than 0"),
    "zero duration": (_profile(duration_s=0), ["body", "reference", 0, "duration_s"], "greater than 0"),
    "1e9 Hz": (_profile(freq_hz=1e9), ["body", "reference", 0, "freq_hz"], "less than or equal to 200"),
    "unknown segment key": (_profile(bogus=1), ["body", "reference", 0, "bogus"], "Extra inputs"),
    "unknown segment type": (_profile(type="square"), ["body", "reference", 0], "tag"),
    "unknown profile key": ({**PROFILE_10S, "speed": 3}, ["body", "speed"], "Extra inputs"),
    "string amplitude": (_profile(amplitude="big"), ["body", "reference", 0, "amplitude"], "number"),
    "over the force limit": (_profile(amplitude=60_000), ["body", "reference", 0, "amplitude"], "limit"),
    "fades longer than the profile": ({**PROFILE_10S, "fade_in_s": 6, "fade_out_s": 6}, ["body", "fade_out_s"], "exceeds"),
    "no segments": ({**PROFILE_10S, "reference": []}, ["body", "reference"], "at least 1"),
    "empty name": ({**PROFILE_10S, "name": ""}, ["body", "name"], "at least 1"),
    "table of one point too many": (
        {**PROFILE_10S, "reference": [{"type": "table", "points": [[i * 0.00025, 0.0] for i in range(MAX_TABLE_POINTS + 1)]}]},
        ["body", "reference", 0, "points"],
        f"at most {MAX_TABLE_POINTS}",
    ),
    "table times not increasing": (
        {**PROFILE_10S, "reference": [{"type": "table", "points": [[0, 0], [1, 5], [1, 6]]}]},
        ["body", "reference", 0, "points"],
        "strictly increasing",
    ),
    "virtual load with a negative mass": (
        {**PROFILE_10S, "virtual_load": {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "mass_kg": -2, "max_force_n": 5000}},
        ["body", "virtual_load", "mass_kg"],
        "greater than or equal to 0",
    ),
    "ragged hinge table": (
        {
            **PROFILE_10S,
            "virtual_load": {
                "model": "hinge_table",
                "position_mm": [-1, 0, 1],
                "force_n": [[-100, 0, 100], [-200, 0]],
                "schedule_time_s": [0, 5],
                "max_force_n": 5000,
            },
        },
        ["body", "virtual_load", "force_n"],
        "row 1 has 2 values",
    ),
    "virtual load in open loop": (
        {
            **PROFILE_10S,
            "mode": "open_loop",
            "reference": [{"type": "hold", "duration_s": 10, "value": 0}],
            "virtual_load": {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "max_force_n": 5000},
        },
        ["body", "virtual_load"],
        "force mode",
    ),
}


@pytest.mark.parametrize("case", list(BAD_PROFILES))
def test_a_bad_profile_is_422_naming_the_field(admin, case):
    body, loc, reason = BAD_PROFILES[case]
    for path in ("/profiles", "/profiles/check"):
        sent = body if path == "/profiles" else {"profile": body}
        detail = _field_error(admin.post(path, json=sent))
        expected = loc if path == "/profiles" else [loc[0], "profile", *loc[1:]]
        matching = [e for e in detail if e["loc"][: len(expected)] == expected]
        assert matching, (case, path, detail)
        assert any(reason.lower() in e["msg"].lower() for e in matching), (case, path, detail)


def test_a_json_nan_or_infinity_literal_is_refused(admin):
    """JSON has no NaN: Python's parser takes the NaN/Infinity/1e400 literals; the profile refuses them."""
    for literal in ("NaN", "Infinity", "-Infinity", "1e400"):
        text = json.dumps(PROFILE_10S).replace('"amplitude": 2000', f'"amplitude": {literal}')
        response = admin.post("/profiles", content=text, headers={"content-type": "application/json"})
        detail = _field_error(response)
        assert detail[0]["loc"] == ["body", "reference", 0, "amplitude"] and "finite" in detail[0]["msg"], (literal, detail)


def test_malformed_json_is_422(admin):
    detail = _field_error(admin.post("/profiles", content=b"{not json", headers={"content-type": "application/json"}))
    assert detail[0]["type"] == "json_invalid"


BAD_CONTROLLERS = {
    "negative gain": ({"controller": {"kp_v_per_n": -1}}, "controller.kp_v_per_n", "greater than 0"),
    "string gain": ({"controller": {"kp_v_per_n": "x"}}, "controller.kp_v_per_n", "number"),
    "unknown key": ({"controller": {"bogus": 1}}, "controller.bogus", "Extra inputs"),
    "unknown nested key": ({"controller": {"reference_ff": {"enabeld": False}}}, "controller.reference_ff.enabeld", "Extra inputs"),
    "section not a mapping": ({"controller": {"reference_ff": 5}}, "controller.reference_ff", "dictionary"),
}


@pytest.fixture
def lease_holder(idle_bench, make_user):
    _, _, operator = make_user("operator")
    assert operator.post("/bench/lease").status_code == 200
    yield operator
    operator.delete("/bench/lease")


@pytest.mark.parametrize("case", list(BAD_CONTROLLERS))
def test_bad_controller_settings_are_422_with_field_and_reason(lease_holder, case):
    body, field, reason = BAD_CONTROLLERS[case]
    detail = _field_error(lease_holder.put("/bench/controller", json=body))
    assert any(e["loc"] == ["body", *field.split(".")] and reason.lower() in e["msg"].lower() for e in detail), detail


def test_unknown_top_level_controller_keys_are_422(lease_holder):
    detail = _field_error(lease_holder.put("/bench/controller", json={"controller": {}, "gains": 1}))
    assert detail[0]["loc"] == ["body", "gains"] and "Extra inputs" in detail[0]["msg"]
    detail = _field_error(lease_holder.put("/bench/controller", json={}))
    assert detail[0]["loc"] == ["body", "controller"]


def test_good_controller_settings_are_applied(lease_holder):
    response = lease_holder.put("/bench/controller", json={"controller": {"reference_ff": {"enabled": False}}})
    assert response.status_code == 200 and response.json()["controller"]["reference_ff"]["enabled"] is False
    response = lease_holder.put("/bench/controller", json=CONTROLLER_OK)
    assert response.status_code == 200 and response.json()["controller"]["reference_ff"]["enabled"] is True


def test_the_control_period_cannot_be_changed_on_the_fly(lease_holder):
    """The loop ticks at the bench's period: a controller designed for another is refused
    (it used to be accepted, and redesigned for 10 ms while the loop went on at 1 ms)."""
    try:
        response = lease_holder.put("/bench/controller", json={"controller": {"period_s": 0.01}})
        assert response.status_code == 422, response.json()
    finally:
        lease_holder.put("/bench/controller", json={"controller": {"period_s": 0.001}})


def test_bad_run_requests_are_422(lease_holder):
    cases = {
        "both profile_id and profile": ({"profile_id": PROFILE_ID, "profile": short_profile()}, ["body"], "exactly one"),
        "neither": ({}, ["body"], "exactly one"),
        "looser limit": ({"profile": short_profile(), "limits": {"force_limit_n": 1e9}}, ["body", "limits"], "looser"),
        "unknown limit": ({"profile": short_profile(), "limits": {"bogus": 1}}, ["body", "limits"], "not a run limit"),
        "nan limit": ({"profile": short_profile(), "limits": {"force_limit_n": "nan"}}, ["body", "limits"], "non-negative"),
        "bad controller": (
            {"profile": short_profile(), "controller": {"kp_v_per_n": 0}},
            ["body", "controller", "kp_v_per_n"],
            "greater than 0",
        ),
        "another control period": (
            {"profile": short_profile(), "controller": {"period_s": 0.005}},
            ["body", "controller", "period_s"],
            "cannot be overridden",
        ),
        "bad inline profile": (
            {"profile": {**short_profile(), "fade_in_s": -1}},
            ["body", "profile", "fade_in_s"],
            "greater than or equal",
        ),
        "response at 0 Hz": ({"profile": short_profile(), "response_at_hz": [5, 0]}, ["body", "response_at_hz", 1], "greater than 0"),
        "response at -5 Hz": ({"profile": short_profile(), "response_at_hz": [-5]}, ["body", "response_at_hz", 0], "greater than 0"),
        "response at Nyquist": (
            {"profile": short_profile(), "response_at_hz": [5, 500]},
            ["body", "response_at_hz", 1],
            "500 Hz is not below 500 Hz, the Nyquist frequency of the 1000 Hz loop's record",
        ),
        "response at 600 Hz": ({"profile": short_profile(), "response_at_hz": [600]}, ["body", "response_at_hz", 0], "not below 500 Hz"),
        "response above any loop's Nyquist": (
            {"profile": short_profile(), "response_at_hz": [2000]},
            ["body", "response_at_hz", 0],
            "less than 2000",
        ),
        "response at nan Hz": ({"profile": short_profile(), "response_at_hz": ["nan"]}, ["body", "response_at_hz", 0], "finite"),
        "response at ten Hz": ({"profile": short_profile(), "response_at_hz": ["ten"]}, ["body", "response_at_hz", 0], "valid number"),
        "response at 21 frequencies": (
            {"profile": short_profile(), "response_at_hz": list(range(1, 22))},
            ["body", "response_at_hz"],
            "at most 20",
        ),
        "response not a list": ({"profile": short_profile(), "response_at_hz": "5"}, ["body", "response_at_hz"], "valid list"),
    }
    for case, (body, loc, reason) in cases.items():
        detail = _field_error(lease_holder.post("/runs", json=body))
        assert any(e["loc"][: len(loc)] == loc and reason.lower() in e["msg"].lower() for e in detail), (case, detail)
    assert lease_holder.post("/runs", json={"profile_id": 999_999}).status_code == 404
    assert lease_holder.get("/bench").json()["state"] == "idle"


def test_an_infeasible_profile_is_refused_unless_allowed_and_audited(server, lease_holder):
    check = lease_holder.post("/profiles/check", json={"profile": INFEASIBLE})
    assert check.status_code == 200 and check.json()["feasible"] is False and check.json()["violations"]

    refused = lease_holder.post("/runs", json={"profile": INFEASIBLE})
    detail = _field_error(refused)
    assert detail[0]["loc"] == ["body", "profile"] and "allow_saturation" in detail[0]["msg"]
    assert detail[0]["type"] == "value_error.saturation" and detail[0]["feasible"] is False
    violations = detail[0]["violations"]
    assert violations and {"start_s", "end_s", "worst_force_n", "required_speed_mm_s", "limit_speed_mm_s"} <= set(violations[0])
    assert all(abs(v["required_speed_mm_s"]) > abs(v["limit_speed_mm_s"]) for v in violations)
    assert lease_holder.get("/bench").json()["state"] == "idle"

    allowed = lease_holder.post("/runs", json={"profile": INFEASIBLE, "allow_saturation": True})
    assert allowed.status_code == 201, allowed.text
    run_id = allowed.json()["id"]
    assert allowed.json()["allow_saturation"] is True

    def aborted_or_ended() -> bool:  # the abort waits for the API's view of the run; a trip may come first
        if lease_holder.post(f"/runs/{run_id}/abort").status_code == 200:
            return True
        return lease_holder.get(f"/runs/{run_id}").json()["state"] not in ("pending", "running")

    wait_until(aborted_or_ended, 15, interval_s=0.1, what="the abort or the end of the run")
    run = wait_run_final(lease_holder, run_id, 30)
    assert run["allow_saturation"] is True and run["state"] in ("aborted", "tripped")

    entries = _audit(server, "run_started", run_id)
    assert len(entries) == 1 and entries[0].details["allow_saturation"] is True
    assert entries[0].username == lease_holder.get("/auth/me").json()["username"] and entries[0].remote_addr == "127.0.0.1"
