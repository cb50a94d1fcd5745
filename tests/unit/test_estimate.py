"""Checks of the estimator (issue 14, item 3) on records simulated with sensor noise on.

A record is made the way a lab makes one: the "true" bench differs from the shipped one (the
console's catalogue values), and the controller is designed from the shipped bench, since the
console designed it from what it knew. The fit starts from the shipped bench.
"""

from __future__ import annotations

import numpy as np
import pytest

from loadsim.analysis.estimate import (
    CORRELATION_WARNING,
    FIT_CHANNELS,
    FIT_KEYS,
    LOOSE_HALF_WIDTH,
    FitRecord,
    estimate,
    noise_levels,
)
from loadsim.analysis.predict import replay, run_loop
from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS, column
from loadsim.controller.design import design_controller
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.profiles import Profile, sample_profile
from tests.conftest import BENCHES

#: The truth: every fitted parameter 10-20 % off the shipped bench's value.
TRUTH = {
    "valve.bandwidth_hz": 92.0,  # 80
    "valve.rated_flow_l_min": 28.0,  # 25
    "supply.pressure_mpa": 10.5,  # 12
    "spring.stiffness_n_per_mm": 1300.0,  # 1130
    "cylinder.viscous_friction_n_s_per_mm": 5.5,  # 6.5
}
#: A few seconds of the force-tracking chirp, swept faster, and of the disturbance rejection.
CHIRP = Profile.model_validate({
    "name": "short chirp", "mode": "force", "fade_in_s": 0.5, "fade_out_s": 0.5,
    "reference": [{"type": "chirp", "duration_s": 4, "amplitude": 1000, "start_hz": 0.5, "end_hz": 20, "sweep": "linear"}],
})  # fmt: skip


def _disturbance(end_hz: float) -> Profile:
    return Profile.model_validate({
        "name": "short disturbance rejection", "mode": "force", "fade_in_s": 0.5, "fade_out_s": 0.5,
        "reference": [{"type": "hold", "duration_s": 4, "value": 0}],
        "test_article": [{"type": "chirp", "duration_s": 4, "amplitude": 5, "start_hz": 1, "end_hz": end_hz, "sweep": "linear"}],
    })  # fmt: skip


#: Up to 5 Hz the valve stays off its limit (at 7 Hz, 5 mm takes more flow than it has).
DISTURBANCE = _disturbance(5.0)
VALVE_CHIRP = Profile.model_validate({
    "name": "open-loop valve chirp", "mode": "open_loop",
    "reference": [{"type": "chirp", "duration_s": 3, "amplitude": 1.5, "start_hz": 2, "end_hz": 40, "sweep": "linear"}],
})  # fmt: skip


def _bench(overrides: dict, path=None, seed: int = 1) -> BenchConfig:
    return load_bench(path, [f"{key}={value}" for key, value in overrides.items()] + [f"simulation.seed={seed}"])


def _record(truth: BenchConfig, start: BenchConfig, profile: Profile) -> Record:
    """The record ``profile`` gives on the true bench under the controller designed from ``start``."""
    samples = sample_profile(profile, truth.controller.period_s)
    open_loop = profile.mode == "open_loop"
    return run_loop(truth, samples.reference, samples.test_position_mm, open_loop, controller=design_controller(start, open_loop))


def _with(record: Record, **channels) -> Record:
    samples = record.samples.copy()
    for name, values in channels.items():
        samples[:, column(name)] = values
    return Record(record.period_s, samples)


@pytest.fixture(scope="module")
def start() -> BenchConfig:
    return load_bench()


@pytest.fixture(scope="module")
def records(start):
    """The chirp and the disturbance rejection on the true bench, two noise seeds."""
    return [
        FitRecord(_record(_bench(TRUTH, seed=seed), start, profile), profile.name, False)
        for seed, profile in ((1, CHIRP), (2, DISTURBANCE))
    ]


@pytest.fixture(scope="module")
def fitted(start, records) -> dict:
    return estimate(start, records, list(TRUTH))


