"""The FMI 3.0 build of the example spring-damper FMU (its loading, step cost and NaN faults, in the
evaluator and in a worker's run: with the FMI 2.0 build's in test_fmu_load.py): it gives the FMI
2.0 build's and the compiled spring's figures."""

import json

import numpy as np
import pytest

from loadsim.analysis.predict import predict
from loadsim.cli.main import main
from loadsim.profiles import Profile
from loadsim.runtime.external_load import LoadRefused, open_external
from tests.virtual_loads import fmu_profile


def test_an_fmi_3_integer_is_not_a_real(spring_fmu3):
    body = fmu_profile(spring_fmu3)
    body["virtual_load"]["inputs"] = {"position_mm": "steps"}
    with pytest.raises(LoadRefused, match="is Int32, not a real; its real input variables: x_mm, v_mm_s, a_mm_s2, t_s$") as caught:
        open_external(Profile.model_validate(body).virtual_load, 0.001)
    assert caught.value.field == ("inputs", "position_mm")


def test_its_prediction_is_the_fmi_2_builds_sample_for_sample(spring_fmu, spring_fmu3, bench):
    records = []
    for path in (spring_fmu, spring_fmu3):
        profile = Profile.model_validate(fmu_profile(path, duration_s=2.0))
        external = open_external(profile.virtual_load, bench.controller.period_s)
        try:
            records.append(predict(bench, profile, external))
        finally:
            external.close()
    fmi2, fmi3 = records
    assert np.abs(fmi3.channel("virtual_load_n")).max() > 500  # the spring works
    for channel in ("virtual_load_n", "force_n", "test_position_mm"):
        np.testing.assert_array_equal(fmi3.channel(channel), fmi2.channel(channel))


def _simulate(tmp_path, capsys, name: str, body: dict) -> dict:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(body))
    assert main(["simulate", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_simulate_gives_the_fmi_2_and_the_compiled_springs_figures(spring_fmu, spring_fmu3, tmp_path, capsys):
    """`loadsim simulate --json` of the same 300 N/mm spring: FMI 3.0 and FMI 2.0 agree on the
    rendered stiffness, phase and force error to the printed digits, and with the compiled
    spring on the stiffness and phase; the error, judged on the noise-free force, is against an
    FMU's recorded force (the model on the loop's estimates: an FMU is not evaluated offline)
    and the compiled model on the true motion, so those agree within 0.5 %."""
    body = fmu_profile(spring_fmu3)
    compiled = {**body, "virtual_load": {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "max_force_n": 5000}}
    fmi3 = _simulate(tmp_path, capsys, "fmi3", body)
    fmi2 = _simulate(tmp_path, capsys, "fmi2", fmu_profile(spring_fmu))
    spring = _simulate(tmp_path, capsys, "compiled", compiled)
    assert fmi3["rendered_stiffness_n_per_mm"] == pytest.approx(300, rel=0.05)
    for key in ("rendered_stiffness_n_per_mm", "rendered_phase_deg", "virtual_load_error_rms_n"):
        assert f"{fmi3[key]:.5g}" == f"{fmi2[key]:.5g}", key
    for key in ("rendered_stiffness_n_per_mm", "rendered_phase_deg"):
        assert f"{fmi3[key]:.5g}" == f"{spring[key]:.5g}", key
    assert fmi3["virtual_load_error_rms_n"] == pytest.approx(spring["virtual_load_error_rms_n"], rel=0.005)
    assert fmi3["virtual_load_error_on_truth"] is spring["virtual_load_error_on_truth"] is True
