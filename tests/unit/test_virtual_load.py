"""Virtual loads: the schema's field errors, the compiled models against plain Python, the
done-when force error on the compliant article, the unload from the total reference, the metrics."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from loadsim.analysis.load_check import check_with_load
from loadsim.analysis.metrics import TRUTH_CHANNELS, steady_part, virtual_load_error_n, virtual_load_metrics
from loadsim.analysis.predict import predict, run_loop
from loadsim.analysis.records import Record
from loadsim.bench.simulated import SimulatedBench
from loadsim.channels import SIGNALS, column
from loadsim.controller import virtual_load as vload
from loadsim.errors import ConfigError
from loadsim.physics.saturation import check_profile
from loadsim.profiles import HingeTable, Profile, SpringDamperMass, load_profile, sample_profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import CommandError, Worker
from tests.conftest import REPO
from tests.virtual_loads import TABLES, motion

HIL = REPO / "profiles" / "hil"
SPRING_2HZ = HIL / "spring-300n-per-mm-2hz.yaml"
_BASE = {"name": "load", "reference": [{"type": "hold", "duration_s": 1, "value": 0}]}
_SPRING = {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "max_force_n": 5000}
_TABLE = {"model": "hinge_table", "position_mm": [0, 1, 2], "force_n": [[0, 10, 20]], "max_force_n": 100}


def _errors(data: dict) -> list[tuple[tuple, str]]:
    with pytest.raises(ValidationError) as info:
        Profile.model_validate(data)
    return [(e["loc"], e["msg"]) for e in info.value.errors()]


@pytest.mark.parametrize(
    ("load", "loc", "words"),
    [
        ({**_SPRING, "mass_kg": -1}, ("virtual_load", "mass_kg"), "greater than or equal to 0"),
        ({**_SPRING, "damping_n_s_per_mm": -0.5}, ("virtual_load", "damping_n_s_per_mm"), "greater than or equal to 0"),
        ({**_SPRING, "dead_band_mm": -1}, ("virtual_load", "dead_band_mm"), "greater than or equal to 0"),
        ({**_SPRING, "max_force_n": 0}, ("virtual_load", "max_force_n"), "greater than 0"),
        ({**_TABLE, "position_mm": [0, 2, 1]}, ("virtual_load", "position_mm"), "strictly increasing"),
        ({**_TABLE, "position_mm": [0]}, ("virtual_load", "position_mm"), "at least 2"),
        ({**_TABLE, "force_n": [[0, 10, 20], [0, 10]], "schedule_time_s": [0, 1]}, ("virtual_load", "force_n"), "row 1 has 2 values"),
        ({**_TABLE, "force_n": [[0, 10, 20], [0, 20, 40]]}, ("virtual_load", "schedule_time_s"), "0 times for 2 rows"),
        ({**_TABLE, "force_n": [[0, 1, 2]] * 2, "schedule_time_s": [1, 1]}, ("virtual_load", "schedule_time_s"), "strictly increasing"),
        ({**_TABLE, "rate_n_s_per_mm": -1}, ("virtual_load", "rate_n_s_per_mm"), "greater than or equal to 0"),
        ({**_TABLE, "position_mm": list(range(101)), "force_n": [list(range(101))] * 100, "schedule_time_s": list(range(100))},
         ("virtual_load", "force_n"), "exceed the 10000 limit"),
        ({"model": "neural_net", "max_force_n": 1}, ("virtual_load",), "does not match any of the expected tags"),
        ({**_SPRING, "load_aware_ff": "maybe"}, ("virtual_load", "load_aware_ff"), "valid boolean"),
        ({**_TABLE, "inertia_compensation_kg": -5}, ("virtual_load", "inertia_compensation_kg"), "greater than or equal to 0"),
    ],
)  # fmt: skip
def test_bad_parameters_name_the_field(load, loc, words):
    ((got_loc, message),) = _errors({**_BASE, "virtual_load": load})
    assert got_loc == loc and words in message


def test_a_virtual_load_needs_force_mode():
    ((loc, message),) = _errors({**_BASE, "mode": "open_loop", "virtual_load": _SPRING})
    assert loc == ("virtual_load",) and "force mode" in message


def test_the_clamp_must_lie_below_the_force_interlock(bench, tmp_path):
    profile = Profile.model_validate({**_BASE, "virtual_load": {**_SPRING, "max_force_n": 17_000}})
    with pytest.raises(ConfigError, match=r"^profile\.virtual_load\.max_force_n: 17000 N must be below the force interlock limit 17000 N"):
        check_with_load(bench, profile)
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    with pytest.raises(CommandError, match="virtual_load.max_force_n"):
        worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})
    assert worker.state == "idle" and not list(tmp_path.glob("*.journal"))


# --- the compiled models against plain Python --------------------------------------------


def _spring_python(load: SpringDamperMass, x_mm, v_mm_s, a_mm_s2):
    """The spring-damper-mass as its docstring says, one sample at a time."""
    out, end = [], 0.0
    for x, v, a in zip(x_mm, v_mm_s, a_mm_s2):
        d = x_mm[0] - x
        half = load.dead_band_mm / 2
        d = d - half if d > half else d + half if d < -half else 0.0
        play = load.backlash_mm / 2
        end = d - play if d - end > play else d + play if d - end < -play else end
        f = load.preload_n + load.stiffness_n_per_mm * end - load.damping_n_s_per_mm * v - load.mass_kg * a * 1e-3
        out.append(min(max(f, -load.max_force_n), load.max_force_n))
    return np.array(out)


def _table_python(load: HingeTable, x_mm, v_mm_s, t_s):
    times = load.schedule_time_s or [0.0]
    out = []
    for x, v, t in zip(x_mm, v_mm_s, t_s):
        rows = [np.interp(x_mm[0] - x, load.position_mm, row) for row in load.force_n]
        f = float(np.interp(t, times, rows)) - load.rate_n_s_per_mm * v
        out.append(min(max(f, -load.max_force_n), load.max_force_n))
    return np.array(out)


@pytest.mark.parametrize(
    "load",
    [
        SpringDamperMass(stiffness_n_per_mm=300, max_force_n=5000),
        SpringDamperMass(stiffness_n_per_mm=-80, damping_n_s_per_mm=2, mass_kg=15, preload_n=150, max_force_n=5000),
        SpringDamperMass(stiffness_n_per_mm=250, dead_band_mm=1.5, max_force_n=5000),
        SpringDamperMass(stiffness_n_per_mm=250, backlash_mm=2.0, max_force_n=5000),
        SpringDamperMass(stiffness_n_per_mm=250, dead_band_mm=1.0, backlash_mm=3.0, damping_n_s_per_mm=1, max_force_n=5000),
        SpringDamperMass(stiffness_n_per_mm=600, max_force_n=900),  # the clamp acts
    ],
)
def test_compiled_spring_damper_mass_equals_plain_python(load):
    t, x, v, a = motion()
    params, table, _ = vload.pack(load)
    got = vload.evaluate(params, table, x, v, a, t)
    np.testing.assert_allclose(got, _spring_python(load, x, v, a), rtol=1e-12, atol=1e-9)
    if load.max_force_n < 1000:
        assert np.max(np.abs(got)) == load.max_force_n


@pytest.mark.parametrize(
    "load", [SpringDamperMass(stiffness_n_per_mm=300, mass_kg=2, max_force_n=5000), HingeTable(**{**_TABLE, "max_force_n": 5000})]
)
def test_the_inertia_compensation_takes_its_mass_times_the_acceleration_off_the_law_not_off_the_load(load):
    t, x, v, a = motion()
    plain = vload.evaluate(*vload.pack(load)[:2], x, v, a, t)
    compensated = load.model_copy(update={"inertia_compensation_kg": 12.0})
    law = vload.evaluate(*vload.pack(compensated)[:2], x, v, a, t)
    np.testing.assert_allclose(law - plain, 1e-3 * 12.0 * a, rtol=1e-12, atol=1e-9)  # a toward the load is -a of the test position
    np.testing.assert_allclose(vload.on_motion(compensated, x, 0.001), vload.on_motion(load, x, 0.001), rtol=0, atol=0)


def test_dead_band_and_backlash_act_as_documented():
    params, table, state = vload.pack(SpringDamperMass(stiffness_n_per_mm=100, dead_band_mm=2, backlash_mm=1, max_force_n=5000))
    force = [vload.force(params, table, state, x, 0.0, 0.0, 0.0) for x in (0.0, -0.9, -1.4, -3.0, -2.8, -2.4, -1.8)]
    # 0.9 mm toward the load: inside the 1 mm half band; 1.4 mm: 0.4 past it, within the 0.5 mm half play;
    # 3 mm: 2 past the band, the spring's end 1.5; back to 2.8 and 2.4 (1.8, 1.4 past): held within the play;
    # 1.8 (0.8 past): the play taken up the other way, the end at 1.3
    np.testing.assert_allclose(force, [0, 0, 0, 150, 150, 150, 130], atol=1e-9)


@pytest.mark.parametrize(
    "load",
    [
        *TABLES,
    ],
)
def test_compiled_hinge_table_equals_plain_python(load):
    t, x, v, _ = motion()
    params, table, _ = vload.pack(load)
    got = vload.evaluate(params, table, x, v, np.zeros_like(x), t)
    np.testing.assert_allclose(got, _table_python(load, x, v, t), rtol=1e-12, atol=1e-9)


def test_no_load_is_zero_and_keeps_no_state():
    params, table, state = vload.no_load()
    assert vload.force(params, table, state, 12.0, 5.0, 1.0, 0.3) == 0.0
    assert not state.any()


# --- in the loop -------------------------------------------------------------------------


def _rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


def test_the_spring_follows_the_measured_motion_of_the_compliant_article(bench):
    """Done-when: 300 N/mm against a 5 mm, 2 Hz sine of the yielding article: the force error
    against the model on the measured motion is within 5 % of the load's RMS; a load that
    reads the set-point instead (planned in advance) misses it by far."""
    quiet = bench.without_sensor_noise()
    profile = load_profile(SPRING_2HZ)
    record = predict(quiet, profile)
    steady = steady_part(profile, record.period_s, len(record))
    measured, setpoint = record.channel("test_position_mm")[steady], record.channel("test_setpoint_mm")[steady]
    assert _rms(measured - measured.mean()) < 0.8 * _rms(setpoint)  # the article yields markedly
    load_n = vload.on_motion(profile.virtual_load, record.channel("test_position_mm"), record.period_s)[steady]
    ratio = _rms(virtual_load_error_n(record, profile)[steady]) / _rms(load_n)
    assert ratio <= 0.05
    np.testing.assert_allclose(record.channel("virtual_load_n")[steady], load_n, atol=0.02 * _rms(load_n))

    samples = sample_profile(profile, record.period_s)
    on_setpoint = samples.reference + vload.on_motion(profile.virtual_load, samples.test_position_mm, record.period_s)
    blind = run_loop(quiet, on_setpoint, samples.test_position_mm)
    blind_load_n = vload.on_motion(profile.virtual_load, blind.channel("test_position_mm"), record.period_s)
    blind_error = blind.channel("force_n") - blind_load_n
    assert _rms(blind_error[steady]) / _rms(blind_load_n[steady]) > 0.05 * 4


@pytest.mark.parametrize(("with_load", "model"), [(True, "spring_damper_mass"), (False, None)])
def test_the_status_says_whether_the_run_has_a_load(bench, tmp_path, with_load, model):
    """The worker's run status (the stream's ``bench.run``) names the run's load model, null without one."""
    profile = load_profile(SPRING_2HZ)
    if not with_load:
        profile = profile.model_copy(update={"virtual_load": None})
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})
    worker.tick()
    assert worker.status().run.virtual_load == model
    assert worker.status().model_dump(mode="json")["run"]["virtual_load"] == model