def test_identifies_each_parameter_within_3_percent(fitted, start):
    """From the shipped bench as the start, each of the five parameters comes back within 3 % of the truth."""
    for key, truth in TRUTH.items():
        estimate_ = fitted["parameters"][key]
        assert estimate_["initial"] == pytest.approx(start.model_dump()[key.split(".")[0]][key.split(".")[1]])
        assert estimate_["value"] == pytest.approx(truth, rel=0.03), key


def test_intervals_are_honest(fitted):
    """Each 95 % interval holds the estimate, pins it to within 15 % either way, and lies within twice
    its half-width of the truth: one noise seed may fall just outside a 95 % interval (coverage over
    seeds is measured in docs/identification.md), but an interval too narrow for coloured residuals
    (the plain Jacobian one) would miss by far more."""
    for key, truth in TRUTH.items():
        lo, hi = fitted["parameters"][key]["ci95"]
        value = fitted["parameters"][key]["value"]
        assert lo < value < hi
        assert abs(truth - value) <= 2 * (hi - lo) / 2, (key, lo, value, hi, truth)
        assert hi - lo < 0.3 * truth, key


def test_result_shape_and_residuals(fitted, start):
    """The JSON shape of the issue; correlations symmetric with a unit diagonal; the residuals are the noise."""
    assert set(fitted) == {"parameters", "correlations", "residual_rms", "warnings", "start"}
    assert list(fitted["parameters"]) == list(TRUTH)
    for estimate_ in fitted["parameters"].values():
        assert set(estimate_) == {"value", "ci95", "initial"} and len(estimate_["ci95"]) == 2
    for a in TRUTH:
        assert fitted["correlations"][a][a] == pytest.approx(1.0)
        for b in TRUTH:
            assert fitted["correlations"][a][b] == pytest.approx(fitted["correlations"][b][a])
            assert abs(fitted["correlations"][a][b]) <= 1.0 + 1e-9
    assert set(fitted["residual_rms"]) == set(FIT_CHANNELS)
    # the fitted model leaves the force transducer's noise, 33 N, and little else
    assert fitted["residual_rms"]["force_n"] == pytest.approx(start.sensors.force_noise_std_n, rel=0.15)
    # from the valve commands the chamber-pressure levels pin rated flow and supply, each within 0.1 %,
    # along nearly one direction of the information: correlated, yet both identified, so not warned of
    assert abs(fitted["correlations"]["valve.rated_flow_l_min"]["supply.pressure_mpa"]) > CORRELATION_WARNING
    for key in ("valve.rated_flow_l_min", "supply.pressure_mpa"):
        assert fitted["parameters"][key]["ci95"][1] / fitted["parameters"][key]["value"] - 1 < 0.1 * LOOSE_HALF_WIDTH
    assert fitted["warnings"] == []


def test_open_loop_free_piston(free_piston):
    """An open-loop valve chirp on the free piston gives bandwidth, rated flow and friction within 3 %."""
    truth = {"valve.bandwidth_hz": 70.0, "valve.rated_flow_l_min": 29.0, "cylinder.viscous_friction_n_s_per_mm": 7.5}
    record = _record(_bench(truth, BENCHES / "metu-2014-free-piston.yaml"), free_piston, VALVE_CHIRP)
    result = estimate(free_piston, [FitRecord(record, "valve chirp", True)], list(truth))
    for key, value in truth.items():
        estimate_ = result["parameters"][key]
        assert estimate_["value"] == pytest.approx(value, rel=0.03), key
        assert estimate_["ci95"][0] <= value <= estimate_["ci95"][1], key
    # 3 s is too short for a Welch estimate (test_frequency_start.py has the open-loop start)
    assert len(result["warnings"]) == 1 and "a frequency response needs at least 4 s" in result["warnings"][0]


