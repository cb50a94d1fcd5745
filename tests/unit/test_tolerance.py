"""Feasibility with tolerances: the profile check on benches drawn from a campaign's parameter
distributions, in process. The 6 kN 1 Hz profile (nominal margin +0.4 %) is feasible on some of
the thesis tolerance study's benches, the 3 kN 5 Hz one (+24 %) on all; the draws are a
campaign's, each bench's verdict the plain check's; errors name the field, in one line."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from pydantic import ValidationError

from loadsim.analysis.load_check import check_with_load
from loadsim.campaigns import load_campaign, sample_parameters
from loadsim.campaigns.sampling import bench_with
from loadsim.campaigns.spec import resolve_nominals
from loadsim.campaigns.tolerance import DEFAULT_SAMPLES, Tolerances, check_on_cluster, check_with_tolerances, tolerance_study
from loadsim.cli.main import main
from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_profile
from loadsim.profiles import load_profile
from tests.conftest import REPO

SHIPPED = REPO / "profiles" / "campaigns" / "thesis-tolerance.yaml"
SIX_KN = REPO / "profiles" / "thesis" / "loading-6kn-1hz.yaml"
THREE_KN = REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml"
VALVE_SPEED = ("valve.rated_flow_l_min", "supply.pressure_mpa")


@pytest.fixture(scope="module")
def six_kn() -> dict:
    return check_with_tolerances(load_bench(), load_profile(SIX_KN), Tolerances(campaign="thesis-tolerance"))


def test_the_edge_profile_is_feasible_on_some_plausible_benches_and_the_valve_matters_most(six_kn):
    assert six_kn["samples"] == six_kn["valid"] == DEFAULT_SAMPLES and six_kn["seed"] == 2014
    lo, hi = six_kn["feasible_fraction_ci95"]
    assert 0.2 < lo <= six_kn["feasible_fraction"] <= hi < 0.8, six_kn  # well inside (0, 1)
    assert six_kn["feasible"] == round(six_kn["feasible_fraction"] * DEFAULT_SAMPLES)
    index = six_kn["sensitivity_index"]
    assert six_kn["most_important"] in VALVE_SPEED and max(index[k] for k in VALVE_SPEED) > index["spring.stiffness_n_per_mm"]
    assert six_kn["min_margin"]["p5"] < 0 < six_kn["min_margin"]["p95"]
    assert six_kn["wall_s"] < 20  # a few seconds in process (2.2 s measured on a loaded 2-core machine)


def test_the_well_inside_profile_is_feasible_on_every_plausible_bench():
    result = check_with_tolerances(load_bench(), load_profile(THREE_KN), Tolerances(campaign="thesis-tolerance"))
    assert result["feasible"] == result["valid"] == DEFAULT_SAMPLES and result["feasible_fraction"] == 1.0
    assert result["feasible_fraction_ci95"][0] > 0.98 and result["min_margin"]["p5"] > 0.1


def test_each_bench_is_a_campaign_sample_checked_as_the_plain_check_does(six_kn):
    """Inline tolerances with the study's seed give the shipped study's answer; sample i's bench is
    the campaign's sample i, and its margin that of check_profile on it (here with the test
    article's stiffness drawn too, which changes the locus each bench is checked on)."""
    study = load_campaign(SHIPPED)
    inline = Tolerances(parameters=study.spec.parameters, seed=2014)
    assert {
        k: v for k, v in check_with_tolerances(load_bench(), load_profile(SIX_KN), inline).items() if k not in ("wall_s", "source")
    } == {k: v for k, v in six_kn.items() if k not in ("wall_s", "source")}
    article = {**study.spec.model_dump(mode="json", exclude_none=True)["parameters"],
               "test_article.stiffness_n_per_mm": {"distribution": "uniform", "tolerance": "±20 %"}}  # fmt: skip
    varied = Tolerances.model_validate({"parameters": article, "seed": 5, "samples": 20})
    profile = load_profile(SIX_KN)
    result = check_with_tolerances(load_bench(), profile, varied)
    drawn = dataclasses.replace(
        study,
        spec=study.spec.model_copy(update={"parameters": varied.parameters, "seed": 5, "samples": 20}),
        nominals=resolve_nominals(varied.parameters, load_bench()),
    )
    margins = []
    for index in range(20):
        bench = load_bench(None, [f"{key}={value!r}" for key, value in sample_parameters(drawn, index).items()])
        margins.append(check_profile(bench, profile).min_margin)
    assert result["feasible"] == sum(m >= 0 for m in margins) and 0 < result["feasible"] < 20
    assert result["min_margin"]["p50"] == pytest.approx(float(np.median(margins)), abs=1e-12)


