"""Feasibility with tolerances on a real server: POST /profiles/check with a shipped campaign's
tolerances or inline ones answers on what fraction of plausible benches the profile is feasible,
with the interval and the parameter that matters most, within the request up to 300 benches;
POST /profiles/check/tolerances runs a check of any size as a background job on the console's
Dask cluster (operators; progress, cancel, the same answer; refused while the bench is armed);
bad tolerances are a 422 naming the field."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from loadsim.profiles import load_profile
from tests.api.conftest import Deployment, deployment
from tests.api.live import settle, wait_bench_state, wait_until
from tests.conftest import REPO
from tests.db import BACKENDS

SIX_KN = load_profile(REPO / "profiles" / "thesis" / "loading-6kn-1hz.yaml").model_dump(mode="json")
THREE_KN = load_profile(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml").model_dump(mode="json")
SUPPLY = {"supply.pressure_mpa": {"distribution": "uniform", "tolerance": "±5 %"}}
ENDED = ("done", "failed", "cancelled")


@pytest.fixture(scope="module", params=BACKENDS)
def server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    """A server of this module's own: its tolerance jobs start a local cluster of two processes, closed 5 s after the last."""
    env = {"LOADSIM_CAMPAIGN_WORKERS": "2", "LOADSIM_CAMPAIGN_CLUSTER_IDLE_S": "5"}
    with deployment(request.param, tmp_path_factory.mktemp(f"tolerances-{request.param}"), "tolerances", env=env) as deployed:
        yield deployed


def wait_job(http: httpx.Client, job_id: str, predicate, what: str) -> dict:
    return wait_until(lambda: (job := http.get(f"/jobs/{job_id}").json()) and predicate(job) and job, 180, interval_s=0.2, what=what)


def test_a_check_with_tolerances_gives_the_feasible_fraction_of_plausible_benches(make_user):
    _, _, http = make_user("viewer")
    plain = http.post("/profiles/check", json={"profile": SIX_KN})
    assert plain.status_code == 200 and plain.json()["tolerance"] is None
    edge = http.post("/profiles/check", json={"profile": SIX_KN, "tolerances": {"campaign": "thesis-tolerance", "samples": 200}})
    assert edge.status_code == 200, edge.text
    body = edge.json()
    assert body["feasible"] is True and body["min_margin"] == plain.json()["min_margin"]  # the nominal check as before
    tolerance = body["tolerance"]
    assert (tolerance["source"], tolerance["samples"], tolerance["valid"], tolerance["seed"]) == (
        "campaign thesis-tolerance",
        200,
        200,
        2014,
    )
    lo, hi = tolerance["feasible_fraction_ci95"]
    assert 0.2 < lo <= tolerance["feasible_fraction"] <= hi < 0.8, tolerance
    assert tolerance["most_important"] in ("valve.rated_flow_l_min", "supply.pressure_mpa")
    inside = http.post("/profiles/check", json={"profile": THREE_KN, "tolerances": {"parameters": SUPPLY, "samples": 50, "seed": 3}}).json()
    assert inside["tolerance"]["feasible"] == 50 and inside["tolerance"]["feasible_fraction"] == 1.0
    assert inside["tolerance"]["most_important"] == "supply.pressure_mpa" and inside["tolerance"]["source"] == "inline"


@pytest.mark.parametrize(
    ("tolerances", "loc", "words"),
    [
        ({"campaign": "no-such-study"}, ["body", "tolerances", "campaign"], "no shipped campaign 'no-such-study'"),
        ({"campaign": "thesis-sizing"}, ["body", "tolerances", "campaign"], "is a sizing study"),
        ({"parameters": {"valve.no_such_key": {"distribution": "uniform", "tolerance": "5 %"}}},
         ["body", "tolerances", "parameters", "valve.no_such_key"], "not a bench value"),
        ({"parameters": {"supply.pressure_mpa": {"distribution": "uniform", "tolerance": "five"}}},
         ["body", "tolerances", "parameters", "supply.pressure_mpa", "uniform", "tolerance"], "percentage"),
        ({"campaign": "thesis-tolerance", "samples": 100_000}, ["body", "tolerances", "samples"], "less than or equal to 2000"),
        ({}, ["body", "tolerances"], "give campaign"),
    ],
)  # fmt: skip
def test_bad_tolerances_are_a_422_naming_the_field(make_user, tolerances, loc, words):
    _, _, http = make_user("viewer")
    refused = http.post("/profiles/check", json={"profile": THREE_KN, "tolerances": tolerances})
    assert refused.status_code == 422, refused.text
    error = refused.json()["detail"][0]
    assert error["loc"][: len(loc)] == loc and words in error["msg"], error


