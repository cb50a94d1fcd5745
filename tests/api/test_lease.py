"""The bench's lease: exclusive control by one operator, released or expiring; stop and abort
stay open to every operator.

The server's lease lasts ``Settings.lease_s`` (30 s), which ``loadsim serve`` does not
expose, so expiry is tested on the :class:`Lease` itself with a fake clock.
"""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import select

from loadsim.server import lease as lease_module
from loadsim.server.lease import Lease
from loadsim.storage.db import make_engine, session_factory
from loadsim.storage.models import AuditEntry
from tests.api.live import short_profile, wait_bench_state, wait_run_final, wait_until

# --- the Lease class, on a fake clock -------------------------------------------------


class _Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch) -> _Clock:
    fake = _Clock()
    monkeypatch.setattr(lease_module.time, "monotonic", fake)
    return fake


def test_a_lease_is_exclusive_until_released(clock):
    lease = Lease(30.0)
    assert lease.holder() is None and lease.describe() is None
    held = lease.take(1, "ann")
    assert held is not None and held.username == "ann" and lease.held_by(1)
    assert lease.take(2, "bob") is None and not lease.held_by(2)
    assert lease.release(2) is False and lease.held_by(1)
    assert lease.release(1) is True and lease.holder() is None
    assert lease.take(2, "bob") is not None and lease.held_by(2)


def test_a_lease_expires_unless_renewed(clock):
    lease = Lease(30.0)
    lease.take(1, "ann")
    clock.now += 29.0
    assert lease.held_by(1) and lease.describe() == {"username": "ann", "purpose": "operator", "expires_in_s": 1.0}
    lease.take(1, "ann")  # renewing starts the time again
    clock.now += 29.0
    assert lease.held_by(1)
    clock.now += 1.5
    assert not lease.held_by(1) and lease.holder() is None and lease.describe() is None
    assert lease.release(1) is False  # nothing left to release
    assert lease.take(2, "bob") is not None  # someone else may take an expired lease


def test_a_lease_may_be_taken_for_a_given_time(clock):
    lease = Lease(30.0)
    lease.take(1, "ann", purpose="plan", duration_s=2.0)
    assert lease.describe() == {"username": "ann", "purpose": "plan", "expires_in_s": 2.0}
    clock.now += 2.5
    assert lease.holder() is None


def test_a_lease_in_use_does_not_expire_and_ends_by_telling(clock):
    using: list[str] = []
    ended = []
    lease = Lease(30.0, in_use=lambda: using[0] if using else None, on_end=ended.append)
    lease.take(1, "ann")
    using.append("run r1")
    clock.now += 60.0
    assert lease.held_by(1) and lease.take(2, "bob") is None  # the run holds it past its time
    assert lease.describe()["expires_in_s"] == 0.0 and ended == []
    using.clear()
    assert lease.take(2, "bob") is not None  # the run over, it has expired: bob may take it
    assert [h.username for h in ended] == ["ann"]
    assert lease.release(2) and [h.username for h in ended] == ["ann", "bob"]
    assert not lease.release(2) and len(ended) == 2  # nothing more ended


def test_a_watched_lease_ends_with_nobody_asking():
    ended = threading.Event()
    stop = threading.Event()
    lease = Lease(0.05, on_end=lambda _holder: ended.set())
    lease.take(1, "ann")
    thread = lease.watch(stop, period_s=0.01)
    try:
        assert ended.wait(5.0), "the watcher did not notice the expiry"
    finally:
        stop.set()
        thread.join(timeout=5)


def test_a_lease_expires_in_real_time():
    lease = Lease(0.05)
    lease.take(1, "ann")
    assert lease.held_by(1)
    wait_until(lambda: not lease.held_by(1), 5.0, interval_s=0.01, what="the lease to expire")
    assert lease.take(2, "bob") is not None


def test_two_operators_taking_a_free_lease_at_once_cannot_both_get_it(monkeypatch):
    lease = Lease(30.0)
    both_looked = threading.Barrier(2, timeout=5)
    original = Lease.holder

    def holder_then_wait(self):
        current = original(self)
        if threading.current_thread().name.startswith("taker"):
            both_looked.wait()  # both requests have seen a free lease before either takes it
        return current

    monkeypatch.setattr(Lease, "holder", holder_then_wait)
    results: dict[int, object] = {}
    threads = [
        threading.Thread(target=lambda uid=uid: results.update({uid: lease.take(uid, f"user{uid}")}), name=f"taker-{uid}") for uid in (1, 2)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=10)
    granted = [uid for uid, held in results.items() if held is not None]
    assert len(granted) == 1, f"both operators were told they hold the lease: {granted}"


