"""A scripted session over REST with an API token, watched over WebSocket, checked sample by sample.

An admin makes an operator; the operator logs in, makes an API token and from then on uses
only that token: lease, profile, feasibility check, prediction, a 10 s run streamed live,
its end, and every stored sample, compared with the worker's journal.
"""

from __future__ import annotations

import io
import json
import math
import time
from datetime import datetime

import numpy as np
import pytest
from websockets.sync.client import connect

from loadsim.channels import CHANNELS, SIGNALS
from loadsim.runtime.journal import read_journal
from tests.api.live import PROFILE_10S, bearer, login, settle, wait_bench_state, wait_run_final

PERIOD_S = 0.001


def _csv(text: str) -> tuple[list[str], np.ndarray]:
    header, _, body = text.partition("\n")
    return header.split(","), np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)


def _frames_during(ws, run_id: str, want: int, timeout_s: float) -> list[dict]:
    """Frames received until ``want`` of them show the run going, or ``timeout_s``."""
    frames, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        frame = json.loads(ws.recv(timeout=5))
        frames.append(frame)
        running = [f for f in frames if f["bench"]["state"] == "running" and (f["bench"]["run"] or {}).get("run_id") == run_id]
        if len(running) >= want:
            break
    return frames


@pytest.fixture(scope="module")
def scripted(server, tmp_path_factory):
    """The session, run once per back end; the tests below check what it saw."""
    admin = server.client(server.admin_token)
    settle(admin)
    seen: dict = {"backend": server.backend}
    started = time.monotonic()

    # An admin makes an operator; the operator logs in and makes a token for scripts.
    username, password = f"script_op_{server.backend}", "operator-password-1"
    created = admin.post("/users", json={"username": username, "password": password, "role": "operator"})
    assert created.status_code == 201, created.text
    session_token = login(server.base_url, username, password)
    with server.client(session_token) as session_client:
        made = session_client.post("/auth/api-tokens", json={"name": "nightly plan"})
    assert made.status_code == 201, made.text
    token = made.json()["access_token"]
    assert token != session_token and made.json()["expires_in_s"] == 90 * 86400  # the default lifetime
    seen["token_is_distinct"] = token != session_token

    api = server.client(token)  # from here on: the API token only
    seen["me"] = api.get("/auth/me").json()
    try:
        lease = api.post("/bench/lease")
        assert lease.status_code == 200, lease.text
        seen["lease"] = lease.json()

        created = api.post("/profiles", json=PROFILE_10S)
        assert created.status_code == 201, created.text
        profile = created.json()
        seen["profile"] = profile
        check = api.post(f"/profiles/{profile['id']}/check")
        seen["check"] = (check.status_code, check.json())
        predict = api.post(f"/profiles/{profile['id']}/predict")
        seen["predict"] = (predict.status_code, predict.json())

        # Subscribe before the start, so the first frames of the run arrive.
        with connect(server.server.ws_url, additional_headers=bearer(token), open_timeout=10, close_timeout=5) as ws:
            json.loads(ws.recv(timeout=5))  # the hub is sending
            start = api.post("/runs", json={"profile_id": profile["id"]})
            assert start.status_code == 201, start.text
            seen["start"] = start.json()
            run_id = start.json()["id"]
            seen["frames"] = _frames_during(ws, run_id, want=25, timeout_s=8.0)
        seen["bench_while_running"] = api.get("/bench").json()
        seen["run"] = wait_run_final(api, run_id, timeout_s=60)
        seen["bench_after"] = wait_bench_state(api, "idle", 30)

        csv = api.get(f"/runs/{run_id}/data.csv")
        seen["csv_response"] = (csv.status_code, csv.headers.get("content-type"), csv.headers.get("content-disposition"))
        seen["csv"] = _csv(csv.text)
        seen["csv_fields_per_row"] = {len(line.split(",")) for line in csv.text.strip().splitlines()}
        seen["decimated"] = api.get(f"/runs/{run_id}/data", params={"max_points": 1000}).json()
        seen["decimated_force"] = api.get(f"/runs/{run_id}/data", params={"max_points": 400, "channels": "force_n"}).json()
        seen["full"] = api.get(f"/runs/{run_id}/data", params={"max_points": 200_000}).json()
        seen["window"] = api.get(
            f"/runs/{run_id}/data", params={"start_s": 2, "end_s": 3, "max_points": 200_000, "channels": "force_n,command_v"}
        ).json()
        seen["events"] = api.get(f"/runs/{run_id}/events").json()
        seen["frf"] = api.get(f"/runs/{run_id}/frf").status_code
        seen["listed"] = [r["id"] for r in api.get("/runs", params={"profile_name": PROFILE_10S["name"]}).json()]
        seen["journal"] = read_journal(server.data_dir / "journals" / f"{run_id}.journal")
        seen["released"] = api.delete("/bench/lease").status_code
    finally:
        api.delete("/bench/lease")
        api.close()
        admin.close()
    seen["elapsed_s"] = time.monotonic() - started
    print(f"\n[{server.backend}] scripted session took {seen['elapsed_s']:.1f} s")
    return seen


