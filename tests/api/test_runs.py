"""Runs on a real server: a swept run's metrics give its response at the frequencies asked for."""

from __future__ import annotations

from tests.api.live import CHIRP_5S, wait_run_final


def test_a_swept_run_reports_its_response_at_the_frequencies_asked_for(idle_bench, make_user):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    started = http.post("/runs", json={"profile": CHIRP_5S, "response_at_hz": [10, 2.5, 5, 10.0]})
    assert started.status_code == 201, started.text
    assert started.json()["response_at_hz"] == [2.5, 5.0, 10.0]  # sorted, each once
    run = wait_run_final(http, started.json()["id"], 60)
    assert run["state"] == "done" and run["response_at_hz"] == [2.5, 5.0, 10.0]
    metrics = run["metrics"]
    assert set(metrics["gain_db_at_hz"]) == set(metrics["phase_deg_at_hz"]) == {"2.5", "5", "10"}
    assert abs(metrics["gain_db_at_hz"]["2.5"]) < 1 and -10 < metrics["phase_deg_at_hz"]["2.5"] < 10  # it tracks a slow sweep
    assert metrics["dual_ten_bandwidth_hz"] > 0
    assert http.get("/runs", params={"limit": 1}).json()[0]["response_at_hz"] == [2.5, 5.0, 10.0]
