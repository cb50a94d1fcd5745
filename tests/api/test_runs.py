"""Runs on a real server: a swept run's metrics give its response at the frequencies asked for;
its stored data, min/max decimated, keeps every channel's extremes."""

from __future__ import annotations

import io

import numpy as np
import pytest

from loadsim.analysis.rendered import LoadLaw, rendered_impedance
from loadsim.channels import SIGNALS
from loadsim.physics.bench import BenchConfig
from loadsim.profiles import load_profile
from tests.api.live import CHIRP_5S, short_profile, wait_run_final
from tests.conftest import REPO
from tests.extremes import assert_every_bucket_extreme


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


def test_stored_data_keeps_every_channels_extremes_of_every_bucket(idle_bench, make_user):
    """/data, whole and over a range cutting chunks, at several max_points, against the run's full-rate data.csv."""
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    started = http.post("/runs", json={"profile": short_profile(3.0, amplitude=2000, name="api data extremes")})
    assert started.status_code == 201, started.text
    run = wait_run_final(http, started.json()["id"], 60)
    assert run["state"] == "done"
    period_s, path = run["period_s"], f"/runs/{run['id']}/data"
    header, _, body = http.get(f"{path}.csv").text.partition("\n")
    table = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    full_ticks = np.rint(table[:, 0] / period_s).astype(np.int64)
    full = {name: table[:, index] for index, name in enumerate(header.split(",")) if name in SIGNALS}
    assert len(full_ticks) == run["samples"] > 3000
    three = "command_v,force_n,spool_v"
    for params in (
        {"max_points": 100},
        {"max_points": 2000},
        {"max_points": 500, "channels": three},
        {"max_points": 300, "channels": three, "start_s": 0.4567, "end_s": 2.3456},  # through chunks of 1000 rows
        {"max_points": 2 * len(SIGNALS), "start_s": 1.5},
    ):
        response = http.get(path, params=params)
        assert response.status_code == 200, (params, response.text)
        data = response.json()
        names = params.get("channels", ",".join(SIGNALS)).split(",")
        assert list(data["channels"]) == names
        lo, hi = params.get("start_s", 0) / period_s - 1e-6, params.get("end_s", np.inf) / period_s + 1e-6
        inside = (full_ticks >= lo) & (full_ticks <= hi)
        assert data["samples"] == inside.sum() and data["decimated"] == (inside.sum() > params["max_points"])
        ticks = np.rint(np.asarray(data["time_s"]) / period_s).astype(np.int64)
        shown = {name: np.array([float(f"{value:.7g}") for value in data["channels"][name]]) for name in names}  # as the CSV prints them
        assert_every_bucket_extreme(full_ticks[inside], {name: full[name][inside] for name in names}, ticks, shown, params["max_points"])
    for params, field in (
        ({"max_points": 2 * len(SIGNALS) - 1}, "max_points"),  # below 2 per channel
        ({"max_points": 5, "channels": three}, "max_points"),
        ({"start_s": 2, "end_s": 1}, "end_s"),
        ({"start_s": "inf"}, "start_s"),
        ({"channels": "force_n,nope"}, "channels"),
    ):
        response = http.get(path, params=params)
        assert response.status_code == 422, (params, response.text)
        assert [error["loc"] for error in response.json()["detail"]] == [["query", field]], response.text