@pytest.mark.parametrize(
    ("blinded", "loose"),
    [
        (("pressure_a_mpa", "pressure_b_mpa"), "supply.pressure_mpa +-"),
        (("pressure_a_mpa", "pressure_b_mpa", "load_position_mm", "load_velocity_mm_s"), "valve.rated_flow_l_min +-"),
    ],
)
def test_flow_and_supply_without_pressures_are_one_product(start, records, blinded, loose):
    """Without the chamber pressures, rated flow and supply show only as flow gain x sqrt(supply):
    warned. From the force (and spool) alone both intervals are wide (measured +-2.8 % and +-5.2 %);
    with the piston's motion too the split rests on a weak effect whose linearised interval is
    narrow and misses (+4.3 % and -7.7 % off, +-0.4 % and +-0.7 %), so a key without the channels
    that inform it counts as loose whatever its interval."""
    chirp = records[0]
    blind = FitRecord(_with(chirp.record, **dict.fromkeys(blinded, np.nan)), "chirp without pressures", False)
    result = estimate(start, [blind], ["valve.rated_flow_l_min", "supply.pressure_mpa"], max_iterations=15)
    warnings = "\n".join(result["warnings"])
    assert "chirp without pressures has no pressure_a_mpa" in warnings
    assert "supply.pressure_mpa: no record has pressure_a_mpa or pressure_b_mpa" in warnings
    assert "valve.rated_flow_l_min and supply.pressure_mpa are correlated" in warnings
    assert "supply.pressure_mpa +-" in warnings and "without pressure_a_mpa or pressure_b_mpa" in warnings
    assert loose in warnings
    assert "flow gain x sqrt(supply)" in warnings
    assert abs(result["correlations"]["valve.rated_flow_l_min"]["supply.pressure_mpa"]) > CORRELATION_WARNING
    if "load_velocity_mm_s" in blinded:
        flow = result["parameters"]["valve.rated_flow_l_min"]
        assert flow["ci95"][1] / flow["value"] - 1 > LOOSE_HALF_WIDTH


def test_warnings_name_what_the_fit_could_not_do(start, records):
    """A start far off stops at its bound; one iteration does not converge; a record of another bench is named."""
    chirp = FitRecord(records[0].record, "chirp", False, bench=_bench(TRUTH))
    far = _bench({"valve.bandwidth_hz": 20.0})
    result = estimate(far, [chirp], ["valve.bandwidth_hz"], max_iterations=1)
    warnings = "\n".join(result["warnings"])
    assert "did not converge in 1 iterations" in warnings
    assert "chirp was recorded on another bench (with other cylinder, valve, supply, spring values)" in warnings
    result = estimate(far, [chirp], ["valve.bandwidth_hz"])
    assert result["parameters"]["valve.bandwidth_hz"]["value"] == pytest.approx(60.0)
    assert "valve.bandwidth_hz stopped at its upper bound" in "\n".join(result["warnings"])


def test_saturated_records_are_fitted_from_their_valve_command(start):
    """A closed-loop record with the valve at its limit: the replay through the controller clips no
    noise there and is biased, the direct replay from the recorded command clips what the valve did."""
    record = _record(_bench({"spring.stiffness_n_per_mm": 1250.0}), start, _disturbance(9.0))
    command_v = record.channel("command_v")
    assert np.mean(np.abs(command_v) >= start.valve.max_command_v * (1 - 1e-6)) > 0.01
    result = estimate(start, [FitRecord(record, "fast sweep", False)], ["spring.stiffness_n_per_mm"])
    fitted = result["parameters"]["spring.stiffness_n_per_mm"]
    assert fitted["value"] == pytest.approx(1250.0, rel=0.005)
    assert fitted["ci95"][0] <= 1250.0 <= fitted["ci95"][1]
    # the one warning: a 1-9 Hz sweep of 4 s at the valve's limit has too few coherent bins for the frequency start
    assert len(result["warnings"]) == 1 and result["warnings"][0].startswith("the frequency-domain start was not used"), result["warnings"]


