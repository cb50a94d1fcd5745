"""POST /profiles/check of a virtual-load profile on a live server: judged along the article's
loaded motion, so issue 12's "5 mm at 8 Hz saturates the valve" is refused with its instants
(and a run of it refused) while the shipped 2.5 mm one passes."""

from __future__ import annotations

import pytest

from loadsim.profiles import load_profile
from tests.conftest import REPO

SPRING_8HZ = REPO / "profiles" / "hil" / "spring-300n-per-mm-8hz-2p5mm.yaml"


def test_5_mm_at_8_hz_is_refused_with_the_instants_and_2p5_mm_passes(idle_bench, make_user):
    _, _, http = make_user("operator")
    shipped = load_profile(SPRING_8HZ).model_dump(mode="json")
    wide = {**shipped, "name": "spring 300 N/mm, 5 mm at 8 Hz", "test_article": [{**shipped["test_article"][0], "amplitude": 5.0}]}
    passed = http.post("/profiles/check", json={"profile": shipped})
    assert passed.status_code == 200, passed.text
    assert passed.json()["feasible"] is True and passed.json()["min_margin"] > 0.4 and passed.json()["violations"] == []
    refused = http.post("/profiles/check", json={"profile": wide}).json()
    assert refused["feasible"] is False and refused["min_margin"] < 0
    first = refused["violations"][0]
    assert first["start_s"] == pytest.approx(1.06, abs=0.03) and first["end_s"] >= first["start_s"]  # after the 1 s fade-in
    assert abs(first["required_speed_mm_s"]) > abs(first["limit_speed_mm_s"])
    assert len(refused["violations"]) > 50 and refused["violations"][-1]["end_s"] < 10
    assert http.post("/bench/lease").status_code == 200
    run = http.post("/runs", json={"profile": wide})
    assert run.status_code == 422, run.text
    (error,) = run.json()["detail"]
    assert error["loc"] == ["body", "profile"] and error["type"] == "value_error.saturation" and "allow_saturation" in error["msg"]
    envelope = {
        **shipped,
        "test_article": [],
        "virtual_load": {**shipped["virtual_load"], "motion_envelope": {"amplitude_mm": 5, "freq_hz": 8}},
    }
    judged = http.post("/profiles/check", json={"profile": envelope}).json()  # the article moved from outside, 5 mm at 8 Hz
    assert judged["feasible"] is False and judged["violations"][0]["start_s"] == pytest.approx(first["start_s"], abs=0.005)
    bad = http.post(
        "/profiles/check", json={"profile": {**envelope, "virtual_load": {**envelope["virtual_load"], "motion_envelope": {"freq_hz": 8}}}}
    )
    assert bad.status_code == 422
    (error,) = bad.json()["detail"]
    assert error["loc"][:4] == ["body", "profile", "virtual_load", "motion_envelope"] and "amplitude_mm" in error["msg"]
