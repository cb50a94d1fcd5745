"""SIGKILL of the server mid-run: the worker unloads and exits by itself; a restarted server
on the same data directory and database finds the run ``interrupted`` with every sample
the journal holds.

One scenario per back end, on servers of its own (not the shared ``server``): the server
process alone is killed, as a crash would; its worker, left without heartbeats, must trip
``lost_supervisor``, ramp the force to zero, close its journal and exit.
"""

from __future__ import annotations

import io
import time

import numpy as np
import pytest

from loadsim.channels import CHANNELS
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import UNLOADED_FORCE_N
from tests.api.conftest import database_for
from tests.api.live import PROFILE_10S, LiveServer, login, process_gone, wait_until
from tests.db import BACKENDS

PERIOD_S = 0.001
KP_POSTED = 0.005  # a new configuration version posted before the crash (the bench file has 0.0065)


@pytest.fixture(scope="module", params=BACKENDS)
def crash(request, tmp_path_factory):
    backend = request.param
    folder = tmp_path_factory.mktemp(f"crash-{backend}")
    seen: dict = {"backend": backend}
    with database_for(backend, folder, "crash") as url:
        data_dir = folder / "data"
        first = LiveServer(data_dir, url, log_path=folder / "first-server.log")
        second = None
        try:
            first.start()
            seen["first_startup_s"] = first.startup_s
            token = first.admin_token()
            with first.client(token) as admin:
                config = admin.get("/bench").json()["configuration"]
                config["controller"]["kp_v_per_n"] = KP_POSTED
                posted = admin.post("/bench/config", json={"config": config, "comment": "softer gain, for the next start"})
                assert posted.status_code == 201, posted.text
                seen["posted_config"] = posted.json()
                assert admin.post("/bench/lease").status_code == 200
                start = admin.post("/runs", json={"profile": PROFILE_10S})
                assert start.status_code == 201, start.text
                run_id = seen["run_id"] = start.json()["id"]
                bench = wait_until(
                    lambda: (b := admin.get("/bench").json())["run"] and b["run"]["rows"] >= 2000 and b, 15, what="2 s of the run"
                )
                seen["rows_before_kill"] = bench["run"]["rows"]
            workers = first.worker_pids()
            assert len(workers) == 1, workers
            socket_path = data_dir / "worker.sock"
            assert socket_path.exists()

            killed = time.monotonic()
            first.kill()  # the server only; its worker is its child and must notice by itself
            wait_until(lambda: not socket_path.exists(), 30, what="the worker to close its socket")
            seen["socket_gone_s"] = time.monotonic() - killed
            seen["worker_exit_s"] = first.wait_worker_exit(30) + seen["socket_gone_s"]
            seen["journal"] = read_journal(data_dir / "journals" / f"{run_id}.journal")

            second = LiveServer(data_dir, url, admin_password=first.admin_password, log_path=folder / "second-server.log")
            second.start()
            seen["second_startup_s"] = second.startup_s
            seen["second_output"] = second.output
            with second.client(login(second.base_url, "admin", first.admin_password)) as admin:
                seen["run"] = admin.get(f"/runs/{run_id}").json()
                csv = admin.get(f"/runs/{run_id}/data.csv")
                seen["csv"] = np.loadtxt(io.StringIO(csv.text), delimiter=",", skiprows=1, ndmin=2)
                seen["bench"] = admin.get("/bench").json()
                seen["versions"] = admin.get("/bench/config/versions").json()
            second_workers = second.worker_pids()
            second.stop()
            seen["second_returncode"] = second.process.returncode
            seen["second_workers_left_at_exit"] = second.workers_left_at_exit
            seen["second_workers_gone"] = bool(second_workers) and all(process_gone(pid) for pid in second_workers)
            seen["socket_after_stop"] = socket_path.exists()
        finally:
            first.stop()
            if second is not None:
                second.stop()
    print(
        f"\n[{backend}] crash: startup {seen.get('first_startup_s', 0):.1f} s, socket gone {seen.get('socket_gone_s', 0):.2f} s "
        f"and worker exited {seen.get('worker_exit_s', 0):.2f} s after the SIGKILL, restart {seen.get('second_startup_s', 0):.1f} s"
    )
    return seen


def test_the_worker_unloads_and_exits_when_its_server_is_killed(crash):
    assert crash["socket_gone_s"] < 10 and crash["worker_exit_s"] < 15
    journal = crash["journal"]
    assert journal.trailer is not None, "the worker never closed the journal"
    assert journal.trailer["end_state"] == "tripped"
    assert journal.trailer["cause"]["cause"] == "lost_supervisor" and journal.trailer["cause"]["action"] == "unload"
    assert journal.contiguous and not journal.torn_tail and not journal.corrupt
    record = journal.record(PERIOD_S)
    # Cut short: more than what had run at the kill, less than the whole profile.
    assert crash["rows_before_kill"] <= len(record) < 10_001
    assert record.channel("force_ref_n")[-1] == 0.0  # the reference ramped to zero
    assert abs(record.channel("force_n")[-1]) < UNLOADED_FORCE_N


def test_after_a_restart_the_run_is_interrupted_with_every_journaled_sample(crash):
    run, record = crash["run"], crash["journal"].record(PERIOD_S)
    assert "imported the journals of 1 interrupted run(s)" in crash["second_output"]
    assert "created user 'admin'" not in crash["second_output"]
    assert run["state"] == "interrupted"
    assert run["samples"] == len(record) and abs(run["duration_s"] - len(record) * PERIOD_S) < 1e-9
    assert run["trip_cause"]["cause"] == "lost_supervisor"
    values = crash["csv"]
    assert values.shape == (len(record), len(CHANNELS))  # time and every signal
    np.testing.assert_allclose(values[:, 1:], record.samples.astype(np.float64), rtol=1e-6, atol=0)
    assert crash["bench"]["state"] == "idle" and crash["bench"]["lease"] is None and crash["bench"]["run"] is None


def test_a_graceful_stop_ends_the_worker_and_removes_its_socket(crash):
    # uvicorn re-raises the SIGTERM it handled once its shutdown is done: -15 is a clean stop.
    assert crash["second_returncode"] in (0, -15)
    assert crash["second_workers_left_at_exit"] == [], "the server exited before its worker"
    assert crash["second_workers_gone"] and not crash["socket_after_stop"]


def test_a_posted_configuration_version_is_in_force_from_the_next_start(crash):
    latest = crash["versions"][-1]
    assert latest["id"] == crash["posted_config"]["id"], [(v["version"], v["comment"]) for v in crash["versions"]]
    assert crash["bench"]["config_version_id"] == crash["posted_config"]["id"]
    assert crash["bench"]["controller"]["kp_v_per_n"] == KP_POSTED