def test_an_unload_drops_the_load_and_ramps_from_the_total_reference(bench, tmp_path):
    profile = load_profile(SPRING_2HZ)
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})["run_id"]
    for _ in range(2125):  # 2.125 s: a quarter period past a zero crossing, the load near its peak
        worker.tick()
    worker.command("stop")
    for _ in range(10_000):
        if worker.run is None:
            break
        worker.tick()
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    reference, load_n = record.channel("force_ref_n"), record.channel("virtual_load_n")
    last = 2124
    assert abs(load_n[last]) > 500 and reference[last] == pytest.approx(load_n[last], abs=1e-3)
    assert not load_n[last + 1 :].any()  # dropped in the unload
    ramp = reference[last + 1 :]
    assert ramp[0] == reference[last]  # the ramp starts from the total, profile and load
    step_n = bench.interlocks.unload_rate_n_per_s * bench.controller.period_s
    np.testing.assert_allclose(np.abs(ramp[1:10]), abs(reference[last]) - step_n * np.arange(1, 10), rtol=1e-5)
    assert (np.diff(np.abs(ramp)) <= 1e-3).all() and ramp[-1] == 0.0


# --- metrics -------------------------------------------------------------------------------


def _synthetic(profile: Profile, stiffness_n_per_mm: float, damping_n_s_per_mm: float) -> Record:
    """A record whose force is exactly a spring-damper on the set-point motion (a perfect real
    bench: no noise-free channels, NaN as in a real bench's record)."""
    samples = sample_profile(profile, 0.001)
    rows = np.zeros((samples.time_s.size, len(SIGNALS)), dtype=np.float64)
    rows[:, [column(name) for name in TRUTH_CHANNELS.values()]] = np.nan
    x = samples.test_position_mm
    rows[:, column("test_position_mm")] = x
    rows[:, column("force_n")] = -stiffness_n_per_mm * (x - x[0]) - damping_n_s_per_mm * np.gradient(x, 0.001)
    return Record(0.001, rows)


