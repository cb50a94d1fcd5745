"""The load-aware reference feedforward (``virtual_load.load_aware_ff``): the compiled models'
rate of the load along the estimated motion, and what it gains in the one control path."""

import numpy as np
import pytest

from loadsim.analysis.metrics import virtual_load_metrics
from loadsim.analysis.predict import predict, run_loop
from loadsim.bench.simulated import SimulatedBench
from loadsim.controller import step as control
from loadsim.controller import virtual_load as vload
from loadsim.controller.design import design_controller
from loadsim.physics.bench import load_bench
from loadsim.profiles import SpringDamperMass, load_profile, sample_profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import Worker
from tests.conftest import BENCHES, REPO
from tests.virtual_loads import TABLES, motion

SPRING_2HZ = REPO / "profiles" / "hil" / "spring-300n-per-mm-2hz.yaml"
PERIOD_S = 0.001


def _along(load, aware: bool):
    """(force, known part, its rate) of ``load`` tick by tick along the motion."""
    t, x, v, a = motion()
    params, table, state = vload.pack(load.model_copy(update={"load_aware_ff": aware}))
    return np.array([vload.force_and_rate(params, table, state, *sample) for sample in zip(x, v, a, t)]).T


@pytest.mark.parametrize(
    "load",
    [
        SpringDamperMass(stiffness_n_per_mm=300, damping_n_s_per_mm=2, preload_n=150, max_force_n=5000),
        SpringDamperMass(stiffness_n_per_mm=250, dead_band_mm=1.0, backlash_mm=3.0, max_force_n=5000),
        SpringDamperMass(stiffness_n_per_mm=600, max_force_n=900),  # the clamp acts
        *TABLES,
    ],
)
def test_the_known_rate_is_the_derivative_of_the_force_along_the_motion(load):
    """Local slope times v, the damping or rate term times a, a table's schedule rate: the
    force's own time derivative wherever it has one (all but the few ticks at a kink)."""
    force_n, known_n, rate_n_s = _along(load, True)
    np.testing.assert_array_equal(known_n, force_n)
    np.testing.assert_array_equal(force_n, vload.evaluate(*vload.pack(load)[:2], *motion()[1:], motion()[0]))
    derivative = np.gradient(force_n, PERIOD_S)
    off = np.abs(rate_n_s - derivative) > 0.01 * np.abs(derivative).max() + 1.0
    assert off.mean() < 0.01, np.flatnonzero(off)[:20]
    assert np.abs(rate_n_s).max() > 100  # the motion does move the load
    plain = _along(load, False)
    np.testing.assert_array_equal(plain[0], force_n)
    assert not plain[1].any() and not plain[2].any()  # without the flag the reference is differentiated whole


def test_no_load_has_no_known_part():
    params, table, state = vload.no_load()
    assert vload.force_and_rate(params, table, state, 1.0, 2.0, 3.0, 0.1) == (0.0, 0.0, 0.0)


def _rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


def test_the_flag_lowers_the_encoders_noise_at_the_valve_and_keeps_the_rendered_spring():
    """The shipped 300 N/mm, 2 Hz spring: the valve command's part caused by the encoder's 5 um
    steps (the command against a run with a 1 nm encoder, same controller, sensor noise on or
    off) falls by half with the flag; the force transducer's noise through K_p stays what it is;
    the rendered stiffness and the force error do not change."""
    noisy = load_bench(BENCHES / "metu-2014.yaml")
    quantised = noisy.without_sensor_noise()
    fine = load_bench(BENCHES / "metu-2014.yaml", ["sensors.test_encoder_resolution_mm=1e-9"]).without_sensor_noise()
    fine_noisy = load_bench(BENCHES / "metu-2014.yaml", ["sensors.test_encoder_resolution_mm=1e-9"])
    controller = design_controller(noisy)
    profile = load_profile(SPRING_2HZ)
    samples = sample_profile(profile, PERIOD_S)
    steady = slice(samples.time_s.size // 5, 4 * samples.time_s.size // 5)

    def command_v(bench, aware):
        load = profile.virtual_load.model_copy(update={"load_aware_ff": aware})
        record = run_loop(bench, samples.reference, samples.test_position_mm, controller=controller, virtual_load=load)
        return record.channel("command_v").astype(float)[steady]

    encoder_noise_v = {aware: _rms(command_v(quantised, aware) - command_v(fine, aware)) for aware in (False, True)}
    assert encoder_noise_v[True] < encoder_noise_v[False] / 1.6, encoder_noise_v
    with_noise_v = {aware: _rms(command_v(noisy, aware) - command_v(fine_noisy, aware)) for aware in (False, True)}
    assert with_noise_v[True] < with_noise_v[False] / 1.6, with_noise_v  # the same seeded transducer noise in both
    total_v = {aware: _rms(command_v(noisy, aware) - command_v(fine, aware)) for aware in (False, True)}
    assert total_v[True] == pytest.approx(total_v[False], rel=0.02)  # dominated by K_p times the force noise

    aware = profile.model_copy(update={"virtual_load": profile.virtual_load.model_copy(update={"load_aware_ff": True})})
    plain_metrics, aware_metrics = (virtual_load_metrics(predict(quantised, p), p) for p in (profile, aware))
    assert aware_metrics["rendered_stiffness_n_per_mm"] == pytest.approx(plain_metrics["rendered_stiffness_n_per_mm"], rel=0.005)
    assert aware_metrics["rendered_phase_deg"] == pytest.approx(plain_metrics["rendered_phase_deg"], abs=0.2)
    assert aware_metrics["virtual_load_error_rms_n"] == pytest.approx(plain_metrics["virtual_load_error_rms_n"], rel=0.05)


def test_an_unload_ramps_the_known_part_with_the_rest(tmp_path):
    """The shipped spring (its profile part 0 N) with the flag, stopped with the load near its
    peak: the unload ramps from the total, and the part the reference filter differentiates
    stays 0 through it, so the filter sees no step of the load's last force (about 6e5 N/s)."""
    bench = load_bench(BENCHES / "metu-2014.yaml").without_sensor_noise()
    profile = load_profile(SPRING_2HZ)
    profile = profile.model_copy(update={"virtual_load": profile.virtual_load.model_copy(update={"load_aware_ff": True})})
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})["run_id"]
    for _ in range(2125):  # 2.125 s: the load near its peak
        worker.tick()
    worker.command("stop")
    filtered = []
    while worker.run is not None and len(filtered) < 10_000:
        worker.tick()
        filtered.append(worker._cstate[control.REF_FILTERED])
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    assert abs(record.channel("force_ref_n")[2124]) > 500 and record.channel("force_ref_n")[-1] == 0.0
    assert np.abs(filtered).max() < 1e-6