def test_a_virtual_load_run_is_checked_against_the_bench_and_graded_by_its_rendered_stiffness(idle_bench, make_user):
    """A load clamped at the force interlock's limit is refused naming the field (check and run), and
    one whose loop with the bench diverges is refused at the start with its margin named (the check
    reports the margins); the shipped 300 N/mm spring runs, records its force and gets the virtual-load metrics."""
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    profile = load_profile(REPO / "profiles" / "hil" / "spring-300n-per-mm-2hz.yaml").model_dump(mode="json")
    too_strong = {**profile, "virtual_load": {**profile["virtual_load"], "max_force_n": 17_000}}
    for path, body in (("/profiles/check", {"profile": too_strong}), ("/runs", {"profile": too_strong})):
        refused = http.post(path, json=body)
        assert refused.status_code == 422, (path, refused.text)
        (error,) = refused.json()["detail"]
        assert error["loc"] == ["body", "profile", "virtual_load", "max_force_n"] and "force interlock limit" in error["msg"]
    check = http.post("/profiles/check", json={"profile": profile}).json()
    assert check["feasible"] is True and max(map(abs, check["locus"]["force_n"])) > 1000  # the load's force is checked
    assert check["virtual_load"]["margins"]["accepted"] is True and check["virtual_load"]["rendered_dual_ten_hz"]["gain_hz"] > 5
    bode = check["virtual_load"]["bode"]  # the rendered impedance beside the commanded 300 N/mm, as the analysis gives it
    bench = BenchConfig.model_validate(http.get("/bench").json()["configuration"])
    expected = rendered_impedance(bench, LoadLaw(300), np.asarray(bode["freq_hz"]))
    np.testing.assert_allclose(bode["rendered_gain_db"], 20 * np.log10(np.abs(expected.rendered_n_per_mm)))
    np.testing.assert_allclose(bode["commanded_gain_db"], 20 * np.log10(300))
    assert bode["commanded_phase_deg"] == [0] * len(bode["freq_hz"]) and bode["stiffness_n_per_mm"] == 300
    band_hz = check["virtual_load"]["rendered_dual_ten_hz"]["gain_hz"]
    inside = np.asarray(bode["freq_hz"]) < band_hz
    assert np.all(np.abs(np.asarray(bode["rendered_gain_db"])[inside] - 20 * np.log10(300)) <= 1)
    assert np.abs(np.asarray(bode["rendered_gain_db"])[~inside] - 20 * np.log10(300)).max() > 1
    diverging = {**profile, "virtual_load": {**profile["virtual_load"], "stiffness_n_per_mm": -400}}  # softer than the article's -170
    assessed = http.post("/profiles/check", json={"profile": diverging}).json()["virtual_load"]
    assert assessed["margins"]["stable"] is False and assessed["margins"]["shortfalls"][0]["name"] == "gain_margin_db"
    assert assessed["bode"]["commanded_phase_deg"][0] == pytest.approx(180)  # a negative stiffness pushes along the motion
    refused = http.post("/runs", json={"profile": diverging})
    assert refused.status_code == 422, refused.text
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "profile", "virtual_load"] and "gain_margin_db" in error["msg"], error
    stiff = {**profile, "virtual_load": {**profile["virtual_load"], "stiffness_n_per_mm": 3000}}
    assert http.post("/profiles/check", json={"profile": stiff}).json()["virtual_load"]["margins"]["accepted"] is True
    stiff_aware = {**stiff, "virtual_load": {**stiff["virtual_load"], "load_aware_ff": True}}  # costs 7 dB of margin
    assert http.post("/profiles/check", json={"profile": stiff_aware}).json()["virtual_load"]["margins"]["accepted"] is False
    refused = http.post("/runs", json={"profile": stiff_aware})
    assert refused.status_code == 422, refused.text
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "profile", "virtual_load"] and "gain_margin_db" in error["msg"], error
    started = http.post("/runs", json={"profile": profile})
    assert started.status_code == 201, started.text
    run = wait_run_final(http, started.json()["id"], 60)
    assert run["state"] == "done"
    metrics = run["metrics"]
    assert abs(metrics["rendered_stiffness_n_per_mm"] - 300) < 15 and -10 < metrics["rendered_phase_deg"] < 0
    assert metrics["virtual_load_error_rms_n"] < 0.06 * 300 * 5 / np.sqrt(2)
    shipped = next(p for p in http.get("/profiles").json() if p["name"] == profile["name"])
    predicted = http.post(f"/profiles/{shipped['id']}/predict").json()["metrics"]
    for key in ("rendered_stiffness_n_per_mm", "rendered_phase_deg", "virtual_load_error_rms_n"):
        assert predicted[key] == pytest.approx(metrics[key], rel=0.02), key
    data = http.get(f"/runs/{run['id']}/data", params={"channels": "virtual_load_n,force_ref_n", "max_points": 20000}).json()
    load_n = np.asarray(data["channels"]["virtual_load_n"])
    assert np.abs(load_n).max() > 800 and np.abs(load_n).max() < 1500