def test_rendered_stiffness_and_phase_of_a_spring_damper():
    load = {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "damping_n_s_per_mm": 2, "max_force_n": 10_000}
    profile = Profile.model_validate(
        {**_BASE, "reference": [{"type": "hold", "duration_s": 6, "value": 0}], "fade_in_s": 1, "fade_out_s": 1,
         "test_article": [{"type": "sine", "duration_s": 6, "amplitude": 4, "freq_hz": 3}], "virtual_load": load}
    )  # fmt: skip
    metrics = virtual_load_metrics(_synthetic(profile, 300, 2), profile)
    w = 2 * np.pi * 3
    assert metrics["rendered_stiffness_n_per_mm"] == pytest.approx(math.hypot(300, 2 * w), rel=2e-3)
    assert metrics["rendered_phase_deg"] == pytest.approx(math.degrees(math.atan2(2 * w, 300)), abs=0.2)
    assert metrics["virtual_load_error_rms_n"] < 0.01
    softer = virtual_load_metrics(_synthetic(profile, 250, 2), profile)
    assert softer["virtual_load_error_rms_n"] == pytest.approx(50 * 4 / math.sqrt(2), rel=0.02)  # 50 N/mm short on 4 mm


def test_the_load_error_is_judged_on_the_noise_free_channels_and_on_the_measured_ones_without_them(bench):
    """A simulated run (sensor noise on) of a 300 N/mm, 0.5 N s/mm spring-damper: the error is
    force_true_n against the model on test_position_true_mm and test_velocity_true_mm_s, and
    says so; the same record without its truth (a real bench's NaN) is judged on force_n and
    test_position_mm (speed by differences), which the sensor noise inflates."""
    body = yaml.safe_load(SPRING_2HZ.read_text())
    body["virtual_load"]["damping_n_s_per_mm"] = 0.5
    profile = Profile.model_validate(body)
    record = predict(bench, profile)
    steady = steady_part(profile, record.period_s, len(record))
    planned = sample_profile(profile, record.period_s).reference[: len(record)]

    def expected_rms(force, position, speed):
        load_n = 300 * (position[0] - position) - 0.5 * speed
        return _rms((force - planned - load_n)[steady])

    on_truth = virtual_load_metrics(record, profile)
    true = [record.channel(name) for name in ("force_true_n", "test_position_true_mm", "test_velocity_true_mm_s")]
    assert on_truth["virtual_load_error_on_truth"] is True
    assert on_truth["virtual_load_error_rms_n"] == pytest.approx(expected_rms(*true), rel=1e-3)

    samples = record.samples.copy()
    samples[:, [column(name) for name in TRUTH_CHANNELS.values()]] = np.nan
    real = Record(record.period_s, samples, first_tick=record.first_tick)
    measured = virtual_load_metrics(real, profile)
    position = real.channel("test_position_mm")
    assert measured["virtual_load_error_on_truth"] is False
    assert measured["virtual_load_error_rms_n"] == pytest.approx(
        expected_rms(real.channel("force_n"), position, np.gradient(position, record.period_s)), rel=1e-3
    )
    assert measured["virtual_load_error_rms_n"] > 1.2 * on_truth["virtual_load_error_rms_n"]  # the noise the truth is free of


