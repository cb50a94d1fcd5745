"""The metric registry is the one list of metrics: run_metrics, criteria and reports follow it."""

import pytest

from loadsim.analysis.metric_registry import METRICS, metric
from loadsim.analysis.metrics import excitation_band_hz, run_metrics, virtual_load_metrics
from loadsim.analysis.predict import predict
from loadsim.campaigns.execute import profile_metrics
from loadsim.physics.bench import load_bench
from loadsim.plans import unit_of
from loadsim.plans.criteria import AT_HZ_METRICS
from loadsim.plans.criteria import METRICS as CRITERION_METRICS
from loadsim.profiles import load_profile
from loadsim.reports.run import _metric_rows
from tests.conftest import BENCHES, REPO


@pytest.fixture(scope="module")
def sweep_metrics():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    profile = load_profile(REPO / "profiles" / "thesis" / "force-tracking-chirp.yaml")
    return run_metrics(predict(bench, profile), bench.valve.max_command_v, band_hz=excitation_band_hz(profile), at_hz=(2.5, 10.0))


@pytest.fixture(scope="module")
def load_metrics():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    metrics = {}
    for name in ("spring-300n-per-mm-2hz", "sweep-2mm-0p5-15hz-spring-300n-per-mm"):
        profile = load_profile(REPO / "profiles" / "hil" / f"{name}.yaml")
        metrics.update(virtual_load_metrics(predict(bench, profile), profile))
    return metrics


@pytest.fixture(scope="module")
def campaign_metrics():
    """What a campaign's sample measures of a profile: its run metrics and its feasibility margin."""
    return profile_metrics(load_bench(BENCHES / "metu-2014.yaml"), load_profile(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml"), ())


def test_every_metric_a_sweep_a_virtual_load_or_a_campaign_produces_is_registered_and_every_registered_one_is_produced(
    sweep_metrics, load_metrics, campaign_metrics
):
    produced = {**campaign_metrics, **sweep_metrics, **load_metrics}
    assert set(produced) == {m.name for m in METRICS}
    for entry in METRICS:
        assert isinstance(produced[entry.name], dict) == entry.at_hz, entry.name


def test_names_are_unique_and_units_follow_the_names():
    names = [m.name for m in METRICS]
    assert len(names) == len(set(names))
    suffix_units = {"_n": "N", "_hz": "Hz", "_s": "s", "_n_per_mm": "N/mm", "_deg": "deg"}
    for entry in METRICS:
        if entry.at_hz:
            assert entry.name.endswith("_at_hz") and entry.unit in ("dB", "deg")
        else:
            assert entry.unit == next((u for suffix, u in suffix_units.items() if entry.name.endswith(suffix)), ""), entry.name
        assert entry.description


def test_criteria_take_their_names_and_units_from_the_registry():
    assert set(CRITERION_METRICS) == {m.name for m in METRICS if m.criterion and not m.at_hz}
    assert set(AT_HZ_METRICS) == {m.name for m in METRICS if m.criterion and m.at_hz}
    assert unit_of("rms_error_n") == "N"
    assert unit_of("phase_deg_at_hz[10]") == "deg"
    assert unit_of("saturated_fraction") == ""
    with pytest.raises(KeyError, match="unknown metric 'speed'"):
        metric("speed")


def test_the_report_lists_each_metric_with_its_unit_and_meaning_in_registry_order(sweep_metrics):
    rows = _metric_rows(sweep_metrics)
    order = [m.name for m in METRICS]
    assert [r[0].split("[")[0] for r in rows] == sorted((r[0].split("[")[0] for r in rows), key=order.index)
    by_name = {r[0]: r for r in rows}
    assert by_name["rms_error_n"][1:3] == (sweep_metrics["rms_error_n"], "N")
    assert by_name["gain_db_at_hz[2.5]"][1:3] == (sweep_metrics["gain_db_at_hz"]["2.5"], "dB")
    assert by_name["phase_deg_at_hz[10]"][3] == metric("phase_deg_at_hz").description
