"""The estimator's frequency-domain start (issue 14, item 3), on records simulated with sensor noise.

The truth is :data:`tests.unit.test_estimate.TRUTH` (bandwidth, rated flow, supply, spring and
viscous friction 10-20 % off the shipped bench), recorded under the controller designed from the
shipped bench, which is also where every fit starts. ``python -m tests.unit.test_frequency_start``
prints the figures of docs/identification.md.
"""

from __future__ import annotations

import pytest

import loadsim.analysis.estimate as estimate_module
from loadsim.analysis.estimate import FitRecord, estimate
from loadsim.analysis.frequency_start import FREQUENCY_KEYS, frequency_start
from loadsim.analysis.predict import predict
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from tests.unit.identification_coverage import FREE_PISTON, VALVE_CHIRP
from tests.unit.test_estimate import CHIRP, DISTURBANCE, TRUTH, _bench, _record, _with

#: A closed-loop hold at zero force with the article at rest: nothing but sensor noise moves.
HOLD = Profile.model_validate({"name": "hold", "mode": "force", "reference": [{"type": "hold", "duration_s": 5, "value": 0}]})
#: The keys the linear model holds, besides the supply (from the chamber-pressure levels).
LINEAR = [key for key in TRUTH if key in FREQUENCY_KEYS]
#: The frequency start's error is at most this share of the shipped bench's, on every key (measured:
#: at most 0.16, the supply's 2.3 % against 14.3 %).
SHARE_OF_BENCH_ERROR = 0.25


def _value(bench, key: str) -> float:
    section, name = key.split(".")
    return getattr(getattr(bench, section), name)


def _records(start, seed: int = 1) -> list[FitRecord]:
    return [
        FitRecord(_record(_bench(TRUTH, seed=2 * seed + offset), start, profile), profile.name, False)
        for offset, profile in ((1, CHIRP), (2, DISTURBANCE))
    ]


@pytest.fixture(scope="module")
def start():
    return load_bench()


@pytest.fixture(scope="module")
def records(start):
    return _records(start)


