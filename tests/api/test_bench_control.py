"""Control of the machine on a real server: an abort is honoured however soon after its start;
an armed bench is disarmed (by disarm, by the bench's abort, by releasing the lease); a run
holds its bench and its lease; concurrent starts leave no phantom runs; stored text is bounded
and free of NUL characters."""

from __future__ import annotations

import threading
import time

import pytest

from tests.api.live import short_profile, wait_bench_state, wait_run_final, wait_until


def _arm(http) -> None:
    assert http.post("/bench/lease").status_code == 200
    armed = http.post("/bench/arm")
    assert armed.status_code == 200 and armed.json()["state"] == "armed", armed.text
    assert wait_bench_state(http, "armed", 5)["valve_enabled"] is True


@pytest.mark.parametrize("action, end_state", [("abort", "aborted"), ("stop", "stopped")])
def test_an_end_sent_right_after_the_start_is_honoured(idle_bench, make_user, action, end_state):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    started = http.post("/runs", json={"profile": short_profile(8.0)})
    assert started.status_code == 201, started.text
    time.sleep(0.001)  # well inside the server's 0.2 s status poll
    ended = http.post(f"/runs/{started.json()['id']}/{action}")
    assert ended.status_code == 200, ended.text
    assert ended.json()["state"] == "unloading"
    run = wait_run_final(http, started.json()["id"], 30)
    assert run["state"] == end_state and run["samples"] < 2000, run
    assert wait_bench_state(http, "idle", 10)["valve_enabled"] is False
    assert http.post(f"/runs/{run['id']}/{action}").status_code == 409  # over: the worker refuses it
    assert http.delete("/bench/lease").status_code == 204


def test_disarm_takes_an_armed_bench_to_idle_and_any_operator_may(idle_bench, make_user):
    _, _, ann = make_user("operator", "ann")
    _, _, bob = make_user("operator", "bob")
    _, _, viewer = make_user("viewer")
    _arm(ann)
    assert viewer.post("/bench/disarm").status_code == 403
    disarmed = bob.post("/bench/disarm")  # no lease needed: safety first
    assert disarmed.status_code == 200 and disarmed.json()["state"] == "idle", disarmed.text
    assert wait_bench_state(bob, "idle", 5)["valve_enabled"] is False
    refused = ann.post("/bench/disarm")
    assert refused.status_code == 409 and "cannot disarm while idle" in refused.json()["detail"]
    assert ann.delete("/bench/lease").status_code == 204


def test_the_bench_abort_unloads_an_armed_bench_and_a_run(idle_bench, make_user):
    _, _, ann = make_user("operator", "ann")
    _, _, bob = make_user("operator", "bob")
    _arm(ann)
    aborted = bob.post("/bench/abort")
    assert aborted.status_code == 200 and aborted.json()["state"] == "unloading", aborted.text
    assert wait_bench_state(bob, "idle", 10)["valve_enabled"] is False
    started = ann.post("/runs", json={"profile": short_profile(8.0)})
    assert started.status_code == 201, started.text
    wait_bench_state(ann, "running", 5)
    assert bob.post("/bench/abort").status_code == 200
    assert wait_run_final(bob, started.json()["id"], 30)["state"] == "aborted"
    assert wait_bench_state(bob, "idle", 10)["valve_enabled"] is False
    refused = bob.post("/bench/abort")
    assert refused.status_code == 409 and "cannot abort while idle" in refused.json()["detail"]
    assert ann.delete("/bench/lease").status_code == 204


def test_releasing_the_lease_of_an_armed_bench_disarms_it(idle_bench, make_user):
    _, _, ann = make_user("operator")
    _arm(ann)
    assert ann.delete("/bench/lease").status_code == 204
    bench = wait_bench_state(ann, "idle", 5)
    assert bench["valve_enabled"] is False and bench["lease"] is None
    assert any(e.get("event") == "disarm" for e in bench["events"]), bench["events"]


