"""Credentials on a real server: changing one's password and its policy, case-insensitive
usernames, admins managing users (role, disable and enable, reset), API tokens that expire and
are listed and revoked, and logins that take as long for unknown users as for known ones."""

from __future__ import annotations

import statistics
import time

import httpx
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from tests.api.live import API, audit_entries, bearer, login, unique

CHANGE_FIRST = "change your password first"


def _token(http: httpx.Client, name: str = "script", **body) -> dict:
    answer = http.post("/auth/api-tokens", json={"name": name, **body})
    assert answer.status_code == 201, answer.text
    return answer.json()


def _user_id(admin: httpx.Client, username: str) -> int:
    return next(u["id"] for u in admin.get("/users").json() if u["username"] == username)


def _detail(answer: httpx.Response) -> tuple[list, str]:
    (error,) = answer.json()["detail"]
    return error["loc"], error["msg"]


# --- one's own password -------------------------------------------------------------------


def test_changing_ones_password_ends_the_other_sessions(server, make_user):
    username, password, http = make_user("operator", "changer")
    other_session = login(server.base_url, username, password)
    api_token = _token(http)["access_token"]
    new = "a much better passphrase"
    wrong = http.post("/auth/password", json={"current_password": "not-it-at-all", "new_password": new})
    assert wrong.status_code == 422 and _detail(wrong) == (["body", "current_password"], "not your current password")
    assert http.post("/auth/password", json={"current_password": password, "new_password": new}).status_code == 204

    assert http.get("/auth/me").json()["must_change_password"] is False  # this session goes on
    with server.client(other_session) as other:
        assert other.get("/auth/me").status_code == 401  # the other session ended
    with server.client(api_token) as script:
        assert script.get("/auth/me").status_code == 200  # API tokens are revoked explicitly
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as anonymous:
        assert anonymous.post("/auth/token", data={"username": username, "password": password}).status_code == 401
    assert login(server.base_url, username, new)
    assert [e.username for e in audit_entries(server.server, "password_changed", username)] == [username]


@pytest.mark.parametrize(
    ("new_password", "reason"),
    [
        ("short-pw", "at least 12 characters"),
        ("x" * 201, "at most 200 characters"),
        ("Password1234", "one of the most common passwords; choose another"),
        ("QWERTYUIOPASDFGH", "one of the most common passwords; choose another"),
        ("{username}-is-my-secret", "must not contain the username"),
        ("{password}", "must differ from the current password"),
    ],
)
def test_a_weak_new_password_is_refused_with_the_reason(server, make_user, new_password, reason):
    username, password, http = make_user("viewer", "weak")
    body = {"current_password": password, "new_password": new_password.format(username=username.upper(), password=password)}
    answer = http.post("/auth/password", json=body)
    assert answer.status_code == 422, answer.text
    assert _detail(answer) == (["body", "new_password"], reason)
    assert login(server.base_url, username, password)  # unchanged


def test_wrong_current_passwords_are_throttled_like_logins(server, make_user):
    _, _, http = make_user("viewer", "guesser")
    codes = [http.post("/auth/password", json={"current_password": f"guess-{n}", "new_password": "x" * 20}).status_code for n in range(6)]
    assert codes == [422] * 5 + [429]


# --- users: policy, case, management ------------------------------------------------------


