"""The FMU virtual load: its schema, its checks at load time, its force, and a run that it faults
(the force, the step cost and the faults through both FMI versions' builds)."""

import math
import zipfile

import numpy as np
import pytest
from pydantic import ValidationError

from loadsim.analysis.predict import predict
from loadsim.bench.simulated import SimulatedBench
from loadsim.errors import ConfigError
from loadsim.profiles import FmuLoad, Profile
from loadsim.runtime.external_load import COST_BUDGET_FRACTION, COST_STEPS, LoadFault, LoadRefused, open_external
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import Worker
from tests.virtual_loads import fmu_profile


def _load(path, **changes) -> FmuLoad:
    return Profile.model_validate(fmu_profile(path)).virtual_load.model_copy(update=changes)


@pytest.mark.parametrize(
    ("change", "loc"),
    [
        ({"inputs": {"velocity_mm_s": "v_mm_s"}}, ("virtual_load", "inputs", "position_mm")),
        ({"outputs": {}}, ("virtual_load", "outputs", "force_n")),
        ({"path": ""}, ("virtual_load", "path")),
        ({"sha256": "not-a-hash"}, ("virtual_load", "sha256")),
        ({"max_force_n": -1}, ("virtual_load", "max_force_n")),
        ({"inputs": {"position_mm": "x_mm", "jerk": "j"}}, ("virtual_load", "inputs", "jerk")),
    ],
)
def test_schema_errors_name_the_field(tmp_path, change, loc):
    body = fmu_profile(tmp_path / "x.fmu")
    body["virtual_load"].update(change)
    with pytest.raises(ValidationError) as caught:
        Profile.model_validate(body)
    assert loc in [tuple(error["loc"]) for error in caught.value.errors()]


def test_a_non_finite_parameter_is_refused(tmp_path):
    body = fmu_profile(tmp_path / "x.fmu")
    body["virtual_load"]["parameters"]["k_n_per_mm"] = math.inf
    with pytest.raises(ValidationError, match="k_n_per_mm"):
        Profile.model_validate(body)


@pytest.mark.parametrize(("fmu", "fmi_version"), [("spring_fmu", "2.0"), ("spring_fmu3", "3.0")])
def test_the_force_follows_the_motion_toward_the_load(request, fmu, fmi_version):
    """x, v are measured toward the load actuator from the first call's position: F = k x + c v,
    through either FMI version's path, with the step cost measured at load time."""
    external = open_external(_load(request.getfixturevalue(fmu), parameters={"k_n_per_mm": 200.0, "c_n_s_per_mm": 3.0}), 0.001)
    try:
        assert external.evaluate(2.0, 0.0, 0.0, 0.0) == 0.0
        assert external.evaluate(1.5, -10.0, 0.0, 0.001) == pytest.approx(200 * 0.5 + 3 * 10)
        info = external.info()
    finally:
        external.close()
    assert info["fmu"] == "spring_damper" and info["fmi_version"] == fmi_version and len(info["sha256"]) == 64
    assert 0 < info["step_cost_p99_s"] < COST_BUDGET_FRACTION * 0.001


@pytest.mark.parametrize(
    ("change", "field", "reason"),
    [
        ({"path": "hil/absent.fmu"}, ("path",), "no FMU file"),
        ({"path": "/nonexistent/x.fmu"}, ("path",), "outside the directories FMUs may be loaded from"),
        ({"inputs": {"position_mm": "steps"}}, ("inputs", "position_mm"), "is Integer, not a real"),
        ({"inputs": {"position_mm": "nope"}}, ("inputs", "position_mm"), "has no variable 'nope'"),
        ({"inputs": {"position_mm": "F_n"}}, ("inputs", "position_mm"), "causality output, not input"),
        ({"outputs": {"force_n": "x_mm"}}, ("outputs", "force_n"), "causality input, not output; its real output variables: F_n"),
        (
            {"parameters": {"spring": 1.0}},
            ("parameters", "spring"),
            "has no variable 'spring'; its real parameter or input variables: x_mm, v_mm_s, a_mm_s2, t_s, k_n_per_mm, c_n_s_per_mm, nan_after_s",
        ),
        ({"sha256": "0" * 64}, ("sha256",), "not the 000"),
    ],
)
def test_load_time_refusals_name_the_field(spring_fmu, change, field, reason):
    body = fmu_profile(spring_fmu)
    body["virtual_load"].update(change)
    with pytest.raises(LoadRefused) as caught:
        open_external(Profile.model_validate(body).virtual_load, 0.001)
    assert caught.value.field == field
    assert reason in caught.value.reason


