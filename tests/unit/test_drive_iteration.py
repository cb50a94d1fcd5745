"""Drive iteration on the model: the thesis chirp's error falls tenfold within five repeats, a
drive learnt on the nominal model keeps most of its gain on a bench that differs from it, a
drive that would saturate the valve is refused before it plays, and bad input is refused."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from loadsim.analysis.drive_iteration import FRF_POINTS, drive_feasibility, final_figures, iterate_drive
from loadsim.analysis.harmonics import first_harmonic, harmonic_error_pct, sine_frequency_hz
from loadsim.analysis.predict import run_loop
from loadsim.controller.design import designed_gains
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, load_bench, merge
from loadsim.profiles import Profile, load_profile, sample_profile
from tests.conftest import BENCHES, REPO

BENCH = load_bench(BENCHES / "metu-2014.yaml")
CHIRP = load_profile(REPO / "profiles" / "thesis" / "force-tracking-chirp.yaml")
#: A 6 kN, 1 Hz sine: the check accepts it with 0.4 % margin, so a compensated drive meets the valve's limit.
EDGE = Profile.model_validate(
    {
        "name": "6 kN at 1 Hz",
        "fade_in_s": 1,
        "fade_out_s": 1,
        "reference": [{"type": "sine", "duration_s": 10, "amplitude": 6000, "freq_hz": 1}],
    }
)


#: A short 2 Hz sine for the quick cases.
SHORT = Profile.model_validate(
    {
        "name": "2 kN at 5 Hz",
        "fade_in_s": 0.2,
        "fade_out_s": 0.2,
        "reference": [{"type": "sine", "duration_s": 2, "amplitude": 2000, "freq_hz": 5}],
    }
)


@pytest.fixture(scope="module")
def chirp():
    return iterate_drive(BENCH, CHIRP, iterations=5)


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def test_the_thesis_chirp_error_falls_tenfold_within_five_repeats(chirp):
    first = chirp.iterations[0]
    assert first.rms_error_n == pytest.approx(109, abs=5)  # the loop alone, noise-free (the figure)
    reduced = [i for i in chirp.kept if i.rms_error_n <= first.rms_error_n / 10]
    assert reduced and reduced[0].index <= 5
    assert all(b.rms_error_n < a.rms_error_n for a, b in zip(chirp.kept, chirp.kept[1:]))  # every kept drive improves
    # The drive is what the loop followed; replaying it gives the kept record's error again.
    samples = sample_profile(CHIRP, BENCH.controller.period_s)
    replayed = run_loop(BENCH.without_sensor_noise(), chirp.drive_n, samples.test_position_mm)
    assert _rms(samples.reference - replayed.channel("force_n")) == pytest.approx(chirp.kept[-1].rms_error_n, rel=1e-6)


def test_a_random_load_of_500_n_rms_error_falls_tenfold_in_one_repeat():
    random = load_profile(REPO / "profiles" / "compensation" / "random-500n-0p5-20hz.yaml")
    result = iterate_drive(BENCH, random, iterations=1)
    first, last = result.iterations[0], result.kept[-1]
    assert first.rms_error_n > 100 and last.index == 1 and last.rms_error_n <= first.rms_error_n / 10


def test_a_nominal_drive_keeps_five_times_less_error_on_a_bench_that_differs(chirp):
    """Supply -10 %, valve bandwidth -20 %, spring +10 %, the controller frozen at the nominal design."""
    gains = designed_gains(BENCH)
    frozen = {
        "controller": {
            "reference_ff": {
                "gain_extension_v_s_per_n": gains["reference_extension_v_s_per_n"],
                "gain_retraction_v_s_per_n": gains["reference_retraction_v_s_per_n"],
            },
            "disturbance_ff": {
                "gain_extension_v_per_mm_s": gains["disturbance_extension_v_per_mm_s"],
                "gain_retraction_v_per_mm_s": gains["disturbance_retraction_v_per_mm_s"],
            },
        },
        "supply": {"pressure_mpa": 0.9 * BENCH.supply.pressure_mpa},
        "valve": {"bandwidth_hz": 0.8 * BENCH.valve.bandwidth_hz},
        "spring": {"stiffness_n_per_mm": 1.1 * BENCH.spring.stiffness_n_per_mm},
    }
    other = BenchConfig.model_validate(merge(BENCH.model_dump(mode="json"), frozen))
    samples = sample_profile(CHIRP, BENCH.controller.period_s)
    alone = _rms(samples.reference - run_loop(other.without_sensor_noise(), samples.reference, samples.test_position_mm).channel("force_n"))
    further = iterate_drive(other, CHIRP, iterations=2, drive_n=chirp.drive_n)
    assert further.iterations[0].rms_error_n <= alone / 5  # the nominal drive, played as it is
    assert further.kept[-1].rms_error_n <= alone / 10


def test_a_drive_that_would_saturate_the_valve_is_refused_and_the_gain_halved():
    result = iterate_drive(BENCH, EDGE, iterations=4)
    refused = [i for i in result.iterations if not i.accepted]
    assert refused and refused[0].reason == "the valve saturates"
    after = result.iterations[refused[0].index + 1]
    assert after.gain == refused[0].gain / 2
    assert np.max(np.abs(result.record.channel("command_v"))) < BENCH.valve.max_command_v  # what is kept never saturates
    assert result.kept[-1].rms_error_n < result.iterations[0].rms_error_n / 10


def test_with_noise_each_repeat_is_reseeded_and_the_error_falls_to_the_noise_floor():
    sine = load_profile(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml")
    result = iterate_drive(BENCH, sine, iterations=2, model_only=False)
    records = [i.record for i in result.iterations]
    assert [r.meta["seed"] for r in records] == [BENCH.simulation.seed + i for i in range(3)]
    noise = records[0].channel("force_n") - run_loop(
        BENCH.without_sensor_noise(), result.target_n, records[0].channel("test_setpoint_mm")
    ).channel("force_n")
    assert _rms(noise) > 20  # the bench's 33 N noise is in the record
    freq_hz = sine_frequency_hz(sine)
    before = harmonic_error_pct(result.target_n, records[0].channel("force_n"), 0.001, freq_hz)
    after = harmonic_error_pct(result.target_n, result.kept[-1].record.channel("force_n"), 0.001, freq_hz)
    assert before > 5 and after < 0.5


def test_bad_input_is_refused_with_the_reason():
    with pytest.raises(ConfigError, match="open_loop"):
        iterate_drive(BENCH, load_profile(REPO / "profiles" / "thesis" / "open-loop-validation.yaml"))
    with pytest.raises(ConfigError, match="saturates the valve"):
        iterate_drive(BENCH, load_profile(REPO / "profiles" / "thesis" / "loading-10kn-1hz.yaml"))
    with pytest.raises(ConfigError, match="the drive has 3 samples"):
        iterate_drive(BENCH, EDGE, drive_n=np.zeros(3))
    with pytest.raises(ConfigError, match="cutoff 400 Hz"):
        iterate_drive(BENCH, EDGE, cutoff_hz=400)


def test_progress_frf_and_a_cancel_before_the_next_repeat():
    """Each repeat is reported as it ends, with the response its drive was learnt through; a cancel
    stops before the next repeat, keeping the repeats done and the best drive so far."""
    seen = []
    result = iterate_drive(BENCH, SHORT, iterations=5, progress=seen.append, cancelled=lambda: len(seen) >= 2)
    assert result.stopped == "cancelled" and [i.index for i in seen] == [0, 1] == [i.index for i in result.iterations]
    assert seen[0].frf is None
    frf = seen[1].frf
    assert 20 <= len(frf["freq_hz"]) <= FRF_POINTS and frf["freq_hz"] == sorted(frf["freq_hz"])
    assert frf["magnitude"][0] == pytest.approx(1.0, abs=0.05)  # the loop follows a slow drive
    assert set(frf["coherence"]) == {0.0}  # the first correction knows the model alone
    assert result.kept[-1].index == 1 and result.drive_n is not result.target_n
    final = final_figures(BENCH, SHORT, result, model_only=True)
    assert final["stopped"] == "cancelled" and final["iterations_run"] == 1 and final["reduction"] > 5
    assert final["drive_saturation"]["feasible"] is True and 0 < final["drive_saturation"]["min_margin"] < 1


def test_the_drive_has_its_own_saturation_margin():
    """A drive asks for more than its target where it compensates the loop's lag: its margin is less than the profile's."""
    result = iterate_drive(BENCH, EDGE, iterations=2)
    profile_margin = drive_feasibility(BENCH, EDGE, result.target_n).min_margin
    drive_margin = drive_feasibility(BENCH, EDGE, result.drive_n).min_margin
    assert 0 < profile_margin < 0.01 and drive_margin < profile_margin
    assert not drive_feasibility(BENCH, EDGE, 1.2 * result.drive_n).feasible


def test_the_first_harmonic_reads_a_sine_amplitude_and_phase():
    t = np.arange(5000) * 0.001
    value = first_harmonic(3.0 * np.cos(2 * np.pi * 5 * t - 0.5) + 1.0, 0.001, 5.0)
    assert abs(value) == pytest.approx(3.0, rel=1e-9) and np.angle(value) == pytest.approx(-0.5, abs=1e-9)
    assert sine_frequency_hz(EDGE) == 1 and sine_frequency_hz(CHIRP) is None


def test_compensate_on_the_command_line():
    done = subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "compensate", str(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml"), "--model-only", "--iterations", "2", "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["method"] == "drive" and result["model_only"] is True and result["saturated"] is False
    assert [i["index"] for i in result["iterations"]] == [0, 1, 2]
    assert result["iterations"][0]["harmonic_error_pct"] > 5 and result["final"]["harmonic_error_pct"] < 1
    assert result["final"]["noise_floor_n"] == 0.0 and result["final"]["reduction"] > 10
    assert result["final"]["drive_saturation"]["feasible"] is True and "saturation margin" not in done.stderr
    noisy = subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "compensate", str(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml"), "--iterations", "1", "--json"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert noisy.returncode == 0, noisy.stderr
    noisy = json.loads(noisy.stdout)
    final, floor_n = noisy["final"], noisy["final"]["noise_floor_n"]
    # the interface's rms_error_n is the noise-free force's; the measured one carries the sensor noise beside it
    assert noisy["judged_on"] == "force_true_n" and floor_n > 0
    for figures in (*noisy["iterations"], final):
        assert figures["rms_error_measured_n"] ** 2 == pytest.approx(figures["rms_error_n"] ** 2 + floor_n**2, rel=0.1)
    assert final["initial_rms_error_measured_n"] > final["initial_rms_error_n"]
    bad = subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "compensate", str(REPO / "profiles" / "thesis" / "loading-10kn-1hz.yaml")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert bad.returncode == 2 and bad.stderr.startswith("loadsim compensate: ") and "Traceback" not in bad.stderr
