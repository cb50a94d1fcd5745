"""The server's heartbeats must not depend on what other requests compute.

The worker trips ``lost_supervisor`` after 1 s without a heartbeat and exits once idle and
orphaned. The heartbeats come from a thread of the server process, so a request that held
the GIL for longer would silence them: a prediction of an hour-long profile (seconds of a
compiled loop, which must release the GIL) asked for by a viewer used to trip the running
test and take the worker down. On a server of its own, since a regression would do that.
"""

from __future__ import annotations

import time

import pytest

from tests.api.conftest import deployment
from tests.api.live import new_user, short_profile, wait_bench_state, wait_until

HOUR_PROFILE = {"name": "an hour of 1 kN at 1 Hz", "reference": [{"type": "sine", "duration_s": 3600, "amplitude": 1000, "freq_hz": 1}]}


@pytest.fixture
def own_server(tmp_path):
    with deployment("sqlite", tmp_path, "heartbeat") as deployed:
        yield deployed


def test_a_long_prediction_does_not_stop_a_running_test(own_server):
    with own_server.client(own_server.admin_token) as admin:
        _, _, viewer_token = new_user(own_server.server, admin, "viewer")
        profile_id = admin.post("/profiles", json=HOUR_PROFILE).json()["id"]
        assert admin.post("/bench/lease").status_code == 200
        start = admin.post("/runs", json={"profile": short_profile(6.0)})
        assert start.status_code == 201, start.text
        run_id = start.json()["id"]
        wait_bench_state(admin, "running", 10)
        with own_server.client(viewer_token) as viewer:
            began = time.monotonic()
            predicted = viewer.post(f"/profiles/{profile_id}/predict", timeout=300)
            took = time.monotonic() - began
        assert predicted.status_code == 200
        run = wait_until(
            lambda: (r := admin.get(f"/runs/{run_id}").json())["state"] not in ("pending", "running") and r,
            60,
            interval_s=0.2,
            what="the run to end",
        )
        bench = admin.get("/bench").json()
        print(f"\nprediction took {took:.1f} s; run {run['state']} ({run['trip_cause']}); bench {bench['state']}")
        assert run["state"] == "done", run["trip_cause"]
        assert bench["state"] == "idle"