def test_a_swept_motion_has_a_rendered_band_and_no_single_frequency_stiffness():
    profile = Profile.model_validate(
        {**_BASE, "reference": [{"type": "hold", "duration_s": 4, "value": 0}],
         "test_article": [{"type": "chirp", "duration_s": 4, "amplitude": 2, "start_hz": 1, "end_hz": 5}], "virtual_load": _SPRING}
    )  # fmt: skip
    metrics = virtual_load_metrics(_synthetic(profile, 300, 0), profile)
    assert set(metrics) == {
        "virtual_load_error_rms_n",
        "virtual_load_error_on_truth",
        "rendered_dual_ten_gain_hz",
        "rendered_dual_ten_phase_hz",
    }
    assert metrics["virtual_load_error_rms_n"] < 0.01 and metrics["virtual_load_error_on_truth"] is False
    # a perfect spring against the sweep: the rendered impedance never leaves the commanded one within the band
    assert metrics["rendered_dual_ten_gain_hz"] == metrics["rendered_dual_ten_phase_hz"] == pytest.approx(5, rel=0.05)
    assert virtual_load_metrics(_synthetic(profile, 300, 0), profile.model_copy(update={"virtual_load": None})) == {}


def test_simulate_json_gives_the_virtual_load_metrics():
    out = subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "simulate", str(SPRING_2HZ), "--json"], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["rendered_stiffness_n_per_mm"] == pytest.approx(300, rel=0.05)
    assert -10 < result["rendered_phase_deg"] < 0  # the loop's lag
    assert 0 < result["virtual_load_error_rms_n"] < 0.06 * 300 * 5 / math.sqrt(2)