def counted_fit(start, records, how: str, monkeypatch) -> tuple[dict, int]:
    """The estimate started ``how``, and the replays it took (every function evaluation replays each record)."""
    calls = [0]
    real = estimate_module.replay

    def counting(*args, **kwargs):
        calls[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(estimate_module, "replay", counting)
    return estimate(start, records, list(TRUTH), start=how), calls[0]


def test_the_start_is_nearer_the_truth_than_the_shipped_bench(start, records):
    """On every key the frequency start's error is under a quarter of the shipped bench's (which is 10-20 %)."""
    found = frequency_start(start, [item.record for item in records], list(TRUTH))
    assert found.warnings == []
    assert set(found.values) == set(TRUTH)
    for key, truth in TRUTH.items():
        bench_error = abs(_value(start, key) / truth - 1)
        error = abs(found.values[key] / truth - 1)
        print(f"\n{key}: start {found.values[key]:.4g} ({error:.2%} off), shipped bench {bench_error:.1%} off")
        assert error < SHARE_OF_BENCH_ERROR * bench_error, key


def test_the_open_loop_start_on_the_free_piston(start):
    """An open-loop valve chirp on the free piston (its command is the excitation) gives the valve's and
    the piston's keys to a quarter of the shipped bench's error, and the fit starts there."""
    truth = {"valve.bandwidth_hz": 70.0, "valve.rated_flow_l_min": 29.0, "cylinder.viscous_friction_n_s_per_mm": 7.5}
    free = load_bench(FREE_PISTON)
    record = predict(load_bench(FREE_PISTON, [f"{key}={value}" for key, value in truth.items()]), VALVE_CHIRP)
    found = frequency_start(free, [record], list(truth))
    assert found.warnings == [] and set(found.values) == set(truth)
    for key, value in truth.items():
        assert abs(found.values[key] / value - 1) < SHARE_OF_BENCH_ERROR * abs(_value(free, key) / value - 1), key
    result = estimate(free, [FitRecord(record, "valve chirp", True)], list(truth), max_iterations=1)
    assert result["start"].pop("method") == "frequency" and result["start"] == pytest.approx(found.values, rel=1e-12)


def test_a_second_order_spool_gives_its_damping():
    """A second-order spool's natural frequency and damping come from the spool response (truth 90 Hz,
    0.5; the bench's 80 Hz, 0.7)."""
    truth = {"valve.bandwidth_hz": 90.0, "valve.damping_ratio": 0.5}
    chirp = Profile.model_validate({
        "name": "valve chirp to 120 Hz", "mode": "open_loop",
        "reference": [{"type": "chirp", "duration_s": 5, "amplitude": 1.5, "start_hz": 2, "end_hz": 120, "sweep": "linear"}],
    })  # fmt: skip
    record = predict(load_bench(FREE_PISTON, ["valve.order=2"] + [f"{key}={value}" for key, value in truth.items()]), chirp)
    found = frequency_start(load_bench(FREE_PISTON, ["valve.order=2"]), [record], list(truth))
    assert found.values == pytest.approx(truth, rel=0.03) and found.warnings == []


def test_the_fit_from_it_reaches_the_same_estimate_in_fewer_replays(start, records, monkeypatch):
    """From the frequency start the fit lands within the intervals of the fit from the bench, with
    fewer replays; each parameter's ``initial`` stays the bench's value."""
    auto, auto_replays = counted_fit(start, records, "auto", monkeypatch)
    bench, bench_replays = counted_fit(start, records, "bench", monkeypatch)
    print(f"\nreplays: {auto_replays} from the frequency start, {bench_replays} from the bench")
    assert auto["start"]["method"] == "frequency" and bench["start"]["method"] == "bench"
    for key, truth in TRUTH.items():
        a, b = auto["parameters"][key], bench["parameters"][key]
        assert a["initial"] == b["initial"] == bench["start"][key] == _value(start, key)
        assert auto["start"][key] != _value(start, key)
        assert b["ci95"][0] <= a["value"] <= b["ci95"][1] and a["ci95"][0] <= b["value"] <= a["ci95"][1], key
        assert a["value"] == pytest.approx(truth, rel=0.03)
    assert auto["warnings"] == bench["warnings"]
    assert auto_replays < bench_replays


def test_a_hold_gives_no_start_and_says_why(start, records):
    """A hold excites nothing: the start falls back to the bench with a warning naming why; beside
    an excited record the hold is left out and the start is made."""
    hold = FitRecord(_record(_bench(TRUTH), start, HOLD), "hold", False)
    result = estimate(start, [hold], LINEAR, max_iterations=2)
    assert result["start"] == {"method": "bench", **{key: _value(start, key) for key in LINEAR}}
    warning = next(w for w in result["warnings"] if "frequency-domain start was not used" in w)
    assert "record 1 has no excitation (force_ref_n and test_setpoint_mm constant)" in warning
    for key in LINEAR:
        assert key in warning
    found = frequency_start(start, [hold.record, records[0].record], LINEAR)
    assert set(found.values) == set(LINEAR) and found.warnings == []


def test_keys_the_linear_model_cannot_see_keep_the_bench_values(start, records):
    """Coulomb friction, the per-direction ratios and the bulk modulus are not the linear model's:
    the start leaves them; a bad start method is refused."""
    found = frequency_start(
        start, [records[0].record], ["valve.flow_ratio_extension", "fluid.bulk_modulus_mpa", "spring.stiffness_n_per_mm"]
    )
    assert set(found.values) == {"spring.stiffness_n_per_mm"}
    with pytest.raises(ValueError, match="start='far'"):
        estimate(start, records, ["spring.stiffness_n_per_mm"], start="far")


def test_the_supply_comes_from_the_pressure_levels_only_when_they_hold_one(start, records):
    """Chambers at the tank pressure, or without pressures, give no supply: it keeps the bench's value, warned."""
    chirp = records[0].record
    for record, why in ((_with(chirp, pressure_a_mpa=0.0, pressure_b_mpa=0.0), "levels sum to 0 MPa above the tank"),
                        (_with(chirp, pressure_a_mpa=float("nan")), "no record has both chamber pressures")):  # fmt: skip
        found = frequency_start(start, [record], ["supply.pressure_mpa"])
        assert found.values == {} and len(found.warnings) == 1, found
        assert found.warnings[0].startswith("supply.pressure_mpa keeps the bench's value") and why in found.warnings[0]


if __name__ == "__main__":
    bench = load_bench()
    fits = _records(bench)
    found = frequency_start(bench, [item.record for item in fits], list(TRUTH))
    print("| parameter | truth | shipped bench | frequency start |\n|---|---|---|---|")
    for key, truth in TRUTH.items():
        shipped = _value(bench, key)
        print(
            f"| `{key}` | {truth:g} | {shipped:g} ({shipped / truth - 1:+.1%}) | {found.values[key]:.4g} ({found.values[key] / truth - 1:+.2%}) |"
        )
    with pytest.MonkeyPatch.context() as patch:
        for how in ("auto", "bench"):
            result, replays = counted_fit(bench, fits, how, patch)
            worst = max(abs(p["value"] / TRUTH[k] - 1) for k, p in result["parameters"].items())
            print(f"start {how}: from the {result['start']['method']}, {replays} replays, largest error {worst:.3%}")