@pytest.mark.parametrize(
    ("tolerances", "field"),
    [
        ({"campaign": "no-such-study"}, "campaign: no shipped campaign 'no-such-study'"),
        ({"campaign": "../benches/metu-2014"}, "campaign: no shipped campaign"),
        ({"campaign": "thesis-sizing"}, "campaign: thesis-sizing is a sizing study: it has no tolerances"),
        ({"parameters": {"valve.no_such_key": {"distribution": "uniform", "tolerance": "5 %"}}}, "parameters.valve.no_such_key: not a bench value"),
    ],
)  # fmt: skip
def test_bad_tolerances_name_the_field(tolerances, field):
    with pytest.raises(ConfigError) as caught:
        check_with_tolerances(load_bench(), load_profile(THREE_KN), Tolerances.model_validate(tolerances))
    assert str(caught.value).startswith(field), str(caught.value)


@pytest.mark.parametrize(
    ("tolerances", "loc"),
    [
        ({}, ()),
        ({"campaign": "thesis-tolerance", "parameters": {"supply.pressure_mpa": {"distribution": "uniform", "tolerance": "5 %"}}}, ()),
        ({"campaign": "thesis-tolerance", "samples": 10}, ("samples",)),
        ({"parameters": {"supply.pressure_mpa": {"distribution": "uniform", "low": 13, "high": 12}}}, ("parameters", "supply.pressure_mpa", "uniform")),
    ],
)  # fmt: skip
def test_a_malformed_tolerance_is_a_validation_error_at_its_field(tolerances, loc):
    with pytest.raises(ValidationError) as caught:
        Tolerances.model_validate(tolerances)
    assert caught.value.errors()[0]["loc"][: len(loc)] == loc


def test_cli_check_with_tolerances(capsys):
    assert main(["check", str(THREE_KN), "--tolerances", str(SHIPPED), "--tolerance-samples", "40", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["feasible"] is True and result["tolerance"]["samples"] == 40 and result["tolerance"]["feasible_fraction"] == 1.0
    assert result["tolerance"]["source"] == "inline" and result["tolerance"]["seed"] == 2014
    assert main(["check", str(SIX_KN), "--tolerances", "thesis-tolerance", "--tolerance-samples", "40"]) == 0
    out = capsys.readouterr().out
    assert "% of 40 plausible benches (95 % CI" in out and "the parameter that matters most: valve." in out
    assert main(["check", str(THREE_KN), "--tolerances", "no-such-study"]) == 2
    err = capsys.readouterr().err
    assert (
        err == "loadsim check: --tolerances no-such-study: campaign: no shipped campaign 'no-such-study' (profiles/campaigns/NAME.yaml)\n"
    )
    assert main(["check", str(THREE_KN), "--tolerances", str(REPO / "profiles" / "campaigns" / "thesis-sizing.yaml")]) == 2
    assert "a sizing study has no tolerances" in capsys.readouterr().err


def test_a_virtual_load_profile_is_judged_along_its_prediction_on_each_plausible_bench():
    profile = load_profile(REPO / "profiles" / "hil" / "spring-300n-per-mm-2hz.yaml")
    result = check_with_tolerances(load_bench(), profile, Tolerances(campaign="thesis-tolerance", samples=20))
    assert result["valid"] == 20 and result["feasible_fraction"] == 1.0, result
    first = sample_parameters(load_campaign(SHIPPED), 0)
    own = check_with_load(bench_with(load_bench().model_dump(mode="json"), first), profile)
    assert own.feasible and result["min_margin"]["p5"] <= own.min_margin


def test_on_a_dask_cluster_the_answer_is_the_in_process_one(six_kn):
    """The benches checked in batches on two worker processes give the in-process answer; a cancel gives none."""
    from loadsim.campaigns.cluster import connect

    study = tolerance_study(load_bench(), load_profile(SIX_KN), Tolerances(campaign="thesis-tolerance"))
    cluster = connect(None, 2)
    try:
        seen: list[tuple[int, int]] = []
        on_cluster = check_on_cluster(study, cluster, progress=lambda done, total: seen.append((done, total)))
        assert check_on_cluster(study, cluster, cancelled=lambda: True) is None
    finally:
        cluster.close()
    assert {k: v for k, v in on_cluster.items() if k != "wall_s"} == {k: v for k, v in six_kn.items() if k != "wall_s"}
    assert len(seen) > 2 and seen[-1] == (DEFAULT_SAMPLES, DEFAULT_SAMPLES) and [d for d, _ in seen] == sorted(d for d, _ in seen)