def test_a_run_ended_before_a_whole_cycle_has_no_rendered_stiffness(bench):
    """A run tripped within its first cycle (a stream stale at once, say) has too little record to
    render a stiffness at the motion's frequency: the keys are absent, the error is still there."""
    profile = load_profile(SPRING_2HZ)
    record = predict(bench, profile)
    short = Record(record.period_s, record.samples[: int(0.2 / record.period_s)], meta=record.meta)
    metrics = virtual_load_metrics(short, profile)
    assert "rendered_stiffness_n_per_mm" not in metrics and "rendered_phase_deg" not in metrics
    assert "virtual_load_error_rms_n" in metrics
    assert "rendered_stiffness_n_per_mm" in virtual_load_metrics(record, profile)


_COMPILED_LOADS = sorted(set(HIL.glob("*.yaml")) - set(HIL.glob("fmu-*.yaml")) - set(HIL.glob("stream-*.yaml")))


@pytest.mark.parametrize("path", _COMPILED_LOADS, ids=lambda p: p.stem)
def test_the_shipped_virtual_load_profiles_are_feasible_with_their_load(bench, path):
    """Each shipped compiled load, judged along the article's loaded motion (the noise-free
    prediction), as the check and a run's start judge them (the FMU's profile loads a file
    `make fmu` builds: test_fmu_load.py; the stream's is run in test_stream_send.py)."""
    profile = load_profile(path)
    check = check_with_load(bench, profile)
    assert check.feasible and check.min_margin > 0
    predicted = predict(bench.without_sensor_noise(), profile)
    np.testing.assert_array_equal(check.force_n, predicted.channel("force_n"))
    assert np.max(np.abs(check.force_n)) > 400  # the load's force is what is checked
    with pytest.raises(ValueError, match="check_with_load"):
        check_profile(bench, profile)
