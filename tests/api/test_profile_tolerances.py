"""Feasibility with tolerances on a real server: POST /profiles/check with a shipped campaign's
tolerances or inline ones answers on what fraction of plausible benches the profile is feasible,
with the interval and the parameter that matters most; bad tolerances are a 422 naming the field."""

from __future__ import annotations

import pytest

from loadsim.profiles import load_profile
from tests.conftest import REPO

SIX_KN = load_profile(REPO / "profiles" / "thesis" / "loading-6kn-1hz.yaml").model_dump(mode="json")
THREE_KN = load_profile(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml").model_dump(mode="json")
SUPPLY = {"supply.pressure_mpa": {"distribution": "uniform", "tolerance": "±5 %"}}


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
