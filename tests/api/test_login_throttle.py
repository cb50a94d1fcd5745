"""Failed logins are throttled per username and address: the sixth try within a minute is 429."""

from __future__ import annotations

from types import SimpleNamespace

import httpx

from loadsim.api.routes import auth
from loadsim.api.settings import Settings
from tests.api.live import API, login


def test_five_failed_logins_within_a_minute_lock_that_username_out(server, make_user):
    username, password, _ = make_user("operator", "throttled")
    other, other_password, _ = make_user("operator", "bystander")
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as http:
        for attempt in range(5):
            wrong = http.post("/auth/token", data={"username": username, "password": f"wrong-{attempt}"})
            assert wrong.status_code == 401, (attempt, wrong.text)
        locked = http.post("/auth/token", data={"username": username, "password": password})
        assert locked.status_code == 429, locked.text  # even the right password, for now
        assert "too many" in locked.json()["detail"]
        assert http.post("/auth/token", data={"username": username, "password": "wrong-again"}).status_code == 429
        # Another username from the same address is not affected, nor are tokens already given.
        assert login(server.base_url, other, other_password)
    with server.client(server.admin_token) as admin:
        assert admin.get("/auth/me").status_code == 200


def test_a_username_that_does_not_exist_is_throttled_the_same(server):
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as http:
        codes = [
            http.post("/auth/token", data={"username": f"ghost_{server.backend}", "password": "nope-nope"}).status_code for _ in range(6)
        ]
    assert codes == [401] * 5 + [429]


def test_the_throttle_forgets_failures_older_than_its_window(monkeypatch):
    now = [500.0]
    monkeypatch.setattr(auth.time, "monotonic", lambda: now[0])
    state = SimpleNamespace(settings=Settings(data_dir=".", database_url="sqlite://"), login_failures={})
    key = ("ann", "127.0.0.1")
    assert (state.settings.login_failures, state.settings.login_window_s) == (5, 60.0)
    for _ in range(5):
        assert not auth._throttled(state, key)
        state.login_failures.setdefault(key, []).append(now[0])
        now[0] += 1.0
    assert auth._throttled(state, key)
    assert not auth._throttled(state, ("ann", "127.0.0.2"))  # another address: its own count
    now[0] += 55.5  # 60.5 s after the first failure, 59.5 s after the second
    assert not auth._throttled(state, key)
    assert len(state.login_failures[key]) == 4
