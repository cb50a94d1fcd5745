"""Criteria: metric names and units, inclusive limits, equals within a tolerance, not measured."""

from __future__ import annotations

import math

import pytest

from loadsim.plans import Criterion, evaluate, frequencies_hz, grade, parse_metric, unit_of
from loadsim.plans.criteria import AT_HZ_METRICS, METRICS, MetricName, nyquist_hz, nyquist_problem


@pytest.mark.parametrize(
    ("name", "unit"),
    [
        ("rms_error_n", "N"),
        ("max_abs_error_n", "N"),
        ("peak_force_n", "N"),
        ("dual_ten_bandwidth_hz", "Hz"),
        ("duration_s", "s"),
        ("saturated_fraction", ""),
        ("samples", ""),
        ("gain_db_at_hz[10]", "dB"),
        ("phase_deg_at_hz[2.5]", "deg"),
    ],
)
def test_units_follow_from_the_name(name, unit):
    assert unit_of(name) == unit


def test_every_known_metric_parses():
    assert all(parse_metric(m) == MetricName(m) for m in METRICS)
    assert parse_metric("gain_db_at_hz[10]") == MetricName("gain_db_at_hz", 10.0)
    assert parse_metric("phase_deg_at_hz[ 0.5 ]") == MetricName("phase_deg_at_hz", 0.5)
    assert set(AT_HZ_METRICS) == {"gain_db_at_hz", "phase_deg_at_hz"}


@pytest.mark.parametrize(
    ("name", "reason"),
    [
        ("rms_error", "unknown metric"),
        ("gain_db_at_hz", "unknown metric"),  # needs a frequency
        ("rms_error_n[10]", "unknown metric"),  # only the response metrics take one
        ("gain_db_at_hz[ten]", "not a number"),
        ("gain_db_at_hz[0]", "above 0"),
        ("phase_deg_at_hz[-3]", "above 0"),
        ("phase_deg_at_hz[nan]", "above 0"),
        ("phase_deg_at_hz[2000]", "below 2000"),  # the Nyquist frequency of the fastest (4 kHz) loop
    ],
)
def test_unknown_or_malformed_metrics_are_refused(name, reason):
    with pytest.raises(ValueError, match=reason):
        parse_metric(name)


def test_upper_limit_is_inclusive_and_the_text_names_value_and_limit():
    c = Criterion(metric="rms_error_n", upper=50)
    assert evaluate(c, {"rms_error_n": 50.0})["passed"] is True
    failed = evaluate(c, {"rms_error_n": 62.1})
    assert failed == {
        "metric": "rms_error_n", "value": 62.1, "unit": "N", "lower": None, "upper": 50.0, "equals": None, "passed": False,
        "text": "rms_error_n = 62.1 N; limit <= 50 N: FAIL",
    }  # fmt: skip


def test_lower_and_range_limits_are_inclusive():
    lower = Criterion(metric="dual_ten_bandwidth_hz", lower=10)
    assert evaluate(lower, {"dual_ten_bandwidth_hz": 10.0})["passed"]
    assert not evaluate(lower, {"dual_ten_bandwidth_hz": 9.999})["passed"]
    band = Criterion(metric="phase_deg_at_hz[10]", lower=-10, upper=10)
    metrics = {"phase_deg_at_hz": {"10": -10.0}}
    result = evaluate(band, metrics)
    assert result["passed"] and result["text"] == "phase_deg_at_hz[10] = -10 deg; limits -10 deg .. 10 deg: PASS"
    assert evaluate(band, {"phase_deg_at_hz": {"10": 10.0}})["passed"]
    assert not evaluate(band, {"phase_deg_at_hz": {"10": 10.01}})["passed"]


def test_equals_compares_within_the_tolerance():
    exact = Criterion(metric="saturated_fraction", equals=0)
    assert evaluate(exact, {"saturated_fraction": 0.0})["passed"]
    assert not evaluate(exact, {"saturated_fraction": 1e-9})["passed"]
    loose = Criterion(metric="saturated_fraction", equals=0, tolerance=0.01)
    assert evaluate(loose, {"saturated_fraction": 0.01})["passed"]
    result = evaluate(loose, {"saturated_fraction": 0.0101})
    assert not result["passed"] and result["text"] == "saturated_fraction = 0.0101; limit == 0 ± 0.01: FAIL"


@pytest.mark.parametrize("metrics", [None, {}, {"rms_error_n": None}, {"rms_error_n": math.nan}, {"rms_error_n": "12"}])
def test_a_metric_not_measured_fails(metrics):
    result = evaluate(Criterion(metric="rms_error_n", upper=50), metrics)
    assert result["value"] is None and result["passed"] is False
    assert result["text"] == "rms_error_n not measured; limit <= 50 N: FAIL"


def test_a_response_metric_at_a_frequency_not_computed_is_not_measured():
    c = Criterion(metric="gain_db_at_hz[7]", lower=-1)
    assert not evaluate(c, {"gain_db_at_hz": {"10": 0.2}})["passed"]
    assert not evaluate(c, {"dual_ten_bandwidth_hz": 20.0})["passed"]
    assert evaluate(c, {"gain_db_at_hz": {"7": -0.5}})["passed"]


def test_grade_passes_only_when_every_criterion_does():
    criteria = [Criterion(metric="rms_error_n", upper=50), Criterion(metric="peak_force_n", lower=1000)]
    measurements, passed = grade(criteria, {"rms_error_n": 10.0, "peak_force_n": 900.0})
    assert [m["passed"] for m in measurements] == [True, False] and passed is False
    assert grade(criteria, {"rms_error_n": 10.0, "peak_force_n": 1000.0})[1] is True
    assert grade([], None) == ([], True)


def test_frequencies_a_step_needs():
    criteria = [
        Criterion(metric="gain_db_at_hz[10]", lower=-1),
        Criterion(metric="phase_deg_at_hz[10]", lower=-10),
        Criterion(metric="phase_deg_at_hz[2.5]", lower=-10),
        Criterion(metric="rms_error_n", upper=50),
    ]
    assert frequencies_hz(criteria) == (2.5, 10.0)
    assert frequencies_hz([]) == ()


def test_a_response_lies_below_the_nyquist_frequency_of_the_record():
    assert nyquist_hz(0.001) == 500.0 and nyquist_hz(0.00025) == 2000.0
    assert parse_metric("gain_db_at_hz[900]").freq_hz == 900.0  # a 4 kHz record can hold it
    assert nyquist_problem(900.0, 0.00025) is None and nyquist_problem(499.9, 0.001) is None
    assert nyquist_problem(500.0, 0.001) == "500 Hz is not below 500 Hz, the Nyquist frequency of the 1000 Hz loop's record"
    assert "below 1000 Hz" in nyquist_problem(1200.0, 0.0005)
