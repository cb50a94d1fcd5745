"""Executions across server restarts: a graceful stop aborts the live execution (its run
unloads and ends ``aborted``); after a SIGKILL, the next start marks it ``interrupted``.

Servers of its own, one scenario per back end, on one data directory and database.
"""

from __future__ import annotations

import pytest

from tests.api.conftest import database_for
from tests.api.live import LiveServer, login, short_profile, wait_until
from tests.db import BACKENDS


def _start_long_execution(http, name: str) -> tuple[int, str]:
    plan = {"name": name, "steps": [{"name": "long sine", "profile": short_profile(30.0), "repeat": 2}]}
    plan_id = http.post("/plans", json=plan).json()["id"]
    started = http.post(f"/plans/{plan_id}/executions")
    assert started.status_code == 201, started.text
    eid = started.json()["id"]

    def running_run():
        step = http.get(f"/executions/{eid}").json()["steps"][0]
        return step["run_state"] == "running" and step["run_id"]

    return eid, wait_until(running_run, 30, interval_s=0.2, what="the execution's first run")


@pytest.fixture(scope="module", params=BACKENDS)
def restarts(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp(f"plan-restart-{request.param}")
    seen: dict = {}
    with database_for(request.param, folder, "planrestart") as url:
        servers = []
        try:
            first = LiveServer(folder / "data", url, log_path=folder / "first.log")
            servers.append(first.start())
            with first.client(first.admin_token()) as http:
                seen["stopped"] = _start_long_execution(http, "stopped by a shutdown")
            first.stop()
            seen["first_returncode"] = first.process.returncode

            second = LiveServer(folder / "data", url, admin_password=first.admin_password, log_path=folder / "second.log")
            servers.append(second.start())
            with second.client(second.admin_token()) as http:
                seen["killed"] = _start_long_execution(http, "killed with its server")
            second.kill()
            second.wait_worker_exit(30)

            third = LiveServer(folder / "data", url, admin_password=first.admin_password, log_path=folder / "third.log")
            servers.append(third.start())
            seen["third_output"] = third.output
            with third.client(login(third.base_url, "admin", first.admin_password)) as http:
                for key in ("stopped", "killed"):
                    eid, run_id = seen[key]
                    seen[f"{key}_execution"] = http.get(f"/executions/{eid}").json()
                    seen[f"{key}_run"] = http.get(f"/runs/{run_id}").json()
                seen["bench"] = http.get("/bench").json()
        finally:
            for server in reversed(servers):
                server.stop()
    return seen


def test_a_graceful_stop_aborts_the_execution_and_unloads_its_run(restarts):
    execution = restarts["stopped_execution"]
    assert restarts["first_returncode"] in (0, -15)
    assert (execution["state"], execution["verdict"], execution["message"]) == ("aborted", None, "the server was shut down"), execution
    assert [s["state"] for s in execution["steps"]] == ["aborted", "skipped"]
    assert restarts["stopped_run"]["state"] == "aborted"
    assert restarts["stopped_run"]["duration_s"] < 30


def test_after_a_crash_the_next_start_marks_the_execution_interrupted(restarts):
    execution = restarts["killed_execution"]
    assert "marked 1 execution(s) the last server left unfinished as interrupted" in restarts["third_output"]
    assert (execution["state"], execution["verdict"], execution["current"]) == ("interrupted", None, None), execution
    assert execution["message"] == "the server stopped during the execution" and execution["ended_at"] is not None
    assert [(s["state"], s["message"]) for s in execution["steps"]] == [("aborted", "the server stopped"), ("skipped", "")]
    assert restarts["killed_run"]["state"] == "interrupted"
    assert restarts["bench"]["lease"] is None and restarts["bench"]["state"] == "idle"
