"""Failed logins are throttled per username and address: the sixth try within a minute is 429;
the throttle's table is bounded in keys and in time."""

from __future__ import annotations

import httpx

from loadsim.server import throttle
from loadsim.server.settings import Settings
from loadsim.server.throttle import LoginThrottle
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
    monkeypatch.setattr(throttle.time, "monotonic", lambda: now[0])
    settings = Settings(data_dir=".", database_url="sqlite://")
    assert (settings.login_failures, settings.login_window_s) == (5, 60.0)
    table = LoginThrottle(settings.login_failures, settings.login_window_s)
    key = ("ann", "127.0.0.1")
    for _ in range(5):
        assert not table.blocked(key)
        table.failed(key)
        now[0] += 1.0
    assert table.blocked(key)
    assert not table.blocked(("ann", "127.0.0.2"))  # another address: its own count
    now[0] += 55.5  # 60.5 s after the first failure, 59.5 s after the second
    assert not table.blocked(key)
    table.failed(key)
    assert table.blocked(key)  # the last five are within the window again
    now[0] += 60.0
    assert not table.blocked(key) and len(table) == 0  # the key itself is forgotten


def test_the_throttle_keeps_a_bounded_number_of_keys(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(throttle.time, "monotonic", lambda: now[0])
    table = LoginThrottle(max_failures=2, window_s=60.0, max_keys=100)
    victim = ("ann", "10.0.0.1")
    table.failed(victim)
    table.failed(victim)
    assert table.blocked(victim)
    for n in range(1000):
        table.failed((f"made-up-{n}", "10.0.0.2"))
        assert len(table) <= 100
    assert len(table) == 100 and not table.blocked(victim)  # least recently failed went first
    table.failed(("made-up-999", "10.0.0.2"))
    assert table.blocked(("made-up-999", "10.0.0.2"))


def test_an_over_long_username_is_a_form_error_and_not_kept(server):
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as http:
        answer = http.post("/auth/token", data={"username": "u" * 101, "password": "whatever-password"})
        assert answer.status_code == 422, answer.text[:200]
        assert answer.json()["detail"][0]["loc"] == ["body", "username"]
        huge = http.post("/auth/token", data={"username": "u" * 1_000_000, "password": "whatever-password"})
        assert huge.status_code == 413 and "at most 16384" in huge.json()["detail"]  # the login's body cap, before it is read
        at_limit = http.post("/auth/token", data={"username": "u" * 100, "password": "whatever-password"})
        assert at_limit.status_code == 401