def test_new_users_follow_the_password_policy_and_names_ignore_case(server, admin):
    name = unique("Mixed.Case")
    for password, reason in (
        ("too-short", "at least 12 characters"),
        ("passwordpassword", "one of the most common passwords; choose another"),
        (f"{name}-x1", None),
    ):
        answer = admin.post("/users", json={"username": name, "password": password, "role": "viewer"})
        assert answer.status_code == 422, answer.text
        loc, msg = _detail(answer)
        assert loc == ["body", "password"] and (reason is None or msg == reason)
    created = admin.post("/users", json={"username": name, "password": "correct horse battery", "role": "viewer"})
    assert created.status_code == 201 and created.json()["username"] == name.lower()
    again = admin.post("/users", json={"username": name.upper(), "password": "correct horse battery", "role": "viewer"})
    assert again.status_code == 409 and name.lower() in again.json()["detail"]
    # Logging in takes the name in any case.
    assert login(server.base_url, name.swapcase(), "correct horse battery")
    bad = admin.post("/users", json={"username": "no spaces", "password": "correct horse battery", "role": "viewer"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "username"]


def test_disabling_a_user_ends_their_sessions_and_tokens_until_enabled(server, admin, make_user):
    username, password, http = make_user("operator", "leaver")
    api_token = _token(http)["access_token"]
    assert http.post("/bench/lease").status_code == 200
    user_id = _user_id(admin, username)
    disabled = admin.patch(f"/users/{user_id}", json={"disabled": True})
    assert disabled.status_code == 200 and disabled.json()["disabled"] is True
    assert http.get("/auth/me").status_code == 401
    with server.client(api_token) as script:
        assert script.get("/auth/me").status_code == 401
    assert admin.get("/bench").json()["lease"] is None  # their lease is gone too
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as anonymous:
        assert anonymous.post("/auth/token", data={"username": username, "password": password}).status_code == 401
    enabled = admin.patch(f"/users/{user_id}", json={"disabled": False})
    assert enabled.status_code == 200 and enabled.json()["disabled"] is False
    assert login(server.base_url, username, password)
    with server.client(api_token) as script:
        assert script.get("/auth/me").status_code == 401  # what was revoked stays revoked
    assert [e.details for e in audit_entries(server.server, "user_updated", username)] == [{"disabled": True}, {"disabled": False}]


def test_an_admin_cannot_disable_themselves_nor_reset_their_own_password(server, admin):
    me = admin.get("/auth/me").json()
    answer = admin.patch(f"/users/{me['id']}", json={"disabled": True})
    assert answer.status_code == 409 and "yourself" in answer.json()["detail"]
    answer = admin.post(f"/users/{me['id']}/password-reset")
    assert answer.status_code == 409 and "/auth/password" in answer.json()["detail"]
    assert admin.patch("/users/2147483647", json={"role": "viewer"}).status_code == 404
    assert admin.patch(f"/users/{me['id']}", json={}).status_code == 422
    assert admin.get("/auth/me").status_code == 200


def test_a_reset_password_must_be_changed_before_anything_else(server, admin, make_user):
    username, _, http = make_user("operator", "forgetful")
    api_token = _token(http)["access_token"]
    reset = admin.post(f"/users/{_user_id(admin, username)}/password-reset")
    assert reset.status_code == 200, reset.text
    generated = reset.json()["password"]
    assert reset.json()["username"] == username and len(generated) >= 12
    assert http.get("/auth/me").status_code == 401  # sessions and tokens of the old password are revoked
    with server.client(api_token) as script:
        assert script.get("/auth/me").status_code == 401

    token = login(server.base_url, username, generated)
    with server.client(token) as pending:
        me = pending.get("/auth/me")
        assert me.status_code == 200 and me.json()["must_change_password"] is True
        for method, path in (("GET", "/bench"), ("GET", "/runs"), ("POST", "/bench/lease"), ("GET", "/auth/tokens")):
            answer = pending.request(method, path)
            assert answer.status_code == 403 and CHANGE_FIRST in answer.json()["detail"], (method, path, answer.text)
        assert pending.post("/auth/api-tokens", json={"name": "sneaky"}).status_code == 403
        with pytest.raises(InvalidStatus):
            connect(server.server.ws_url, additional_headers=bearer(token), open_timeout=10)
        changed = pending.post("/auth/password", json={"current_password": generated, "new_password": "my own good passphrase"})
        assert changed.status_code == 204, changed.text
        assert pending.get("/auth/me").json()["must_change_password"] is False
        assert pending.get("/bench").status_code == 200
    assert [e.username for e in audit_entries(server.server, "password_reset", username)] == ["admin"]


def test_a_token_never_acts_above_its_users_role(server, admin, make_user):
    _, _, viewer = make_user("viewer", "watcher")
    with server.client(_token(viewer)["access_token"]) as viewer_script:
        assert viewer_script.get("/bench").status_code == 200
        refused = viewer_script.post("/bench/lease")
        assert refused.status_code == 403 and "operator role" in refused.json()["detail"]
    username, _, operator = make_user("operator", "demoted")
    with server.client(_token(operator)["access_token"]) as operator_script:
        assert operator_script.post("/bench/lease").status_code == 200
        assert operator_script.delete("/bench/lease").status_code == 204
        demoted = admin.patch(f"/users/{_user_id(admin, username)}", json={"role": "viewer"})
        assert demoted.status_code == 200 and demoted.json()["role"] == "viewer"
        assert operator_script.post("/bench/lease").status_code == 403  # the role of now, not of the token's making
        assert admin.get("/bench").json()["lease"] is None


# --- API tokens ------------------------------------------------------------------------------


def test_api_tokens_expire_within_a_year(make_user):
    _, _, http = make_user("operator", "tokens")
    assert _token(http)["expires_in_s"] == 90 * 86400
    made = _token(http, expires_in_days=365)
    assert made["expires_in_s"] == 365 * 86400 and made["name"] == "script" and "T" in made["expires_at"]
    for days in (0, 366, "forever"):
        answer = http.post("/auth/api-tokens", json={"name": "x", "expires_in_days": days})
        assert answer.status_code == 422 and answer.json()["detail"][0]["loc"] == ["body", "expires_in_days"]


def test_tokens_are_listed_and_revoked_by_their_owner_or_an_admin(server, admin, make_user):
    ann, _, ann_http = make_user("operator", "ann")
    bob, _, bob_http = make_user("operator", "bob")
    ann_token, bob_token = _token(ann_http, "ann's"), _token(bob_http, "bob's")
    listed = ann_http.get("/auth/tokens").json()
    assert [(t["id"], t["name"], t["username"]) for t in listed] == [(ann_token["id"], "ann's", ann)]
    assert "access_token" not in listed[0]
    everyone = {t["id"]: t["username"] for t in admin.get("/auth/tokens").json()}
    assert everyone[ann_token["id"]] == ann and everyone[bob_token["id"]] == bob

    assert bob_http.delete(f"/auth/tokens/{ann_token['id']}").status_code == 404  # not bob's
    assert ann_http.delete(f"/auth/tokens/{ann_token['id']}").status_code == 204
    assert ann_http.delete(f"/auth/tokens/{ann_token['id']}").status_code == 404  # gone already
    assert admin.delete(f"/auth/tokens/{bob_token['id']}").status_code == 204
    for token in (ann_token, bob_token):
        with server.client(token["access_token"]) as script:
            assert script.get("/auth/me").status_code == 401
    assert ann_http.get("/auth/tokens").json() == []
    assert {e.details["owner"] for e in audit_entries(server.server, "api_token_revoked", "bob's")} == {bob}


def test_logging_out_with_an_api_token_leaves_it_valid(server, make_user):
    _, _, http = make_user("viewer", "logout")
    token = _token(http)["access_token"]
    with server.client(token) as script:
        assert script.post("/auth/logout").status_code == 204
        assert script.get("/auth/me").status_code == 200


# --- login timing -----------------------------------------------------------------------------


def _median_login_s(base_url: str, attempts: list[tuple[str, str]], expect: int) -> float:
    times = []
    with httpx.Client(base_url=f"{base_url}{API}", timeout=30) as http:
        for username, password in attempts:
            started = time.perf_counter()
            answer = http.post("/auth/token", data={"username": username, "password": password})
            times.append(time.perf_counter() - started)
            http.cookies.clear()  # a script's next POST with the session cookie but no Origin would be refused as cross-site
            assert answer.status_code == expect, answer.text
    return statistics.median(times)


def test_a_login_for_an_unknown_user_takes_as_long_as_for_a_known_one(server, make_user):
    known = [make_user("viewer", "timed")[:2] for _ in range(4)]
    # Two wrong tries per known user and one name per unknown try: nobody reaches the throttle.
    wrong = [(name, f"wrong-{n}") for name, _ in known for n in range(2)]
    unknown = [(unique("ghost"), "wrong-password") for _ in range(len(wrong))]
    right = [(name, password) for name, password in known for _ in range(2)]
    _median_login_s(server.base_url, unknown[:1], 401)  # warm up
    unknown_s = _median_login_s(server.base_url, unknown[1:], 401)
    wrong_s = _median_login_s(server.base_url, wrong[1:], 401)
    right_s = _median_login_s(server.base_url, right[1:], 200)
    print(
        f"\n[{server.backend}] median login: unknown {unknown_s * 1e3:.1f} ms, wrong password {wrong_s * 1e3:.1f} ms, right {right_s * 1e3:.1f} ms"
    )
    assert 0.5 < unknown_s / wrong_s < 2.0
    assert 0.5 < unknown_s / right_s < 2.0