def test_the_controller_sets_the_start_and_the_valve_command_the_estimate(start):
    """A record run without the reference feedforward is replayed through its own settings in the
    first stage; the estimate comes from its valve command, whatever the settings."""
    settings = start.controller.model_copy(update={"reference_ff": start.controller.reference_ff.model_copy(update={"enabled": False})})
    truth = _bench({"spring.stiffness_n_per_mm": 1250.0})
    samples = sample_profile(CHIRP, start.controller.period_s)
    record = run_loop(truth, samples.reference, samples.test_position_mm, controller=design_controller(start, settings=settings))
    keys = ["spring.stiffness_n_per_mm"]
    own = estimate(start, [FitRecord(record, "chirp", False, controller=settings)], keys, max_iterations=10)
    assert own["parameters"]["spring.stiffness_n_per_mm"]["value"] == pytest.approx(1250.0, rel=0.005)
    replayed, _ = replay(start, record, controller=design_controller(start, settings=settings))
    wrong, _ = replay(start, record)
    error = record.channel("force_n") - replayed.channel("force_n")
    assert np.sqrt(np.mean((record.channel("force_n") - wrong.channel("force_n")) ** 2)) > 2 * np.sqrt(np.mean(error**2))
    stored = estimate(start, [FitRecord(record, "chirp", False)], keys, max_iterations=10)
    assert stored["parameters"]["spring.stiffness_n_per_mm"]["value"] == pytest.approx(1250.0, rel=0.005)


def test_noise_levels_from_a_rest_record(start):
    """A rest record's spread about a line sets the levels; a still channel falls back to its quantisation."""
    rng = np.random.default_rng(3)
    rows = 2000
    samples = np.zeros((rows, len(SIGNALS)), dtype=np.float32)
    samples[:, column("force_n")] = 500 + 0.01 * np.arange(rows) + rng.normal(0, 20.0, rows)  # drift + noise
    samples[:, column("pressure_a_mpa")] = rng.normal(4.0, 0.05, rows)
    levels = noise_levels(start, rest=Record(0.001, samples))
    assert levels["force_n"] == pytest.approx(20.0, rel=0.05)
    assert levels["pressure_a_mpa"] == pytest.approx(0.05, rel=0.05)
    assert levels["load_position_mm"] == pytest.approx(start.sensors.load_encoder_resolution_mm / np.sqrt(12))
    simulated = noise_levels(start)  # a simulated rest in closed loop: the loop moves the spool with the force noise
    assert simulated["force_n"] == pytest.approx(start.sensors.force_noise_std_n, rel=0.1)
    assert simulated["spool_v"] > 10 * start.sensors.spool_noise_std_v
    assert noise_levels(start, open_loop=True)["spool_v"] == pytest.approx(start.sensors.spool_noise_std_v, rel=0.1)


@pytest.mark.parametrize(
    ("keys", "change", "match"),
    [
        (["valve.bandwith_hz"], None, "'valve.bandwith_hz' is not a bench parameter a fit can move"),
        (["valve.bandwidth_hz", "valve.bandwidth_hz"], None, "valve.bandwidth_hz is given twice"),
        ([""], None, "give one or more bench keys"),
        (["controller.kp_v_per_n"], None, "not a bench parameter"),
        (["cylinder.viscous_friction_n_s_per_mm"], "friction 0", "needs a positive starting value"),
        (["valve.bandwidth_hz"], "period", "sampled every 2 ms, the bench's control period is 1 ms"),
        (["valve.bandwidth_hz"], "short", "a fit needs at least 500 per record"),
        (["valve.bandwidth_hz"], "no reference", "no complete force_ref_n channel to replay"),
        (["valve.bandwidth_hz"], "no outputs", "none of the channels"),
        (["valve.bandwidth_hz"], "no records", "give at least one record"),
        (["valve.bandwidth_hz"], "short rest", "the rest record has 100 samples"),
    ],
)
def test_refusals(start, records, keys, change, match):
    """Keys, records and rest records that cannot be fitted raise ConfigError with a one-line reason."""
    record, bench, rest = records[0].record, start, None
    items = None
    if change == "friction 0":
        bench = _bench({"cylinder.viscous_friction_n_s_per_mm": 0})
    elif change == "period":
        record = Record(0.002, record.samples)
    elif change == "short":
        record = Record(record.period_s, record.samples[:400])
    elif change == "no reference":
        record = _with(record, force_ref_n=np.nan)
    elif change == "no outputs":
        record = _with(record, **{name: np.nan for name in FIT_CHANNELS})
    elif change == "no records":
        items = []
    elif change == "short rest":
        rest = Record(record.period_s, record.samples[:100])
    items = [FitRecord(record, "chirp", False)] if items is None else items
    with pytest.raises(ConfigError, match=match) as error:
        estimate(bench, items, keys, rest=rest, max_iterations=1)
    assert "\n" not in str(error.value)