def test_the_script_uses_its_own_api_token(scripted):
    assert scripted["token_is_distinct"]
    assert scripted["me"]["username"] == f"script_op_{scripted['backend']}" and scripted["me"]["role"] == "operator"
    assert scripted["lease"]["username"] == scripted["me"]["username"] and scripted["lease"]["expires_in_s"] > 0
    assert scripted["released"] == 204


def test_the_profile_is_stored_checked_and_predicted(scripted):
    profile = scripted["profile"]
    assert profile["source"] == "user" and profile["version"] == 1 and profile["versions"] == [1]
    assert profile["body"]["reference"][0]["amplitude"] == 2000

    status, check = scripted["check"]
    assert status == 200
    assert check["feasible"] is True and check["violations"] == []
    locus = check["locus"]
    assert set(locus) == {"time_s", "force_n", "speed_mm_s", "margin"}
    assert 100 < len(locus["time_s"]) <= 2000 and len({len(v) for v in locus.values()}) == 1
    assert max(abs(f) for f in locus["force_n"]) == pytest.approx(2000, rel=0.05)
    curves = check["saturation_curves"]
    arrays = [v for v in curves.values() if isinstance(v, list)]
    assert arrays and all(len(a) > 10 for a in arrays) and len({len(a) for a in arrays}) == 1
    assert all(math.isfinite(x) for a in arrays for x in a)

    status, predicted = scripted["predict"]
    assert status == 200
    metrics, trace = predicted["metrics"], predicted["trace"]
    assert metrics["samples"] == 10_001 and metrics["duration_s"] == pytest.approx(10.001)
    assert metrics["saturated_fraction"] == 0 and metrics["rms_error_n"] < 200
    assert set(trace) >= {"time_s", "force_ref_n", "force_n", "command_v"}
    assert 100 < len(trace["time_s"]) <= 2000 and len({len(v) for v in trace.values()}) == 1


def test_websocket_frames_show_the_run(scripted):
    run_id = scripted["start"]["id"]
    running = [f for f in scripted["frames"] if f["bench"]["state"] == "running" and (f["bench"]["run"] or {}).get("run_id") == run_id]
    assert len(running) >= 25, f"{len(running)} running frames of {len(scripted['frames'])}"
    for frame in running:
        assert frame["type"] == "frame" and frame["period_s"] == PERIOD_S
        assert frame["bench"]["valve_enabled"] is True and frame["bench"]["lease"]["username"] == scripted["me"]["username"]
    with_data = [f for f in running if f["buckets"] > 0]
    assert len(with_data) >= 20
    for frame in with_data:
        assert set(frame["channels"]) == {
            "force_ref_n",
            "force_n",
            "command_v",
            "spool_v",
            "test_position_mm",
            "test_velocity_est_mm_s",
            "pressure_a_mpa",
            "pressure_b_mpa",
        }
        for name, series in frame["channels"].items():
            assert len(series["min"]) == len(series["max"]) == frame["buckets"] > 0, name
            assert all(lo <= hi for lo, hi in zip(series["min"], series["max"])), name
        assert frame["first_tick"] <= frame["last_tick"]
    seqs = [f["seq"] for f in scripted["frames"]]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    ticks = [f["first_tick"] for f in with_data]
    assert ticks == sorted(ticks)
    # The force follows a 2 kN sine: over the frames it swings both ways.
    peaks = [max(f["channels"]["force_ref_n"]["max"]) for f in with_data]
    assert max(peaks) > 500