def test_a_model_exchange_only_fmu_is_refused(spring_fmu, tmp_path):
    exchange = tmp_path / "exchange.fmu"
    with zipfile.ZipFile(spring_fmu) as source, zipfile.ZipFile(exchange, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b"<CoSimulation", b"<ModelExchange").replace(b' canHandleVariableCommunicationStepSize="true"', b"")
            target.writestr(item, data)
    with pytest.raises(LoadRefused, match="no co-simulation interface") as caught:
        open_external(_load(exchange), 0.001)
    assert caught.value.field == ("path",)


def test_a_step_cost_over_budget_is_refused_saying_by_how_much(spring_fmu):
    """At a 1 us period the budget is 0.3 us, far below what any FMU step through fmpy costs."""
    with pytest.raises(LoadRefused, match=r"step cost p99 [\d.]+ us exceeds 30% of the 1 us period \(0.3 us\) by \d+%"):
        open_external(_load(spring_fmu), 1e-6)
    assert COST_STEPS == 2000


@pytest.mark.parametrize("fmu", ["spring_fmu", "spring_fmu3"])
def test_nan_from_the_fmu_is_a_load_fault(request, fmu):
    """Either FMI version's build: finite forces until its nan_after_s, then a LoadFault saying when."""
    external = open_external(_load(request.getfixturevalue(fmu), parameters={"k_n_per_mm": 300.0, "nan_after_s": 0.005}), 0.001)
    try:
        for k in range(5):
            assert math.isfinite(external.evaluate(0.0, 0.0, 0.0, k * 0.001))
        with pytest.raises(LoadFault, match=r"FMU spring_damper returned nan at t = 0.0050 s"):
            external.evaluate(0.0, 0.0, 0.0, 0.005)
    finally:
        external.close()


def test_prediction_needs_the_fmu_evaluator(spring_fmu, bench):
    with pytest.raises(ConfigError, match="needs its external evaluator"):
        predict(bench, Profile.model_validate(fmu_profile(spring_fmu)))


def test_the_fmu_spring_renders_the_compiled_spring(spring_fmu, bench):
    """The FMU spring's prediction is the compiled spring's to rounding: the same law through the seam."""
    body = fmu_profile(spring_fmu, duration_s=2.0)
    fmu = Profile.model_validate(body)
    compiled = Profile.model_validate(
        {**body, "virtual_load": {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "max_force_n": 5000}}
    )
    external = open_external(fmu.virtual_load, bench.controller.period_s)
    try:
        through_fmu = predict(bench, fmu, external)
    finally:
        external.close()
    expected = predict(bench, compiled)
    load_n = through_fmu.channel("virtual_load_n")
    assert np.abs(load_n).max() > 500  # the spring works
    np.testing.assert_allclose(load_n, expected.channel("virtual_load_n"), rtol=0, atol=0.05)
    np.testing.assert_allclose(through_fmu.channel("force_n"), expected.channel("force_n"), rtol=0, atol=0.5)


@pytest.mark.parametrize("fmu", ["spring_fmu", "spring_fmu3"])
def test_nan_trips_the_run_to_a_controlled_unload_in_that_tick(request, fmu, bench, tmp_path):
    """A NaN from the FMU (either FMI version's build) at 1 s: the run trips (cause virtual_load)
    in that very tick and unloads from the reference last applied, without a step, to the valve off."""
    body = fmu_profile(request.getfixturevalue(fmu), duration_s=3.0, nan_after_s=1.0)
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": body}})["run_id"]
    for _ in range(20_000):
        if worker.run is None:
            break
        worker.tick()
    summary = worker.last_run
    assert summary["end_state"] == "tripped"
    assert summary["cause"]["cause"] == "virtual_load" and summary["cause"]["action"] == "unload"
    assert "returned nan" in summary["cause"]["message"]
    trip_tick = summary["cause"]["tick"] - summary["first_tick"]
    assert trip_tick == 1000  # the FMU's time passes 1 s in the step from 1.000 s (to 1.001 s)
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    reference = record.channel("force_ref_n")
    assert np.isfinite(reference).all()
    assert abs(reference[trip_tick] - reference[trip_tick - 1]) < 50  # the ramp starts where the load was
    assert np.all(np.diff(np.abs(reference[trip_tick:])) <= 1e-3)  # and only goes down
    assert np.all(record.channel("virtual_load_n")[trip_tick:] == 0.0)
    assert not worker.status().valve_enabled