#: Fit keys whose default is 0 (off): a fit of them starts from a value given with --set.
OFF_BY_DEFAULT = {"cylinder.coulomb_friction_n", "cylinder.leakage_mm3_s_per_mpa"}


def test_every_fit_key_is_a_bench_key(start):
    """The keys a fit may move are real fields of the shipped bench, positive unless off by default."""
    dump = start.model_dump()
    for key in FIT_KEYS:
        section, name = key.split(".")
        assert dump[section][name] == 0 if key in OFF_BY_DEFAULT else dump[section][name] > 0, key


def test_a_first_reading_off_its_count_does_not_move_the_estimate(start):
    """On a real bench the article rests anywhere within a count: here 0.4 of a count off the
    encoder's grid, so the first reading, which the direct replay starts from at rest, is 2 µm off
    (k_s x 2 µm = 2.6 N of spring force for the whole replay, which moved the spring ~1 %). The
    fitted offset of that reading takes it up: the spring comes back within its interval, and the
    interval stays narrow (measured: +0.02 %, +-0.12 %; without the offset +1.5 %, +-1.9 %)."""
    truth = _bench(TRUTH, seed=4)
    offset_mm = 0.4 * start.sensors.test_encoder_resolution_mm
    samples = sample_profile(CHIRP, start.controller.period_s)  # the article yields under the force: the record that pins the spring
    record = run_loop(truth, samples.reference, samples.test_position_mm + offset_mm, controller=design_controller(start))
    assert record.channel("test_position_mm")[0] == 0.0 and record.channel("test_position_true_mm")[0] == pytest.approx(offset_mm)
    keys = ["spring.stiffness_n_per_mm", "cylinder.viscous_friction_n_s_per_mm"]
    known = _bench({**TRUTH, **{key: start.model_dump()[key.split(".")[0]][key.split(".")[1]] for key in keys}})
    result = estimate(known, [FitRecord(record, "off-grid", False)], keys)
    spring = result["parameters"]["spring.stiffness_n_per_mm"]
    assert spring["ci95"][0] <= TRUTH["spring.stiffness_n_per_mm"] <= spring["ci95"][1], spring
    assert spring["ci95"][1] / spring["value"] - 1 < 0.004, spring
    assert result["warnings"] == []


def test_a_preloaded_record_is_replayed_from_its_preload(start):
    """A closed-loop record that starts holding 2 kN (the held-article force sweep's preload) is
    replayed from its valve command starting at that rest, not at zero force: from zero, the
    command's integral kept the force some 580 N rms off the record, the spring came back 3.4 % off
    and the first reading's offset stopped at its bound (warned)."""
    profile = CHIRP.model_copy(update={"preload_n": 2000.0, "name": "preloaded chirp"})
    record = _record(_bench({"spring.stiffness_n_per_mm": 1250.0}), start, profile)
    assert record.channel("force_ref_n")[0] == 2000.0
    result = estimate(start, [FitRecord(record, "preloaded chirp", False)], ["spring.stiffness_n_per_mm"])
    spring = result["parameters"]["spring.stiffness_n_per_mm"]
    assert spring["value"] == pytest.approx(1250.0, rel=0.002) and spring["ci95"][0] <= 1250.0 <= spring["ci95"][1], spring
    assert result["residual_rms"]["force_n"] == pytest.approx(start.sensors.force_noise_std_n, rel=0.15)
    assert result["warnings"] == []
