"""The first start's admin must replace the printed password before anything else; the last
enabled admin cannot be demoted or disabled. On a server of its own (per back end), whose first
login is this test's."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from tests.api.conftest import database_for
from tests.api.live import API, LiveServer, login
from tests.db import BACKENDS

NEW_PASSWORD = "the lab's own passphrase"


@pytest.fixture(scope="module", params=BACKENDS)
def fresh(request, tmp_path_factory) -> Iterator[LiveServer]:
    folder = tmp_path_factory.mktemp(f"first-admin-{request.param}")
    with database_for(request.param, folder, "first_admin") as url:
        live = LiveServer(folder / "data", url)
        try:
            yield live.start()
        finally:
            live.stop()


def test_the_first_admin_must_change_the_printed_password(fresh):
    printed = fresh.admin_password
    token = login(fresh.base_url, "admin", printed)
    with fresh.client(token) as http:
        me = http.get("/auth/me").json()
        assert (me["username"], me["role"], me["must_change_password"]) == ("admin", "admin", True)
        for method, path in (("GET", "/bench"), ("GET", "/users"), ("GET", "/profiles"), ("POST", "/auth/api-tokens")):
            answer = http.request(method, path, json={"name": "x"} if method == "POST" else None)
            assert answer.status_code == 403, (method, path, answer.text)
            assert answer.json()["detail"] == "change your password first (POST /api/v1/auth/password)"
        weak = http.post("/auth/password", json={"current_password": printed, "new_password": "admin-password-1"})
        assert weak.status_code == 422 and weak.json()["detail"][0]["msg"] == "must not contain the username"
        assert http.post("/auth/password", json={"current_password": printed, "new_password": NEW_PASSWORD}).status_code == 204
        assert http.get("/auth/me").json()["must_change_password"] is False
        assert http.get("/users").status_code == 200
    with httpx.Client(base_url=f"{fresh.base_url}{API}", timeout=30) as anonymous:
        assert anonymous.post("/auth/token", data={"username": "admin", "password": printed}).status_code == 401
    assert login(fresh.base_url, "ADMIN", NEW_PASSWORD)


def test_the_last_enabled_admin_stays(fresh):
    with fresh.client(login(fresh.base_url, "admin", NEW_PASSWORD)) as admin:
        me = admin.get("/auth/me").json()
        for change in ({"role": "operator"}, {"role": "viewer"}):
            refused = admin.patch(f"/users/{me['id']}", json=change)
            assert refused.status_code == 409 and refused.json()["detail"] == "admin is the last enabled admin"
        second = admin.post("/users", json={"username": "second_admin", "password": "another good passphrase", "role": "admin"})
        assert second.status_code == 201
        with fresh.client(login(fresh.base_url, "second_admin", "another good passphrase")) as other:
            assert other.patch(f"/users/{me['id']}", json={"disabled": True}).status_code == 200  # one admin left: second_admin
            refused = other.patch(f"/users/{second.json()['id']}", json={"role": "operator"})
            assert refused.status_code == 409 and refused.json()["detail"] == "second_admin is the last enabled admin"
            assert other.patch(f"/users/{me['id']}", json={"disabled": False}).status_code == 200
            demoted = other.patch(f"/users/{second.json()['id']}", json={"role": "operator"})  # admin is enabled again
            assert demoted.status_code == 200 and demoted.json()["role"] == "operator"
            assert other.get("/users").status_code == 403
        assert admin.get("/auth/me").status_code == 401  # the disabling ended this session
    with fresh.client(login(fresh.base_url, "admin", NEW_PASSWORD)) as admin:
        assert [u["role"] for u in admin.get("/users").json()] == ["admin", "operator"]