def test_a_large_check_runs_as_a_job_with_the_answer_the_request_gives(make_user):
    _, _, http = make_user("operator")
    body = {"profile": SIX_KN, "tolerances": {"campaign": "thesis-tolerance", "samples": 300}}
    in_request = http.post("/profiles/check", json=body)
    assert in_request.status_code == 200, in_request.text
    started = http.post("/profiles/check/tolerances", json=body)
    assert started.status_code == 202, started.text
    job = started.json()
    assert job["kind"] == "tolerance_check" and job["heavy"] is True and "300 benches" in job["title"]
    done = wait_job(http, job["id"], lambda j: j["state"] in ENDED, "the tolerance job to end")
    assert done["state"] == "done" and done["progress"] == 1.0, done
    result = done["result"]
    expected = in_request.json()["tolerance"]
    assert {k: v for k, v in result.items() if k not in ("wall_s", "cluster")} == {k: v for k, v in expected.items() if k != "wall_s"}
    assert result["cluster"]["scheduler"].startswith("tcp://127.0.0.1:")

    # Above 300 benches only as a job: 2000 of them, followed to the end on the same cluster.
    big = {"profile": SIX_KN, "tolerances": {"campaign": "thesis-tolerance", "samples": 2000}}
    refused = http.post("/profiles/check", json=big)
    assert refused.status_code == 422, refused.text
    error = refused.json()["detail"][0]
    assert error["loc"] == ["body", "tolerances", "samples"] and "POST /profiles/check/tolerances" in error["msg"], error
    started = http.post("/profiles/check/tolerances", json=big)
    assert started.status_code == 202, started.text
    seen = wait_job(http, started.json()["id"], lambda j: j["state"] in ENDED or j["message"].endswith("/2000 benches"), "its progress")
    done = wait_job(http, started.json()["id"], lambda j: j["state"] in ENDED, "the 2000-bench job to end")
    assert done["state"] == "done", done
    assert seen["state"] in ENDED or "/2000 benches" in seen["message"]
    result = done["result"]
    assert (result["samples"], result["valid"]) == (2000, 2000) and result["cluster"]["reused"] is True
    lo, hi = result["feasible_fraction_ci95"]
    assert 0.2 < lo <= result["feasible_fraction"] <= hi < 0.8 and hi - lo < 0.05, result


def test_a_tolerance_job_is_cancelled_refused_while_armed_and_for_viewers(idle_bench, make_user):
    _, _, viewer = make_user("viewer")
    _, _, http = make_user("operator")
    body = {"profile": SIX_KN, "tolerances": {"campaign": "thesis-tolerance", "samples": 2000}}
    assert viewer.post("/profiles/check/tolerances", json=body).status_code == 403
    started = http.post("/profiles/check/tolerances", json=body)
    assert started.status_code == 202, started.text
    job_id = started.json()["id"]
    wait_job(http, job_id, lambda j: j["progress"] > 0 or j["state"] in ENDED, "its first batch")
    cancelled = http.post(f"/jobs/{job_id}/cancel")
    assert cancelled.status_code == 200, cancelled.text
    ended = wait_job(http, job_id, lambda j: j["state"] in ENDED, "the cancelled job to end")
    assert ended["state"] == "cancelled" and ended["result"] is None, ended

    assert http.post("/bench/lease").status_code == 200
    try:
        assert http.post("/bench/arm").status_code == 200
        refused = http.post("/profiles/check/tolerances", json=body)
        assert refused.status_code == 409 and "the bench is armed" in refused.json()["detail"], refused.text
        small = http.post("/profiles/check", json={"profile": SIX_KN, "tolerances": {"campaign": "thesis-tolerance", "samples": 50}})
        assert small.status_code == 200 and small.json()["tolerance"]["samples"] == 50  # the small check still answers
        assert http.post("/bench/disarm").status_code == 200
        wait_bench_state(http, "idle")
    finally:
        settle(http)
        http.delete("/bench/lease")


@pytest.mark.parametrize(
    ("tolerances", "loc", "words"),
    [
        ({"campaign": "no-such-study"}, ["body", "tolerances", "campaign"], "no shipped campaign 'no-such-study'"),
        ({"parameters": {"valve.no_such_key": {"distribution": "uniform", "tolerance": "5 %"}}},
         ["body", "tolerances", "parameters", "valve.no_such_key"], "not a bench value"),
        ({"campaign": "thesis-tolerance", "samples": 100_000}, ["body", "tolerances", "samples"], "less than or equal to 2000"),
    ],
)  # fmt: skip
def test_a_bad_tolerance_job_is_a_422_naming_the_field_and_starts_nothing(make_user, tolerances, loc, words):
    _, _, http = make_user("operator")
    before = len(http.get("/jobs").json())
    refused = http.post("/profiles/check/tolerances", json={"profile": THREE_KN, "tolerances": tolerances})
    assert refused.status_code == 422, refused.text
    error = refused.json()["detail"][0]
    assert error["loc"][: len(loc)] == loc and words in error["msg"], error
    assert len(http.get("/jobs").json()) == before