def test_the_run_ends_done_with_every_sample(scripted):
    run, start = scripted["run"], scripted["start"]
    assert start["state"] == "running" and start["samples"] == 0 and start["allow_saturation"] is False
    assert run["state"] == "done" and run["trip_cause"] is None
    assert run["profile_name"] == PROFILE_10S["name"] and run["period_s"] == PERIOD_S
    # Samples cover the profile (10 s + the end point) and the unload after it.
    assert run["samples"] >= 10_001
    assert abs(run["samples"] - run["duration_s"] / PERIOD_S) <= 1
    assert run["metrics"]["samples"] == 10_001 and run["metrics"]["saturated_fraction"] == 0
    assert run["timing"]["ticks"] >= run["samples"] - 1
    assert scripted["bench_while_running"]["run"]["run_id"] == run["id"]
    assert scripted["bench_after"]["state"] == "idle" and scripted["bench_after"]["run"] is None
    assert run["id"] in scripted["listed"]
    assert scripted["frf"] == 200


def test_the_csv_has_every_sample_of_every_channel(scripted):
    run = scripted["run"]
    status, content_type, disposition = scripted["csv_response"]
    assert status == 200 and content_type.startswith("text/csv") and run["id"] in disposition
    header, values = scripted["csv"]
    assert header == list(CHANNELS)
    assert scripted["csv_fields_per_row"] == {len(CHANNELS)}
    assert values.shape == (run["samples"], len(CHANNELS))
    assert abs(values.shape[0] - run["duration_s"] * 1000) <= 1
    assert np.all(np.isfinite(values))
    np.testing.assert_allclose(values[:, 0], np.arange(values.shape[0]) * PERIOD_S, atol=1e-9)


def test_the_stored_data_equals_the_journal(scripted):
    journal = scripted["journal"]
    assert journal.trailer["end_state"] == "done" and journal.contiguous and not journal.torn_tail and not journal.corrupt
    record = journal.record(PERIOD_S)
    _, values = scripted["csv"]
    assert len(record) == scripted["run"]["samples"] == values.shape[0]
    # The CSV prints float32 with %.7g: equal to 7 significant digits.
    np.testing.assert_allclose(values[:, 1:], record.samples.astype(np.float64), rtol=1e-6, atol=0)
    full = scripted["full"]
    assert full["decimated"] is False and full["samples"] == len(record)
    for name in SIGNALS:
        np.testing.assert_array_equal(np.asarray(full["channels"][name], dtype=np.float32), record.channel(name).astype(np.float32))


def test_the_data_endpoint_decimates_and_keeps_the_peaks(scripted):
    run, (_, values) = scripted["run"], scripted["csv"]
    data = scripted["decimated"]
    assert data["samples"] == run["samples"] and data["decimated"] is True
    assert 500 <= len(data["time_s"]) <= 1000
    assert set(data["channels"]) == set(SIGNALS)
    assert all(len(series) == len(data["time_s"]) for series in data["channels"].values())
    assert data["time_s"] == sorted(data["time_s"])
    force_ref = values[:, 1 + SIGNALS.index("force_ref_n")]
    assert max(data["channels"]["force_ref_n"]) == pytest.approx(force_ref.max(), rel=1e-6)
    assert min(data["channels"]["force_ref_n"]) == pytest.approx(force_ref.min(), rel=1e-6)

    force = scripted["decimated_force"]
    assert list(force["channels"]) == ["force_n"] and force["decimated"] and len(force["time_s"]) <= 400
    measured = values[:, 1 + SIGNALS.index("force_n")]
    assert max(force["channels"]["force_n"]) == pytest.approx(measured.max(), rel=1e-6)
    assert min(force["channels"]["force_n"]) == pytest.approx(measured.min(), rel=1e-6)

    window = scripted["window"]
    assert set(window["channels"]) == {"force_n", "command_v"} and not window["decimated"]
    assert window["time_s"][0] == pytest.approx(2.0) and window["time_s"][-1] == pytest.approx(3.0)
    assert window["samples"] == 1001


def test_the_run_events_tell_its_states(scripted):
    kinds = [(e["kind"], e.get("to")) for e in scripted["events"]]
    assert ("state", "running") in kinds and ("state", "unloading") in kinds and ("state", "idle") in kinds


def test_event_times_are_run_times(scripted):
    """Event times are run times (they were the worker's tick count times the period)."""
    finish = next(e for e in scripted["events"] if e.get("event") == "finish")
    assert finish["time_s"] == pytest.approx(10.0, abs=0.05)  # the profile ends at 10 s


def test_run_timestamps_round_trip(scripted):
    """POST /runs and GET /runs/{id} give the same created_at, with its UTC offset."""
    posted = datetime.fromisoformat(scripted["start"]["created_at"])
    fetched = datetime.fromisoformat(scripted["run"]["created_at"])
    assert fetched == posted and fetched.utcoffset() is not None
