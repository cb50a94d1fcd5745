"""A worker that dies while its server lives is replaced: the run it left is ``failed`` with
what its journal holds, a new worker comes up idle with the valve closed, and the next run
records and streams as before (the recorder and the stream attach to the new trace ring).

On a server of its own (SQLite): the shared ones must not lose their worker.
"""

from __future__ import annotations

import json
import os
import signal

import pytest
from websockets.sync.client import connect

from tests.api.conftest import deployment
from tests.api.live import PROFILE_10S, bearer, process_gone, short_profile, wait_bench_state, wait_run_final, wait_until


@pytest.fixture(scope="module")
def replaced(tmp_path_factory):
    with deployment("sqlite", tmp_path_factory.mktemp("restart"), "restart") as deployed:
        with deployed.client(deployed.admin_token) as admin:
            assert admin.post("/bench/lease").status_code == 200
            started = admin.post("/runs", json={"profile": PROFILE_10S})
            assert started.status_code == 201, started.text
            wait_until(lambda: (b := admin.get("/bench").json())["run"] and b["run"]["rows"] >= 1000, 15, what="1 s of the run")
            (first,) = deployed.server.worker_pids()
            os.kill(first, signal.SIGKILL)
            wait_until(lambda: process_gone(first), 10, what="the worker to die")
            killed_run = wait_run_final(admin, started.json()["id"], timeout_s=30)
            wait_bench_state(admin, "idle", 30)
            (second,) = deployed.server.worker_pids()
            bench = admin.get("/bench").json()
            with connect(deployed.server.ws_url, additional_headers=bearer(deployed.admin_token), open_timeout=10) as ws:
                again = admin.post("/runs", json={"profile": short_profile(2.0)})
                assert again.status_code == 201, again.text
                rows_streamed = 0
                for _ in range(200):  # 8 s of frames at most
                    frame = json.loads(ws.recv(timeout=5))
                    if frame["bench"]["run"] and frame["bench"]["run"]["run_id"] == again.json()["id"] and frame["buckets"]:
                        rows_streamed += frame["last_tick"] - frame["first_tick"] + 1
                        if rows_streamed >= 1000:
                            break
            next_run = wait_run_final(admin, again.json()["id"], timeout_s=30)
            admin.delete("/bench/lease")
        yield {"first": first, "second": second, "killed_run": killed_run, "bench": bench, "rows_streamed": rows_streamed,
               "next_run": next_run, "output": deployed.server.output}  # fmt: skip


def test_the_run_of_a_dead_worker_fails_with_its_journaled_samples(replaced):
    run = replaced["killed_run"]
    assert run["state"] == "failed" and run["samples"] >= 900, run  # 1 s ran; the journal flushes every few ticks
    cause = run["trip_cause"]
    assert (cause["cause"], cause["signal"], cause["exit_code"]) == ("worker_exited", "SIGKILL", -9), cause
    assert cause["message"] == "the worker process was killed by SIGKILL"


def test_a_new_worker_comes_up_idle_with_the_valve_closed(replaced):
    assert replaced["second"] != replaced["first"]
    bench = replaced["bench"]
    assert (bench["state"], bench["valve_enabled"], bench["trip"], bench["run"]) == ("idle", False, None, None)
    assert "the worker exited (code -9); starting a new one in 1 s" in replaced["output"]
    assert "worker 2 ready" in replaced["output"]


def test_the_next_run_streams_and_records_from_the_new_worker(replaced):
    assert replaced["rows_streamed"] >= 1000
    run = replaced["next_run"]
    assert run["state"] == "done" and run["samples"] >= 2000, run
