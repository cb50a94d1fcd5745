"""The server's heartbeats must not depend on what other requests compute.

The worker trips ``lost_supervisor`` after 1 s without a heartbeat and exits once idle and
orphaned. The heartbeats used to come from a thread of the server process, so a request that
held the GIL for longer silenced them: a prediction of an hour-long profile asked for by a
viewer, or a large profile parsed and sampled, tripped the running test and took the worker
down. They now come from a process of their own (loadsim.runtime.heartbeat). On a server of
its own, since a regression would do that.
"""

from __future__ import annotations

import threading
import time

import pytest

from loadsim.profiles import MAX_DURATION_S, MAX_MULTISINE_COMPONENTS, MAX_PROFILE_COMPONENTS, MAX_TABLE_POINTS, Profile
from tests.api.conftest import deployment
from tests.api.live import new_user, short_profile, wait_bench_state, wait_run_final, wait_until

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


def largest_profile() -> dict:
    """The largest profile the schema allows: an hour long, every table point and multisine component used."""
    multisines = MAX_PROFILE_COMPONENTS // MAX_MULTISINE_COMPONENTS
    components = [{"amplitude": 1.0, "freq_hz": 1.0 + i / 10, "phase_deg": i} for i in range(MAX_MULTISINE_COMPONENTS)]
    table_s = MAX_DURATION_S - 2.0 * multisines
    step_s = table_s / (MAX_TABLE_POINTS - 1)
    points = [[round(i * step_s, 6), 500.0 * (i % 7) / 7] for i in range(MAX_TABLE_POINTS - 1)] + [[table_s, 0.0]]
    reference = [{"type": "table", "duration_s": table_s, "points": points}]
    reference += [{"type": "multisine", "duration_s": 2.0, "components": components} for _ in range(multisines)]
    body = {"name": "the largest profile allowed", "description": "d" * 2000, "reference": reference}
    Profile.model_validate(body)  # allowed, just
    return body


def test_a_flood_of_the_heaviest_viewer_requests_does_not_stop_a_60_s_run(own_server):
    heavy = largest_profile()
    with own_server.client(own_server.admin_token) as admin:
        _, _, viewer_token = new_user(own_server.server, admin, "viewer")
        stored = admin.post("/profiles", json=heavy)
        assert stored.status_code == 201, stored.text
        assert admin.post("/bench/lease").status_code == 200
        start = admin.post("/runs", json={"profile": short_profile(60.0)})
        assert start.status_code == 201, start.text
        run_id = start.json()["id"]
        wait_bench_state(admin, "running", 10)
        done = threading.Event()
        took: dict[str, list[float]] = {"sample": [], "predict": []}
        failures: list[str] = []

        def flood(kind: str) -> None:
            with own_server.client(viewer_token) as viewer:
                while not done.is_set():
                    began = time.monotonic()
                    if kind == "sample":
                        answer = viewer.post("/profiles/sample", json=heavy, timeout=300)
                    else:
                        answer = viewer.post(f"/profiles/{stored.json()['id']}/predict", timeout=300)
                    took[kind].append(time.monotonic() - began)
                    if answer.status_code != 200:
                        failures.append(f"{kind}: {answer.status_code} {answer.text[:200]}")

        threads = [threading.Thread(target=flood, args=(kind,), daemon=True) for kind in ("sample", "sample", "predict")]
        for thread in threads:
            thread.start()
        time.sleep(40.0)  # most of the run under the flood
        held = admin.get("/bench").json()["lease"]  # 40 s after it was taken, never renewed: the run holds it
        done.set()
        for thread in threads:
            thread.join(timeout=300)
        run = wait_run_final(admin, run_id, 90)
        bench = admin.get("/bench").json()
        timing = run["timing"] or {}
        print(
            f"\n{len(took['sample'])} samples ({max(took['sample'], default=0):.1f} s at most), "
            f"{len(took['predict'])} predictions ({max(took['predict'], default=0):.1f} s at most) during the run; "
            f"run {run['state']} ({run['trip_cause']}); late ticks {timing.get('late_ticks')}; bench {bench['state']}"
        )
        assert not failures, failures
        assert len(took["sample"]) >= 2 and len(took["predict"]) >= 1
        assert run["state"] == "done", run["trip_cause"]
        assert bench["state"] == "idle"
        assert held is not None and held["username"] == "admin", held
        wait_until(lambda: admin.get("/bench").json()["lease"] is None, 10, what="the lease to expire once the run is over")