def test_a_renewal_renews_the_lease_it_holds_and_never_takes_one(idle_bench, make_user):
    _, _, ann = make_user("operator", "ann")
    _, _, bob = make_user("operator", "bob")
    refused = ann.post("/bench/lease/renew")  # a renewal that arrives after its release
    assert refused.status_code == 409 and "do not hold" in refused.json()["detail"], refused.text
    assert ann.get("/bench").json()["lease"] is None
    assert ann.post("/bench/lease").status_code == 200
    assert bob.post("/bench/lease/renew").status_code == 409  # not bob's to renew
    renewed = ann.post("/bench/lease/renew")
    assert renewed.status_code == 200 and renewed.json()["purpose"] == "operator", renewed.text
    assert ann.delete("/bench/lease").status_code == 204
    assert ann.post("/bench/lease/renew").status_code == 409 and ann.get("/bench").json()["lease"] is None


def test_a_run_holds_its_bench_and_records_the_holders_controller_changes(idle_bench, make_user):
    ann_name, _, ann = make_user("operator", "ann")
    _, _, bob = make_user("operator", "bob")
    assert ann.post("/bench/lease").status_code == 200
    started = ann.post("/runs", json={"profile": short_profile(6.0)})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    assert started.json()["settings_history"] == []
    wait_until(lambda: ((ann.get("/bench").json()["run"] or {}).get("rows") or 0) >= 1000, 15, what="a second of the run")

    taken = bob.post("/bench/lease")
    assert taken.status_code == 409 and f"run {run_id}" in taken.json()["detail"], taken.text
    released = ann.delete("/bench/lease")
    assert released.status_code == 409 and f"run {run_id}" in released.json()["detail"], released.text
    change = {"reference_ff": {"enabled": False}}
    assert bob.put("/bench/controller", json={"controller": change}).status_code == 409  # only the holder
    changed = ann.put("/bench/controller", json={"controller": change})
    assert changed.status_code == 200, changed.text

    run = wait_run_final(ann, run_id, 30)
    assert run["state"] == "done"
    (entry,) = run["settings_history"]
    assert entry["user"] == ann_name and entry["change"] == change and 1.0 <= entry["time_s"] < 6.0, entry
    report = ann.get(f"/runs/{run_id}/report")
    assert report.status_code == 200 and "Controller changes during the run" in report.text and ann_name in report.text
    wait_bench_state(ann, "idle", 10)
    assert ann.put("/bench/controller", json={"controller": {"reference_ff": {"enabled": True}}}).status_code == 200
    assert ann.get(f"/runs/{run_id}").json()["settings_history"] == [entry]  # a change between runs is no run's
    assert ann.delete("/bench/lease").status_code == 204


def test_concurrent_starts_start_one_run_and_store_no_other(idle_bench, make_user, admin):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    before = {r["id"] for r in admin.get("/runs", params={"limit": 500}).json()}
    go = threading.Barrier(4, timeout=10)
    answers = []

    def start():
        go.wait()
        answers.append(http.post("/runs", json={"profile": short_profile(2.0)}))

    threads = [threading.Thread(target=start) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    codes = sorted(a.status_code for a in answers)
    assert codes == [201, 409, 409, 409], [a.text for a in answers]
    (won,) = [a.json()["id"] for a in answers if a.status_code == 201]
    assert wait_run_final(http, won, 30)["state"] == "done"
    new = [r for r in admin.get("/runs", params={"limit": 500}).json() if r["id"] not in before]
    assert [(r["id"], r["state"]) for r in new] == [(won, "done")]
    assert http.delete("/bench/lease").status_code == 204


def test_stored_text_with_a_nul_character_or_too_long_is_refused(make_user):
    _, _, http = make_user("operator")
    nul = http.post("/profiles", json=short_profile(name="bad\x00name"))
    assert nul.status_code == 422, nul.text
    (error,) = nul.json()["detail"]
    assert error["loc"] == ["body", "name"] and "NUL character" in error["msg"]
    long = http.post("/profiles", json={**short_profile(), "description": "x" * 2001})
    assert long.status_code == 422 and long.json()["detail"][0]["loc"] == ["body", "description"], long.text
    plan = {"name": "nul\x00plan", "steps": [{"name": "s", "profile_key": "thesis/force-tracking-chirp"}]}
    refused = http.post("/plans", json=plan)
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"][-1] == "name", refused.text