# --- on the live server ---------------------------------------------------------------


def _audit_actions(server, target: str) -> list[tuple[str, str]]:
    engine = make_engine(server.server.database_url)
    try:
        with session_factory(engine)() as session:
            rows = session.scalars(select(AuditEntry).where(AuditEntry.target == target).order_by(AuditEntry.id))
            return [(row.action, row.username) for row in rows]
    finally:
        engine.dispose()


def test_a_held_lease_is_refused_to_a_second_operator_until_released(idle_bench, make_user):
    ann_name, _, ann = make_user("operator", "ann")
    bob_name, _, bob = make_user("operator", "bob")
    taken = ann.post("/bench/lease")
    assert taken.status_code == 200 and taken.json()["username"] == ann_name and 29 <= taken.json()["expires_in_s"] <= 30

    refused = bob.post("/bench/lease")
    assert refused.status_code == 409 and ann_name in refused.json()["detail"]
    assert bob.delete("/bench/lease").status_code == 409  # not his to release
    start = bob.post("/runs", json={"profile": short_profile()})
    assert start.status_code == 409 and ann_name in start.json()["detail"]
    assert bob.get("/bench").json()["lease"]["username"] == ann_name

    assert ann.post("/bench/lease").status_code == 200  # the holder renews
    assert ann.delete("/bench/lease").status_code == 204
    assert ann.delete("/bench/lease").status_code == 409
    assert bob.get("/bench").json()["lease"] is None

    taken = bob.post("/bench/lease")
    assert taken.status_code == 200 and taken.json()["username"] == bob_name
    assert ann.post("/bench/lease").status_code == 409
    assert bob.delete("/bench/lease").status_code == 204


@pytest.mark.parametrize("action, end_state", [("stop", "stopped"), ("abort", "aborted")])
def test_any_operator_may_end_a_run_they_did_not_start(server, idle_bench, make_user, action, end_state):
    ann_name, _, ann = make_user("operator", "ann")
    bob_name, _, bob = make_user("operator", "bob")
    _, _, viewer = make_user("viewer")
    assert ann.post("/bench/lease").status_code == 200
    start = ann.post("/runs", json={"profile": short_profile(8.0)})
    assert start.status_code == 201, start.text
    run_id = start.json()["id"]
    wait_until(lambda: ((bob.get("/bench").json()["run"] or {}).get("rows") or 0) >= 1000, 15, what="a second of the run")
    assert viewer.post(f"/runs/{run_id}/{action}").status_code == 403

    ended = bob.post(f"/runs/{run_id}/{action}")  # Bob holds no lease: safety first
    assert ended.status_code == 200, ended.text
    assert ended.json()["state"] == "unloading"
    run = wait_run_final(bob, run_id, 30)
    assert run["state"] == end_state and run["operator_id"] == ann.get("/auth/me").json()["id"]
    assert 1000 < run["samples"] < 8000  # ended early, unload included
    assert abs(run["samples"] - run["duration_s"] * 1000) <= 1
    assert ann.get("/bench").json()["lease"]["username"] == ann_name

    actions = _audit_actions(server, run_id)
    assert ("run_started", ann_name) in actions and (f"run_{action}", bob_name) in actions


def test_the_lease_holder_arms_and_runs_from_armed(idle_bench, make_user):
    _, _, ann = make_user("operator", "ann")
    assert ann.post("/bench/lease").status_code == 200
    armed = ann.post("/bench/arm")
    assert armed.status_code == 200 and armed.json()["state"] == "armed"
    assert wait_bench_state(ann, "armed", 5)["valve_enabled"] is True
    start = ann.post("/runs", json={"profile": short_profile(1.0)})
    assert start.status_code == 201, start.text
    assert wait_run_final(ann, start.json()["id"], 30)["state"] == "done"
    assert wait_bench_state(ann, "idle", 10)["valve_enabled"] is False
